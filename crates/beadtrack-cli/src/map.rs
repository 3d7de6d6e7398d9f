//! `beadtrack map` (issue #12): a run directory's frames stitched into a
//! plate mosaic in mm (`beadtrack_map::mosaic`, registered on the overlaps),
//! the bead's geometry along it (`geometry`), the geometry screen
//! (`anomaly`), the pictures a person looks at (the map with the
//! centreline, the camera path and the flags; width and deviation along
//! the bead), and, for simulated runs or `--truth`, the errors against
//! the plate's truth.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use beadtrack_core::AnyFrame;
use beadtrack_map::{BeadGeometry, Flag, FlagKind, GeometryConfig, Mosaic, MosaicConfig, PlacedFrame, ScreenConfig};
use clap::Args;
use image::{Rgb, RgbImage};
use serde_json::{Value, json};

use crate::track::{JobConfig, is_capture_dir, read_run_log, run_frame_path, write_run_file};

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack track --out runs/plate7 && beadtrack map runs/plate7
  beadtrack map --mm-per-px 0.2 runs/plate7          a coarser map of a long bead
  beadtrack map --width-mm 3 --width-tol-mm 0.5 runs/plate7   flag against a drawing's width
  beadtrack map --truth axis.csv runs/plate-img      a --plate-image run against its true axis

Places every recorded frame by its logged pose and the run's calibration
(config.toml [calibration]) into one image of the plate, in workobject mm
(x to the right, y down), then moves each frame by up to --max-shift-mm to
line it up with the frames before it (phase correlation on the overlap: the
robot's reported pose is not exactly where the camera was), and blends the
overlaps. The camera's own shading (lamp, lens) is taken out.

Then measures the bead every --step-mm along it: centreline, width edge to
edge, deviation from the fitted line, start and end; and screens it: gaps
(no bead where the map shows the plate, --min-gap-mm or longer), width
outside nominal ± tolerance, contrast drops, stretches no frame shows. The
screen reads geometry only: it says where to look, it does not classify
defects.

Writes, in RUN_DIR/map or --out: mosaic16.png (16-bit counts), mosaic.png
(8-bit preview), mosaic.json (mm_per_px, the plate position of pixel (0, 0),
each frame's placement), map.png (the map with centreline, camera path and
flags), profile.svg (width and deviation along the bead), bead.csv (one row
per station), bead.json (geometry, flags, truth). `beadtrack report RUN_DIR`
then includes the map. A simulated run (scenario.toml) or one with a truth
axis (--truth, or the truth.csv a --plate-image run keeps) is measured
against it.")]
pub struct MapArgs {
    /// A run directory written by `beadtrack track` (or `track --plate-image`).
    #[arg(value_name = "RUN_DIR")]
    dir: PathBuf,
    /// Where to write (default RUN_DIR/map).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// The map's pixel size, mm ([map] mm_per_px; default: the camera's).
    #[arg(long, value_name = "S")]
    mm_per_px: Option<f64>,
    /// The largest map, pixels; a bigger one is refused with the size it would
    /// need ([map] max_pixels, default 60000000).
    #[arg(long, value_name = "N")]
    max_pixels: Option<u64>,
    /// Keep the camera's shading (the lamp, the lens) in the map ([map] flat_field = false).
    #[arg(long)]
    no_flat_field: bool,
    /// Place frames by their logged poses only, without registration ([map] register = false).
    #[arg(long)]
    no_register: bool,
    /// Registration moves a frame at most this far from its logged pose, mm
    /// ([map] max_shift_mm, default 1).
    #[arg(long, value_name = "MM")]
    max_shift_mm: Option<f64>,
    /// Distance between the stations of the bead's profile, mm ([map] step_mm, default 1).
    #[arg(long, value_name = "MM")]
    step_mm: Option<f64>,
    /// The bead's nominal width for the screen, mm ([map] width_mm; default:
    /// the median measured).
    #[arg(long, value_name = "MM")]
    width_mm: Option<f64>,
    /// The width band is nominal ± this, mm ([map] width_tol_mm; default: 25 %
    /// of nominal).
    #[arg(long, value_name = "MM")]
    width_tol_mm: Option<f64>,
    /// The shortest stretch without bead that is flagged as a gap, mm
    /// ([map] min_gap_mm, default 2).
    #[arg(long, value_name = "MM")]
    min_gap_mm: Option<f64>,
    /// The true bead axis of a --plate-image run: CSV `x_px,y_px` in plate-image
    /// pixels (default: the run's truth.csv).
    #[arg(long, value_name = "FILE")]
    truth: Option<PathBuf>,
    /// Print the map's summary as one JSON object.
    #[arg(long)]
    json: bool,
    /// Print nothing (the map of `track --map`).
    #[arg(skip)]
    quiet: bool,
}

impl MapArgs {
    /// The defaults for `dir`, printing nothing: `track --map`.
    pub fn quiet_defaults(dir: &Path) -> MapArgs {
        MapArgs {
            dir: dir.to_path_buf(),
            out: None,
            mm_per_px: None,
            max_pixels: None,
            no_flat_field: false,
            no_register: false,
            max_shift_mm: None,
            step_mm: None,
            width_mm: None,
            width_tol_mm: None,
            min_gap_mm: None,
            truth: None,
            json: false,
            quiet: true,
        }
    }
}

/// `[map]`: the bead map (`beadtrack map`, `track --map`; issue #12). A
/// run keeps its job config, so `beadtrack map RUN_DIR` takes the `[map]`
/// of the run; each key has a flag of `beadtrack map` that overrides it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct MapConfig {
    /// The map's pixel size, mm; absent: the camera's.
    pub mm_per_px: Option<f64>,
    /// The largest map, pixels; a bigger one is refused with the size it would need.
    pub max_pixels: u64,
    /// Take the camera's shading (the lamp, the lens) out of the map.
    pub flat_field: bool,
    /// Register each frame on the frames before it (else: the logged poses only).
    pub register: bool,
    /// Registration moves a frame at most this far from its logged pose, mm.
    pub max_shift_mm: f64,
    /// Distance between the stations of the bead's profile, mm.
    pub step_mm: f64,
    /// The bead's nominal width for the screen, mm; absent: the median measured.
    pub width_mm: Option<f64>,
    /// The width band is nominal ± this, mm; absent: 25 % of nominal.
    pub width_tol_mm: Option<f64>,
    /// The shortest stretch without bead that is flagged as a gap, mm.
    pub min_gap_mm: f64,
}

impl Default for MapConfig {
    fn default() -> Self {
        let (m, s) = (MosaicConfig::default(), ScreenConfig::default());
        MapConfig {
            mm_per_px: m.mm_per_px,
            max_pixels: m.max_pixels,
            flat_field: m.flat_field,
            register: m.register,
            max_shift_mm: m.max_shift_mm,
            step_mm: GeometryConfig::default().step_mm,
            width_mm: s.width_mm,
            width_tol_mm: s.width_tolerance_mm,
            min_gap_mm: s.min_gap_mm,
        }
    }
}

impl MapConfig {
    /// This config with `a`'s flags laid over it.
    fn with_flags(&self, a: &MapArgs) -> MapConfig {
        MapConfig {
            mm_per_px: a.mm_per_px.or(self.mm_per_px),
            max_pixels: a.max_pixels.unwrap_or(self.max_pixels),
            flat_field: self.flat_field && !a.no_flat_field,
            register: self.register && !a.no_register,
            max_shift_mm: a.max_shift_mm.unwrap_or(self.max_shift_mm),
            step_mm: a.step_mm.unwrap_or(self.step_mm),
            width_mm: a.width_mm.or(self.width_mm),
            width_tol_mm: a.width_tol_mm.or(self.width_tol_mm),
            min_gap_mm: a.min_gap_mm.unwrap_or(self.min_gap_mm),
        }
    }

    /// Every value in range, or the key and why.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        for (key, v, ok) in [
            ("max_shift_mm", self.max_shift_mm, self.max_shift_mm.is_finite() && self.max_shift_mm >= 0.0),
            ("step_mm", self.step_mm, self.step_mm.is_finite() && self.step_mm >= 0.01),
            ("min_gap_mm", self.min_gap_mm, self.min_gap_mm.is_finite() && self.min_gap_mm >= 0.0),
            ("mm_per_px", self.mm_per_px.unwrap_or(1.0), self.mm_per_px.is_none_or(positive)),
            ("width_mm", self.width_mm.unwrap_or(1.0), self.width_mm.is_none_or(positive)),
            (
                "width_tol_mm",
                self.width_tol_mm.unwrap_or(0.0),
                self.width_tol_mm.is_none_or(|v| v.is_finite() && v >= 0.0),
            ),
        ] {
            if !ok {
                let want = match key {
                    "step_mm" => "at least 0.01 mm",
                    "mm_per_px" | "width_mm" => "a positive number of mm",
                    _ => "0 or more mm",
                };
                return Err(format!("[map] {key} (--{}) {v}: {want}", key.replace('_', "-")));
            }
        }
        if self.max_pixels == 0 {
            return Err("[map] max_pixels (--max-pixels) 0: at least 1".into());
        }
        Ok(())
    }
}

/// A logged frame that is left out of the map, and why.
struct LeftOut {
    index: u64,
    why: String,
}

/// Runs `beadtrack map`.
pub fn run(a: MapArgs) -> Result<ExitCode> {
    if is_capture_dir(&a.dir) {
        bail!(
            "{} is a capture: its frames have no poses to place them by; map a run of `beadtrack track`",
            a.dir.display()
        );
    }
    let log = a.dir.join("log.jsonl");
    if !log.is_file() {
        bail!("{} is not a run directory (no log.jsonl)", a.dir.display());
    }
    let cfg = JobConfig::load(Some(&a.dir.join("config.toml")))?;
    let m = cfg.map.with_flags(&a);
    m.validate().map_err(anyhow::Error::msg)?;
    let cal = cfg.calibration.clone().context("config.toml has no [calibration]: the map needs the pixel size")?;
    let (lines, cut) = read_run_log(&log)?;
    if let Some(note) = &cut {
        tracing::warn!("{note}");
    }
    let mut left_out = pose_jumps(&lines, &cal);
    let frames_dir = a.dir.join("frames");
    // The frames mapped, with their log line.
    let mut frames: Vec<(AnyFrame, usize)> = Vec::new();
    for (k, (step, _)) in lines.iter().enumerate() {
        if left_out.iter().any(|l| l.index == step.index) {
            continue;
        }
        match beadtrack_io::read_frame(&run_frame_path(&frames_dir, step.index)) {
            Ok(f) => frames.push((f, k)),
            Err(e) => {
                tracing::warn!("frame {}: {e}; left out of the map", step.index);
                left_out.push(LeftOut { index: step.index, why: format!("unreadable: {e}") });
            }
        }
    }
    left_out.sort_by_key(|l| l.index);
    if frames.is_empty() {
        bail!("{}: none of the {} logged frames could be mapped", a.dir.display(), lines.len());
    }
    let placed: Vec<PlacedFrame<'_>> =
        frames.iter().map(|(frame, k)| PlacedFrame { frame, pose: lines[*k].0.pose }).collect();
    let mcfg = MosaicConfig {
        mm_per_px: m.mm_per_px,
        max_pixels: m.max_pixels,
        flat_field: m.flat_field,
        register: m.register,
        max_shift_mm: m.max_shift_mm,
        ..MosaicConfig::default()
    };
    // Where the tracker saw the bead, as logged: the camera's shading is
    // measured beside it.
    let (mut seen, mut seen_w) = (Vec::new(), Vec::new());
    for (_, k) in &frames {
        if let Some(s) = &lines[*k].0.decision.state
            && s.mode == beadtrack_track::bead::TrackMode::Track
        {
            seen.push(s.axis_mm);
            seen_w.push(s.width_mm);
        }
    }
    seen_w.retain(|w: &f64| w.is_finite() && *w > 0.0);
    seen_w.sort_by(f64::total_cmp);
    // The tracker's median width: the flat field's bead band, and the profile's prior.
    let tracked_width_mm = seen_w.get(seen_w.len() / 2).copied();
    let bead = tracked_width_mm.map(|w| (seen.as_slice(), 0.5 * w + 1.5 + m.max_shift_mm));
    let mosaic =
        Mosaic::build_along(&placed, &cal, &mcfg, bead).with_context(|| format!("mapping {}", a.dir.display()))?;
    let out = a.out.clone().unwrap_or_else(|| a.dir.join("map"));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;

    // The guide of the bead's profile: the tracker's axis point at each
    // mapped frame where it tracked, else the camera centre, both moved by
    // the frame's registration.
    let mut guide = Vec::new();
    let mut heading = None;
    for ((_, k), p) in frames.iter().zip(&mosaic.placement) {
        let step = &lines[*k].0;
        let c = p.correction_mm;
        let at = match &step.decision.state {
            Some(s) if s.mode == beadtrack_track::bead::TrackMode::Track => {
                heading = Some(s.heading_deg);
                s.axis_mm
            }
            _ => [step.pose.x_mm, step.pose.y_mm],
        };
        guide.push([at[0] + c[0], at[1] + c[1]]);
    }
    guide.dedup_by(|a, b| (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-6);
    if guide.len() == 1 {
        // One place only (a single frame): across the frame along the bead's heading.
        let h = heading.unwrap_or(placed[0].pose.theta_deg).to_radians();
        let q = mosaic.footprints_mm[0];
        let half = 0.5 * (q[0][0] - q[1][0]).hypot(q[0][1] - q[1][1]);
        let (c, t) = (guide[0], [h.cos(), h.sin()]);
        guide = vec![[c[0] - half * t[0], c[1] - half * t[1]], [c[0] + half * t[0], c[1] + half * t[1]]];
    }
    let gcfg = GeometryConfig {
        step_mm: m.step_mm,
        width_mm: tracked_width_mm.unwrap_or(GeometryConfig::default().width_mm),
        // A ridge stands out of the map's noise by 8 sigma.
        min_contrast: (8.0 * mosaic.noise_sigma()).max(1.0),
        ..GeometryConfig::default()
    };
    let geometry = beadtrack_map::geometry::measure(&mosaic, &guide, &gcfg);
    let scfg = ScreenConfig {
        width_mm: m.width_mm,
        width_tolerance_mm: m.width_tol_mm,
        min_gap_mm: m.min_gap_mm,
        ..ScreenConfig::default()
    };
    let (mut flags, bands) = beadtrack_map::anomaly::screen(&geometry, &scfg);
    for f in &mut flags {
        // The frames (log indices) that show the flag's middle.
        let mid = [0.5 * (f.from_mm[0] + f.to_mm[0]), 0.5 * (f.from_mm[1] + f.to_mm[1])];
        f.frames = mosaic.frames_showing(mid).into_iter().map(|m| lines[frames[m].1].0.index as usize).collect();
    }
    let truth = match simulated_truth(&a.dir, &geometry, &flags, &mosaic, &frames, &lines)? {
        Some(t) => Some(t),
        None => axis_truth(&a, &geometry)?,
    };
    let mapped: Vec<u64> = frames.iter().map(|(_, k)| lines[*k].0.index).collect();
    let views = Views { mosaic: &mosaic, geometry: &geometry, flags: &flags };
    write_outputs(
        &out,
        &views,
        &Extras { left_out: &left_out, mapped: &mapped, bands, gcfg: &gcfg, scfg: &scfg, truth: truth.as_ref() },
        if a.quiet {
            Print::Nothing
        } else if a.json {
            Print::Json
        } else {
            Print::Text
        },
    )?;
    Ok(ExitCode::SUCCESS)
}

/// Frames whose logged pose jumps away from both neighbours while those
/// agree: a glitch of the pose stream, not a move (a camera does not go and
/// come back between two frames). They are left out of the map.
fn pose_jumps(lines: &[(beadtrack_track::run::Step, Value)], cal: &beadtrack_track::Calibration) -> Vec<LeftOut> {
    let p: Vec<[f64; 2]> = lines.iter().map(|(s, _)| [s.pose.x_mm, s.pose.y_mm]).collect();
    let mut steps: Vec<f64> = p.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).collect();
    steps.sort_by(f64::total_cmp);
    let typical = steps.get(steps.len() / 2).copied().unwrap_or(0.0);
    let short_side = lines.first().map_or(0.0, |(s, _)| s.width.min(s.height) as f64 * cal.mm_per_px);
    // Off by more than a quarter of the view and two typical steps, while
    // the neighbours are no further apart than three.
    let jump = (0.25 * short_side).max(2.0 * typical).max(1.0);
    let apart = 3.0 * typical + 1.0;
    let mut out = Vec::new();
    for k in 1..p.len().saturating_sub(1) {
        let (a, b, c) = (p[k - 1], p[k], p[k + 1]);
        let mid = [0.5 * (a[0] + c[0]), 0.5 * (a[1] + c[1])];
        let off = (b[0] - mid[0]).hypot(b[1] - mid[1]);
        if off > jump && (c[0] - a[0]).hypot(c[1] - a[1]) < apart {
            out.push(LeftOut {
                index: lines[k].0.index,
                why: format!("its pose jumps {off:.1} mm off those of the frames either side"),
            });
        }
    }
    for l in &out {
        tracing::warn!("frame {}: {}; left out of the map", l.index, l.why);
    }
    out
}

/// RMS and largest of `v`.
fn rms_max(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    ((v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt(), v.iter().fold(0.0, |m: f64, x| m.max(x.abs())))
}

/// The map against the simulated plate (a run of the simulator: its
/// scenario.toml): registration, centreline and width errors, gap recall
/// and precision.
fn simulated_truth(
    dir: &Path,
    geometry: &BeadGeometry,
    flags: &[Flag],
    mosaic: &Mosaic,
    frames: &[(AnyFrame, usize)],
    lines: &[(beadtrack_track::run::Step, Value)],
) -> Result<Option<Value>> {
    let path = dir.join("scenario.toml");
    if !path.is_file() {
        return Ok(None);
    }
    let sc = crate::sim::load_scenario(None, Some(&path))?;
    let sim = beadtrack_sim::Simulator::new(sc.clone());
    let nearest = |c: [f64; 2]| {
        sim.paths().iter().map(|p| p.nearest(c)).enumerate().min_by(|a, b| a.1.distance_mm.total_cmp(&b.1.distance_mm))
    };
    let in_gap = |b: usize, s: f64, pad: f64| sim.bead_gaps_mm(b).iter().any(|g| s >= g[0] - pad && s <= g[1] + pad);
    let (mut centre, mut width) = (Vec::new(), Vec::new());
    for st in &geometry.stations {
        let (Some(c), Some(w)) = (st.centre_mm, st.width_mm) else { continue };
        let Some((k, near)) = nearest(c) else { continue };
        // Where the bead is missing there is nothing to measure against.
        if in_gap(k, near.s_mm, 1.0) {
            continue;
        }
        // The true local centre and width: the axis and each edge's wobble.
        let Some([left, right]) = sim.bead_half_widths_mm(k, near.s_mm) else { continue };
        let n_left = [near.tangent[1], -near.tangent[0]];
        let shift = 0.5 * (left - right);
        let true_c = [near.point[0] + shift * n_left[0], near.point[1] + shift * n_left[1]];
        centre.push((c[0] - true_c[0]) * n_left[0] + (c[1] - true_c[1]) * n_left[1]);
        width.push(w - (left + right));
    }
    // Registration: each frame's placed pose against the true one, less the
    // map's overall offset (the mean; nothing in the frames tells where the plate is).
    let mut resid = Vec::new();
    let mut logged = Vec::new();
    for ((_, k), p) in frames.iter().zip(&mosaic.placement) {
        let (step, v) = &lines[*k];
        let t = &v["truth"]["pose"];
        if let (Some(x), Some(y)) = (t["x_mm"].as_f64(), t["y_mm"].as_f64()) {
            let e = [step.pose.x_mm - x, step.pose.y_mm - y];
            logged.push(e);
            resid.push([e[0] + p.correction_mm[0], e[1] + p.correction_mm[1]]);
        }
    }
    let spread = |v: &[[f64; 2]]| {
        let n = v.len().max(1) as f64;
        let m = [v.iter().map(|e| e[0]).sum::<f64>() / n, v.iter().map(|e| e[1]).sum::<f64>() / n];
        let d: Vec<f64> = v.iter().map(|e| (e[0] - m[0]).hypot(e[1] - m[1])).collect();
        (rms_max(&d), m)
    };
    let ((reg_rms, reg_max), reg_mean) = spread(&resid);
    let ((log_rms, _), _) = spread(&logged);
    // Gaps: each placed gap within the stretch mapped, found when a gap flag overlaps it.
    let gap_flags: Vec<&Flag> = flags.iter().filter(|f| f.kind == FlagKind::Gap).collect();
    let flag_span = |f: &Flag| -> Option<(usize, f64, f64)> {
        let (a, b) = (nearest(f.from_mm)?, nearest(f.to_mm)?);
        (a.0 == b.0).then(|| (a.0, a.1.s_mm.min(b.1.s_mm) - 0.5, a.1.s_mm.max(b.1.s_mm) + 0.5))
    };
    let mapped_span = |b: usize| -> Option<(f64, f64)> {
        let (s, e) = (nearest(geometry.start_mm?)?, nearest(geometry.end_mm?)?);
        (s.0 == b && e.0 == b).then(|| (s.1.s_mm.min(e.1.s_mm), s.1.s_mm.max(e.1.s_mm)))
    };
    let mut placed = Vec::new();
    let mut matched_flags = vec![false; gap_flags.len()];
    for b in 0..sim.paths().len() {
        for g in sim.bead_gaps_mm(b) {
            let mapped = mapped_span(b).is_some_and(|(s, e)| g[0] > s && g[1] < e);
            let mut found = false;
            for (i, f) in gap_flags.iter().enumerate() {
                if let Some((fb, s0, s1)) = flag_span(f)
                    && fb == b
                    && s0 <= g[1] + 1.0
                    && s1 >= g[0] - 1.0
                {
                    found = true;
                    matched_flags[i] = true;
                }
            }
            placed
                .push(json!({ "bead": b, "at_mm": g[0], "length_mm": g[1] - g[0], "mapped": mapped, "found": found }));
        }
    }
    // Between two beads the map runs across (thesis sequence 4: collinear
    // beads with a gap): a gap too, from one's end to the next one's start.
    let centreline = geometry.centreline_mm();
    for b in 0..sim.paths().len().saturating_sub(1) {
        let (end, start) = (sim.paths()[b].point_at(sim.paths()[b].length_mm()), sim.paths()[b + 1].point_at(0.0));
        let len = (start[0] - end[0]).hypot(start[1] - end[1]);
        if len > 30.0 {
            continue; // another weld, not a gap in this one
        }
        let on_course = |p: [f64; 2]| centreline.iter().any(|c| (c[0] - p[0]).hypot(c[1] - p[1]) < 3.0);
        let mapped = on_course(end) && on_course(start);
        let seg_dist = |p: [f64; 2]| {
            let (dx, dy) = (start[0] - end[0], start[1] - end[1]);
            let t = (((p[0] - end[0]) * dx + (p[1] - end[1]) * dy) / (dx * dx + dy * dy).max(1e-12)).clamp(0.0, 1.0);
            (p[0] - end[0] - t * dx).hypot(p[1] - end[1] - t * dy)
        };
        let mut found = false;
        for (i, f) in gap_flags.iter().enumerate() {
            let mid = [0.5 * (f.from_mm[0] + f.to_mm[0]), 0.5 * (f.from_mm[1] + f.to_mm[1])];
            if seg_dist(mid) < 2.0 {
                found = true;
                matched_flags[i] = true;
            }
        }
        placed.push(json!({ "between_beads": [b, b + 1], "length_mm": len, "mapped": mapped, "found": found }));
    }
    let target: Vec<&Value> =
        placed.iter().filter(|g| g["mapped"] == true && g["length_mm"].as_f64().unwrap_or(0.0) >= 3.0 - 1e-9).collect();
    let recall =
        (!target.is_empty()).then(|| target.iter().filter(|g| g["found"] == true).count() as f64 / target.len() as f64);
    let precision =
        (!gap_flags.is_empty()).then(|| matched_flags.iter().filter(|&&m| m).count() as f64 / gap_flags.len() as f64);
    let (c_rms, c_max) = rms_max(&centre);
    let (w_rms, w_max) = rms_max(&width);
    let finite = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    Ok(Some(json!({
        "source": "simulated plate (scenario.toml)",
        "stations": centre.len(),
        "centreline_rms_mm": finite(c_rms),
        "centreline_max_mm": finite(c_max),
        "width_rms_mm": finite(w_rms),
        "width_max_mm": finite(w_max),
        "centreline_mean_mm": finite(centre.iter().sum::<f64>() / centre.len().max(1) as f64),
        "width_mean_error_mm": finite(width.iter().sum::<f64>() / width.len().max(1) as f64),
        "registration": {
            "frames": resid.len(),
            "logged_pose_rms_mm": finite(log_rms),
            "placed_rms_mm": finite(reg_rms),
            "placed_max_mm": finite(reg_max),
            "map_offset_mm": reg_mean,
        },
        "gaps": {
            "placed": placed,
            "recall_3mm": recall,
            "precision": precision,
            "gap_flags": gap_flags.len(),
        },
        "flags_total": flags.len(),
    })))
}

/// The centreline against a true axis polyline (a `--plate-image` run's `--truth`).
fn axis_truth(a: &MapArgs, geometry: &BeadGeometry) -> Result<Option<Value>> {
    let file = match &a.truth {
        Some(f) => f.clone(),
        None if a.dir.join("truth.csv").is_file() => a.dir.join("truth.csv"),
        None => return Ok(None),
    };
    let info: Value = std::fs::read_to_string(a.dir.join("run.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null);
    let Some(mm_per_px) = info["plate_mm_per_px"].as_f64() else {
        bail!(
            "--truth is in plate-image pixels, but {} is not a --plate-image run (no plate_mm_per_px in run.json)",
            a.dir.display()
        );
    };
    let points = crate::plate::read_truth(&file, mm_per_px)?;
    let axis = beadtrack_sim::path::PathSpec::Polyline { points }.build();
    let centre: Vec<f64> =
        geometry.stations.iter().filter_map(|s| s.centre_mm).map(|c| axis.nearest(c).distance_mm).collect();
    let (rms, max) = rms_max(&centre);
    let finite = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    Ok(Some(json!({
        "source": format!("true axis {}", file.display()),
        "stations": centre.len(),
        "centreline_rms_mm": finite(rms),
        "centreline_max_mm": finite(max),
        "width_rms_mm": Value::Null,
    })))
}

/// What the pictures show.
struct Views<'a> {
    mosaic: &'a Mosaic,
    geometry: &'a BeadGeometry,
    flags: &'a [Flag],
}

/// The rest of what is written.
struct Extras<'a> {
    left_out: &'a [LeftOut],
    mapped: &'a [u64],
    bands: Option<beadtrack_map::Bands>,
    gcfg: &'a GeometryConfig,
    scfg: &'a ScreenConfig,
    truth: Option<&'a Value>,
}

fn flag_colour(k: FlagKind) -> Rgb<u8> {
    match k {
        FlagKind::Gap => Rgb([255, 40, 40]),
        FlagKind::Width => Rgb([255, 150, 0]),
        FlagKind::Contrast => Rgb([255, 0, 255]),
        FlagKind::Uncovered => Rgb([255, 255, 0]),
    }
}

fn kind_name(k: FlagKind) -> &'static str {
    match k {
        FlagKind::Gap => "gap",
        FlagKind::Width => "width",
        FlagKind::Contrast => "contrast",
        FlagKind::Uncovered => "uncovered",
    }
}

/// The map as a picture: the preview, at most 2400 px wide (mean of
/// blocks), with the frames' outlines, the camera path, the centreline and
/// the flags, numbered as in bead.json.
fn map_picture(v: &Views<'_>) -> RgbImage {
    let m = v.mosaic;
    let prev = m.preview();
    let (pw, ph) = (prev.width(), prev.height());
    let k = pw.div_ceil(2400).max(1);
    let (w, h) = (pw.div_ceil(k) as u32, ph.div_ceil(k) as u32);
    let img = RgbImage::from_fn(w, h, |x, y| {
        let (mut s, mut n) = (0u32, 0u32);
        for yy in (y as usize * k)..((y as usize + 1) * k).min(ph) {
            for xx in (x as usize * k)..((x as usize + 1) * k).min(pw) {
                s += u32::from(prev.get(xx, yy).unwrap_or(0));
                n += 1;
            }
        }
        let g = (s / n.max(1)) as u8;
        Rgb([g, g, g])
    });
    let to_px = |p: [f64; 2]| {
        let q = m.to_pixel(p);
        ((q[0] + 0.5) / k as f64, (q[1] + 0.5) / k as f64)
    };
    let mut sk = crate::overlay::Sketch::new(img);
    let outline = Rgb([70, 110, 170]);
    for q in &m.footprints_mm {
        for i in 0..4 {
            sk.line(to_px(q[i]), to_px(q[(i + 1) % 4]), outline, Some(3));
        }
    }
    let centres: Vec<[f64; 2]> = m
        .footprints_mm
        .iter()
        .map(|q| [0.25 * q.iter().map(|p| p[0]).sum::<f64>(), 0.25 * q.iter().map(|p| p[1]).sum::<f64>()])
        .collect();
    let path = Rgb([60, 140, 255]);
    for w in centres.windows(2) {
        sk.line(to_px(w[0]), to_px(w[1]), path, None);
    }
    for c in &centres {
        sk.dot(to_px(*c), path);
    }
    let green = Rgb([40, 230, 60]);
    let st = &v.geometry.stations;
    for w in st.windows(2) {
        if let (Some(a), Some(b)) = (w[0].centre_mm, w[1].centre_mm) {
            sk.line(to_px(a), to_px(b), green, None);
        }
    }
    for (i, f) in v.flags.iter().enumerate() {
        let c = flag_colour(f.kind);
        let (a, b) = (to_px(f.from_mm), to_px(f.to_mm));
        let pad = 12.0 / k as f64 + 4.0;
        let lo = (a.0.min(b.0) - pad, a.1.min(b.1) - pad);
        let hi = (a.0.max(b.0) + pad, a.1.max(b.1) + pad);
        sk.rect(lo, hi, c);
        sk.rect((lo.0 - 1.0, lo.1 - 1.0), (hi.0 + 1.0, hi.1 + 1.0), c);
        sk.label(lo.0 as i64, (lo.1 - 11.0) as i64, &format!("{} {}", i + 1, kind_name(f.kind)), c);
    }
    sk.label(4, 4, "blue: frames and camera path  green: centreline  boxes: flags", Rgb([255, 255, 255]));
    sk.into_image()
}

/// Width and deviation along the bead, the width band and the flags.
fn profile_svg(v: &Views<'_>, bands: Option<beadtrack_map::Bands>) -> Result<String> {
    use plotters::prelude::*;
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("plot: {e}");
    let st = &v.geometry.stations;
    let s_max = st.last().map_or(1.0, |s| s.s_mm).max(1.0);
    let widths: Vec<(f64, f64)> = st.iter().filter_map(|s| Some((s.s_mm, s.width_mm?))).collect();
    let devs: Vec<(f64, f64)> = st.iter().filter_map(|s| Some((s.s_mm, s.deviation_mm?))).collect();
    let w_hi =
        widths.iter().map(|p| p.1).fold(bands.map_or(1.0, |b| b.width_mm + b.width_tolerance_mm), f64::max) * 1.1;
    let d_lim = devs.iter().map(|p| p.1.abs()).fold(0.1, f64::max) * 1.15;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let (top, bottom) = root.split_vertically(260);
        let shade = |chart: &mut ChartContext<
            '_,
            _,
            Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
        >,
                     lo: f64,
                     hi: f64|
         -> Result<()> {
            for f in v.flags {
                let c = flag_colour(f.kind);
                let colour = RGBColor(c.0[0], c.0[1], c.0[2]).mix(0.25).filled();
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(f.from_s_mm - 0.5, lo), (f.to_s_mm + 0.5, hi)],
                        colour,
                    )))
                    .map_err(|e| err(&e))?;
            }
            Ok(())
        };
        let mut c = ChartBuilder::on(&top)
            .caption("bead width along the bead", ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..s_max, 0.0..w_hi)
            .map_err(|e| err(&e))?;
        c.configure_mesh().x_desc("along the bead (mm)").y_desc("width (mm)").draw().map_err(|e| err(&e))?;
        shade(&mut c, 0.0, w_hi)?;
        if let Some(b) = bands {
            for y in [b.width_mm - b.width_tolerance_mm, b.width_mm + b.width_tolerance_mm] {
                c.draw_series(DashedLineSeries::new(vec![(0.0, y), (s_max, y)], 6, 4, BLACK.mix(0.5).stroke_width(1)))
                    .map_err(|e| err(&e))?;
            }
        }
        c.draw_series(widths.iter().map(|&p| Circle::new(p, 2, BLUE.filled()))).map_err(|e| err(&e))?;
        let mut d = ChartBuilder::on(&bottom)
            .caption("centreline deviation from the fitted line (left of travel +)", ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..s_max, -d_lim..d_lim)
            .map_err(|e| err(&e))?;
        d.configure_mesh().x_desc("along the bead (mm)").y_desc("deviation (mm)").draw().map_err(|e| err(&e))?;
        shade(&mut d, -d_lim, d_lim)?;
        d.draw_series(devs.iter().map(|&p| Circle::new(p, 2, RGBColor(0, 150, 40).filled()))).map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    Ok(svg)
}

fn write_atomic_png(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = path.with_extension("png.tmp");
    write(&tmp)?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// What `beadtrack map` prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Print {
    Text,
    Json,
    Nothing,
}

fn write_outputs(out: &Path, v: &Views<'_>, x: &Extras<'_>, print: Print) -> Result<()> {
    let (mosaic, geometry) = (v.mosaic, v.geometry);
    let found = geometry.stations.iter().filter(|s| s.centre_mm.is_some()).count();
    let mut csv =
        String::from("s_mm,guide_x_mm,guide_y_mm,centre_x_mm,centre_y_mm,width_mm,deviation_mm,contrast,covered\n");
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.4}")).unwrap_or_default();
    for st in &geometry.stations {
        csv.push_str(&format!(
            "{:.3},{:.4},{:.4},{},{},{},{},{},{}\n",
            st.s_mm,
            st.guide_mm[0],
            st.guide_mm[1],
            opt(st.centre_mm.map(|c| c[0])),
            opt(st.centre_mm.map(|c| c[1])),
            opt(st.width_mm),
            opt(st.deviation_mm),
            opt(st.contrast),
            u8::from(st.covered)
        ));
    }
    write_run_file(&out.join("bead.csv"), csv)?;
    let left_out: Vec<Value> = x.left_out.iter().map(|l| json!({ "frame": l.index, "why": l.why })).collect();
    let length_mm = match (geometry.start_mm, geometry.end_mm) {
        (Some(_), Some(_)) => {
            let c = geometry.centreline_mm();
            Some(c.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum::<f64>())
        }
        _ => None,
    };
    let bead = json!({
        "note": "a geometry screen, not a defect classifier: a flag says where to look",
        "config": x.gcfg,
        "screen": x.scfg,
        "bands": x.bands,
        "stations": geometry.stations.len(),
        "stations_with_bead": found,
        "start_mm": geometry.start_mm,
        "end_mm": geometry.end_mm,
        "length_mm": length_mm,
        "reference": geometry.reference.map(|(p, d)| json!({ "point_mm": p, "direction": d })),
        "flags": v.flags,
        "truth": x.truth,
        "centreline_mm": geometry.centreline_mm(),
    });
    write_run_file(&out.join("bead.json"), serde_json::to_string_pretty(&bead)?)?;
    write_atomic_png(&out.join("mosaic16.png"), |p| Ok(beadtrack_io::write_png_u16(p, &mosaic.image)?))?;
    write_atomic_png(&out.join("mosaic.png"), |p| Ok(beadtrack_io::write_png_u8(p, &mosaic.preview())?))?;
    let picture = map_picture(v);
    write_atomic_png(&out.join("map.png"), |p| crate::overlay::save(&picture, p))?;
    write_run_file(&out.join("profile.svg"), profile_svg(v, x.bands)?)?;
    let covered = mosaic.covered.as_slice().iter().filter(|&&c| c == 1).count();
    let (w, h) = (mosaic.image.width(), mosaic.image.height());
    let registered = mosaic.placement.iter().filter(|p| p.registered).count();
    let placement: Vec<Value> = x
        .mapped
        .iter()
        .zip(&mosaic.placement)
        .map(|(i, p)| json!({ "frame": i, "correction_mm": p.correction_mm, "registered": p.registered, "psr": p.psr }))
        .collect();
    let info = json!({
        "mm_per_px": mosaic.mm_per_px,
        "origin_mm": mosaic.origin_mm,
        "axes": "pixel (i, j) is the plate point origin_mm + mm_per_px * (i, j): workobject x to the right, y down",
        "width_px": w,
        "height_px": h,
        "extent_mm": [w as f64 * mosaic.mm_per_px, h as f64 * mosaic.mm_per_px],
        "covered_mm2": covered as f64 * mosaic.mm_per_px * mosaic.mm_per_px,
        "frames": mosaic.frames,
        "frames_registered": registered,
        "frames_left_out": left_out,
        "placement": placement,
        "bead_stations": geometry.stations.len(),
        "bead_found": found,
        "flags": v.flags.len(),
        "truth": x.truth,
        "mosaic16": "mosaic16.png",
        "preview": "mosaic.png",
        "picture": "map.png",
        "profile": "profile.svg",
    });
    write_run_file(&out.join("mosaic.json"), serde_json::to_string_pretty(&info)?)?;
    match print {
        Print::Json => {
            println!("{info}");
            return Ok(());
        }
        Print::Nothing => return Ok(()),
        Print::Text => {}
    }
    println!(
        "map of {} frames ({registered} registered on the overlaps): {w} x {h} px at {} mm/px ({:.1} x {:.1} mm) in {}",
        mosaic.frames,
        mosaic.mm_per_px,
        w as f64 * mosaic.mm_per_px,
        h as f64 * mosaic.mm_per_px,
        out.display()
    );
    println!(
        "bead found at {found} of {} stations ({} mm apart){}: bead.csv, bead.json, map.png, profile.svg",
        geometry.stations.len(),
        x.gcfg.step_mm,
        length_mm.map(|l| format!(", {l:.1} mm long")).unwrap_or_default()
    );
    if v.flags.is_empty() {
        println!("no flags: no gap, width inside its band, contrast steady");
    }
    for (i, f) in v.flags.iter().enumerate() {
        println!(
            "flag {}: {} at {:.1}..{:.1} mm along ({:.1}, {:.1}) mm: {}; frames {:?}",
            i + 1,
            kind_name(f.kind),
            f.from_s_mm,
            f.to_s_mm,
            f.from_mm[0],
            f.from_mm[1],
            f.reason,
            f.frames
        );
    }
    if let Some(t) = x.truth {
        let g = |v: &Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.3}"));
        print!(
            "against the {}: centreline {} mm RMS ({} max), width {} mm RMS",
            t["source"].as_str().unwrap_or("truth"),
            g(&t["centreline_rms_mm"]),
            g(&t["centreline_max_mm"]),
            g(&t["width_rms_mm"])
        );
        if !t["registration"].is_null() {
            let r = &t["registration"];
            print!(
                "; frames placed {} mm RMS from their true poses (logged {} mm)",
                g(&r["placed_rms_mm"]),
                g(&r["logged_pose_rms_mm"])
            );
        }
        println!();
        if let Some(gaps) = t["gaps"]["placed"].as_array()
            && !gaps.is_empty()
        {
            println!(
                "gaps placed: {}; found {} of those of 3 mm or more; gap flags right {}",
                gaps.len(),
                t["gaps"]["recall_3mm"].as_f64().map_or("-".into(), |r| format!("{:.0} %", 100.0 * r)),
                t["gaps"]["precision"].as_f64().map_or("-".into(), |r| format!("{:.0} %", 100.0 * r)),
            );
        }
    }
    if !x.left_out.is_empty() {
        println!("{} frames left out of the map:", x.left_out.len());
        for l in x.left_out {
            println!("  frame {}: {}", l.index, l.why);
        }
    }
    Ok(())
}
