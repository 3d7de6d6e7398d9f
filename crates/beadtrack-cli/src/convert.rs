//! `beadtrack convert`: any recording or frame folder to a PNG folder, a
//! multi-page TIFF or a MATLAB v5 `.mat` file (issue #6).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack convert data/ir/rec.sfmov -o rec.mat                 MATLAB/scipy: variable `frames`, H x W x N
  beadtrack convert data/ir/PyradiSampleLWIR.ptw -o lwir.tiff    one page per frame
  beadtrack convert seq.mat --var img -o frames/                 16-bit PNGs frame_00000.png, ...
  beadtrack convert data/ir/rec.sfmov -o png/ --scale 1000       degrees C x 1000 as 16-bit counts
  beadtrack convert lwir.ptw --radiometry cam.toml -o lwir_c.mat  counts to degrees C (Planck R, B, F, O)

The output format follows OUTPUT: .mat, .tif/.tiff, or else a folder of PNGs.
Samples keep their type (uint8, uint16, single, double) in .mat and TIFF;
PNG takes 8- and 16-bit frames, and float frames with --scale.")]
pub struct ConvertArgs {
    /// A recording (.ptw, .sfmov, .mat, multi-page TIFF), a frame, or a folder of frames.
    #[arg(value_name = "INPUT")]
    input: PathBuf,
    /// Output: a .mat file, a .tif/.tiff file, or a folder for PNGs.
    #[arg(short = 'o', long, value_name = "OUTPUT")]
    output: PathBuf,
    /// The input .mat variable (default: the largest 2-D or 3-D numeric array).
    #[arg(long, value_name = "NAME")]
    var: Option<String>,
    /// The output .mat variable.
    #[arg(long, value_name = "NAME", default_value = "frames")]
    name: String,
    /// Float frames to PNG: counts = round((value - offset) x scale), clamped to 0..65535.
    #[arg(long)]
    scale: Option<f64>,
    /// See --scale.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    offset: f64,
    /// Only the first N frames.
    #[arg(long, value_name = "N")]
    frames: Option<usize>,
    /// Counts to °C first, with this radiometric calibration (TOML: r, b, f,
    /// o, emissivity, reflected_c; bare or in a [radiometry] table).
    #[arg(long, value_name = "FILE")]
    radiometry: Option<PathBuf>,
}

/// Loads a radiometric calibration file.
pub fn load_radiometry(path: &std::path::Path) -> Result<beadtrack_io::radiometry::Radiometry> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let table: toml::Table = toml::from_str(&text).with_context(|| format!("in {}", path.display()))?;
    let value = table.get("radiometry").cloned().unwrap_or(toml::Value::Table(table));
    let r: beadtrack_io::radiometry::Radiometry =
        value.try_into().with_context(|| format!("in {}: not a radiometric calibration", path.display()))?;
    r.validate().map_err(anyhow::Error::msg).with_context(|| format!("in {}", path.display()))?;
    Ok(r)
}

/// Runs `beadtrack convert`.
pub fn run(a: ConvertArgs) -> Result<ExitCode> {
    if let Some(s) = a.scale
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--scale must be a positive number, got {s}");
    }
    let radiometry = a.radiometry.as_deref().map(load_radiometry).transpose()?;
    let mut rec = beadtrack_io::open_recording(&a.input, &beadtrack_io::OpenOptions { mat_var: a.var.clone() })?;
    let n = a.frames.map_or(rec.len(), |n| n.min(rec.len()));
    let bar = crate::progress(Some(n as u64), "{bar:40} {pos}/{len} frames  {elapsed_precise}", false);
    // The declared count may be hostile: memory grows with the frames read.
    let mut frames = Vec::with_capacity(n.min(1024));
    for k in 0..n {
        let f = rec.read(k).with_context(|| format!("frame {k}"))?.frame;
        frames.push(match &radiometry {
            Some(r) => beadtrack_core::AnyFrame::F32(r.apply(&f)),
            None => f,
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    let ext = a.output.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("mat") => beadtrack_io::write_mat(&a.output, &a.name, &frames)?,
        Some("tif" | "tiff") => beadtrack_io::write_tiff_stack(&a.output, &frames)?,
        _ => {
            beadtrack_io::write_png_folder(&a.output, &frames, a.scale.map(|s| (s, a.offset)))?;
        }
    }
    println!("{}: {} frames ({}) -> {}", a.input.display(), n, rec.format(), a.output.display());
    Ok(ExitCode::SUCCESS)
}
