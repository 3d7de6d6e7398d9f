//! End-to-end tests of `beadtrack track`, `replay`, `eval` and `calibrate`.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn beadtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beadtrack")).args(args).current_dir(repo()).output().unwrap()
}

fn ok_json(out: &Output) -> Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Every file below `dir`.
fn walk(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() { out.extend(walk(&p)) } else { out.push(p) }
    }
    out
}

#[test]
fn track_records_a_complete_run_that_replays_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let s = ok_json(&beadtrack(&["track", "--json", "--out", dir.to_str().unwrap()]));
    for key in [
        "scenario",
        "tracker",
        "seed",
        "images",
        "mean_offset_mm",
        "max_offset_mm",
        "frac_below_1mm",
        "frac_below_2mm",
        "frac_below_5mm",
        "stop_reason",
        "end_error_mm",
        "run_dir",
    ] {
        assert!(!s[key].is_null(), "{key} missing: {s}");
    }
    assert_eq!(s["scenario"], "seq1a");
    assert_eq!(s["tracker"], "beadtrack", "the default tracker");
    let images = s["images"].as_u64().unwrap();
    assert!(images >= 5, "{s}");
    assert!(s["mean_offset_mm"].as_f64().unwrap() < 0.3, "the default straight plate tracks: {s}");
    assert_eq!(s["stop_reason"], "bead_end");
    assert!(s["end_error_mm"].as_f64().unwrap() < 2.0, "it stops at the bead's end: {s}");
    let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
    assert_eq!(log.lines().count() as u64, images);
    for (i, line) in log.lines().enumerate() {
        let v: Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["step"]["index"], i as u64);
        assert!(v["truth"]["offset_mm"].is_number() && v["step"]["decision"]["action"].is_string());
        assert!(dir.join("frames").join(format!("frame_{i:05}.png")).exists());
    }
    for f in ["config.toml", "scenario.toml", "summary.json"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    // Every file is written to a temporary name and renamed: none is left.
    let leftovers: Vec<_> = walk(&dir).into_iter().filter(|p| p.to_string_lossy().ends_with(".tmp")).collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let out = beadtrack(&["replay", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("identical"));
    // A run cut off mid-line (killed while writing) replays up to its last whole frame.
    let cut = tmp.path().join("cut");
    std::fs::create_dir_all(cut.join("frames")).unwrap();
    for f in ["config.toml", "scenario.toml", "run.json"] {
        std::fs::copy(dir.join(f), cut.join(f)).unwrap();
    }
    for i in 0..4 {
        let name = format!("frames/frame_{i:05}.png");
        std::fs::copy(dir.join(&name), cut.join(&name)).unwrap();
    }
    let whole: String = log.lines().take(3).map(|l| format!("{l}\n")).collect();
    let fourth = log.lines().nth(3).unwrap();
    std::fs::write(cut.join("log.jsonl"), format!("{whole}{}", &fourth[..fourth.len() / 2])).unwrap();
    let out = beadtrack(&["replay", cut.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}{err}", String::from_utf8_lossy(&out.stdout));
    assert!(err.contains("line 4 of log.jsonl is cut off") && err.contains("3 complete frames"), "{err}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("3 frames, identical"));
    // A changed frame is reported.
    let f0 = dir.join("frames/frame_00001.png");
    let blank = image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(320, 256, image::Luma([5000]));
    blank.save(&f0).unwrap();
    let out = beadtrack(&["replay", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("frame 1"));
}

#[test]
fn a_plate_edge_drags_the_thesis_tracker_off_but_not_beadtrack() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("t.toml");
    std::fs::write(&cfg, "[tracker]\nmax_images = 60\n").unwrap();
    let dir = tmp.path().join("run");
    let out = beadtrack(&[
        "track",
        "--tracker",
        "thesis",
        "--scenario",
        "edge-end",
        "--config",
        cfg.to_str().unwrap(),
        "--json",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    // The thesis's fate near a plate edge: it does not stop at the bead's end.
    assert!(s["end_error_mm"].as_f64().unwrap() > 10.0, "{s}");
    assert!(["max_images", "robot_refused"].contains(&s["stop_reason"].as_str().unwrap()), "{s}");
    // A robot that refuses the move (out of its working area) is an error exit; the image budget is not.
    let refused = s["stop_reason"] == "robot_refused";
    assert_eq!(out.status.code(), Some(if refused { 1 } else { 0 }), "{}", String::from_utf8_lossy(&out.stderr));
    // The beadtrack tracker tells the edge (a step) from the bead (a ridge) and stops at the end.
    let dir = tmp.path().join("run-beadtrack");
    let s = ok_json(&beadtrack(&["track", "--scenario", "edge-end", "--json", "--out", dir.to_str().unwrap()]));
    assert_eq!(s["stop_reason"], "bead_end", "{s}");
    assert!(s["end_error_mm"].as_f64().unwrap() < 2.0, "{s}");
    let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
    assert!(log.contains("single steps (plate edge or shadow border), not followed"), "the log gives the reason");
}

#[test]
fn bad_calibration_is_an_error_at_start_up() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("t.toml");
    for bad in ["[calibration]\nmm_per_px = 0.0\n", "[calibration]\nmm_per_px = 0.1\naxes = [[1.0, 0.0], [2.0, 0.0]]\n"]
    {
        std::fs::write(&cfg, bad).unwrap();
        let dir = tmp.path().join("never");
        let out = beadtrack(&["track", "--config", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(1));
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("calibration"),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!dir.exists(), "no run directory for a run that cannot start");
    }
}

#[test]
fn ctrl_c_ends_the_run_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let cfg = tmp.path().join("t.toml");
    std::fs::write(&cfg, "[tracker]\nmax_images = 100000\n").unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_beadtrack"))
        .args([
            "track",
            "--tracker",
            "thesis",
            "--scenario",
            "edge-end",
            "--json",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ])
        .current_dir(repo())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until frames are being written, then interrupt.
    for _ in 0..200 {
        if dir.join("frames/frame_00020.png").exists() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(25));
    }
    Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    let out = child.wait_with_output().unwrap();
    let s: Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    assert!(["cancelled", "robot_refused"].contains(&s["stop_reason"].as_str().unwrap()), "{s}");
    let lines = std::fs::read_to_string(dir.join("log.jsonl")).unwrap().lines().count() as u64;
    assert_eq!(lines, s["images"].as_u64().unwrap(), "the log is complete up to the last frame");
    assert!(dir.join("summary.json").exists());
}

#[test]
fn eval_prints_the_table_and_writes_json_csv_and_plots() {
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("eval");
    let out = beadtrack(&["eval", "--seeds", "2", "--scenarios", "seq1a,seq2a", "--out", out_dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let row = text.lines().find(|l| l.starts_with("seq1a") && l.contains("thesis ")).unwrap();
    assert!(row.contains("0.46"), "the thesis's figure is beside ours: {row}");
    assert!(text.lines().any(|l| l.starts_with("seq1a") && l.contains("beadtrack")), "both trackers: {text}");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(out_dir.join("eval.json")).unwrap()).unwrap();
    assert_eq!(v["rows"].as_array().unwrap().len(), 4, "2 scenarios x 2 trackers");
    assert_eq!(v["runs"].as_array().unwrap().len(), 8);
    let csv = std::fs::read_to_string(out_dir.join("eval.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5);
    let svg = std::fs::read_to_string(out_dir.join("seq2a.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("offset"));
}

#[test]
fn calibrate_writes_a_usable_calibration() {
    let tmp = tempfile::tempdir().unwrap();
    let f = tmp.path().join("c.toml");
    let out = beadtrack(&["calibrate", "--lines", "400:40,205:20.5", "-o", f.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&f).unwrap();
    assert!(text.contains("[calibration]") && text.contains("mm_per_px = 0.1"), "{text}");
    let pts = tmp.path().join("p.csv");
    std::fs::write(&pts, "u,v,x,y\n0,0,10,10\n100,0,20,10\n0,100,10,20\n").unwrap();
    let out = beadtrack(&["calibrate", "--points", pts.to_str().unwrap()]);
    let text = String::from_utf8(out.stdout).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap();
    let scale = v["calibration"]["mm_per_px"].as_float().unwrap();
    assert!((scale - 0.1).abs() < 1e-12, "{text}");
    // A config with it tracks.
    let dir = tmp.path().join("run");
    ok_json(&beadtrack(&["track", "--config", f.to_str().unwrap(), "--json", "--out", dir.to_str().unwrap()]));
    let out = beadtrack(&["calibrate", "--lines", "0:1"]);
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn measure_reproduces_a_hand_computed_distance() {
    let tmp = tempfile::tempdir().unwrap();
    let cal = tmp.path().join("c.toml");
    let out = beadtrack(&["calibrate", "--mm-per-px", "0.1", "-o", cal.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // 320 x 256: the centre (159.5, 127.5) is 32 / sqrt(2) px from y = x, and 0 px from x = 159.5.
    let marks = tmp.path().join("m.csv");
    std::fs::write(&marks, "frame,x1_px,y1_px,x2_px,y2_px\n0,0,0,10,10\n1,159.5,0,159.5,255\n").unwrap();
    let dir = tmp.path().join("out");
    let args = ["measure", "--annotations", marks.to_str().unwrap(), "--calibration", cal.to_str().unwrap()];
    let s = ok_json(&beadtrack(&[&args[..], &["--json", "--out", dir.to_str().unwrap()]].concat()));
    let want = 32.0 / 2f64.sqrt() * 0.1 / 2.0;
    assert!((s["mean_offset_mm"].as_f64().unwrap() - want).abs() < 1e-9, "{s}");
    assert!((s["offsets_mm"][0]["offset_mm"].as_f64().unwrap() - 2.0 * want).abs() < 1e-9, "{s}");
    assert!(dir.join("measure.csv").exists() && dir.join("measure.svg").exists());
    // The image size from a recording: 160 x 128, centre (79.5, 63.5).
    std::fs::write(&marks, "frame,x1_px,y1_px,x2_px,y2_px\n34,0,60.5,159,60.5\n").unwrap();
    let s = ok_json(&beadtrack(
        &[&args[..], &["--json", "--out", dir.to_str().unwrap(), "--frames", "data/ir/rec.sfmov"]].concat(),
    ));
    assert!((s["max_offset_mm"].as_f64().unwrap() - 0.3).abs() < 1e-9, "{s}");
    // A frame the recording does not have, and a bad line, are errors.
    std::fs::write(&marks, "frame,x1_px,y1_px,x2_px,y2_px\n35,0,60.5,159,60.5\n").unwrap();
    let out = beadtrack(&[&args[..], &["--frames", "data/ir/rec.sfmov"]].concat());
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::write(&marks, "frame,x1_px,y1_px,x2_px,y2_px\n0,1,1,1,1\n").unwrap();
    let out = beadtrack(&args);
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 2"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn a_plate_image_is_tracked_in_closed_loop_and_bad_plates_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    // A 100 x 50 mm plate drawn at 0.1 mm/px, a straight bead from (10, 20) to (90, 30) mm.
    let sc = tmp.path().join("plate.toml");
    std::fs::write(
        &sc,
        "name = \"p\"\ndescription = \"d\"\n[plate]\nwidth_mm = 100.0\nheight_mm = 50.0\n\
         [[beads]]\npath = { kind = \"line\", from = [10.0, 20.0], to = [90.0, 30.0] }\nwidth_mm = 3.0\n\
         [lighting]\nlamp_fraction = 0.0\n[camera]\nwidth_px = 1000\nheight_px = 500\n[start]\nx_mm = 50.0\ny_mm = 25.0\n",
    )
    .unwrap();
    let img = tmp.path().join("plate.png");
    let out = beadtrack(&["render", "--scenario-file", sc.to_str().unwrap(), "-o", img.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The axis in plate pixels: pixel i has its centre at (i + 0.5) 0.1 mm.
    let truth = tmp.path().join("axis.csv");
    std::fs::write(&truth, "x_px,y_px\n99.5,199.5\n899.5,299.5\n").unwrap();
    let dir = tmp.path().join("run");
    let heading = (10f64).atan2(80.0).to_degrees().to_string();
    let s = ok_json(&beadtrack(&[
        "track",
        "--plate-image",
        img.to_str().unwrap(),
        "--mm-per-px",
        "0.1",
        "--start",
        "12,20.5",
        "--heading",
        &heading,
        "--truth",
        truth.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(s["stop_reason"], "bead_end", "{s}");
    assert!(s["mean_offset_mm"].as_f64().unwrap() < 0.2, "{s}");
    assert!(s["end_error_mm"].as_f64().unwrap() < 2.0, "{s}");
    for f in ["log.jsonl", "summary.json", "config.toml", "path.png", "frames/frame_00000.png", "truth.csv"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    // Its bead map, against the truth axis the run keeps (issue #12).
    let info = ok_json(&beadtrack(&["map", "--json", dir.to_str().unwrap()]));
    let t = &info["truth"];
    assert!(t["source"].as_str().unwrap().contains("truth.csv"), "{t}");
    assert!(t["stations"].as_u64().unwrap() > 60, "{t}");
    assert!(t["centreline_rms_mm"].as_f64().unwrap() < 0.1, "{t}");
    // A plate smaller than the camera window, a start off the plate, a bad truth file.
    let small = tmp.path().join("small.png");
    beadtrack_io::write_png_u16(&small, &beadtrack_core::Frame::filled(100, 100, 1000u16)).unwrap();
    let out = beadtrack(&["track", "--plate-image", small.to_str().unwrap(), "--mm-per-px", "0.1", "--start", "5,5"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("smaller than the camera window"));
    let out = beadtrack(&["track", "--plate-image", img.to_str().unwrap(), "--mm-per-px", "0.1", "--start", "500,5"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("off the plate"), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::write(&truth, "x,y\n1,2\n").unwrap();
    let out = beadtrack(&[
        "track",
        "--plate-image",
        img.to_str().unwrap(),
        "--mm-per-px",
        "0.1",
        "--start",
        "12,20",
        "--truth",
        truth.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("x_px,y_px"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn a_partial_job_config_keeps_the_shipped_values_it_leaves_out() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("t.toml");
    std::fs::write(&cfg, "[beadtrack]\nwindow_mm = 2.5\n\n[detect.crop]\nx1 = 0.95\n").unwrap();
    let dir = tmp.path().join("run");
    ok_json(&beadtrack(&["track", "--config", cfg.to_str().unwrap(), "--json", "--out", dir.to_str().unwrap()]));
    let used: toml::Value = toml::from_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    let crop = &used["detect"]["crop"];
    // x1 from the file, x0 and y0 from configs/track.toml (not the full-frame default 0.0).
    assert_eq!(crop["x1"].as_float(), Some(0.95));
    assert_eq!(crop["x0"].as_float(), Some(0.20));
    assert_eq!(crop["y0"].as_float(), Some(0.03));
    assert_eq!(used["beadtrack"]["window_mm"].as_float(), Some(2.5));
    assert_eq!(used["beadtrack"]["slice_px"].as_float(), Some(4.0));
    // A misspelt key still fails, with the user's own line number.
    std::fs::write(&cfg, "[beadtrack]\nwindow_mm = 2.5\nwindow_mn = 3.0\n").unwrap();
    let out = beadtrack(&["track", "--config", cfg.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("window_mn") && err.contains("line 3"), "{err}");
}

#[test]
fn max_images_is_the_number_of_images_for_both_trackers() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("t.toml");
    std::fs::write(&cfg, "[tracker]\nmax_images = 7\n\n[beadtrack]\nmax_images = 7\n").unwrap();
    for tracker in ["thesis", "beadtrack"] {
        let dir = tmp.path().join(tracker);
        let c = cfg.to_str().unwrap();
        let s = ok_json(&beadtrack(&[
            "track",
            "--tracker",
            tracker,
            "--config",
            c,
            "--json",
            "--out",
            dir.to_str().unwrap(),
        ]));
        assert_eq!(s["images"], 7, "{tracker}: {s}");
        assert_eq!(s["stop_reason"], "max_images", "{tracker}: {s}");
    }
}

/// Checks a run directory as a killed or failed run leaves it: every
/// logged frame has a whole image (its own, or the temporary one of a kill
/// between its log line and the rename), every named image has its log line,
/// and a temporary image is only that of the last logged frame or of the
/// frame in flight. Returns the number of frames logged.
fn check_consistent(dir: &std::path::Path) -> usize {
    let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap_or_default();
    let whole: Vec<&str> = log.split_inclusive('\n').filter(|l| l.ends_with('\n')).collect();
    let logged: Vec<u64> =
        whole.iter().map(|l| serde_json::from_str::<Value>(l).unwrap()["step"]["index"].as_u64().unwrap()).collect();
    assert_eq!(logged, (0..logged.len() as u64).collect::<Vec<_>>(), "{}: log out of order", dir.display());
    let n = logged.len() as u64;
    let frames = dir.join("frames");
    for &k in &logged {
        let named = frames.join(format!("frame_{k:05}.png"));
        let pending = frames.join(format!(".frame_{k:05}.png.tmp"));
        let image = if named.exists() { named } else { pending };
        beadtrack_io::read_frame(&image).unwrap_or_else(|e| panic!("logged frame {k} without a whole image: {e}"));
    }
    for f in std::fs::read_dir(&frames).into_iter().flatten() {
        let name = f.unwrap().file_name().into_string().unwrap();
        let k: u64 = name
            .trim_start_matches('.')
            .trim_start_matches("frame_")
            .split('.')
            .next()
            .unwrap()
            .parse()
            .unwrap_or_else(|_| panic!("a stray file {name}"));
        if name.starts_with('.') {
            assert!(k + 1 == n || k == n, "a leftover temporary {name} (logged {n})");
        } else {
            assert!(k < n, "{name}: an image without its log line (logged {n})");
        }
    }
    logged.len()
}

/// `kill -9` at random moments of a real `beadtrack track` run (issue #10):
/// nothing the log holds is lost, no image is without its log line, and the
/// run directory replays. 12 trials
/// here; `BEADTRACK_KILL_TRIALS=50 cargo test -p beadtrack-cli --test
/// track_cli killed` for the README's figure.
#[test]
fn killed_runs_keep_every_logged_frame() {
    let trials: u64 = std::env::var("BEADTRACK_KILL_TRIALS").ok().and_then(|v| v.parse().ok()).unwrap_or(12);
    let tmp = tempfile::tempdir().unwrap();
    // How long a whole run takes here, to spread the kills over it: the
    // quicker of two warm runs, and the kills within its first three
    // quarters. (Timed once, cold, on a busy shared machine, the later runs
    // were quicker than the span and only 5 of 12 were killed mid-run, a
    // failure of .ci/run at 1b6b911 with nothing wrong in the run directory.)
    let mut span_ms = u64::MAX;
    for k in 0..2 {
        let t0 = std::time::Instant::now();
        let whole = tmp.path().join(format!("whole{k}"));
        ok_json(&beadtrack(&["track", "--json", "--out", whole.to_str().unwrap()]));
        span_ms = span_ms.min(t0.elapsed().as_millis() as u64);
    }
    let span_ms = span_ms * 3 / 4;
    let (mut killed, mut logged_total, mut cut_lines) = (0, 0, 0);
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    for trial in 0..trials {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        let at_ms = (state >> 33) % span_ms.max(1);
        let dir = tmp.path().join(format!("run{trial}"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_beadtrack"))
            .args(["track", "--json", "--out", dir.to_str().unwrap()])
            .current_dir(repo())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(at_ms));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            killed += 1;
        }
        child.wait().unwrap();
        if !dir.join("log.jsonl").exists() {
            continue; // killed before the log was started
        }
        let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
        cut_lines += usize::from(!log.is_empty() && !log.ends_with('\n'));
        let n = check_consistent(&dir);
        logged_total += n;
        if n > 0 && trial % 4 == 0 {
            let out = beadtrack(&["replay", dir.to_str().unwrap()]);
            assert!(out.status.success(), "replay of {}: {}", dir.display(), String::from_utf8_lossy(&out.stdout));
        }
    }
    eprintln!(
        "{trials} trials, {killed} killed mid-run, {logged_total} logged frames all whole, {cut_lines} cut-off log lines"
    );
    assert!(killed * 2 >= trials, "only {killed} of {trials} runs were killed mid-run");
}

/// A disk that fills during a run (here the file-size limit, RLIMIT_FSIZE,
/// with SIGXFSZ ignored so that writes fail with EFBIG): the run ends with an
/// error naming what it could not write, and the directory stays consistent.
#[test]
fn a_full_disk_ends_the_run_with_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    // 132 blocks of 1 kB (bash): every frame image (< 131 kB) fits, the log
    // (about 4 kB a frame) does not.
    let script = format!(
        "trap '' XFSZ; ulimit -f 132; exec '{}' track --json --out '{}'",
        env!("CARGO_BIN_EXE_beadtrack"),
        dir.display()
    );
    let out = Command::new("bash").args(["-c", &script]).current_dir(repo()).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a full disk went unnoticed: {stderr}");
    assert!(stderr.contains("File too large"), "{stderr}");
    assert!(stderr.contains("the run stopped early"), "{stderr}");
    // The log line failed, not an image: the cut-back path ran.
    assert!(stderr.contains("cannot append frame"), "{stderr}");
    let n = check_consistent(&dir);
    assert!(n > 10, "only {n} frames logged");
    let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
    assert!(log.ends_with('\n'), "the log was left with a cut-off line");
    assert_eq!(std::fs::read_dir(dir.join("frames")).unwrap().count(), n, "an image without its log line");
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["images"], n as u64);
    let replay = beadtrack(&["replay", dir.to_str().unwrap()]);
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stdout));
}

/// `eval --faults` (issue #10), quick form: one seed of seq1a under each
/// loop fault, and the link faults on tight-arc (a 63 mm bead: the link runs
/// in real time, and seq1a's 270 mm took 40 s of the test suite; tight-arc's
/// 11 frames take about 2.7 s, the robot's settling, not the CPU, so the
/// link still falls silent 2 s in, mid-run). Each run
/// completes or stops safely, every move asked beyond the cap is shortened
/// and logged, every dropped frame is in the log, and the link corrections
/// stay within their per-cycle cap.
#[test]
fn under_every_fault_the_run_completes_or_stops_safely_within_its_caps() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("faults");
    let eval = |scenario: &str, trackers: &str, extra: &[&str], out: &std::path::Path| {
        let mut args =
            vec!["eval", "--faults", "--scenarios", scenario, "--seeds", "1", "--trackers", trackers, "--json"];
        args.extend_from_slice(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        ok_json(&beadtrack(&args))
    };
    let loops = eval("seq1a", "beadtrack,thesis", &["--no-link"], &out);
    let links = eval("tight-arc", "beadtrack", &[], &tmp.path().join("links"));
    let is_link = |r: &&Value| r["case"].as_str().unwrap().starts_with("link");
    let rows: Vec<Value> = loops["rows"]
        .as_array()
        .unwrap()
        .iter()
        .chain(links["rows"].as_array().unwrap().iter().filter(is_link))
        .cloned()
        .collect();
    // 9 loop cases for both trackers, 5 link cases for beadtrack.
    assert_eq!(rows.len(), 23, "{loops} {links}");
    assert!(loops["rows"].as_array().unwrap().iter().all(|r| !is_link(&r)), "--no-link ran a link case: {loops}");
    for r in &rows {
        let case = r["case"].as_str().unwrap();
        let stops = r["stops"].as_object().unwrap();
        // The thesis tracker's large moves meet the cap: a move over it is
        // shortened and logged, never sent as asked.
        assert!(r["clamped"] == r["over_cap"], "{case}: a move over the cap went unshortened or unlogged: {r}");
        let dropped = r["injected"]["dropped"].as_u64().unwrap_or(0);
        assert_eq!(r["missed_logged"].as_u64().unwrap(), dropped, "{case}: a dropped frame is missing from the log");
        if r["tracker"] == "thesis" {
            // It stops by one of its own rules, or safely on a refusal.
            assert!(
                stops
                    .keys()
                    .all(|k| ["small_increment", "bead_end", "max_images", "robot_refused", "no_bead"]
                        .contains(&k.as_str())),
                "{case}: {r}"
            );
            continue;
        }
        let want = if case.contains("refused") || case.contains("stops") { "robot_refused" } else { "bead_end" };
        assert_eq!(stops.get(want).and_then(Value::as_u64), Some(1), "{case}: {r}");
        if case.starts_with("link") {
            assert!(r["largest_move_mm"].as_f64().unwrap() <= r["cap_mm"].as_f64().unwrap() + 1e-9, "{case}: {r}");
        }
        if want == "bead_end" {
            assert!(r["mean_offset_mm"].as_f64().unwrap() < 1.0, "{case}: {r}");
            assert!(r["end_error_mm"].as_f64().unwrap() < 2.0, "{case}: {r}");
        }
        let injected: u64 = r["injected"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
        let quiet = case == "none" || case == "link: none" || case.contains("stops");
        assert_eq!(injected == 0, quiet, "{case}: {r}");
    }
    let link = |case: &str| rows.iter().find(|r| r["case"] == case).unwrap()["link_events"].clone();
    assert!(link("link: garbage 10 %")["malformed"].as_u64().unwrap() > 0);
    assert!(link("link: stops after 2 s")["lost"].as_u64().unwrap() > 0);
    assert!(out.join("faults.json").is_file());
    assert!(tmp.path().join("links/faults.json").is_file());
}

/// `track --faults` logs every injected fault: in the frame lines, and all of
/// them in faults.json; a refused move stops the run with an error.
#[test]
fn track_faults_logs_every_fault_and_a_refusal_stops_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let out = beadtrack(&["track", "--faults", "drop=0.2,stale=0.1,refuse_move=20", "--out", dir.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("move 20 refused"));
    let all: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(dir.join("faults.json")).unwrap()).unwrap();
    let log = std::fs::read_to_string(dir.join("log.jsonl")).unwrap();
    let lines: Vec<Value> = log.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let in_lines: usize = lines.iter().map(|l| l["faults"].as_array().map_or(0, Vec::len)).sum();
    // The refusal comes after its frame's line; everything else is in a line.
    assert_eq!(in_lines + 1, all.len());
    assert_eq!(all.last().unwrap()["kind"], "refused");
    let dropped = all.iter().filter(|e| e["kind"] == "dropped").count() as u64;
    let missed: u64 = lines.iter().map(|l| l["step"]["missed_before"].as_u64().unwrap_or(0)).sum();
    assert!(dropped > 0);
    assert_eq!(missed, dropped);
    check_consistent(&dir);
}
