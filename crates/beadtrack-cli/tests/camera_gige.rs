//! `beadtrack cameras`, `capture`, `detect` and `replay` against a genuine
//! GigE Vision peer: Aravis's fake camera (`arv-fake-gv-camera-0.8`, Debian
//! `aravis-tools`) on the loopback interface of a network namespace made for
//! the test (`unshare -n`), so that discovery never reaches a real network.
//! The fake camera is then stopped mid-capture: an unplugged camera. Needs
//! `--features aravis`; a missing tool fails the test with what to install.
#![cfg(feature = "aravis")]
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

/// Runs `script` in a fresh network namespace with the fake camera serving
/// on 127.0.0.1 (`$BT` is beadtrack, `$CAM` the fake camera's pid).
fn in_namespace(script: &str) -> Output {
    for tool in ["unshare", "ip", "arv-fake-gv-camera-0.8"] {
        let found = Command::new("sh").arg("-c").arg(format!("command -v {tool}")).output().unwrap().status.success();
        assert!(found, "`{tool}` is not installed: apt-get install aravis-tools iproute2 util-linux");
    }
    let full = format!(
        "ip link set lo up || exit 99\n\
         arv-fake-gv-camera-0.8 -i 127.0.0.1 -s GV07 & CAM=$!\n\
         sleep 1\n\
         {script}\n\
         rc=$?; kill $CAM 2>/dev/null; exit $rc"
    );
    let out = Command::new("unshare")
        .args(["-n", "sh", "-c", &full])
        .env("BT", env!("CARGO_BIN_EXE_beadtrack"))
        .output()
        .unwrap();
    assert_ne!(out.status.code(), Some(99), "cannot bring up loopback in a network namespace (needs CAP_SYS_ADMIN)");
    out
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn cameras_lists_and_capture_records_the_fake_gige_camera_for_detect_and_replay() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("cap");
    let out = in_namespace(&format!(
        "\"$BT\" cameras --json || exit 1\n\
         \"$BT\" detect --camera aravis:127.0.0.1 --frames 3 --overlay {0}.overlay > {0}.live.jsonl || exit 1\n\
         \"$BT\" capture --camera aravis:127.0.0.1 --pixel-format Mono16 --roi 0,0,320,256 --fps 50 \
         --exposure-us 2000 --frames 40 --json -o {0}",
        dir.display()
    ));
    let all = text(&out);
    assert!(out.status.success(), "{all}");
    assert!(all.contains("\"camera\":\"aravis:Aravis-Fake-GV07\""), "not listed: {all}");
    // Live detection: a line per frame, with the camera's ids, and its overlays.
    let live = lines(&tmp.path().join("cap.live.jsonl"));
    assert_eq!(live.len(), 3);
    assert!(live.iter().all(|l| l["camera"]["frame_id"].as_u64().is_some() && l["width"] == 512), "{live:?}");
    assert_eq!(std::fs::read_dir(tmp.path().join("cap.overlay")).unwrap().count(), 3);
    let summary: Value = all.lines().filter_map(|l| serde_json::from_str::<Value>(l).ok()).next_back().unwrap();
    assert_eq!(summary["frames"], 40, "{summary}");
    assert_eq!(summary["capture"]["camera_dropped"], 0, "{summary}");
    assert_eq!(summary["capture"]["incomplete"], 0, "{summary}");
    assert!(summary["description"].as_str().unwrap().contains("320x256 Mono16"), "{summary}");

    let log = lines(&dir.join("capture.jsonl"));
    assert_eq!(log.len(), 40);
    assert!(log.iter().all(|l| l["width"] == 320 && l["height"] == 256 && l["sample"] == "u16"));
    let ids: Vec<u64> = log.iter().map(|l| l["frame_id"].as_u64().unwrap()).collect();
    let stamps: Vec<u64> = log.iter().map(|l| l["timestamp_ns"].as_u64().unwrap()).collect();
    // GigE Vision ids are 16 bits and wrap from 65535 to 1.
    assert!(ids.windows(2).all(|w| w[1] == w[0] % 65535 + 1), "{ids:?}");
    assert!(stamps.windows(2).all(|w| w[1] > w[0]), "{stamps:?}");
    // --fps 50 took: 20 ms a frame on the camera's clock, against the fake
    // camera's default 40 ms (25 fps). The fake camera is a process on this
    // shared machine and slips under load (22.6 ms was seen), so the bound
    // tells the two rates apart without timing the machine.
    let period_ms = (stamps[39] - stamps[0]) as f64 / 39.0 * 1e-6;
    assert!((18.0..32.0).contains(&period_ms), "{period_ms} ms a frame");
    let frame = beadtrack_io::read_frame(&dir.join("frames/frame_00000.png")).unwrap();
    assert_eq!((frame.width(), frame.height()), (320, 256));

    // detect and replay read the capture back (the fake camera shows no bead).
    let bt = env!("CARGO_BIN_EXE_beadtrack");
    let det = Command::new(bt).arg("detect").arg(&dir).output().unwrap();
    assert!(det.status.success(), "{}", text(&det));
    assert_eq!(String::from_utf8_lossy(&det.stdout).lines().count(), 40);
    let rep = Command::new(bt).args(["replay", "--json", "--mm-per-px", "0.1"]).arg(&dir).output().unwrap();
    assert!(rep.status.success(), "{}", text(&rep));
    let rep: Vec<Value> =
        String::from_utf8_lossy(&rep.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rep.iter().map(|l| l["frame_id"].as_u64().unwrap()).collect::<Vec<_>>(), ids);
}

#[test]
fn a_camera_stopped_mid_capture_ends_it_cleanly_with_the_frames_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("cap");
    let out = in_namespace(&format!(
        "\"$BT\" capture --camera aravis:127.0.0.1 --fps 25 --frame-timeout-ms 500 --frames 100000 -o {} & BTP=$!\n\
         sleep 2; kill $CAM; wait $BTP",
        dir.display()
    ));
    let all = text(&out);
    eprintln!("{all}");
    assert_eq!(out.status.code(), Some(1), "{all}");
    assert!(all.contains("the capture stopped after") && all.contains("of 100000 frames"), "{all}");
    let meta: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("capture.json")).unwrap()).unwrap();
    let frames = meta["frames"].as_u64().unwrap();
    assert!(frames >= 10, "{meta}");
    assert_eq!(lines(&dir.join("capture.jsonl")).len() as u64, frames);
    let pngs = std::fs::read_dir(dir.join("frames"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png"))
        .count();
    assert_eq!(pngs as u64, frames);
}

#[test]
fn no_camera_at_the_address_and_a_format_it_lacks_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let out = in_namespace(&format!(
        "\"$BT\" capture --camera aravis:Nobody-0000 --frames 1 -o {0}/a; echo rc=$?\n\
         \"$BT\" capture --camera aravis:127.0.0.1 --pixel-format Mono12 --frames 1 -o {0}/b; echo rc=$?\n\
         \"$BT\" capture --camera aravis:127.0.0.1 --roi 0,0,4000,4000 --frames 1 -o {0}/c; echo rc=$?",
        tmp.path().display()
    ));
    let all = text(&out);
    assert_eq!(all.matches("rc=1").count(), 3, "{all}");
    assert!(all.contains("no camera Nobody-0000"), "{all}");
    assert!(all.contains("does not offer pixel format Mono12; it offers") && all.contains("Mono16"), "{all}");
    assert!(all.contains("region 4000x4000: the camera takes"), "{all}");
}

#[test]
fn track_takes_the_gige_camera_with_an_egm_robot_and_logs_each_frames_camera_id() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let out = in_namespace(&format!(
        "\"$BT\" track --camera aravis:127.0.0.1 --fps 50 --robot egm://127.0.0.1:6510 --json --out {0} > {0}.json & T=$!\n\
         sleep 0.5\n\
         \"$BT\" robot-emulator egm --sensor 127.0.0.1:6510 --quit-when-silent-s 0.5 > /dev/null\n\
         wait $T",
        dir.display()
    ));
    let all = text(&out);
    assert!(out.status.success(), "{all}");
    let s: Value = serde_json::from_str(&std::fs::read_to_string(tmp.path().join("run.json")).unwrap()).unwrap();
    // The fake camera shows no bead: the tracker stops for want of one.
    assert!(["no_bead", "lost"].contains(&s["stop_reason"].as_str().unwrap()), "{s}");
    // A live camera has no ground truth: no offsets are claimed.
    assert!(s["mean_offset_mm"].is_null() && s["offsets_mm"].as_array().unwrap().is_empty(), "{s}");
    let log = lines(&dir.join("log.jsonl"));
    assert_eq!(log.len() as u64, s["images"].as_u64().unwrap());
    assert!(log.iter().all(|l| l["truth"].is_null()));
    let ids: Vec<u64> = log.iter().map(|l| l["camera"]["frame_id"].as_u64().unwrap()).collect();
    assert!(ids.windows(2).all(|w| id_distance(w[0], w[1]) > 0), "{ids:?}");
    let run: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    assert_eq!((run["camera"].as_str(), run["ground_truth"].as_bool()), (Some("aravis:127.0.0.1"), Some(false)));
    assert!(dir.join("link.json").is_file() && dir.join("camera.json").is_file());
}

/// How far on a 16-bit GigE Vision id is from another (wrapping 65535 to 1).
fn id_distance(a: u64, b: u64) -> u64 {
    if b > a { b - a } else { b + 65535 - a }
}
