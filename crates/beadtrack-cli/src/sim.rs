//! `beadtrack scenarios` and `beadtrack render`: the simulator on the command line.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use beadtrack_core::{AnyFrame, Pose};
use beadtrack_sim::{Scenario, Simulator, library};
use clap::Args;
use serde_json::json;

/// Loads a built-in scenario by name or a scenario file.
pub fn load_scenario(name: Option<&str>, file: Option<&std::path::Path>) -> Result<Scenario> {
    match (name, file) {
        (Some(n), None) => Ok(library::get(n)?),
        (None, Some(f)) => {
            let text = std::fs::read_to_string(f).with_context(|| format!("cannot read scenario {}", f.display()))?;
            Ok(Scenario::from_toml(&text, &f.display().to_string())?)
        }
        (None, None) => bail!("give --scenario NAME (see `beadtrack scenarios`) or --scenario-file FILE"),
        (Some(_), Some(_)) => bail!("give either --scenario or --scenario-file, not both"),
    }
}

/// Runs `beadtrack scenarios`.
pub fn list(show: Option<String>) -> Result<ExitCode> {
    if let Some(name) = show {
        let Some((_, text)) = library::BUILT_IN.iter().find(|(n, _)| *n == name) else {
            library::get(&name)?;
            bail!("no scenario {name}");
        };
        print!("{text}");
        return Ok(ExitCode::SUCCESS);
    }
    let mut out = std::io::stdout().lock();
    for sc in library::all()? {
        writeln!(out, "{:<13} {}", sc.name, sc.description)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn parse_pose(s: &str) -> Result<Pose> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().with_context(|| format!("pose {s:?}: {p:?} is not a number")))
        .collect::<Result<_>>()?;
    match v.as_slice() {
        [x, y] => Ok(Pose::new(*x, *y, 0.0)),
        [x, y, t] => Ok(Pose::new(*x, *y, *t)),
        _ => bail!("pose {s:?} must be X,Y or X,Y,THETA (mm, mm, degrees)"),
    }
    .and_then(|p| if p.is_finite() { Ok(p) } else { bail!("pose {s:?} must be finite") })
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack render --scenario seq1a -o frame.png           start pose, ground truth as JSON
  beadtrack render --scenario seq2a --pose 120,50,0 -o f.png
  beadtrack render --scenario-file my-plate.toml --seed 3 -o f.png
  beadtrack render --scenario seq2a --sweep 2 --out-dir target/sweep

Poses are the image centre on the plate in mm (workobject frame: x along the
plate, y across it) and the image rotation in degrees. Frames are 16-bit PNGs
of 14-bit counts. The ground truth's offset_mm is the thesis's metric: the
distance from the image centre to the nearest bead axis.")]
pub struct RenderArgs {
    /// A built-in scenario (see `beadtrack scenarios`).
    #[arg(long, value_name = "NAME")]
    scenario: Option<String>,
    /// A scenario file (TOML; see docs/scenarios.md).
    #[arg(long, value_name = "FILE")]
    scenario_file: Option<PathBuf>,
    /// Camera pose X,Y[,THETA] in mm and degrees (default: the start pose).
    #[arg(long, value_name = "X,Y,THETA", allow_hyphen_values = true)]
    pose: Option<String>,
    /// Seed of the noise and the start jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output PNG (16-bit).
    #[arg(short = 'o', long, value_name = "FILE", required_unless_present = "sweep")]
    output: Option<PathBuf>,
    /// Export frames every STEP_MM along the true bead (the nearest to the start) instead.
    #[arg(long, value_name = "STEP_MM", requires = "out_dir")]
    sweep: Option<f64>,
    /// Folder for --sweep: `frame_NNNNN.png` and `index.jsonl`.
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
}

/// Runs `beadtrack render`.
pub fn render(a: RenderArgs) -> Result<ExitCode> {
    let sc = load_scenario(a.scenario.as_deref(), a.scenario_file.as_deref())?;
    let mut sim = Simulator::new(sc);
    if let Some(step) = a.sweep {
        if !(step.is_finite() && step > 0.0) {
            bail!("--sweep must be a positive step in mm, got {step}");
        }
        let dir = a.out_dir.as_ref().context("--sweep needs --out-dir")?;
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let start = sim.start_pose(a.seed);
        let bead = sim.truth(start).bead;
        let path = sim.paths()[bead].clone();
        let n = (path.length_mm() / step).floor() as usize + 1;
        let mut index = std::io::BufWriter::new(
            std::fs::File::create(dir.join("index.jsonl"))
                .with_context(|| format!("cannot write in {}", dir.display()))?,
        );
        let bar = crate::progress(Some(n as u64), "{bar:40} {pos}/{len} frames  {elapsed_precise}", false);
        for k in 0..n {
            let s = (k as f64 * step).min(path.length_mm());
            let p = path.point_at(s);
            let ahead = path.point_at((s + 0.5).min(path.length_mm()));
            let behind = path.point_at((s - 0.5).max(0.0));
            let heading = (ahead[1] - behind[1]).atan2(ahead[0] - behind[0]).to_degrees();
            let pose = Pose::new(p[0], p[1], start.theta_deg);
            let frame = sim.render(pose, a.seed, k as u64);
            let file = dir.join(format!("frame_{k:05}.png"));
            beadtrack_io::write_png_u16(&file, &frame)?;
            let truth = sim.truth(pose);
            writeln!(
                index,
                "{}",
                json!({ "file": file.file_name().map(|f| f.to_string_lossy().into_owned()), "s_mm": s,
                        "bead_heading_deg": heading, "truth": truth })
            )?;
            bar.inc(1);
        }
        bar.finish_and_clear();
        index.flush()?;
        tracing::info!("render: wrote {n} frames and index.jsonl to {}", dir.display());
        return Ok(ExitCode::SUCCESS);
    }
    let pose = match &a.pose {
        Some(p) => parse_pose(p)?,
        None => sim.start_pose(a.seed),
    };
    let frame = sim.render(pose, a.seed, 0);
    let out = a.output.context("give -o FILE")?;
    beadtrack_io::write_frame(&out.with_extension(""), &AnyFrame::U16(frame)).map(|_| ())?;
    let truth = sim.truth(pose);
    let mut v = serde_json::to_value(&truth)?;
    v["file"] = json!(out.with_extension("png").display().to_string());
    v["scenario"] = json!(sim.scenario().name);
    v["seed"] = json!(a.seed);
    println!("{v}");
    Ok(ExitCode::SUCCESS)
}
