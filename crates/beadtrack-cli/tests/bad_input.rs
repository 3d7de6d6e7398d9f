//! The bad-input catalogue (docs/bad-input.md), one row per entry: each bad
//! command line, config, file or run directory gives a clear error naming
//! what is wrong, never a panic (issue #10).
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::{Path, PathBuf};
use std::process::Command;

use beadtrack_core::{AnyFrame, Frame};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Files the rows use, in `dir`.
fn fixtures(dir: &Path) {
    let w = |name: &str, text: &str| std::fs::write(dir.join(name), text).unwrap();
    let grey = Frame::from_vec(64, 48, (0..64 * 48).map(|i| (i % 64 * 500) as u16).collect()).unwrap();
    beadtrack_io::write_png_u16(&dir.join("plate.png"), &grey).unwrap();
    let float = Frame::from_vec(64, 48, vec![1.5f32; 64 * 48]).unwrap();
    beadtrack_io::write_tiff(&dir.join("float.tif"), &AnyFrame::F32(float)).unwrap();
    std::fs::create_dir_all(dir.join("empty")).unwrap();
    w("radiometry.toml", "r = 1.0\nwavelength = 3\n");
    w("calib.toml", "mm_per_px = 0.1\n");
    w("calib-zero.toml", "mm_per_px = 0.0\n");
    w("calib-key.toml", "mm_per_px = 0.1\nscale = 2\n");
    w("points.csv", "u,v,x,y\n1,2,x\n");
    w("one-point.csv", "1,2,3,4\n");
    w("truth.csv", "x_px,y_px\n1,x\n");
    w("truth-one.csv", "x_px,y_px\n10,10\n");
    w("marks.csv", "frame,x1_px,y1_px,x2_px,y2_px\n0,1,1,5,5\n");
    w("syntax.toml", "[tracker\nmax_images = 3\n");
    w("wrong-type.toml", "[tracker]\nmax_images = \"many\"\n");
    w("tracker-range.toml", "[tracker]\nprobe_fraction = 2.0\n");
    w("robot-nan.toml", "[robot.safety]\nmax_speed_mm_s = nan\n");
    w("robot-watchdog.toml", "[robot.safety]\nwatchdog_cycles = 0\n");
    w("robot-rsi.toml", "[robot.rsi]\npose_element = \"R Ist\"\n");
    w("negative-count.toml", "[median]\nsize = -3\n");
    w("robot-priority.toml", "[robot]\nrealtime_priority = 120\n");
    w("robot-cell-offset.toml", "[robot.cell]\ncamera_offset_mm = [0.0, 45.0]\n");
    w("hough.toml", "mode = \"straight\"\n[hough]\ntheta_resolution_deg = 1e-9\n");
    // Run directories.
    std::fs::create_dir_all(dir.join("not-a-run")).unwrap();
    let no_frames = dir.join("no-frames");
    std::fs::create_dir_all(&no_frames).unwrap();
    std::fs::write(no_frames.join("log.jsonl"), "").unwrap();
    std::fs::write(no_frames.join("run.json"), "{\"tracker\":\"beadtrack\"}").unwrap();
    std::fs::copy(repo().join("configs/track.toml"), no_frames.join("config.toml")).unwrap();
    let eval = dir.join("bad-eval");
    std::fs::create_dir_all(&eval).unwrap();
    std::fs::write(eval.join("eval.json"), "{ not json").unwrap();
    let eval = dir.join("eval-no-rows");
    std::fs::create_dir_all(&eval).unwrap();
    std::fs::write(eval.join("eval.json"), "{\"seeds\": 1}").unwrap();
}

/// `(entry, arguments, what stderr must say, exit status)`. `{d}` is the fixtures' folder.
const ROWS: &[(&str, &str, &str, i32)] = &[
    // Files.
    ("folder with no frames", "detect {d}/empty", "no PNG or TIFF frames found", 1),
    ("float plate image", "track --plate-image {d}/float.tif --mm-per-px 0.1 --start 1,1", "a float plate image", 1),
    (
        "radiometry file with an unknown key",
        "convert {d}/plate.png -o {d}/out.tif --radiometry {d}/radiometry.toml",
        "not a radiometric calibration",
        1,
    ),
    (
        "calibration of zero scale",
        "measure --annotations {d}/marks.csv --calibration {d}/calib-zero.toml --out {d}/m1",
        "mm_per_px must be a positive number, got 0",
        1,
    ),
    (
        "calibration with an unknown key",
        "measure --annotations {d}/marks.csv --calibration {d}/calib-key.toml --out {d}/m2",
        "not a calibration",
        1,
    ),
    ("calibrate --points with a bad line", "calibrate --points {d}/points.csv", "is not 4 numbers separated by ','", 1),
    ("calibrate --points with one point", "calibrate --points {d}/one-point.csv", "need at least 2", 1),
    (
        "--truth with a bad row",
        "track --plate-image {d}/plate.png --mm-per-px 1 --start 30,20 --truth {d}/truth.csv --out {d}/t1",
        "expected two numbers x_px,y_px",
        1,
    ),
    (
        "--truth with one vertex",
        "track --plate-image {d}/plate.png --mm-per-px 1 --start 30,20 --truth {d}/truth-one.csv --out {d}/t2",
        "at least two vertices",
        1,
    ),
    // Configs.
    ("negative count in a detect config", "detect --config {d}/negative-count.toml {d}/plate.png", "expected usize", 1),
    ("Hough resolution beyond memory", "detect --config {d}/hough.toml {d}/plate.png", "hough.theta_resolution_deg", 1),
    ("job config syntax error", "track --config {d}/syntax.toml --out {d}/c1", "syntax.toml", 1),
    ("job config value of the wrong type", "track --config {d}/wrong-type.toml --out {d}/c2", "invalid type", 1),
    (
        "[tracker] out of range",
        "track --config {d}/tracker-range.toml --out {d}/c3",
        "tracker.probe_fraction must be in (0, 1], got 2",
        1,
    ),
    (
        "[robot] NaN",
        "track --config {d}/robot-nan.toml --out {d}/c4",
        "safety.max_speed_mm_s = NaN: must be a positive number",
        1,
    ),
    (
        "[robot] zero watchdog",
        "track --config {d}/robot-watchdog.toml --out {d}/c5",
        "watchdog_cycles = 0: must be at least 1",
        1,
    ),
    (
        "[robot.rsi] name that is not an XML name",
        "track --config {d}/robot-rsi.toml --out {d}/c6",
        "must be an XML name",
        1,
    ),
    (
        "[robot] realtime_priority above 99",
        "track --config {d}/robot-priority.toml --out {d}/c7",
        "realtime_priority = 120: 1 to 99",
        1,
    ),
    (
        "camera_offset_mm under [robot.cell]",
        "track --config {d}/robot-cell-offset.toml --out {d}/c8",
        "camera_offset_mm is a [calibration] key",
        1,
    ),
    // Command-line values.
    ("--egm-mode without egm://", "track --egm-mode path --out {d}/e1", "--egm-mode is for --robot egm://HOST:PORT", 1),
    (
        "--robot address that cannot be bound",
        "track --robot egm://192.0.2.1:6510 --out {d}/e2",
        "cannot listen for the EGM controller on 192.0.2.1:6510",
        1,
    ),
    ("--faults out of range", "track --faults drop=2 --out {d}/e3", "a probability, 0 to 1", 2),
    ("--faults with an unknown key", "track --faults jitter=1 --out {d}/e4", "unknown field", 2),
    (
        "convert --scale not positive",
        "convert {d}/plate.png -o {d}/out.png --scale 0",
        "--scale must be a positive number, got 0",
        1,
    ),
    (
        "--mm-per-px not positive",
        "track --plate-image {d}/plate.png --mm-per-px 0 --start 1,1",
        "--mm-per-px must be a positive number of mm per pixel, got 0",
        1,
    ),
    (
        "--noise negative",
        "track --plate-image {d}/plate.png --mm-per-px 1 --start 30,20 --noise=-1",
        "--noise must be ≥ 0, got -1",
        1,
    ),
    (
        "--window too small",
        "track --plate-image {d}/plate.png --mm-per-px 0.5 --start 1,1 --window 10x10",
        "whole pixels, 16..8192 a side",
        1,
    ),
    (
        "--start not two numbers",
        "track --plate-image {d}/plate.png --mm-per-px 0.5 --start 1",
        "expected two numbers",
        1,
    ),
    (
        "--heading nan",
        "track --plate-image {d}/plate.png --mm-per-px 1 --start 30,20 --heading nan --out {d}/h1",
        "--heading must be a finite angle",
        1,
    ),
    (
        "render --sweep not positive",
        "render --scenario seq1a --sweep 0 --out-dir {d}/r1",
        "--sweep must be a positive step in mm, got 0",
        1,
    ),
    ("eval --seeds 0", "eval --seeds 0 --out {d}/ev", "--seeds must be at least 1", 1),
    ("eval --random 0", "eval --random 0 --out {d}/ev0", "the number of plates must be at least 1, got 0", 1),
    ("eval --random beyond its range", "eval --random 2000000 --out {d}/ev1", "at most 1000000 plates, got 2000000", 1),
    (
        "scenarios --random 0",
        "scenarios --random 0 --out {d}/plates0",
        "the number of plates must be at least 1, got 0",
        1,
    ),
    ("eval --random with --faults", "eval --random 5 --faults --out {d}/ev2", "cannot be used with", 2),
    ("eval --seed without --random", "eval --seed 3 --out {d}/ev3", "--random", 2),
    ("scenarios --random without --out", "scenarios --random 3", "--out", 2),
    (
        "measure --size of zero",
        "measure --annotations {d}/marks.csv --calibration {d}/calib.toml --size 0x5 --out {d}/m3",
        "both sides must be at least 1",
        1,
    ),
    (
        "measure --size not WxH",
        "measure --annotations {d}/marks.csv --calibration {d}/calib.toml --size 5 --out {d}/m4",
        "--size 5: expected WxH",
        1,
    ),
    (
        "measure --size not numbers",
        "measure --annotations {d}/marks.csv --calibration {d}/calib.toml --size axb --out {d}/m5",
        "--size axb: expected WxH",
        1,
    ),
    ("calibrate without a source", "calibrate", "give exactly one of --mm-per-px, --lines or --points", 1),
    ("calibrate --camera-offset not two numbers", "calibrate --mm-per-px 0.1 --camera-offset 1", "is not 2 numbers", 1),
    ("bench --n 0", "bench --n 0", "--n must be at least 1", 1),
    ("report --frames out of range", "report {d}/not-a-run --frames 500", "500 is not in 1..=200", 2),
    (
        "robot-emulator --drop out of range",
        "robot-emulator egm --sensor 127.0.0.1:9 --drop 2",
        "--drop 2: a probability, 0 to 1",
        1,
    ),
    (
        "robot-emulator --cycle-ms out of range",
        "robot-emulator egm --sensor 127.0.0.1:9 --cycle-ms 0.1",
        "--cycle-ms 0.1: 0.5 to 1000",
        1,
    ),
    (
        "robot-emulator --start not three numbers",
        "robot-emulator egm --sensor 127.0.0.1:9 --start 1,2",
        "expected X,Y,THETA",
        1,
    ),
    (
        "robot-emulator rsi --mode path",
        "robot-emulator rsi --sensor 127.0.0.1:9 --mode path",
        "--mode path is EGM's",
        1,
    ),
    // Run directories.
    ("replay of a folder that is no run", "replay {d}/not-a-run", "is not a run directory (no log.jsonl)", 1),
    ("replay of an empty log", "replay {d}/no-frames", "no frame is logged", 1),
    ("report of a folder that is no run", "report {d}/not-a-run", "is neither a run directory", 1),
    ("report of an eval.json that is not JSON", "report {d}/bad-eval", "is not JSON", 1),
    ("report of an eval.json without rows", "report {d}/eval-no-rows", "no \"rows\"", 1),
    // Filesystem.
    ("--out that cannot be created", "track --out /proc/beadtrack-cannot", "cannot create /proc/beadtrack-cannot", 1),
];

#[test]
fn every_bad_input_row_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    fixtures(d);
    let mut failures = Vec::new();
    for &(entry, args, want, status) in ROWS {
        let args = args.replace("{d}", d.to_str().unwrap());
        let out =
            Command::new(env!("CARGO_BIN_EXE_beadtrack")).args(args.split(' ')).current_dir(repo()).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        let stdout = String::from_utf8_lossy(&out.stdout);
        let said = format!("{stderr}{stdout}");
        if said.contains("panicked") || out.status.code() != Some(status) || !said.contains(want) {
            failures.push(format!(
                "{entry}: `beadtrack {args}` -> {:?}\n  wanted {want:?} (exit {status})\n  got: {}",
                out.status.code(),
                said.trim()
            ));
        }
    }
    assert!(failures.is_empty(), "{} of {} rows:\n{}", failures.len(), ROWS.len(), failures.join("\n"));
}

/// `--out` that exists: a new folder beside it, nothing overwritten.
#[test]
fn an_existing_out_folder_is_never_overwritten() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "mine").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_beadtrack"))
        .args(["track", "--json", "--out", out.to_str().unwrap()])
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_to_string(out.join("keep.txt")).unwrap(), "mine");
    assert!(!out.join("log.jsonl").exists());
    assert!(tmp.path().join("run-2/log.jsonl").is_file());
}

/// Copies a run directory.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let q = to.join(p.file_name().unwrap());
        if p.is_dir() { copy_dir(&p, &q) } else { std::fs::copy(&p, &q).map(|_| ()).unwrap() }
    }
}

fn beadtrack(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_beadtrack")).args(args).current_dir(repo()).output().unwrap()
}

/// A recorded run edited after the fact: `replay` says what is wrong, with
/// exit status 1, and never panics.
#[test]
fn an_edited_run_directory_is_a_clear_replay_error() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let o = beadtrack(&["track", "--json", "--out", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let variant = |name: &str, edit: &dyn Fn(&Path)| {
        let d = tmp.path().join(name);
        copy_dir(&run, &d);
        edit(&d);
        let o = beadtrack(&["replay", d.to_str().unwrap()]);
        let said = format!("{}{}", String::from_utf8_lossy(&o.stderr), String::from_utf8_lossy(&o.stdout));
        assert!(!said.contains("panicked"), "{name}: {said}");
        (o.status.code(), said)
    };
    let (code, said) = variant("bad-config", &|d| std::fs::write(d.join("config.toml"), "[tracker\n").unwrap());
    assert!(code == Some(1) && said.contains("config.toml"), "{said}");
    let (code, said) = variant("no-calibration", &|d| {
        let mut t: toml::Table = toml::from_str(&std::fs::read_to_string(d.join("config.toml")).unwrap()).unwrap();
        t.remove("calibration");
        std::fs::write(d.join("config.toml"), toml::to_string(&t).unwrap()).unwrap();
    });
    assert!(code == Some(1) && said.contains("config.toml has no [calibration]"), "{said}");
    let (code, said) = variant("no-run-json", &|d| std::fs::remove_file(d.join("run.json")).unwrap());
    assert!(code == Some(1) && said.contains("cannot tell which tracker recorded the run"), "{said}");
    let (code, said) = variant("frame-missing", &|d| std::fs::remove_file(d.join("frames/frame_00005.png")).unwrap());
    assert!(code == Some(1) && said.contains("frame_00005.png") && said.contains("the replay took 5 frames"), "{said}");
    let (code, said) = variant("frame-resized", &|d| {
        let small = beadtrack_core::Frame::from_vec(64, 48, vec![9000u16; 64 * 48]).unwrap();
        beadtrack_io::write_png_u16(&d.join("frames/frame_00003.png"), &small).unwrap();
    });
    assert!(code == Some(1) && said.contains("frame 3: the detection differs"), "{said}");
}

/// stdout closed early (`beadtrack detect ... | head -1`): exit 0, no error.
#[test]
fn a_reader_that_stops_early_is_not_an_error() {
    use std::io::BufRead;
    let mut child = Command::new(env!("CARGO_BIN_EXE_beadtrack"))
        .args(["detect", "data/samples", "data/samples", "data/samples"])
        .current_dir(repo())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut first).unwrap();
    assert!(first.contains("\"found\""));
    // The reader is gone: the next write meets a broken pipe.
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !stderr.contains("panicked") && !stderr.contains("error"), "{stderr}");
}

/// A full disk while `eval` writes its results: an error naming the file
/// it could not write, and no eval.json.
#[test]
fn a_full_disk_in_eval_names_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("eval");
    let script = format!(
        "trap '' XFSZ; ulimit -f 1; exec '{}' eval --scenarios seq1a --seeds 1 --trackers beadtrack --out '{}'",
        env!("CARGO_BIN_EXE_beadtrack"),
        out.display()
    );
    let o = Command::new("bash").args(["-c", &script]).current_dir(repo()).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    // The first file written (a plot) is the one named.
    let named = stderr.contains(&format!("{}/", out.display()));
    assert!(!o.status.success() && named && stderr.contains("File too large"), "{stderr}");
    assert!(!out.join("eval.json").exists());
}
