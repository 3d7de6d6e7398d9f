//! `beadtrack measure`: the thesis's offset measurement (section 3.2) from
//! annotated frames: two points per frame on the bead's axis, the distance
//! from the image centre to that line in mm, summarised and plotted as
//! `beadtrack eval` does.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use beadtrack_track::Calibration;
use beadtrack_track::measure::{ANNOTATION_HEADER, offsets_mm, parse_annotations};
use clap::Args;
use serde_json::json;

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack measure --annotations marks.csv --calibration calib.toml
  beadtrack measure --annotations marks.csv --calibration calib.toml --frames seq.mat --json
  beadtrack measure --annotations marks.csv --calibration calib.toml --one-based   points from a MATLAB figure

The annotation file is CSV with the header frame,x1_px,y1_px,x2_px,y2_px: per
frame, two points on the bead's axis in the frame's pixels (centres from 0,
x to the right, y down; --one-based for MATLAB's figure coordinates). The
offset is the perpendicular distance from the image centre to the line through
the two points, times the calibration's mm per pixel. The calibration file is
what `beadtrack calibrate` writes (a [calibration] section or the bare keys).
Writes measure.csv and measure.svg (offset per frame) to --out.")]
pub struct MeasureArgs {
    /// Annotations: CSV `frame,x1_px,y1_px,x2_px,y2_px`.
    #[arg(long, value_name = "FILE")]
    annotations: PathBuf,
    /// Calibration (TOML, from `beadtrack calibrate`).
    #[arg(long, value_name = "FILE")]
    calibration: PathBuf,
    /// The recording or frame whose size sets the image centre.
    #[arg(long, value_name = "PATH", conflicts_with = "size")]
    frames: Option<PathBuf>,
    /// Frame size WxH when no --frames is given.
    #[arg(long, value_name = "WxH", default_value = "320x256")]
    size: String,
    /// Coordinates are from 1 (MATLAB's figure), not 0.
    #[arg(long)]
    one_based: bool,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "target/measure")]
    out: PathBuf,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

fn load_calibration(path: &std::path::Path) -> Result<Calibration> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let table: toml::Table = toml::from_str(&text).with_context(|| format!("in {}", path.display()))?;
    let value = table.get("calibration").cloned().unwrap_or(toml::Value::Table(table));
    let cal: Calibration = value.try_into().with_context(|| format!("in {}: not a calibration", path.display()))?;
    cal.validate().with_context(|| format!("in {}", path.display()))?;
    Ok(cal)
}

/// Runs `beadtrack measure`.
pub fn run(a: MeasureArgs) -> Result<ExitCode> {
    let cal = load_calibration(&a.calibration)?;
    let text =
        std::fs::read_to_string(&a.annotations).with_context(|| format!("cannot read {}", a.annotations.display()))?;
    let annotations = parse_annotations(&text, a.one_based)
        .with_context(|| format!("in {} (expected header `{ANNOTATION_HEADER}`)", a.annotations.display()))?;
    let (w, h) = match &a.frames {
        Some(p) => {
            let mut r = beadtrack_io::open_recording(p, &beadtrack_io::OpenOptions::default())?;
            let f = r.read(0)?.frame;
            if let Some(last) = annotations.iter().map(|x| x.frame).max()
                && last as usize >= r.len()
            {
                bail!(
                    "{}: frame {last} is annotated but {} has {} frames",
                    a.annotations.display(),
                    p.display(),
                    r.len()
                );
            }
            (f.width(), f.height())
        }
        None => {
            let (w, h) = a.size.split_once('x').with_context(|| format!("--size {}: expected WxH", a.size))?;
            let side = |v: &str| v.trim().parse::<usize>().with_context(|| format!("--size {}: expected WxH", a.size));
            let (w, h) = (side(w)?, side(h)?);
            if w == 0 || h == 0 {
                bail!("--size {}: both sides must be at least 1", a.size);
            }
            (w, h)
        }
    };
    let offsets = offsets_mm(&annotations, w, h, &cal);
    let values: Vec<f64> = offsets.iter().map(|o| o.1).collect();
    let n = values.len() as f64;
    let frac = |lim: f64| values.iter().filter(|&&v| v < lim).count() as f64 / n;
    let mean = values.iter().sum::<f64>() / n;
    let max = values.iter().copied().fold(0.0, f64::max);
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let mut csv = String::from("frame,offset_mm\n");
    for (f, o) in &offsets {
        csv.push_str(&format!("{f},{o:.6}\n"));
    }
    std::fs::write(a.out.join("measure.csv"), csv)?;
    let title = format!("{}: offset per annotated frame", a.annotations.display());
    crate::plot::write_offsets(&a.out.join("measure.svg"), &title, &[("annotated", &values)])?;
    let summary = json!({
        "annotations": a.annotations.display().to_string(), "frames": offsets.len(), "width": w, "height": h,
        "mm_per_px": cal.mm_per_px, "mean_offset_mm": mean, "max_offset_mm": max,
        "frac_below_1mm": frac(1.0), "frac_below_2mm": frac(2.0), "frac_below_5mm": frac(5.0),
        "offsets_mm": offsets.iter().map(|o| json!({ "frame": o.0, "offset_mm": o.1 })).collect::<Vec<_>>(),
    });
    if a.json {
        println!("{summary}");
    } else {
        println!(
            "{} annotated frames of {w}x{h} px at {:.6} mm/px: offset mean {mean:.2} mm, max {max:.2} mm; {:.0} % < 1 mm, {:.0} % < 2 mm, {:.0} % < 5 mm",
            offsets.len(),
            cal.mm_per_px,
            100.0 * frac(1.0),
            100.0 * frac(2.0),
            100.0 * frac(5.0)
        );
        println!("wrote {0}/measure.csv and {0}/measure.svg", a.out.display());
    }
    Ok(ExitCode::SUCCESS)
}
