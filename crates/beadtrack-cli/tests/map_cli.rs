//! `beadtrack map` on a tracked run: the mosaic in mm with its sidecar, the
//! bead's profile along its length, the screen's flags, the pictures; gaps
//! placed in a plate are found, a clean bead gets no flag, registration
//! undoes a robot's pose errors (a `--plate-image` run against its truth
//! axis: `track_cli.rs`); a missing frame, a pose glitch and a single frame are
//! mapped as far as they go and said; a capture (no poses) and a map over
//! the memory bound are refused.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn beadtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beadtrack"))
        .args(args)
        .current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.."))
        .output()
        .unwrap()
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_tracked_run_maps_to_a_mosaic_and_a_bead_profile() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let r = run.to_str().unwrap();
    assert!(beadtrack(&["track", "--out", r]).status.success());
    let out = beadtrack(&["map", "--json", r]);
    assert!(out.status.success(), "{}", err(&out));
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["mm_per_px"], 0.1);
    assert_eq!(info["frames_left_out"].as_array().unwrap().len(), 0);
    // A clean bead: no flag.
    assert_eq!(info["flags"], 0, "{info}");
    for f in ["map.png", "profile.svg", "mosaic.png"] {
        assert!(run.join("map").join(f).is_file(), "{f}");
    }
    // seq1a's bead runs 266 mm along x: the map spans it, a camera's height across.
    let ext = info["extent_mm"].as_array().unwrap();
    assert!(ext[0].as_f64().unwrap() > 266.0 && ext[1].as_f64().unwrap() < 120.0, "{info}");
    let img = beadtrack_io::read_frame(&run.join("map/mosaic16.png")).unwrap();
    assert_eq!(
        (img.width() as u64, img.height() as u64),
        (info["width_px"].as_u64().unwrap(), info["height_px"].as_u64().unwrap())
    );
    assert!(run.join("map/mosaic.png").is_file());
    let bead: Value = serde_json::from_str(&std::fs::read_to_string(run.join("map/bead.json")).unwrap()).unwrap();
    let (n, found) = (bead["stations"].as_u64().unwrap(), bead["stations_with_bead"].as_u64().unwrap());
    assert!(n > 250 && found as f64 > 0.95 * n as f64, "{found} of {n} stations");
    // Against the simulated plate's true edges (seq1a: 3 mm wide, wobbling edges).
    let t = &info["truth"];
    assert!(t["centreline_rms_mm"].as_f64().unwrap() < 0.1, "{t}");
    assert!(t["width_rms_mm"].as_f64().unwrap() < 0.3, "{t}");
    let csv = std::fs::read_to_string(run.join("map/bead.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, n + 1);
    assert!(
        csv.starts_with("s_mm,guide_x_mm,guide_y_mm,centre_x_mm,centre_y_mm,width_mm,deviation_mm,contrast,covered")
    );
    // The report shows the map.
    assert!(beadtrack(&["report", r]).status.success());
    let html = std::fs::read_to_string(run.join("report.html")).unwrap();
    assert!(html.contains("Bead map") && html.contains("No flags"), "no map section in the report");

    // A frame gone from the run: mapped without it, and said.
    std::fs::remove_file(run.join("frames/frame_00003.png")).unwrap();
    let out = beadtrack(&["map", "--json", "--out", tmp.path().join("m2").to_str().unwrap(), r]);
    assert!(out.status.success(), "{}", err(&out));
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["frames_left_out"][0]["frame"], 3, "{info}");
    assert!(info["frames_left_out"][0]["why"].as_str().unwrap().contains("unreadable"), "{info}");
    assert!(err(&out).contains("frame 3"), "{}", err(&out));

    // A pose glitch: frame 10 logged 25 mm off its course. Left out, and said.
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    let glitched: Vec<String> = log
        .lines()
        .map(|l| {
            let mut v: Value = serde_json::from_str(l).unwrap();
            if v["step"]["index"] == 10 {
                let y = v["step"]["pose"]["y_mm"].as_f64().unwrap();
                v["step"]["pose"]["y_mm"] = serde_json::json!(y + 25.0);
            }
            v.to_string()
        })
        .collect();
    std::fs::write(run.join("log.jsonl"), glitched.join("\n") + "\n").unwrap();
    let out = beadtrack(&["map", "--json", "--out", tmp.path().join("m4").to_str().unwrap(), r]);
    assert!(out.status.success(), "{}", err(&out));
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    let left: Vec<&Value> = info["frames_left_out"].as_array().unwrap().iter().collect();
    assert!(left.iter().any(|l| l["frame"] == 10 && l["why"].as_str().unwrap().contains("jumps")), "{info}");
    assert_eq!(info["flags"], 0, "the glitch left no mark: {info}");

    // A single frame: a map of it, the bead across it.
    let first = log.lines().next().unwrap();
    std::fs::write(run.join("log.jsonl"), format!("{first}\n")).unwrap();
    let out = beadtrack(&["map", "--json", "--out", tmp.path().join("m5").to_str().unwrap(), r]);
    assert!(out.status.success(), "{}", err(&out));
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["frames"], 1, "{info}");
    assert!(info["bead_found"].as_u64().unwrap() >= 20, "a 32 mm frame shows 20 mm of bead at least: {info}");

    // Over the memory bound: refused with the size it would need.
    let out = beadtrack(&["map", "--max-pixels", "1000", "--out", tmp.path().join("m3").to_str().unwrap(), r]);
    assert_eq!(out.status.code(), Some(1));
    assert!(err(&out).contains("pixels") && err(&out).contains("MB"), "{}", err(&out));
}

#[test]
fn a_capture_has_no_poses_to_map() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let c = cap.to_str().unwrap();
    assert!(beadtrack(&["capture", "--camera", "synthetic:fps=200", "--frames", "3", "-o", c]).status.success());
    let out = beadtrack(&["map", c]);
    assert_eq!(out.status.code(), Some(1));
    assert!(err(&out).contains("no poses"), "{}", err(&out));
}

#[test]
fn placed_gaps_are_found_and_registration_undoes_pose_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("gaps");
    let r = run.to_str().unwrap();
    // `track --map` makes the map at the end of the run.
    let out = beadtrack(&["track", "-q", "--scenario-file", "scenarios/map/gaps.toml", "--out", r, "--map"]);
    assert!(out.status.success(), "{}", err(&out));
    let bead: Value = serde_json::from_str(&std::fs::read_to_string(run.join("map/bead.json")).unwrap()).unwrap();
    let g = &bead["truth"]["gaps"];
    assert_eq!(g["recall_3mm"], 1.0, "{g}");
    assert_eq!(g["precision"], 1.0, "{g}");
    let flags = bead["flags"].as_array().unwrap();
    assert!(flags.iter().all(|f| f["kind"] == "gap" && !f["frames"].as_array().unwrap().is_empty()), "{flags:?}");
    // 3, 5, 8 and 4 mm, each within a station step.
    let mut lengths: Vec<f64> = flags.iter().map(|f| f["length_mm"].as_f64().unwrap()).filter(|&l| l >= 3.0).collect();
    lengths.sort_by(f64::total_cmp);
    assert_eq!(lengths.len(), 4, "{flags:?}");
    for (got, want) in lengths.iter().zip([3.0, 4.0, 5.0, 8.0]) {
        assert!((got - want).abs() <= 1.0, "{got} for {want}");
    }

    let run = tmp.path().join("noise");
    let r = run.to_str().unwrap();
    assert!(
        beadtrack(&["track", "-q", "--scenario-file", "scenarios/map/pose-noise.toml", "--out", r]).status.success()
    );
    let on: Value = serde_json::from_slice(&beadtrack(&["map", "--json", r]).stdout).unwrap();
    let off: Value = serde_json::from_slice(
        &beadtrack(&["map", "--json", "--no-register", "--out", tmp.path().join("off").to_str().unwrap(), r]).stdout,
    )
    .unwrap();
    let placed = |v: &Value| v["truth"]["registration"]["placed_rms_mm"].as_f64().unwrap();
    let logged = on["truth"]["registration"]["logged_pose_rms_mm"].as_f64().unwrap();
    assert!(logged > 0.3, "{on}");
    assert!((placed(&off) - logged).abs() < 1e-9, "unregistered frames sit at their logged poses");
    assert!(placed(&on) < 0.3 * logged, "registered {} of logged {logged}", placed(&on));
    assert!(on["truth"]["centreline_rms_mm"].as_f64().unwrap() < off["truth"]["centreline_rms_mm"].as_f64().unwrap());
}

#[test]
fn the_job_configs_map_section_sets_the_screen_and_flags_override_it() {
    let tmp = tempfile::tempdir().unwrap();
    let shipped =
        std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/track.toml")).unwrap();
    // seq1a's bead is 3 mm wide: against a drawing's 2.0 ± 0.3 mm it is too wide all along.
    let job = tmp.path().join("job.toml");
    std::fs::write(&job, shipped.replace("min_gap_mm = 2.0 ", "width_mm = 2.0\nwidth_tol_mm = 0.3\nmin_gap_mm = 2.0 "))
        .unwrap();
    let run = tmp.path().join("run");
    let r = run.to_str().unwrap();
    let out = beadtrack(&["track", "--config", job.to_str().unwrap(), "--map", "--out", r]);
    assert!(out.status.success(), "{}", err(&out));
    let bead: Value = serde_json::from_str(&std::fs::read_to_string(run.join("map/bead.json")).unwrap()).unwrap();
    let flags = bead["flags"].as_array().unwrap();
    assert!(!flags.is_empty() && flags.iter().all(|f| f["kind"] == "width"), "{flags:?}");
    // The run keeps its [map]; a flag overrides it.
    let out = beadtrack(&["map", "--json", "--width-mm", "3.0", "--out", tmp.path().join("m").to_str().unwrap(), r]);
    assert!(out.status.success(), "{}", err(&out));
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["flags"], 0, "{info}");
    // A bad value names its key and its flag, from a config and from the command line.
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, "[map]\nstep_mm = 0.0\n").unwrap();
    let out = beadtrack(&["track", "--config", bad.to_str().unwrap(), "--out", tmp.path().join("b").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(err(&out).contains("[map] step_mm (--step-mm) 0: at least 0.01 mm"), "{}", err(&out));
    let out = beadtrack(&["map", "--min-gap-mm=-1", r]);
    assert_eq!(out.status.code(), Some(1));
    assert!(err(&out).contains("[map] min_gap_mm (--min-gap-mm) -1: 0 or more mm"), "{}", err(&out));
}
