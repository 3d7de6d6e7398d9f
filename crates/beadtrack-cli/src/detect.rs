//! `beadtrack detect`: the vision pipeline over files and folders, JSON Lines out.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use beadtrack_core::{AnyFrame, BeadDetection, DetectionMode};
use beadtrack_vision::Detector;
use clap::{Args, ValueEnum};
use serde_json::{Value, json};

use crate::overlay;

/// Detection mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// Section 4.2: Otsu-Canny, convex hull, minimum-area rectangle (default).
    General,
    /// Section 4.1: binarise, morphology, Canny, Hough, axis-aligned rectangle.
    Straight,
}

/// Output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// One JSON object per frame (JSON Lines; schema in docs/detect-json.md).
    Json,
    /// One human-readable line per frame.
    Text,
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack detect data/samples
  beadtrack detect --mode straight --config my.toml frame_001.tif
  beadtrack detect --stages out/stages --overlay out/overlay data/samples/weld_320x256_0_u16.png
  beadtrack detect --format text data/ir/rec.sfmov          a FLIR recording, a line per frame
  beadtrack detect --var frames sequence.mat                a MATLAB H x W x N stack
  beadtrack detect --camera aravis:192.168.10.20 --frames 200 --overlay live/   live, from a GigE camera
  beadtrack detect --camera synthetic --frames 20 --format text

Coordinates in the output are pixels of the cropped region (the --stages
images); add roi.x, roi.y for frame coordinates. Frames of a recording carry
\"frame\" (from 0) and are named <stem>_fNNNNN in --stages and --overlay. A frame without a bead gives
\"found\": false with a reason; a file that cannot be read gives an \"error\"
line, the others are still processed, and the exit status is 1.")]
pub struct DetectArgs {
    /// Frame files (PNG, TIFF; 8/16-bit or float), folders of them, or
    /// recordings: Cedip/FLIR `.ptw`, FLIR `.sfmov`, MATLAB v5 `.mat`
    /// (H×W or H×W×N), multi-page TIFF.
    /// A run or capture directory stands for its `frames` folder.
    #[arg(required_unless_present = "camera", value_name = "PATH")]
    paths: Vec<PathBuf>,
    /// Live detection: the camera to read (see `beadtrack cameras`), with its settings.
    #[command(flatten)]
    camera: crate::camera::CameraArgs,
    /// Live detection: frames to take from the camera.
    #[arg(long, value_name = "N", default_value_t = 100, requires = "camera")]
    frames: u64,
    /// The `.mat` variable holding the frames (default: the largest 2-D or 3-D numeric array).
    #[arg(long, value_name = "NAME")]
    var: Option<String>,
    /// Pipeline; overrides `mode` in the config file.
    #[arg(long, value_enum)]
    mode: Option<ModeArg>,
    /// Detection config (TOML); see `beadtrack --show-default-config`.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Write `<stem>.overlay.png` per frame here, in the thesis's marker
    /// convention (1 green asterisk, 2 blue plus, 3 yellow square, 4 magenta
    /// diamond, image centre cyan pentagram; hull, rectangle, edges).
    #[arg(long, value_name = "DIR")]
    overlay: Option<PathBuf>,
    /// The pixel size on the plate (mm), for a scale bar and widths in mm on
    /// the overlays.
    #[arg(long, value_name = "MM", value_parser = positive_mm)]
    mm_per_px: Option<f64>,
    /// Write every intermediate image here as `<stem>.<stage>.png` for stages
    /// crop, stretch, median, binary, morph, edges (crop keeps the frame's
    /// depth; float crops are TIFF).
    #[arg(long, value_name = "DIR")]
    stages: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
    /// Shorthand for `--format json`.
    #[arg(long, conflicts_with = "format")]
    json: bool,
}

fn positive_mm(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a positive number of mm")),
    }
}

/// The caption of a `detect --overlay` picture.
fn overlay_caption(
    stem: &str,
    det: &BeadDetection,
    centre: beadtrack_core::Point2,
    mm_per_px: Option<f64>,
) -> Vec<String> {
    let mut lines = vec![stem.chars().take(20).collect::<String>()];
    let in_units = |px: f64| match mm_per_px {
        Some(m) => format!("{:.2} mm", px * m),
        None => format!("{px:.1} px"),
    };
    if det.found {
        lines.push(format!("bead at {:.1} deg", det.orientation_deg));
        lines.push(format!("width {}", in_units(det.width_px)));
        // The image centre's distance from the rectangle's long axis (1-2 and 3-4 are the short sides).
        if let Some(r) = det.rect {
            let (a, b) = (r.mid_12(), r.mid_34());
            let len = b.sub(a).norm();
            if len > 0.0 {
                lines.push(format!("offset {}", in_units(b.sub(a).cross(centre.sub(a)).abs() / len)));
            }
        }
    } else {
        lines.push("no bead".into());
        if let Some(r) = det.no_bead {
            lines.push(r.to_string());
        }
    }
    lines.push(format!("Otsu {} eta {:.2}", det.otsu_level, det.separability));
    lines
}

/// The JSON record of one frame.
pub fn record(file: &Path, frame: &AnyFrame, det: &BeadDetection) -> Value {
    let mut v = serde_json::to_value(det).unwrap_or_else(|e| json!({ "serialise_error": e.to_string() }));
    if let Value::Object(m) = &mut v {
        let rect = det.rect.map(|r| json!(r.vertices));
        m.insert("rect".into(), rect.unwrap_or(Value::Null));
        m.insert("file".into(), json!(file.display().to_string()));
        m.insert("width".into(), json!(frame.width()));
        m.insert("height".into(), json!(frame.height()));
        m.insert("sample".into(), json!(frame.kind()));
    }
    v
}

fn text_line(file: &Path, det: &BeadDetection) -> String {
    if det.found {
        let c = det.center.unwrap_or_default();
        format!(
            "{}: bead, centre ({:.1}, {:.1}) px, length {:.1} px, width {:.1} px, orientation {:.1} deg, otsu {} eta {:.2}, {} edges",
            file.display(),
            c.x,
            c.y,
            det.length_px,
            det.width_px,
            det.orientation_deg,
            det.otsu_level,
            det.separability,
            det.edge_pixels
        )
    } else {
        let why = det.no_bead.map(|r| r.to_string()).unwrap_or_default();
        format!("{}: no bead ({why})", file.display())
    }
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "frame".into())
}

/// Output stems: the file stem, or `<stem>_<ext>` where two inputs share a stem
/// (`a.png` and `a.tif`), so that no stage image overwrites another.
fn output_stems(files: &[PathBuf]) -> Vec<String> {
    let stems: Vec<String> = files.iter().map(|f| stem(f)).collect();
    stems
        .iter()
        .zip(files)
        .map(|(s, f)| {
            if stems.iter().filter(|t| *t == s).count() > 1 {
                let ext = f.extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_default();
                format!("{s}_{ext}")
            } else {
                s.clone()
            }
        })
        .collect()
}

/// Writes the stage images; returns each stage's path.
fn write_stages(dir: &Path, stem: &str, det: &Detector) -> Result<Vec<(&'static str, PathBuf)>> {
    let s = det.stage_images();
    let mut written = Vec::new();
    if let Some(crop) = &s.crop {
        written.push(("crop", beadtrack_io::write_frame(&dir.join(format!("{stem}.crop")), crop)?));
    }
    for (name, img) in [
        ("stretch", &s.stretch),
        ("median", &s.median),
        ("binary", &s.binary),
        ("morph", &s.morph),
        ("edges", &s.edges),
    ] {
        let path = dir.join(format!("{stem}.{name}.png"));
        beadtrack_io::write_png_u8(&path, img)?;
        written.push((name, path));
    }
    Ok(written)
}

/// Where a frame came from, for its output line.
struct Emitted<'a> {
    file: &'a Path,
    index: Option<usize>,
    stem: &'a str,
    timestamp_s: Option<f64>,
    /// A live camera's frame id and timestamp.
    camera: Option<Value>,
}

/// Writes one frame's line, and its stage and overlay images when asked.
fn emit(
    args: &DetectArgs,
    format: Format,
    detector: &Detector,
    out: &mut dyn Write,
    at: &Emitted<'_>,
    frame: &AnyFrame,
    det: &BeadDetection,
) -> Result<()> {
    let (file, stem) = (at.file, at.stem);
    let mut rec = record(file, frame, det);
    if let Some(k) = at.index {
        rec["frame"] = json!(k);
        if let Some(t) = at.timestamp_s {
            rec["timestamp_s"] = json!(t);
        }
    }
    if let Some(c) = &at.camera {
        rec["camera"] = c.clone();
    }
    if let Some(dir) = &args.stages {
        let written = write_stages(dir, stem, detector)?;
        let map: serde_json::Map<String, Value> =
            written.into_iter().map(|(k, p)| (k.to_string(), json!(p.display().to_string()))).collect();
        rec["stages"] = Value::Object(map);
    }
    if let Some(dir) = &args.overlay {
        let centre = overlay::crop_centre(frame.width(), frame.height(), det);
        let caption = overlay_caption(stem, det, centre, args.mm_per_px);
        let ann = overlay::Annotations { mm_per_px: args.mm_per_px, caption: &caption, ..Default::default() };
        let img = overlay::of_detector(detector, frame, det, &ann);
        overlay::save(&img, &dir.join(format!("{stem}.overlay.png")))?;
    }
    match format {
        Format::Json => writeln!(out, "{rec}")?,
        Format::Text => {
            let name = match at.index {
                Some(k) => PathBuf::from(format!("{}#{k}", file.display())),
                None => file.to_path_buf(),
            };
            writeln!(out, "{}", text_line(&name, det))?
        }
    }
    Ok(())
}

/// Runs `beadtrack detect`.
pub fn run(args: DetectArgs) -> Result<ExitCode> {
    let mut cfg = crate::load_config(args.config.as_deref())?;
    if let Some(m) = args.mode {
        cfg.mode = match m {
            ModeArg::General => DetectionMode::General,
            ModeArg::Straight => DetectionMode::Straight,
        };
    }
    let mut detector = Detector::new(cfg).context("invalid detection config")?;
    for dir in [&args.stages, &args.overlay].into_iter().flatten() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let format = if args.json { Format::Json } else { args.format };
    if args.camera.camera.is_some() {
        return run_live(&args, format, &mut detector);
    }
    // A run or capture directory: its frames.
    let paths: Vec<PathBuf> = args
        .paths
        .iter()
        .map(|p| if p.join("run.json").is_file() && p.join("frames").is_dir() { p.join("frames") } else { p.clone() })
        .collect();
    let files = beadtrack_io::expand_inputs(&paths)?;
    if files.is_empty() {
        anyhow::bail!("no PNG or TIFF frames found in {:?}", args.paths);
    }
    let want_images = args.stages.is_some() || args.overlay.is_some();
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let (mut failed, mut found, mut frames) = (0usize, 0usize, 0usize);
    let stems = output_stems(&files);
    let opts = beadtrack_io::OpenOptions { mat_var: args.var.clone() };
    let error_line = |out: &mut dyn Write, file: &Path, frame: Option<usize>, e: &anyhow::Error| -> Result<()> {
        tracing::error!("{e:#}");
        match format {
            Format::Json => writeln!(
                out,
                "{}",
                json!({ "file": file.display().to_string(), "frame": frame, "found": false, "error": format!("{e:#}") })
            )?,
            Format::Text => writeln!(out, "{}: error: {e:#}", file.display())?,
        }
        Ok(())
    };
    let bar = crate::progress(Some(files.len() as u64), "{bar:40} {pos}/{len} files  {msg}", files.len() < 2);
    for (file, st) in files.iter().zip(&stems) {
        bar.inc(1);
        bar.set_message(st.clone());
        // A recording (several frames in one file), or one frame.
        let tiff = matches!(
            file.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(),
            Some("tif" | "tiff")
        );
        let recording = if beadtrack_io::recording::is_recording(file) || tiff {
            match beadtrack_io::open_recording(file, &opts) {
                Ok(r) if r.format() != "frames" && (r.len() > 1 || !tiff) => Some(r),
                Ok(_) => None,
                Err(e) => {
                    failed += 1;
                    frames += 1;
                    error_line(&mut out, file, None, &anyhow::Error::from(e))?;
                    continue;
                }
            }
        } else {
            None
        };
        let n = recording.as_ref().map_or(1, |r| r.len());
        let mut recording = recording;
        for k in 0..n {
            frames += 1;
            let (index, stem) = match &recording {
                Some(_) => (Some(k), format!("{st}_f{k:05}")),
                None => (None, st.clone()),
            };
            let read = match recording.as_mut() {
                Some(r) => r.read(k).map(|f| (f.frame, f.timestamp_s)),
                None => beadtrack_io::read_frame(file).map(|f| (f, None)),
            };
            let outcome = read.map_err(anyhow::Error::from).and_then(|(frame, ts)| {
                let det = if want_images { detector.detect_with_stages(&frame) } else { detector.detect(&frame) }
                    .with_context(|| match index {
                        Some(k) => format!("{} frame {k}", file.display()),
                        None => format!("{}", file.display()),
                    })?;
                Ok((frame, ts, det))
            });
            match outcome {
                Ok((frame, ts, det)) => {
                    found += usize::from(det.found);
                    let at = Emitted { file, index, stem: &stem, timestamp_s: ts, camera: None };
                    emit(&args, format, &detector, &mut out, &at, &frame, &det)?;
                }
                Err(e) => {
                    failed += 1;
                    error_line(&mut out, file, index, &e)?;
                }
            }
        }
    }
    bar.finish_and_clear();
    out.flush()?;
    if failed > 0 {
        tracing::warn!("{frames} frames, bead found in {found}, {failed} failed (see the error lines)");
    } else {
        tracing::info!("{frames} frames, bead found in {found}");
    }
    Ok(if failed > 0 { ExitCode::from(1) } else { ExitCode::SUCCESS })
}

/// `beadtrack detect --camera`: live detection, a line per camera frame.
fn run_live(args: &DetectArgs, format: Format, detector: &mut Detector) -> Result<ExitCode> {
    use beadtrack_camera::{CameraError, Capture};
    let camera = crate::camera::open(&args.camera, crate::camera::walk_scene)?;
    let name = camera.describe();
    tracing::info!("live detection on {name}: {} frames", args.frames);
    let capture = Capture::start(camera);
    let timeout = std::time::Duration::from_millis(args.camera.frame_timeout_ms.max(1));
    let want_images = args.stages.is_some() || args.overlay.is_some();
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let source = PathBuf::from(args.camera.camera.as_ref().map(|c| c.to_string()).unwrap_or_default());
    let (mut found, mut failed, mut first_ts) = (0u64, 0u64, None);
    let bar = crate::progress(Some(args.frames), "{bar:40} {pos}/{len} frames  {msg}", false);
    let mut end = None;
    for k in 0..args.frames {
        let f = match capture.next(timeout) {
            Ok(f) => f,
            Err(CameraError::Timeout(t)) => {
                failed += 1;
                tracing::warn!("frame {k}: no frame within {} ms", t.as_millis());
                continue;
            }
            Err(e) => {
                end = Some(e);
                break;
            }
        };
        bar.inc(1);
        let det = if want_images { detector.detect_with_stages(&f.frame) } else { detector.detect(&f.frame) }
            .with_context(|| format!("camera frame {}", f.frame_id))?;
        found += u64::from(det.found);
        let t0 = *first_ts.get_or_insert(f.timestamp_ns);
        let stem = format!("live_f{k:05}");
        let at = Emitted {
            file: &source,
            index: Some(k as usize),
            stem: &stem,
            timestamp_s: Some(f.timestamp_ns.saturating_sub(t0) as f64 * 1e-9),
            camera: Some(json!({ "frame_id": f.frame_id, "timestamp_ns": f.timestamp_ns })),
        };
        emit(args, format, detector, &mut out, &at, &f.frame, &det)?;
        out.flush()?;
    }
    bar.finish_and_clear();
    let s = capture.stats();
    tracing::info!(
        "{} frames from {name}, bead found in {found}; {} not taken (the detector was busy), the camera lost {}, {} incomplete",
        s.delivered,
        s.stale,
        s.camera_dropped,
        s.incomplete
    );
    if let Some(e) = end {
        anyhow::bail!("the camera stopped after {} frames: {e}", s.delivered);
    }
    Ok(if failed > 0 { ExitCode::from(1) } else { ExitCode::SUCCESS })
}
