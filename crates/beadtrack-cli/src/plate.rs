//! `beadtrack track --plate-image`: the closed loop on real imagery (issue
//! #6). One large image of a plate (a photograph, a scan, a radiograph, a
//! mosaic of IR frames) stands for the plate; the camera is a window moving
//! over it under the tracker's control, and an ideal robot carries out every
//! move at once. Plate coordinates are mm from the image's top-left corner,
//! x to the right, y down (pixel (i, j) covers i·S..(i+1)·S mm, its centre at
//! (i + ½)·S); the camera's image axes are the plate's.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use beadtrack_core::{AnyFrame, Frame, Move, Pose, RobotError, RobotLink};
use beadtrack_track::run::{self, FrameSource};
use beadtrack_track::{BeadTracker, Calibration, ThesisTracker, Tracker};
use beadtrack_vision::Detector;
use serde_json::json;

use crate::track::{JobConfig, TrackerArg};

/// What `--plate-image` needs.
#[derive(Debug, Clone)]
pub struct PlateArgs {
    /// The plate image.
    pub image: PathBuf,
    /// Its scale (mm per pixel).
    pub mm_per_px: f64,
    /// Start of the camera centre (mm from the top-left corner).
    pub start_mm: [f64; 2],
    /// Direction of travel at the start (degrees from +x, y down).
    pub heading_deg: f64,
    /// Camera window (px).
    pub camera: (usize, usize),
    /// Camera scale (mm per pixel).
    pub camera_mm_per_px: f64,
    /// Gaussian noise (grey levels of the plate image), 0 = none.
    pub noise: f64,
    /// Ground-truth bead axis: CSV `x_px,y_px` in plate-image pixels.
    pub truth: Option<PathBuf>,
    /// Noise seed.
    pub seed: u64,
    /// Write a picture of the plate with the camera's path here (PNG).
    pub overlay: Option<PathBuf>,
}

/// The camera as a window on the plate image.
struct Window {
    plate: Frame<f32>,
    plate_mm_per_px: f64,
    w: usize,
    h: usize,
    mm_per_px: f64,
    noise: f64,
    seed: u64,
}

impl Window {
    fn sample(&self, x: f64, y: f64) -> f32 {
        let (pw, ph) = (self.plate.width(), self.plate.height());
        if !(x >= 0.0 && y >= 0.0 && x <= (pw - 1) as f64 && y <= (ph - 1) as f64) {
            return 0.0; // off the plate: nothing
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(pw - 1), (y0 + 1).min(ph - 1));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let p = self.plate.as_slice();
        let at = |x: usize, y: usize| p[y * pw + x];
        let top = at(x0, y0) + fx * (at(x1, y0) - at(x0, y0));
        let bottom = at(x0, y1) + fx * (at(x1, y1) - at(x0, y1));
        top + fy * (bottom - top)
    }
}

impl FrameSource for Window {
    fn capture(&mut self, pose: Pose, index: u64) -> Result<AnyFrame, beadtrack_track::run::CaptureError> {
        let (s, c) = pose.theta_deg.to_radians().sin_cos();
        let k = self.mm_per_px / self.plate_mm_per_px;
        let (cx, cy) = (pose.x_mm / self.plate_mm_per_px - 0.5, pose.y_mm / self.plate_mm_per_px - 0.5);
        let mut rng = self.seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x2545_f491_4f6c_dd1d;
        let mut gauss = move || {
            // Irwin-Hall(12) − 6: unit variance.
            (0..12)
                .map(|_| {
                    rng ^= rng << 13;
                    rng ^= rng >> 7;
                    rng ^= rng << 17;
                    (rng >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        };
        let mut px = Vec::with_capacity(self.w * self.h);
        for v in 0..self.h {
            for u in 0..self.w {
                let (du, dv) =
                    ((u as f64 - (self.w as f64 - 1.0) / 2.0) * k, (v as f64 - (self.h as f64 - 1.0) / 2.0) * k);
                let (x, y) = (cx + c * du - s * dv, cy + s * du + c * dv);
                let mut g = f64::from(self.sample(x, y));
                if self.noise > 0.0 {
                    g += self.noise * gauss();
                }
                px.push(g.round().clamp(0.0, 65535.0) as u16);
            }
        }
        Frame::from_vec(self.w, self.h, px).map(AnyFrame::U16).map_err(|e| e.to_string().into())
    }
}

/// A robot that carries out every move at once, inside the plate.
struct IdealRobot {
    pose: Pose,
    area: [f64; 4],
}

impl RobotLink for IdealRobot {
    fn current_pose(&mut self) -> Result<Pose, RobotError> {
        Ok(self.pose)
    }
    fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
        if !m.is_finite() {
            return Err(RobotError::NonFinite(m));
        }
        let target = self.pose.moved(m);
        let [x0, x1, y0, y1] = self.area;
        if !(x0..=x1).contains(&target.x_mm) || !(y0..=y1).contains(&target.y_mm) {
            return Err(RobotError::OutsideWorkArea { target, area: self.area });
        }
        self.pose = target;
        Ok(())
    }
}

/// Reads the ground-truth polyline (`x_px,y_px` per vertex) in mm.
pub(crate) fn read_truth(path: &Path, mm_per_px: f64) -> Result<Vec<[f64; 2]>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let header: String =
        lines.next().map(|(_, l)| l.chars().filter(|c| !c.is_whitespace()).collect()).unwrap_or_default();
    if header != "x_px,y_px" {
        bail!("{}: line 1: the header must be `x_px,y_px`, got `{header}`", path.display());
    }
    let mut out = Vec::new();
    for (i, l) in lines {
        let cells: Vec<&str> = l.split(',').map(str::trim).collect();
        let v: Vec<f64> = cells.iter().filter_map(|c| c.parse().ok()).filter(|v: &f64| v.is_finite()).collect();
        if cells.len() != 2 || v.len() != 2 {
            bail!("{}: line {}: expected two numbers x_px,y_px, got `{l}`", path.display(), i + 1);
        }
        out.push([(v[0] + 0.5) * mm_per_px, (v[1] + 0.5) * mm_per_px]);
    }
    if out.len() < 2 {
        bail!("{}: a polyline needs at least two vertices", path.display());
    }
    Ok(out)
}

/// Runs the closed loop on a plate image and writes the run directory.
pub fn run(
    p: &PlateArgs,
    kind: TrackerArg,
    cfg: &JobConfig,
    out: Option<PathBuf>,
    json_out: bool,
) -> Result<(ExitCode, PathBuf)> {
    for (name, v) in [("--mm-per-px", p.mm_per_px), ("--camera-mm-per-px", p.camera_mm_per_px)] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name} must be a positive number of mm per pixel, got {v}");
        }
    }
    if !(p.noise.is_finite() && p.noise >= 0.0) {
        bail!("--noise must be ≥ 0, got {}", p.noise);
    }
    if !p.heading_deg.is_finite() {
        bail!("--heading must be a finite angle in degrees, got {}", p.heading_deg);
    }
    let plate = beadtrack_io::read_frame(&p.image)?;
    let plate: Frame<f32> = match &plate {
        AnyFrame::U8(f) => {
            Frame::from_vec(f.width(), f.height(), f.as_slice().iter().map(|&v| f32::from(v)).collect())?
        }
        AnyFrame::U16(f) => {
            Frame::from_vec(f.width(), f.height(), f.as_slice().iter().map(|&v| f32::from(v)).collect())?
        }
        _ => bail!("{}: a float plate image; give an 8- or 16-bit one", p.image.display()),
    };
    let (pw_mm, ph_mm) = (plate.width() as f64 * p.mm_per_px, plate.height() as f64 * p.mm_per_px);
    let (cw_mm, ch_mm) = (p.camera.0 as f64 * p.camera_mm_per_px, p.camera.1 as f64 * p.camera_mm_per_px);
    if cw_mm > pw_mm || ch_mm > ph_mm {
        bail!(
            "{}: the plate image is {pw_mm:.1} x {ph_mm:.1} mm, smaller than the camera window {cw_mm:.1} x {ch_mm:.1} mm",
            p.image.display()
        );
    }
    let [sx, sy] = p.start_mm;
    if !(sx.is_finite() && sy.is_finite() && (0.0..=pw_mm).contains(&sx) && (0.0..=ph_mm).contains(&sy)) {
        bail!("--start {sx},{sy} mm is off the plate image (0..{pw_mm:.1} x 0..{ph_mm:.1} mm)");
    }
    let truth = p.truth.as_deref().map(|t| read_truth(t, p.mm_per_px)).transpose()?;
    // The simulator's exact nearest-point queries on the true axis.
    let axis = truth.clone().map(|points| beadtrack_sim::path::PathSpec::Polyline { points }.build());
    let calibration = cfg.calibration.clone().unwrap_or_else(|| Calibration::with_scale(p.camera_mm_per_px));
    calibration.validate()?;
    let mut detector = Detector::new(kind.detect_config(cfg)).context("invalid detection config")?;
    let mut tracker: Box<dyn Tracker + Send> = match kind {
        TrackerArg::Beadtrack => {
            Box::new(BeadTracker::new(cfg.beadtrack.clone(), calibration.clone()).with_initial_heading(p.heading_deg))
        }
        TrackerArg::Thesis => Box::new(ThesisTracker::new(cfg.tracker.clone(), calibration.clone())),
    };
    let mut source = Window {
        plate,
        plate_mm_per_px: p.mm_per_px,
        w: p.camera.0,
        h: p.camera.1,
        mm_per_px: p.camera_mm_per_px,
        noise: p.noise,
        seed: p.seed,
    };
    let mut robot = IdealRobot { pose: Pose::new(sx, sy, 0.0), area: [0.0, pw_mm, 0.0, ph_mm] };
    let stem = p.image.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "plate".into());
    let dir = crate::track::fresh_dir(out.unwrap_or_else(|| PathBuf::from(format!("target/runs/plate-{stem}"))))?;
    let used = JobConfig { calibration: Some(calibration), ..cfg.clone() };
    crate::track::write_run_file(&dir.join("config.toml"), toml::to_string(&used).unwrap_or_default())?;
    crate::track::write_run_file(
        &dir.join("run.json"),
        json!({ "plate_image": p.image.display().to_string(), "plate_mm_per_px": p.mm_per_px, "start_mm": p.start_mm,
                "heading_deg": p.heading_deg, "camera": [p.camera.0, p.camera.1], "camera_mm_per_px": p.camera_mm_per_px,
                "noise": p.noise, "seed": p.seed, "tracker": kind, "version": env!("CARGO_PKG_VERSION"),
                "truth": p.truth.as_ref().map(|_| "truth.csv") })
        .to_string(),
    )?;
    // The truth goes with the run: `beadtrack map` measures against it.
    if let Some(t) = &p.truth {
        let text = std::fs::read_to_string(t).with_context(|| format!("cannot read {}", t.display()))?;
        crate::track::write_run_file(&dir.join("truth.csv"), text)?;
    }
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let c = cancel.clone();
        let _ = ctrlc::set_handler(move || c.store(true, Ordering::Relaxed));
    }
    let mut recorder = crate::track::RunRecorder::create(&dir)?;
    let mut offsets = Vec::new();
    let mut poses = Vec::new();
    let mut to_end = f64::NAN;
    let outcome = run::run_loop(&mut source, &mut detector, tracker.as_mut(), &mut robot, &cancel, |step, frame| {
        let t = axis.as_ref().map(|a| {
            let n = a.nearest([step.pose.x_mm, step.pose.y_mm]);
            let end = a.point_at(a.length_mm());
            (n.distance_mm, a.length_mm() - n.s_mm, (step.pose.x_mm - end[0]).hypot(step.pose.y_mm - end[1]))
        });
        if let Some((d, _, e)) = t {
            offsets.push(d);
            to_end = e;
        }
        poses.push([step.pose.x_mm, step.pose.y_mm]);
        let truth_json = t.map(|(d, e, _)| json!({ "offset_mm": d, "distance_to_end_mm": e }));
        let image = matches!(frame, AnyFrame::U8(_) | AnyFrame::U16(_)).then_some(frame);
        recorder.record(step.index, image, &json!({ "step": step, "truth": truth_json }))
    });
    let rest = if offsets.len() > 1 { &offsets[1..] } else { &offsets[..] };
    let n = rest.len().max(1) as f64;
    let frac = |lim: f64| rest.iter().filter(|&&o| o < lim).count() as f64 / n;
    let summary = json!({
        "plate_image": p.image.display().to_string(), "tracker": kind, "images": outcome.frames,
        "mean_offset_mm": if rest.is_empty() { None } else { Some(rest.iter().sum::<f64>() / n) },
        "max_offset_mm": rest.iter().copied().reduce(f64::max),
        "frac_below_1mm": (!rest.is_empty()).then(|| frac(1.0)), "frac_below_2mm": (!rest.is_empty()).then(|| frac(2.0)),
        "end_error_mm": to_end.is_finite().then_some(to_end),
        "stop_reason": outcome.stop.name(), "stop": outcome.stop,
        "poses_mm": poses, "offsets_mm": offsets, "run_dir": dir.display().to_string(),
    });
    crate::track::write_summary(&dir, &summary, &outcome.stop)?;
    let picture = p.overlay.clone().unwrap_or_else(|| dir.join("path.png"));
    draw_path(&picture, &source.plate, p.mm_per_px, &poses, truth.as_deref(), (cw_mm, ch_mm))?;
    if json_out {
        println!("{summary}");
    } else {
        print!("{} on {}: {} images", kind_name(kind), p.image.display(), outcome.frames);
        match summary["mean_offset_mm"].as_f64() {
            Some(m) => println!(
                ", offset mean {m:.2} mm, max {:.2} mm (against --truth)",
                summary["max_offset_mm"].as_f64().unwrap_or(f64::NAN)
            ),
            None => println!(" (no --truth: no offsets)"),
        }
        println!("stopped: {}", outcome.stop);
        println!("run directory: {}", dir.display());
    }
    Ok((ExitCode::SUCCESS, dir))
}

/// The plate (grey, at most 1000 px wide), the true axis (green), the
/// camera's centre per frame (red, joined) and its last footprint (yellow).
fn draw_path(
    path: &Path,
    plate: &Frame<f32>,
    mm_per_px: f64,
    poses: &[[f64; 2]],
    truth: Option<&[[f64; 2]]>,
    footprint_mm: (f64, f64),
) -> Result<()> {
    let (pw, ph) = (plate.width(), plate.height());
    let k = (pw as f64 / 1000.0).max(1.0);
    let (w, h) = (((pw as f64) / k) as u32, ((ph as f64) / k) as u32);
    let (lo, hi) = plate.as_slice().iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let span = (hi - lo).max(1.0);
    let mut img = image::RgbImage::from_fn(w, h, |x, y| {
        // The mean over the k × k block: a picture, not the sensor noise.
        let (x0, y0) = (((x as f64) * k) as usize, ((y as f64) * k) as usize);
        let (x1, y1) = ((((x + 1) as f64) * k) as usize, (((y + 1) as f64) * k) as usize);
        let (x1, y1) = (x1.clamp(x0 + 1, pw), y1.clamp(y0 + 1, ph));
        let mut sum = 0.0f32;
        for yy in y0.min(ph - 1)..y1 {
            for xx in x0.min(pw - 1)..x1 {
                sum += plate.as_slice()[yy * pw + xx];
            }
        }
        let v = sum / ((y1 - y0.min(ph - 1)) * (x1 - x0.min(pw - 1))) as f32;
        // Quantised to 32 levels: the picture stays small.
        let g = ((255.0 * (v - lo) / span) as u8) & 0xf8;
        image::Rgb([g, g, g])
    });
    let to_px = |p: [f64; 2]| (p[0] / mm_per_px / k - 0.5, p[1] / mm_per_px / k - 0.5);
    let dot = |img: &mut image::RgbImage, x: f64, y: f64, r: i64, c: [u8; 3]| {
        for dy in -r..=r {
            for dx in -r..=r {
                let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
                if dx * dx + dy * dy <= r * r && px >= 0 && py >= 0 && (px as u32) < w && (py as u32) < h {
                    img.put_pixel(px as u32, py as u32, image::Rgb(c));
                }
            }
        }
    };
    let line = |img: &mut image::RgbImage, a: [f64; 2], b: [f64; 2], c: [u8; 3]| {
        let ((x0, y0), (x1, y1)) = (to_px(a), to_px(b));
        let n = ((x1 - x0).hypot(y1 - y0).ceil() as usize).clamp(1, 100_000);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            dot(img, x0 + t * (x1 - x0), y0 + t * (y1 - y0), 0, c);
        }
    };
    if let Some(t) = truth {
        for s in t.windows(2) {
            line(&mut img, s[0], s[1], [40, 200, 60]);
        }
    }
    for s in poses.windows(2) {
        line(&mut img, s[0], s[1], [230, 40, 40]);
    }
    for p in poses {
        let (x, y) = to_px(*p);
        dot(&mut img, x, y, 2, [230, 40, 40]);
    }
    if let Some(last) = poses.last() {
        let (hw, hh) = (footprint_mm.0 / 2.0, footprint_mm.1 / 2.0);
        let c = [
            [last[0] - hw, last[1] - hh],
            [last[0] + hw, last[1] - hh],
            [last[0] + hw, last[1] + hh],
            [last[0] - hw, last[1] + hh],
        ];
        for i in 0..4 {
            line(&mut img, c[i], c[(i + 1) % 4], [240, 220, 40]);
        }
    }
    img.save(path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn kind_name(k: TrackerArg) -> &'static str {
    match k {
        TrackerArg::Thesis => "thesis tracker",
        TrackerArg::Beadtrack => "beadtrack tracker",
    }
}
