//! `beadtrack`: weld bead detection and tracking from infrared (or any grey) frames.

mod bench;
mod convert;
mod detect;
mod measure;
mod overlay;
mod plate;
mod robot;
mod sim;
mod track;

use std::process::ExitCode;

use anyhow::{Context, Result};
use beadtrack_vision::DetectConfig;
use clap::{Parser, Subcommand};

/// The commented default configuration, also the reference for `DetectConfig::default()`.
pub const DEFAULT_CONFIG_TOML: &str = include_str!("../../../configs/default.toml");

const ABOUT: &str = "Weld bead tracking with an infrared (or any grey-scale) camera on a robot.

beadtrack finds the weld bead in each frame with the pipeline of the thesis
\"Weld bead tracking by use of an infrared vision system\" (2014, chapter 4):
crop, contrast stretch, median filter, Otsu, morphology, Canny, then the
convex hull and a minimum-area rectangle (general mode) or Hough lines
(straight mode). It decides where the camera goes next (beadtrack's own
tracker, the default: profiles across the predicted bead axis, a Kalman
filter, jump gating, lost-bead search, a stop at the bead's end; or the
thesis's push tracker), moves the robot, and records every frame with its
pose. It reads IR recordings (.ptw, .sfmov, .mat, TIFF stacks). A built-in
simulator (plates, beads, lamp, IR camera, robot) gives ground truth, so
every figure can be measured.";

const AFTER_HELP: &str = "Examples:
  beadtrack track                                   track the default simulated plate, with a report
  beadtrack eval                                    the thesis's results table, on every scenario
  beadtrack detect data/samples                     one JSON line per frame
  beadtrack detect --stages out/ --overlay out/ frame.png
  beadtrack --show-default-config > my.toml         every parameter, commented
  beadtrack detect --config my.toml frames/
  beadtrack bench --json                            per-stage timings
  beadtrack scenarios                               the simulated plates
  beadtrack render --scenario seq2a -o frame.png    a simulated frame and its ground truth
  beadtrack detect --format text rec.sfmov          a FLIR recording (.ptw, .sfmov, .mat, TIFF stacks)
  beadtrack convert rec.ptw -o rec.mat              a recording for MATLAB or scipy
  beadtrack measure --annotations m.csv --calibration c.toml   offsets from marked frames (3.2)
  beadtrack track --plate-image plate.png --mm-per-px 0.1 --start 17,54 --heading -29
                                                    the closed loop over a picture of a plate";

#[derive(Debug, Parser)]
#[command(name = "beadtrack", version, about = ABOUT, after_help = AFTER_HELP)]
struct Cli {
    /// Print the default detection config (commented TOML) and exit.
    #[arg(long)]
    show_default_config: bool,

    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Track a bead in closed loop on a simulated plate (the main job) or a plate picture, and record the run.
    Track(track::TrackArgs),
    /// Evaluate the tracker on every built-in scenario, as in thesis chapter 5.
    Eval(track::EvalArgs),
    /// Recompute a recorded run from its frames and report any difference.
    Replay(track::ReplayArgs),
    /// Make a pixel <-> mm calibration (scale, axes, camera offset).
    Calibrate(track::CalibrateArgs),
    /// Measure offsets from annotated frames (two points on the bead axis), as in thesis section 3.2.
    Measure(measure::MeasureArgs),
    /// Detect the bead in frames or recordings (PNG, TIFF, .ptw, .sfmov, .mat) and print JSON Lines.
    Detect(detect::DetectArgs),
    /// Convert a recording or frame folder to PNGs, a multi-page TIFF or a MATLAB .mat file.
    Convert(convert::ConvertArgs),
    /// Time every stage on synthetic or given frames; optionally beside OpenCV.
    Bench(bench::BenchArgs),
    /// List the built-in simulated plates (scenarios), or print one as TOML.
    Scenarios {
        /// Print this scenario's TOML (a starting point for your own plate).
        #[arg(long, value_name = "NAME")]
        show: Option<String>,
    },
    /// Render simulated IR frames of a scenario, with their ground truth.
    Render(sim::RenderArgs),
    /// Play a robot controller (ABB EGM) on loopback, to run a robot link against.
    RobotEmulator(robot::EmulatorArgs),
}

/// Loads a detection config file, or the defaults.
pub fn load_config(path: Option<&std::path::Path>) -> Result<DetectConfig> {
    match path {
        None => Ok(DetectConfig::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read config {}", p.display()))?;
            DetectConfig::from_toml(&text).with_context(|| format!("in config {}", p.display()))
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = if cli.show_default_config {
        print!("{DEFAULT_CONFIG_TOML}");
        Ok(ExitCode::SUCCESS)
    } else {
        match cli.command {
            Some(Command::Track(a)) => track::track(a),
            Some(Command::Eval(a)) => track::eval(a),
            Some(Command::Replay(a)) => track::replay(a),
            Some(Command::Calibrate(a)) => track::calibrate(a),
            Some(Command::Measure(a)) => measure::run(a),
            Some(Command::Detect(a)) => detect::run(a),
            Some(Command::Bench(a)) => bench::run(a),
            Some(Command::Convert(a)) => convert::run(a),
            Some(Command::Scenarios { show }) => sim::list(show),
            Some(Command::Render(a)) => sim::render(a),
            Some(Command::RobotEmulator(a)) => robot::emulate(a),
            None => {
                eprintln!("beadtrack: no command given; try `beadtrack --help`");
                Ok(ExitCode::from(2))
            }
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("beadtrack: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commented_default_config_is_the_default() {
        assert_eq!(DetectConfig::from_toml(DEFAULT_CONFIG_TOML).unwrap(), DetectConfig::default());
    }

    #[test]
    fn shipped_configs_parse() {
        let text = include_str!("../../../configs/opencv-bench.toml");
        DetectConfig::from_toml(text).unwrap();
    }

    #[test]
    fn cli_definition_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }
}
