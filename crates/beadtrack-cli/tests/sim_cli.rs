//! End-to-end tests of `beadtrack scenarios` and `beadtrack render`.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn beadtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beadtrack")).args(args).current_dir(repo()).output().unwrap()
}

fn json(out: &Output) -> Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn scenarios_lists_the_library_with_descriptions() {
    let out = beadtrack(&["scenarios"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for name in ["seq1a", "seq1b", "seq1c", "seq2a", "seq2b", "seq2c", "seq3", "seq4", "edge-end", "shadow"] {
        let line = text.lines().find(|l| l.split_whitespace().next() == Some(name)).unwrap_or_else(|| panic!("{name}"));
        assert!(line.len() > name.len() + 10, "{line}");
    }
    assert!(text.lines().count() >= 13);
}

#[test]
fn render_writes_a_16_bit_frame_and_its_truth_deterministically() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (tmp.path().join("a.png"), tmp.path().join("b.png"), tmp.path().join("c.png"));
    let t = json(&beadtrack(&["render", "--scenario", "seq1a", "-o", a.to_str().unwrap()]));
    for key in ["offset_mm", "bead", "distance_to_end_mm", "plate_edge_in_view"] {
        assert!(!t[key].is_null(), "{key} in {t}");
    }
    assert!(t["offset_mm"].as_f64().unwrap() < 3.0);
    let img = image::open(&a).unwrap();
    assert_eq!(img.color(), image::ColorType::L16);
    assert_eq!((img.width(), img.height()), (320, 256));
    json(&beadtrack(&["render", "--scenario", "seq1a", "-o", b.to_str().unwrap()]));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), "same seed, same bytes");
    json(&beadtrack(&["render", "--scenario", "seq1a", "--seed", "9", "-o", c.to_str().unwrap()]));
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&c).unwrap());
    // An explicit pose, with a negative angle; and one far off the plate.
    let t = json(&beadtrack(&["render", "--scenario", "seq4", "--pose", "80,53,-10", "-o", c.to_str().unwrap()]));
    assert!((t["offset_mm"].as_f64().unwrap() - 3.0).abs() < 1e-9, "{t}");
    let t = json(&beadtrack(&["render", "--scenario", "seq4", "--pose", "-400,-400", "-o", c.to_str().unwrap()]));
    assert_eq!(t["plate_edge_in_view"], true);
    // The detector finds the rendered bead.
    let d = beadtrack(&["detect", "--config", "configs/samples.toml", a.to_str().unwrap()]);
    let d: Value = serde_json::from_slice(&d.stdout).unwrap();
    assert_eq!(d["found"], true, "{d}");
}

#[test]
fn sweep_exports_frames_along_the_bead_with_an_index() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    let out = beadtrack(&["render", "--scenario", "seq2a", "--sweep", "40", "--out-dir", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let index = std::fs::read_to_string(dir.join("index.jsonl")).unwrap();
    let lines: Vec<Value> = index.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(lines.len() >= 7, "{} frames", lines.len());
    for (k, l) in lines.iter().enumerate() {
        assert!(dir.join(l["file"].as_str().unwrap()).exists());
        assert!(l["truth"]["offset_mm"].as_f64().unwrap() < 1e-6, "sweep frames sit on the bead");
        assert!((l["s_mm"].as_f64().unwrap() - 40.0 * k as f64).abs() < 1e-9);
    }
}

#[test]
fn a_shown_scenario_reads_back_as_a_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = beadtrack(&["scenarios", "--show", "seq3"]);
    assert!(out.status.success());
    let f = tmp.path().join("seq3.toml");
    std::fs::write(&f, &out.stdout).unwrap();
    let png = tmp.path().join("x.png");
    let a = json(&beadtrack(&["render", "--scenario-file", f.to_str().unwrap(), "-o", png.to_str().unwrap()]));
    let b = json(&beadtrack(&["render", "--scenario", "seq3", "-o", png.to_str().unwrap()]));
    assert_eq!(a["offset_mm"], b["offset_mm"]);
}

#[test]
fn bad_scenario_files_name_the_field_and_the_line() {
    let tmp = tempfile::tempdir().unwrap();
    let good = String::from_utf8(beadtrack(&["scenarios", "--show", "seq1a"]).stdout).unwrap();
    let png = tmp.path().join("x.png");
    let cases = [
        (good.replace("width_mm = 3.0", "width_mm = -3.0"), "beads[0].width_mm", "line 10"),
        (good.replace("[start]", "[camera]\nmm_per_px = 0.0\n\n[start]"), "camera.mm_per_px", "line 17"),
        (good.replace("[start]", "[camera]\nheight_px = 0\n\n[start]"), "camera.height_px", "line 17"),
        (good.replace("to = [280.0, 15.0]", "to = [380.0, 15.0]"), "beads[0].path", "line 9"),
        (good.replace("contrast = 0.22", "contrast = 0.22\ncolour = 3"), "colour", "line 15"),
        (good.replace("height_mm = 100.0", "height_mm = "), "toml", "line 6"),
    ];
    for (i, (text, field, line)) in cases.iter().enumerate() {
        let f = tmp.path().join(format!("bad{i}.toml"));
        std::fs::write(&f, text).unwrap();
        let out = beadtrack(&["render", "--scenario-file", f.to_str().unwrap(), "-o", png.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(1), "case {i}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(field) && err.contains(line) && err.contains(&format!("bad{i}.toml")), "case {i}: {err}");
    }
    let out = beadtrack(&["render", "--scenario", "nope", "-o", png.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("seq1a"), "unknown names list the library");
    let out = beadtrack(&["render", "--scenario", "seq1a", "--pose", "1,x", "-o", png.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
}
