//! End-to-end tests of `beadtrack detect` and `beadtrack bench` through the binary.

#![allow(clippy::unwrap_used, clippy::panic)] // tests: a failed read is a failed test

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use beadtrack_core::{Frame, Point2};
use beadtrack_vision::{hull, otsu, rect};
use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn beadtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beadtrack")).args(args).current_dir(repo()).output().unwrap()
}

fn lines(out: &Output) -> Vec<Value> {
    String::from_utf8(out.stdout.clone())
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect()
}

fn read_u8(p: &Path) -> Frame<u8> {
    match image::open(p).unwrap() {
        image::DynamicImage::ImageLuma8(g) => {
            let (w, h) = g.dimensions();
            Frame::from_vec(w as usize, h as usize, g.into_raw()).unwrap()
        }
        other => panic!("{}: expected 8-bit grey, got {:?}", p.display(), other.color()),
    }
}

fn points(v: &Value) -> Vec<Point2> {
    v.as_array().unwrap().iter().map(|p| Point2::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap())).collect()
}

fn sorted(mut p: Vec<Point2>) -> Vec<Point2> {
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p
}

#[test]
fn stages_and_overlays_are_consistent_with_the_json_on_every_sample() {
    let tmp = tempfile::tempdir().unwrap();
    let (st, ov) = (tmp.path().join("stages"), tmp.path().join("overlay"));
    let out = beadtrack(&[
        "detect",
        "--config",
        "configs/samples.toml",
        "--stages",
        st.to_str().unwrap(),
        "--overlay",
        ov.to_str().unwrap(),
        "--json",
        "data/samples",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let recs = lines(&out);
    assert_eq!(recs.len(), 10, "one line per sample frame (8/16-bit, PNG/TIFF)");
    for r in &recs {
        let file = r["file"].as_str().unwrap();
        for key in ["width", "height", "otsu_level", "separability", "edge_pixels", "orientation_deg", "length_px"] {
            assert!(r[key].is_number(), "{file}: {key} missing in {r}");
        }
        assert_eq!(r["found"], true, "{file}: {r}");
        let stage = |name: &str| PathBuf::from(r["stages"][name].as_str().unwrap());
        for name in ["crop", "stretch", "median", "binary", "morph", "edges"] {
            let p = stage(name);
            assert!(p.exists(), "{}", p.display());
            assert!(p.file_name().unwrap().to_string_lossy().ends_with(&format!(".{name}.png")));
        }
        // The crop keeps the frame's depth; the working images are 8-bit.
        let crop = image::open(stage("crop")).unwrap();
        let want16 = r["sample"] == "u16";
        assert_eq!(crop.color() == image::ColorType::L16, want16, "{file}: crop depth {:?}", crop.color());
        assert_eq!(image::open(stage("stretch")).unwrap().color(), image::ColorType::L8);
        // Otsu of the written median image is the reported level.
        let median = read_u8(&stage("median"));
        let mut hist = [0u32; 256];
        otsu::histogram_u8(&median, &mut hist);
        assert_eq!(u64::from(otsu::otsu_from_histogram(&hist).level), r["otsu_level"].as_u64().unwrap(), "{file}");
        // The hull and rectangle are those of the written edge pixels.
        let edges = read_u8(&stage("edges"));
        let mut px: Vec<Point2> = (0..edges.height())
            .flat_map(|y| (0..edges.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| edges.get(x, y) != Some(0))
            .map(|(x, y)| Point2::new(x as f64, y as f64))
            .collect();
        assert_eq!(px.len() as u64, r["edge_pixels"].as_u64().unwrap(), "{file}");
        let h = hull::convex_hull(&mut px);
        assert_eq!(sorted(h.clone()), sorted(points(&r["hull"])), "{file}: hull");
        let c = rect::min_area_rect(&h).unwrap();
        let ours = points(&r["rect"]);
        assert_eq!(ours.len(), 4);
        for v in &c {
            assert!(ours.iter().any(|o| o.distance(*v) < 1e-9), "{file}: corner {v:?} not in {ours:?}");
        }
        // Vertex order: 1-2 and 3-4 are the short sides.
        assert!(ours[0].distance(ours[1]) <= ours[1].distance(ours[2]) + 1e-9, "{file}: {ours:?}");
        assert!(
            ov.join(format!(
                "{}.overlay.png",
                stage("crop").file_name().unwrap().to_string_lossy().trim_end_matches(".crop.png")
            ))
            .exists()
        );
    }
    // The PNG and TIFF of one frame share a stem: both keep their stage images.
    assert!(st.join("weld_320x256_0_u16_png.crop.png").exists());
    assert!(st.join("weld_320x256_0_u16_tif.crop.png").exists());
}

#[test]
fn bad_files_give_error_lines_and_the_rest_is_processed() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(d.join("a_empty.png"), b"").unwrap();
    std::fs::write(d.join("b_text.png"), b"this is not an image").unwrap();
    let good = std::fs::read(repo().join("data/samples/weld_320x256_1_u16.png")).unwrap();
    std::fs::write(d.join("c_truncated.png"), &good[..good.len() / 3]).unwrap();
    std::fs::write(d.join("d_good.png"), &good).unwrap();
    image::GrayImage::from_pixel(1, 1, image::Luma([7])).save(d.join("e_one_pixel.png")).unwrap();
    image::GrayImage::from_pixel(64, 48, image::Luma([0])).save(d.join("f_black.png")).unwrap();
    image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(64, 48, image::Luma([65535]))
        .save(d.join("g_saturated.png"))
        .unwrap();
    std::fs::write(d.join("h_truncated.tif"), b"II*\0\x08\0\0\0\x10\0").unwrap();
    let mut nan = vec![0.25f32; 64 * 48];
    nan[5 * 64 + 7] = f32::NAN;
    let nan = beadtrack_core::AnyFrame::F32(Frame::from_vec(64, 48, nan).unwrap());
    beadtrack_io::write_tiff(&d.join("i_nan.tif"), &nan).unwrap();
    let out = beadtrack(&["detect", d.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let recs = lines(&out);
    assert_eq!(recs.len(), 9);
    let by = |name: &str| recs.iter().find(|r| r["file"].as_str().unwrap().ends_with(name)).unwrap();
    for bad in ["a_empty.png", "b_text.png", "c_truncated.png", "h_truncated.tif", "i_nan.tif"] {
        let r = by(bad);
        assert_eq!(r["found"], false);
        let msg = r["error"].as_str().unwrap_or_else(|| panic!("{bad}: no error in {r}"));
        assert!(msg.contains(bad), "the error names the file: {msg}");
    }
    assert!(by("d_good.png")["error"].is_null());
    for flat in ["f_black.png", "g_saturated.png"] {
        let r = by(flat);
        assert_eq!(r["found"], false, "{r}");
        assert!(r["error"].is_null(), "a constant frame is a result, not an error: {r}");
    }
    let nan_msg = by("i_nan.tif")["error"].as_str().unwrap().to_lowercase();
    assert!(nan_msg.contains("(7, 5)") || nan_msg.contains("x=7"), "the error says where: {nan_msg}");
    // A 1x1 frame is either "no bead" or an error naming the file; never a crash.
    let r = by("e_one_pixel.png");
    assert_eq!(r["found"], false);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn a_crop_outside_the_frame_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("c.toml");
    std::fs::write(&cfg, "[crop]\nunit = \"px\"\nx0 = 300\nx1 = 400\ny0 = 0\ny1 = 10\n").unwrap();
    let out = beadtrack(&["detect", "--config", cfg.to_str().unwrap(), "data/samples/weld_320x256_0_u8.png"]);
    assert_eq!(out.status.code(), Some(1));
    let r = &lines(&out)[0];
    let msg = r["error"].as_str().unwrap();
    assert!(msg.contains("weld_320x256_0_u8.png") && msg.contains("region of interest"), "{msg}");
}

#[test]
fn bad_config_files_are_rejected_with_the_field_named() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("c.toml");
    std::fs::write(&cfg, "[median]\nsize = 3\nsise = 5\n").unwrap();
    let out = beadtrack(&["detect", "--config", cfg.to_str().unwrap(), "data/samples"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("sise"));
}

#[test]
fn default_config_is_printed_and_reads_back() {
    let out = beadtrack(&["--show-default-config"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(beadtrack_vision::DetectConfig::from_toml(&text).unwrap(), beadtrack_vision::DetectConfig::default());
}

#[test]
fn straight_mode_reports_lines() {
    let out = beadtrack(&[
        "detect",
        "--mode",
        "straight",
        "--config",
        "configs/samples.toml",
        "data/samples/weld_320x256_2_u16.png",
    ]);
    assert!(out.status.success());
    let r = &lines(&out)[0];
    assert_eq!(r["mode"], "straight");
    assert!(r["lines"].is_array());
}

#[test]
fn bench_json_has_a_results_array_with_every_stage() {
    // Small everywhere: one seed of the evaluation, a short link run.
    let out = beadtrack(&[
        "bench",
        "--json",
        "--sizes",
        "64x48",
        "--n",
        "3",
        "--warmup",
        "1",
        "--opencv",
        "never",
        "--render",
        "",
        "--tracking",
        "seq1a",
        "--eval-seeds",
        "1",
        "--link-cycles",
        "100",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let results = v["results"].as_array().unwrap();
    for mode in ["general", "straight"] {
        let total = results
            .iter()
            .find(|r| r["mode"] == mode && r["stage"] == "total")
            .unwrap_or_else(|| panic!("no total for {mode}"));
        assert_eq!((total["width"].as_u64(), total["height"].as_u64()), (Some(64), Some(48)));
        let (med, min) = (total["median_ms"].as_f64().unwrap(), total["min_ms"].as_f64().unwrap());
        assert!(min > 0.0 && min <= med, "{total}");
        assert!(total["ns_per_pixel"].as_f64().unwrap() > 0.0, "{total}");
    }
    assert!(results.iter().any(|r| r["stage"] == "median"));
    // Issue #9's targets: each measured one has a value, a limit and a verdict.
    let targets = v["targets"].as_array().unwrap();
    let named = |part: &str| targets.iter().find(|t| t["target"].as_str().unwrap().contains(part)).cloned();
    for part in ["tracker step", "peak resident memory", "closed-loop eval", "egm link", "rsi link"] {
        let t = named(part).unwrap_or_else(|| panic!("no target {part:?} in {targets:?}"));
        let (value, limit) = (t["value"].as_f64().unwrap(), t["limit"].as_f64().unwrap());
        assert!(value.is_finite() && value > 0.0 && limit > 0.0, "{t}");
        assert_eq!(t["met"].as_bool(), Some(value <= limit), "{t}");
    }
    assert_eq!(v["eval"]["runs"], 28, "14 scenarios x 1 seed x 2 trackers");
    assert!(v["memory"]["peak_rss_mib"].as_f64().unwrap() > v["memory"]["rss_before_frames_mib"].as_f64().unwrap());
}

#[test]
fn recordings_give_a_line_per_frame_and_errors_name_the_file() {
    let out =
        beadtrack(&["detect", "data/ir/PyradiSampleLWIR.ptw", "data/ir/rec.sfmov", "data/golden/mat/stack_u16.mat"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<serde_json::Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 100 + 35 + 3);
    assert_eq!(lines[0]["frame"], 0);
    assert_eq!(lines[99]["frame"], 99);
    assert_eq!((lines[0]["width"].as_u64(), lines[0]["height"].as_u64()), (Some(75), Some(68)));
    assert_eq!((lines[100]["width"].as_u64(), lines[100]["sample"].as_str()), (Some(160), Some("f32")));
    assert_eq!(lines[137]["frame"], 2);
    let out = beadtrack(&["detect", "data/golden/mat/complex.mat"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stdout);
    assert!(err.contains("complex.mat") && err.contains("complex"), "{err}");
}

#[test]
fn convert_writes_what_detect_reads_back() {
    let tmp = tempfile::tempdir().unwrap();
    let mat = tmp.path().join("rec.mat");
    let out = beadtrack(&["convert", "data/ir/rec.sfmov", "-o", mat.to_str().unwrap(), "--frames", "4"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = beadtrack(&["detect", mat.to_str().unwrap()]);
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 4);
    // Float frames to PNG need a scale.
    let png = tmp.path().join("png");
    let out = beadtrack(&["convert", "data/ir/rec.sfmov", "-o", png.to_str().unwrap(), "--frames", "2"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("scale"));
    let out =
        beadtrack(&["convert", "data/ir/rec.sfmov", "-o", png.to_str().unwrap(), "--frames", "2", "--scale", "1000"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let truth = std::fs::read(repo().join("data/ir/rec.sfmov.frame0.png")).unwrap();
    let ours = beadtrack_io::read_frame(&png.join("frame_00000.png")).unwrap();
    let want = beadtrack_io::read_frame(&repo().join("data/ir/rec.sfmov.frame0.png")).unwrap();
    assert!(!truth.is_empty());
    assert_eq!(ours, want, "degrees C x 1000 is the ground-truth PNG");
}

#[test]
fn convert_turns_counts_into_degrees_with_a_radiometric_calibration() {
    let tmp = tempfile::tempdir().unwrap();
    let cam = tmp.path().join("cam.toml");
    std::fs::write(&cam, "[radiometry]\nr = 16556.0\nb = 1428.0\nf = 1.0\no = -342.0\n").unwrap();
    let out_mat = tmp.path().join("c.mat");
    let out = beadtrack(&[
        "convert",
        "data/ir/PyradiSampleLWIR.ptw",
        "--radiometry",
        cam.to_str().unwrap(),
        "--frames",
        "1",
        "-o",
        out_mat.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut r = beadtrack_io::open_recording(&out_mat, &beadtrack_io::OpenOptions::default()).unwrap();
    let beadtrack_core::AnyFrame::F32(f) = r.read(0).unwrap().frame else { panic!("°C as single") };
    // px[0, 0] = 5793 counts (data/ir/README.md): T = B / ln(R / (S - O) + F) - 273.15.
    let want = 1428.0 / (16556.0f64 / (5793.0 + 342.0) + 1.0).ln() - 273.15;
    assert!((f64::from(f.get(0, 0).unwrap()) - want).abs() < 1e-3, "{:?} vs {want}", f.get(0, 0));
    std::fs::write(&cam, "r = 16556.0\nb = 1428.0\nf = 1.0\no = -342.0\nemissivity = 1.5\n").unwrap();
    let out = beadtrack(&[
        "convert",
        "data/ir/PyradiSampleLWIR.ptw",
        "--radiometry",
        cam.to_str().unwrap(),
        "-o",
        out_mat.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("emissivity"));
}
