//! Live cameras end to end, with the synthetic camera (no hardware): `capture`
//! records a sequence that `detect` and `replay` read back; `track --camera`
//! closes the loop through the capture thread, records every camera frame with
//! `--record all`, holds the robot while frames are missing and logs it, and
//! stops cleanly, its run directory complete, when the camera is unplugged;
//! its recording, replayed, maps (`beadtrack map`).
//! The GenICam path against a genuine GigE Vision peer is `camera_gige.rs`.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn beadtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beadtrack")).args(args).current_dir(repo()).output().unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn pngs(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png"))
        .count()
}

#[test]
fn capture_records_a_sequence_that_detect_and_replay_read_back() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("cap");
    let d = dir.to_str().unwrap();
    let out = beadtrack(&["capture", "--camera", "synthetic:fps=100", "--frames", "12", "-o", d, "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["frames"], 12);
    assert_eq!(summary["stop"], "frames");
    assert_eq!(pngs(&dir.join("frames")), 12);
    let log = lines(&dir.join("capture.jsonl"));
    assert_eq!(log.len(), 12);
    let ids: Vec<u64> = log.iter().map(|l| l["frame_id"].as_u64().unwrap()).collect();
    let stamps: Vec<u64> = log.iter().map(|l| l["timestamp_ns"].as_u64().unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[1] > w[0]) && stamps.windows(2).all(|w| w[1] > w[0]), "{ids:?} {stamps:?}");
    assert!(log.iter().all(|l| l["width"] == 320 && l["height"] == 256 && l["sample"] == "u16"));
    let meta: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("capture.json")).unwrap()).unwrap();
    assert_eq!(meta["capture"]["camera_dropped"], 0);

    // detect takes the capture directory for its frames.
    let out = beadtrack(&["detect", d]);
    assert!(out.status.success(), "{}", stderr(&out));
    let det: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(det.len(), 12);
    assert!(det.iter().all(|l| l["found"] == true), "the synthetic camera walks along a bead");

    // replay runs the tracker over them.
    let out = beadtrack(&["replay", "--json", "--tracker", "thesis", "--mm-per-px", "0.1", d]);
    assert!(out.status.success(), "{}", stderr(&out));
    let rep: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rep.len(), 12);
    assert_eq!(rep.iter().map(|l| l["frame_id"].as_u64().unwrap()).collect::<Vec<_>>(), ids);
    assert!(rep.iter().all(|l| l["found"] == true && l["action"] == "move"), "{rep:?}");
    // Without a scale, a capture cannot be tracked in mm.
    let out = beadtrack(&["replay", d]);
    assert!(!out.status.success() && stderr(&out).contains("--mm-per-px"), "{}", stderr(&out));
}

#[test]
fn an_unplugged_camera_stops_the_capture_with_every_frame_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("cap");
    let out = beadtrack(&[
        "capture",
        "--camera",
        "synthetic:fps=200,unplug_after=7",
        "--frames",
        "50",
        "-o",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("stopped after 7 of 50 frames: the camera is gone"), "{}", stderr(&out));
    assert_eq!(pngs(&dir.join("frames")), 7);
    assert_eq!(lines(&dir.join("capture.jsonl")).len(), 7);
    let meta: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("capture.json")).unwrap()).unwrap();
    assert!(meta["stop"].as_str().unwrap().starts_with("camera_lost"), "{meta}");
}

#[test]
fn track_with_a_live_camera_closes_the_loop_and_records_every_camera_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let d = dir.to_str().unwrap();
    let out = beadtrack(&["track", "--camera", "synthetic:fps=100", "--record", "all", "--json", "--out", d]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["stop_reason"], "bead_end", "{s}");
    assert!(s["mean_offset_mm"].as_f64().unwrap() < 0.5, "{s}");
    let images = s["images"].as_u64().unwrap() as usize;
    let log = lines(&dir.join("log.jsonl"));
    assert_eq!(log.len(), images);
    // Each frame carries the camera's id; the tracker took newer frames each time.
    let ids: Vec<u64> = log.iter().map(|l| l["camera"]["frame_id"].as_u64().unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[1] > w[0]), "{ids:?}");
    // --record all: every frame the camera sent, at least those the tracker used.
    let all = lines(&dir.join("camera.jsonl"));
    assert_eq!(pngs(&dir.join("camera")), all.len());
    assert!(all.len() >= images, "{} < {images}", all.len());
    let recorded: Vec<u64> = all.iter().map(|l| l["frame_id"].as_u64().unwrap()).collect();
    assert!(ids.iter().all(|i| recorded.contains(i)), "a used frame is missing from camera/");
    let cam: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("camera.json")).unwrap()).unwrap();
    assert_eq!(cam["stats"]["record_dropped"], 0, "{cam}");
    // The frames the tracker used replay exactly.
    let out = beadtrack(&["replay", d]);
    assert!(out.status.success(), "{}{}", String::from_utf8_lossy(&out.stdout), stderr(&out));
    // The live recording, replayed, maps (issue #12): its frames came from the
    // camera's thread, matched to poses by arrival.
    let out = beadtrack(&["map", "--json", d]);
    assert!(out.status.success(), "{}", stderr(&out));
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["frames"].as_u64().unwrap() as usize, images, "{info}");
    let (found, stations) = (info["bead_found"].as_f64().unwrap(), info["bead_stations"].as_f64().unwrap());
    assert!(stations > 200.0 && found > 0.9 * stations, "{info}");
    assert_eq!(info["flags"], 0, "{info}");
    if !info["truth"].is_null() {
        assert!(info["truth"]["centreline_rms_mm"].as_f64().unwrap() < 0.2, "{info}");
    }
}

#[test]
fn missing_frames_hold_the_robot_in_the_log_and_an_unplug_stops_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    // 8 frames a second, waited for 40 ms: most captures time out first.
    let out = beadtrack(&[
        "track",
        "--camera",
        "synthetic:fps=8,unplug_after=6",
        "--frame-timeout-ms",
        "40",
        "--settle-frames",
        "0",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("unplugged after 6 frames") && err.contains("complete up to its last frame"), "{err}");
    assert!(err.contains("the robot holds"), "{err}");
    let log = lines(&dir.join("log.jsonl"));
    assert!(!log.is_empty() && log.len() <= 6, "{}", log.len());
    let held: Vec<&Value> = log.iter().filter(|l| l.get("camera_holds").is_some()).collect();
    assert!(!held.is_empty(), "no hold logged");
    for l in held {
        let holds = l["camera_holds"].as_array().unwrap();
        assert_eq!(l["step"]["missed_before"].as_u64().unwrap() as usize, holds.len());
        assert!(holds[0].as_str().unwrap().contains("within 40 ms"), "{holds:?}");
    }
    assert!(dir.join("summary.json").is_file() && dir.join("camera.json").is_file());
    assert_eq!(pngs(&dir.join("frames")), log.len());
}

#[test]
fn camera_mistakes_are_clear_errors() {
    for (args, want, code) in [
        (&["capture", "--camera", "webcam", "--frames", "1", "-o", "x"][..], "expected synthetic", 2),
        (&["capture", "--camera", "synthetic:fps=-3", "-o", "x"][..], "expected fps=HZ", 2),
        (&["capture", "--camera", "synthetic", "--roi", "1,2,3", "-o", "x"][..], "expected X,Y,W,H", 2),
        (&["track", "--camera", "v4l:0"][..], "a real camera rides on a real robot", 1),
        (&["track", "--record", "all"][..], "give --camera", 1),
        (&["detect", "--frames", "3"][..], "--camera", 2),
    ] {
        let out = beadtrack(args);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(want), "{args:?}: {}", stderr(&out));
    }
    // A camera this build lacks says how to get it.
    #[cfg(not(feature = "aravis"))]
    {
        let tmp = tempfile::tempdir().unwrap();
        let out = beadtrack(&["capture", "--camera", "aravis", "-o", tmp.path().join("c").to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(1));
        assert!(
            stderr(&out).contains("--features aravis") && stderr(&out).contains("libaravis-dev"),
            "{}",
            stderr(&out)
        );
    }
    #[cfg(not(feature = "v4l"))]
    {
        let tmp = tempfile::tempdir().unwrap();
        let out = beadtrack(&["capture", "--camera", "v4l:/dev/video0", "-o", tmp.path().join("c").to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(1));
        assert!(stderr(&out).contains("--features v4l"), "{}", stderr(&out));
    }
}

#[test]
fn live_detection_writes_a_line_and_an_overlay_per_camera_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let overlay = tmp.path().join("overlay");
    let out = beadtrack(&[
        "detect",
        "--camera",
        "synthetic:fps=100",
        "--frames",
        "4",
        "--overlay",
        overlay.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let det: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(det.len(), 4);
    let ids: Vec<u64> = det.iter().map(|l| l["camera"]["frame_id"].as_u64().unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[1] > w[0]), "{ids:?}");
    assert!(det.iter().all(|l| l["found"] == true && l["width"] == 320));
    assert_eq!(pngs(&overlay), 4);
    assert!(overlay.join("live_f00003.overlay.png").is_file());
}
