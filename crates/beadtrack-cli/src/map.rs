//! `beadtrack map` (issue #12): a run directory's frames stitched into a
//! plate mosaic in mm (`beadtrack_map::mosaic`), written as a 16-bit PNG, an
//! 8-bit preview and a sidecar JSON with the scale and origin.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use beadtrack_core::AnyFrame;
use beadtrack_map::{BeadGeometry, GeometryConfig, Mosaic, MosaicConfig, PlacedFrame};
use clap::Args;
use serde_json::json;

use crate::track::{JobConfig, is_capture_dir, read_run_log, run_frame_path, write_run_file};

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack track --out runs/plate7 && beadtrack map runs/plate7
  beadtrack map --mm-per-px 0.2 runs/plate7          a coarser map of a long bead

Places every recorded frame by its logged pose and the run's calibration
(config.toml [calibration]) into one image of the plate, in workobject mm
(x to the right, y down), feathering the overlaps. Writes, in RUN_DIR/map or
--out: mosaic16.png (the blended counts, 16-bit), mosaic.png (an 8-bit
preview) and mosaic.json (mm_per_px, the plate position of pixel (0, 0),
the size, the frames placed and those missing).")]
pub struct MapArgs {
    /// A run directory written by `beadtrack track` (or `track --plate-image`).
    #[arg(value_name = "RUN_DIR")]
    dir: PathBuf,
    /// Where to write (default RUN_DIR/map).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// The map's pixel size, mm (default: the camera's).
    #[arg(long, value_name = "S")]
    mm_per_px: Option<f64>,
    /// The largest map, pixels; a bigger one is refused with the size it would need.
    #[arg(long, value_name = "N", default_value_t = MosaicConfig::default().max_pixels)]
    max_pixels: u64,
    /// Keep the camera's shading (the lamp, the lens) in the map instead of
    /// taking out its mean along the direction of travel.
    #[arg(long)]
    no_flat_field: bool,
    /// Distance between the stations of the bead's profile, mm.
    #[arg(long, value_name = "MM", default_value_t = 1.0)]
    step_mm: f64,
    /// Print the map's summary as one JSON object.
    #[arg(long)]
    json: bool,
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
    let cal = cfg.calibration.clone().context("config.toml has no [calibration]: the map needs the pixel size")?;
    let (lines, cut) = read_run_log(&log)?;
    if let Some(note) = &cut {
        tracing::warn!("{note}");
    }
    let frames_dir = a.dir.join("frames");
    let mut frames: Vec<(AnyFrame, beadtrack_core::Pose)> = Vec::new();
    // The guide of the bead's profile: the tracker's axis point at each
    // frame where it tracked, else the camera centre; and its width estimate.
    let mut guide = Vec::new();
    let mut widths = Vec::new();
    for (step, _) in &lines {
        match &step.decision.state {
            Some(s) if s.mode == beadtrack_track::bead::TrackMode::Track => {
                guide.push(s.axis_mm);
                widths.push(s.width_mm);
            }
            _ => guide.push([step.pose.x_mm, step.pose.y_mm]),
        }
    }
    let mut missing = Vec::new();
    for (step, _) in &lines {
        match beadtrack_io::read_frame(&run_frame_path(&frames_dir, step.index)) {
            Ok(f) => frames.push((f, step.pose)),
            Err(e) => {
                tracing::warn!("frame {}: {e}; left out of the map", step.index);
                missing.push(step.index);
            }
        }
    }
    if frames.is_empty() {
        bail!("{}: none of the {} logged frames could be read", a.dir.display(), lines.len());
    }
    let placed: Vec<PlacedFrame<'_>> = frames.iter().map(|(frame, pose)| PlacedFrame { frame, pose: *pose }).collect();
    let mcfg = MosaicConfig {
        mm_per_px: a.mm_per_px,
        max_pixels: a.max_pixels,
        flat_field: !a.no_flat_field,
        ..MosaicConfig::default()
    };
    let mosaic = Mosaic::build(&placed, &cal, &mcfg).with_context(|| format!("mapping {}", a.dir.display()))?;
    let out = a.out.clone().unwrap_or_else(|| a.dir.join("map"));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    widths.retain(|w: &f64| w.is_finite() && *w > 0.0);
    widths.sort_by(f64::total_cmp);
    let gcfg = GeometryConfig {
        step_mm: a.step_mm,
        width_mm: widths.get(widths.len() / 2).copied().unwrap_or(GeometryConfig::default().width_mm),
        // A ridge stands out of the map's noise by 8 sigma.
        min_contrast: (8.0 * mosaic.noise_sigma()).max(1.0),
        ..GeometryConfig::default()
    };
    let geometry = beadtrack_map::geometry::measure(&mosaic, &guide, &gcfg);
    let truth = simulated_truth(&a.dir, &geometry)?;
    write_outputs(&out, &mosaic, &missing, &geometry, &gcfg, truth.as_ref(), a.json)?;
    Ok(ExitCode::SUCCESS)
}

/// The profile against the simulated plate's true beads (a run of the
/// simulator: its scenario.toml): centreline and width errors, RMS, mm.
fn simulated_truth(dir: &Path, geometry: &BeadGeometry) -> Result<Option<serde_json::Value>> {
    let path = dir.join("scenario.toml");
    if !path.is_file() {
        return Ok(None);
    }
    let sc = crate::sim::load_scenario(None, Some(&path))?;
    let sim = beadtrack_sim::Simulator::new(sc.clone());
    let (mut c2, mut w2, mut n) = (0.0, 0.0, 0usize);
    let mut worst: f64 = 0.0;
    for st in &geometry.stations {
        let (Some(c), Some(w)) = (st.centre_mm, st.width_mm) else { continue };
        // The nearest true bead.
        let Some((k, near)) = sim
            .paths()
            .iter()
            .map(|p| p.nearest(c))
            .enumerate()
            .min_by(|a, b| a.1.distance_mm.total_cmp(&b.1.distance_mm))
        else {
            continue;
        };
        // The true local centre and width: the axis and each edge's wobble.
        let Some([left, right]) = sim.bead_half_widths_mm(k, near.s_mm) else { continue };
        let n_left = [near.tangent[1], -near.tangent[0]];
        let shift = 0.5 * (left - right);
        let true_c = [near.point[0] + shift * n_left[0], near.point[1] + shift * n_left[1]];
        let err = ((c[0] - true_c[0]) * n_left[0] + (c[1] - true_c[1]) * n_left[1]).abs();
        c2 += err * err;
        w2 += (w - (left + right)) * (w - (left + right));
        worst = worst.max(err);
        n += 1;
    }
    if n == 0 {
        return Ok(None);
    }
    Ok(Some(json!({
        "stations": n,
        "centreline_rms_mm": (c2 / n as f64).sqrt(),
        "centreline_max_mm": worst,
        "width_rms_mm": (w2 / n as f64).sqrt(),
    })))
}

fn write_outputs(
    out: &Path,
    mosaic: &Mosaic,
    missing: &[u64],
    geometry: &BeadGeometry,
    gcfg: &GeometryConfig,
    truth: Option<&serde_json::Value>,
    json: bool,
) -> Result<()> {
    let found = geometry.stations.iter().filter(|s| s.centre_mm.is_some()).count();
    let mut csv = String::from("s_mm,guide_x_mm,guide_y_mm,centre_x_mm,centre_y_mm,width_mm,deviation_mm,contrast\n");
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.4}")).unwrap_or_default();
    for st in &geometry.stations {
        csv.push_str(&format!(
            "{:.3},{:.4},{:.4},{},{},{},{},{}\n",
            st.s_mm,
            st.guide_mm[0],
            st.guide_mm[1],
            opt(st.centre_mm.map(|c| c[0])),
            opt(st.centre_mm.map(|c| c[1])),
            opt(st.width_mm),
            opt(st.deviation_mm),
            opt(st.contrast)
        ));
    }
    write_run_file(&out.join("bead.csv"), csv)?;
    write_run_file(
        &out.join("bead.json"),
        serde_json::to_string_pretty(&json!({
            "config": gcfg,
            "stations": geometry.stations.len(),
            "stations_with_bead": found,
            "start_mm": geometry.start_mm,
            "end_mm": geometry.end_mm,
            "reference": geometry.reference.map(|(p, d)| json!({ "point_mm": p, "direction": d })),
            "truth": truth,
            "centreline_mm": geometry.centreline_mm(),
        }))?,
    )?;
    let png16 = out.join("mosaic16.png");
    let tmp = out.join(".mosaic16.png.tmp");
    beadtrack_io::write_png_u16(&tmp, &mosaic.image)?;
    std::fs::rename(&tmp, &png16).with_context(|| format!("cannot write {}", png16.display()))?;
    let preview = out.join("mosaic.png");
    let tmp = out.join(".mosaic.png.tmp");
    beadtrack_io::write_png_u8(&tmp, &mosaic.preview())?;
    std::fs::rename(&tmp, &preview).with_context(|| format!("cannot write {}", preview.display()))?;
    let covered = mosaic.covered.as_slice().iter().filter(|&&c| c == 1).count();
    let (w, h) = (mosaic.image.width(), mosaic.image.height());
    let info = json!({
        "mm_per_px": mosaic.mm_per_px,
        "origin_mm": mosaic.origin_mm,
        "axes": "pixel (i, j) is the plate point origin_mm + mm_per_px * (i, j): workobject x to the right, y down",
        "width_px": w,
        "height_px": h,
        "extent_mm": [w as f64 * mosaic.mm_per_px, h as f64 * mosaic.mm_per_px],
        "covered_mm2": covered as f64 * mosaic.mm_per_px * mosaic.mm_per_px,
        "frames": mosaic.frames,
        "frames_missing": missing,
        "frames_registered": mosaic.placement.iter().filter(|p| p.registered).count(),
        "placement": mosaic.placement,
        "bead_stations": geometry.stations.len(),
        "bead_found": found,
        "truth": truth,
        "mosaic16": "mosaic16.png",
        "preview": "mosaic.png",
    });
    write_run_file(&out.join("mosaic.json"), serde_json::to_string_pretty(&info)?)?;
    if json {
        println!("{info}");
    } else {
        println!(
            "map of {} frames: {w} x {h} px at {} mm/px ({:.1} x {:.1} mm) in {}",
            mosaic.frames,
            mosaic.mm_per_px,
            w as f64 * mosaic.mm_per_px,
            h as f64 * mosaic.mm_per_px,
            out.display()
        );
        println!(
            "bead found at {found} of {} stations ({} mm apart): bead.csv, bead.json",
            geometry.stations.len(),
            gcfg.step_mm
        );
        if let Some(t) = truth {
            println!(
                "against the simulated plate: centreline {:.3} mm RMS ({:.3} max), width {:.3} mm RMS",
                t["centreline_rms_mm"].as_f64().unwrap_or(f64::NAN),
                t["centreline_max_mm"].as_f64().unwrap_or(f64::NAN),
                t["width_rms_mm"].as_f64().unwrap_or(f64::NAN)
            );
        }
        if !missing.is_empty() {
            println!("{} frames could not be read and are left out: {missing:?}", missing.len());
        }
    }
    Ok(())
}
