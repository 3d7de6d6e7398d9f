//! The closed loop through each robot protocol, end to end on loopback:
//! tracker → link → `beadtrack robot-emulator` → pose → simulator → frame.
//! Each must track as well as `--robot sim`.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_beadtrack"));
    c.current_dir(repo());
    c
}

/// The shipped job config, with a faster correction speed and gain so that
/// the test is quick: a 7 mm step settles to 0.02 mm in about 60 ms at
/// 100 /s instead of 240 ms at the default 25 /s (these tests took 51 s at
/// 25 /s, 27 s at 100). Not for path correction, which runs at the
/// program's speed whatever the gain, and whose lateral loop a frame's
/// delay makes ring at 100 /s.
fn config(dir: &Path) -> PathBuf {
    config_named(dir, "track", "\n[robot.control]\nkp_per_s = 100.0\n")
}

/// The shipped job config at 200 mm/s, with `extra`, as `dir/NAME.toml`.
fn config_named(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("configs/track.toml")).unwrap();
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!("{text}\n[robot]\nsettle_timeout_s = 1.0\n\n[robot.safety]\nmax_speed_mm_s = 200.0\n{extra}"),
    )
    .unwrap();
    p
}

/// These runs are real time: one at a time, so that they do not starve each other of the 2 cores.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `track --robot LINK` against `robot-emulator PROTOCOL`; returns the summary and the emulator's report.
fn through(link: &str, protocol: &str, extra: &[&str], emu_extra: &[&str], dir: &Path) -> (Value, Value) {
    let cfg = config(dir);
    through_configs(link, protocol, extra, emu_extra, dir, (&cfg, &cfg))
}

/// As [`through`], with the job config of `track` and that of the emulator.
fn through_configs(
    link: &str,
    protocol: &str,
    extra: &[&str],
    emu_extra: &[&str],
    dir: &Path,
    (cfg, emu_cfg): (&Path, &Path),
) -> (Value, Value) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let out = dir.join(format!("run-{protocol}-{}", cfg.file_stem().unwrap().to_string_lossy()));
    let mut track = bin()
        .args(["track", "--robot", link, "--json", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(track.stderr.take().unwrap());
    let mut line = String::new();
    let addr = loop {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "track ended before listening");
        if let Some(i) = line.find("listening on ") {
            break line[i + 13..].split(';').next().unwrap().trim().to_string();
        }
    };
    let emu = bin()
        .args([
            "robot-emulator",
            protocol,
            "--sensor",
            &addr,
            "--quit-when-silent-s",
            "0.5",
            "--config",
            emu_cfg.to_str().unwrap(),
        ])
        .args(emu_extra)
        .output()
        .unwrap();
    assert!(emu.status.success(), "{}", String::from_utf8_lossy(&emu.stderr));
    let done = track.wait_with_output().unwrap();
    assert!(done.status.success());
    let summary: Value = serde_json::from_slice(&done.stdout).unwrap();
    (summary, serde_json::from_slice(&emu.stdout).unwrap())
}

fn sim(dir: &Path) -> Value {
    // Not beside a real-time run either: it takes a core.
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let out = dir.join("run-sim");
    let o = bin().args(["track", "--json", "--out", out.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success());
    serde_json::from_slice(&o.stdout).unwrap()
}

fn as_good_as(s: &Value, reference: &Value, what: &str) {
    assert_eq!(s["stop_reason"], "bead_end", "{what}: {s}");
    let (m, r) = (s["mean_offset_mm"].as_f64().unwrap(), reference["mean_offset_mm"].as_f64().unwrap());
    assert!(m <= r + 0.05 && s["max_offset_mm"].as_f64().unwrap() < 0.5, "{what}: mean {m} vs sim {r}: {s}");
    let (n, rn) = (s["images"].as_i64().unwrap(), reference["images"].as_i64().unwrap());
    assert!((n - rn).abs() <= 2, "{what}: {n} images vs sim {rn}");
}

#[test]
fn each_protocol_tracks_as_well_as_the_simulated_robot() {
    let tmp = tempfile::tempdir().unwrap();
    let reference = sim(tmp.path());
    let (egm, emu) = through("egm://127.0.0.1:0", "egm", &[], &[], tmp.path());
    as_good_as(&egm, &reference, "egm pose");
    // The link answers the controller's cycles: at most 10 % missed, nothing
    // malformed or non-finite. Three threads share the 2 cores here (tracker,
    // link, controller), and 3.2 to 3.8 % of the 4 ms cycles were answered late
    // in some runs; the reply latency itself is measured by `beadtrack soak link`.
    assert!(emu["missing"].as_u64().unwrap() * 10 <= emu["cycles"].as_u64().unwrap(), "{emu}");
    assert_eq!((emu["malformed"].as_u64(), emu["non_finite"].as_u64()), (Some(0), Some(0)), "{emu}");
    // 200 mm/s at 4 ms: at most 0.8 mm a cycle.
    assert!(emu["max_step_mm"].as_f64().unwrap() <= 0.8 + 1e-6, "{emu}");
    let (rsi, emu) = through("rsi://127.0.0.1:0", "rsi", &[], &[], tmp.path());
    as_good_as(&rsi, &reference, "rsi");
    assert_eq!((emu["wrong_echo"].as_u64(), emu["malformed"].as_u64()), (Some(0), Some(0)), "{emu}");
    let (rapid, emu) = through("rapid://127.0.0.1:0", "rapid", &[], &[], tmp.path());
    as_good_as(&rapid, &reference, "rapid");
    assert_eq!(emu["frames"], rapid["images"], "{emu}");
    // The link's counters and events are in the run directory.
    let link: Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("run-egm-track/link.json")).unwrap()).unwrap();
    assert!(link["stats"]["replies"].as_u64().unwrap() > 100, "{link}");
}

#[test]
fn a_camera_off_the_tool_point_is_placed_by_the_calibration() {
    let tmp = tempfile::tempdir().unwrap();
    let reference = sim(tmp.path());
    let plain = config(tmp.path());
    // The controller's tool point is 45 mm beside the image centre (seq1a's camera: 0.1 mm/px).
    let offset = tmp.path().join("offset.toml");
    let text = std::fs::read_to_string(&plain).unwrap();
    std::fs::write(&offset, format!("{text}\n[calibration]\nmm_per_px = 0.1\ncamera_offset_mm = [0.0, 45.0]\n"))
        .unwrap();
    for (link, protocol) in [("egm://127.0.0.1:0", "egm"), ("rapid://127.0.0.1:0", "rapid")] {
        let (s, emu) = through_configs(link, protocol, &[], &[], tmp.path(), (&offset, &offset));
        as_good_as(&s, &reference, &format!("{protocol} with the camera off the tool point"));
        // The emulator reports where its camera ended: the poses agree.
        let log = std::fs::read_to_string(tmp.path().join(format!("run-{protocol}-offset/log.jsonl"))).unwrap();
        let last: Value = serde_json::from_str(log.lines().last().unwrap()).unwrap();
        let (a, b) = (&emu["final_pose"], &last["step"]["pose"]);
        let d = (a["x_mm"].as_f64().unwrap() - b["x_mm"].as_f64().unwrap())
            .hypot(a["y_mm"].as_f64().unwrap() - b["y_mm"].as_f64().unwrap());
        assert!(d < 25.0, "{protocol}: the robot's camera ended at {a}, the log's last frame at {b}");
    }
    // A link that took the tool point for the camera would look 45 mm beside the bead.
    let (s, _) = through_configs("egm://127.0.0.1:0", "egm", &[], &[], tmp.path(), (&plain, &offset));
    assert_ne!(s["stop_reason"], "bead_end", "{s}");
}

#[test]
fn path_correction_tracks_a_straight_bead_on_its_own_program() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config_named(tmp.path(), "track", "");
    let (s, emu) = through_configs(
        "egm://127.0.0.1:0",
        "egm",
        &["--egm-mode", "path"],
        &["--mode", "path", "--path-speed-mm-s", "25", "--path-length-mm", "300"],
        tmp.path(),
        (&cfg, &cfg),
    );
    assert_eq!(s["stop_reason"], "bead_end", "{s}");
    // The program moves on between frames: the last frame, past the bead's
    // end, may overshoot by up to one frame period of travel (25 mm/s x 40 ms
    // = 1 mm); it measured 0.37 to 0.63 mm, depending on the machine's load.
    assert!(s["mean_offset_mm"].as_f64().unwrap() < 0.1 && s["max_offset_mm"].as_f64().unwrap() < 1.0, "{s}");
    assert!(emu["max_lateral_mm"].as_f64().unwrap() <= 5.0, "{emu}");
}

#[test]
fn a_lossy_link_still_tracks_and_logs_what_it_saw() {
    let tmp = tempfile::tempdir().unwrap();
    let (s, _) = through(
        "rsi://127.0.0.1:0",
        "rsi",
        &[],
        &["--drop", "0.2", "--duplicate", "0.05", "--reorder", "0.05", "--garbage", "0.05", "--seed", "0"],
        tmp.path(),
    );
    assert_eq!(s["stop_reason"], "bead_end", "{s}");
    assert!(s["mean_offset_mm"].as_f64().unwrap() < 0.1, "{s}");
    let link: Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("run-rsi-track/link.json")).unwrap()).unwrap();
    let st = &link["stats"];
    assert!(
        st["malformed"].as_u64().unwrap() > 0
            && st["stale"].as_u64().unwrap() > 0
            && st["skipped"].as_u64().unwrap() > 0,
        "{st}"
    );
    let log = std::fs::read_to_string(tmp.path().join("run-rsi-track/log.jsonl")).unwrap();
    assert!(log.contains("\"robot_events\"") && log.contains("\"malformed\""), "events in the run log");
}

#[test]
fn bad_robot_arguments_are_clear_errors() {
    for (arg, want) in
        [("ftp://x:1", "unknown robot link"), ("egm://nowhere", "not a HOST:PORT"), ("egm", "expected sim")]
    {
        let o = bin().args(["track", "--robot", arg]).output().unwrap();
        assert_eq!(o.status.code(), Some(2));
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(want), "{arg}: {e}");
    }
}

#[test]
fn a_controller_that_never_connects_is_an_error_not_an_empty_success() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("t.toml");
    std::fs::write(&cfg, "[robot]\nconnect_timeout_s = 0.3\n").unwrap();
    let dir = tmp.path().join("run");
    let o = bin()
        .args([
            "track",
            "--robot",
            "egm://127.0.0.1:0",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("took no frame") && e.contains("no packet from the controller"), "{e}");
    assert!(!String::from_utf8_lossy(&o.stdout).contains("NaN"));
    // The run directory is still consistent: its config, an empty log and the link's record.
    for f in ["config.toml", "log.jsonl", "summary.json", "link.json"] {
        assert!(dir.join(f).is_file(), "{f}");
    }
}
