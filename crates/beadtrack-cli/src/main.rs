//! `beadtrack`: weld bead detection and tracking from infrared (or any grey) frames.

mod bench;
mod camera;
mod config_doc;
mod convert;
mod detect;
mod faults;
mod map;
mod measure;
mod overlay;
mod plate;
mod plot;
mod random;
mod report;
mod robot;
mod sim;
mod soak;
mod track;

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use beadtrack_vision::DetectConfig;
use clap::{CommandFactory, Parser, Subcommand, ValueEnum};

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
  beadtrack track --report                          track the default simulated plate; an HTML report
  beadtrack eval --report                           the thesis's results table, on every scenario
  beadtrack report target/runs/seq1a-seed0          the HTML report of a run (or an eval directory)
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
                                                    the closed loop over a picture of a plate
  beadtrack completions bash > ~/.local/share/bash-completion/completions/beadtrack

Every subcommand has --help with examples. The user guide is docs/guide.md,
every config key is in docs/config.md.

Exit status: 0 success; 1 error (the message names the file, the field and
what to do; `replay` also returns 1 when the replay differs from the run);
2 usage error (an unknown flag or a bad value). Logs and progress bars go to
stderr, results to stdout; progress bars only on a terminal.";

#[derive(Debug, Parser)]
#[command(name = "beadtrack", version, about = ABOUT, after_help = AFTER_HELP)]
struct Cli {
    /// Print a default config (commented TOML) and exit: `detect` (the
    /// detection pipeline, for `detect --config`; the default) or `track`
    /// (the job config of `track` and `eval`: detection, trackers, robot).
    #[arg(long, value_name = "WHICH", num_args = 0..=1, default_missing_value = "detect", value_enum)]
    show_default_config: Option<ConfigKind>,

    /// Only errors: no progress bars, no informational messages.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,

    /// More log output on stderr: -v debug, -vv trace (per frame).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,

    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the cameras beadtrack can reach (GenICam/GigE Vision, V4L2, synthetic).
    Cameras(camera::CamerasArgs),
    /// Record every frame a live camera sends into a directory, without tracking.
    Capture(camera::CaptureArgs),
    /// Track a bead in closed loop on a simulated plate (the main job) or a plate picture, and record the run.
    Track(Box<track::TrackArgs>),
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
    /// Long runs for reliability: the closed loop for 10^5 frames, a robot link for 10^5 cycles.
    Soak(soak::SoakArgs),
    /// List the built-in simulated plates (scenarios), or print one as TOML.
    #[command(after_help = "Examples:
  beadtrack scenarios                               name, bead shape and what each plate tests
  beadtrack scenarios --show seq2a > my-plate.toml  a starting point for your own plate
  beadtrack track --scenario-file my-plate.toml
  beadtrack scenarios --random 20 --seed 3 --out plates/   20 random plates as TOML, with index.jsonl

Every key of a scenario file is described in docs/scenarios.md.")]
    Scenarios {
        /// Print this scenario's TOML (a starting point for your own plate).
        #[arg(long, value_name = "NAME", conflicts_with = "random")]
        show: Option<String>,
        /// Write N random plates (docs/scenarios.md, "Random plates") to --out.
        #[arg(long, value_name = "N", requires = "out")]
        random: Option<u64>,
        /// With --random: the block of plates (the same seed gives the same plates).
        #[arg(long, value_name = "S", default_value_t = 0, requires = "random")]
        seed: u64,
        /// With --random: the folder for the TOML files and index.jsonl.
        #[arg(long, value_name = "DIR", requires = "random")]
        out: Option<std::path::PathBuf>,
    },
    /// Render simulated IR frames of a scenario, with their ground truth.
    Render(sim::RenderArgs),
    /// Play a robot controller (ABB EGM, KUKA RSI or the RAPID module) on loopback, to run a robot link against.
    RobotEmulator(robot::EmulatorArgs),
    /// Stitch a run's frames into a plate map in mm (a mosaic), for NDT.
    Map(map::MapArgs),
    /// Write the HTML report of a run directory or an eval directory.
    Report(report::ReportArgs),
    /// Print the reference of every config key, as markdown (docs/config.md).
    #[command(after_help = "Examples:
  beadtrack config-reference > config.md
  beadtrack config-reference | grep max_step

Generated from the config types: every key of the job config (track, eval)
and of its [detect] section (detect --config), with type, default and the
shipped configs/track.toml value.")]
    ConfigReference,
    /// Print a shell completion script.
    #[command(after_help = "Examples:
  beadtrack completions bash > ~/.local/share/bash-completion/completions/beadtrack
  beadtrack completions zsh > ~/.zfunc/_beadtrack        (with fpath+=~/.zfunc in ~/.zshrc)
  beadtrack completions fish > ~/.config/fish/completions/beadtrack.fish")]
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
}

/// Which default config `--show-default-config` prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ConfigKind {
    /// The detection pipeline (configs/default.toml).
    Detect,
    /// The job config of `track` and `eval`: every section and key, commented,
    /// with the values used without `--config`.
    Track,
}

static QUIET: AtomicBool = AtomicBool::new(false);

/// A progress bar on stderr: a bar for `len` items or a spinner; hidden when
/// stderr is not a terminal (indicatif's own check), with `--quiet`, or when `hidden`.
pub fn progress(len: Option<u64>, template: &str, hidden: bool) -> indicatif::ProgressBar {
    let bar = match len {
        Some(n) => indicatif::ProgressBar::new(n),
        None => indicatif::ProgressBar::new_spinner(),
    };
    if let Ok(style) = indicatif::ProgressStyle::with_template(template) {
        bar.set_style(style);
    }
    if hidden || QUIET.load(Ordering::Relaxed) {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}

/// Logs to stderr at the level of `-q`/`-v`; `RUST_LOG` overrides.
fn init_logging(quiet: bool, verbose: u8) {
    let level = match (quiet, verbose) {
        (true, _) => "error",
        (false, 0) => "info",
        (false, 1) => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let builder = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    if verbose == 0 {
        builder.event_format(Plain).init();
    } else {
        builder.with_target(true).init();
    }
}

/// Log lines as the rest of the CLI's messages: `beadtrack: ...`,
/// `beadtrack: warning: ...`, `beadtrack: error: ...`.
struct Plain;

impl<S, N> tracing_subscriber::fmt::FormatEvent<S, N> for Plain
where
    S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
    N: for<'a> tracing_subscriber::fmt::FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &tracing_subscriber::fmt::FmtContext<'_, S, N>,
        mut writer: tracing_subscriber::fmt::format::Writer<'_>,
        event: &tracing::Event<'_>,
    ) -> std::fmt::Result {
        let prefix = match *event.metadata().level() {
            tracing::Level::ERROR => "beadtrack: error: ",
            tracing::Level::WARN => "beadtrack: warning: ",
            _ => "beadtrack: ",
        };
        writer.write_str(prefix)?;
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

/// Output cut short by the reader (`beadtrack detect ... | head`): not an error.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe))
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
    QUIET.store(cli.quiet, Ordering::Relaxed);
    init_logging(cli.quiet, cli.verbose);
    let result = if let Some(kind) = cli.show_default_config {
        match kind {
            ConfigKind::Detect => print!("{DEFAULT_CONFIG_TOML}"),
            ConfigKind::Track => print!("{}", config_doc::commented_job_toml()),
        }
        Ok(ExitCode::SUCCESS)
    } else {
        match cli.command {
            Some(Command::Track(a)) => track::track(*a),
            Some(Command::Cameras(a)) => camera::list(a),
            Some(Command::Capture(a)) => camera::capture(a),
            Some(Command::Eval(a)) => track::eval(a),
            Some(Command::Replay(a)) => track::replay(a),
            Some(Command::Calibrate(a)) => track::calibrate(a),
            Some(Command::Measure(a)) => measure::run(a),
            Some(Command::Detect(a)) => detect::run(a),
            Some(Command::Bench(a)) => bench::run(a),
            Some(Command::Soak(a)) => soak::run(a),
            Some(Command::Convert(a)) => convert::run(a),
            Some(Command::Scenarios { random: Some(n), seed, out: Some(out), .. }) => random::write(n, seed, &out),
            Some(Command::Scenarios { show, .. }) => sim::list(show),
            Some(Command::Render(a)) => sim::render(a),
            Some(Command::RobotEmulator(a)) => robot::emulate(a),
            Some(Command::Report(a)) => report::run(a),
            Some(Command::Map(a)) => map::run(a),
            Some(Command::ConfigReference) => {
                print!("{}", config_doc::markdown());
                Ok(ExitCode::SUCCESS)
            }
            Some(Command::Completions { shell }) => {
                clap_complete::generate(shell, &mut Cli::command(), "beadtrack", &mut std::io::stdout());
                Ok(ExitCode::SUCCESS)
            }
            None => {
                eprintln!("beadtrack: no command given; try `beadtrack --help`");
                Ok(ExitCode::from(2))
            }
        }
    };
    match result {
        Ok(code) => code,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("beadtrack: error: {e:#}");
            ExitCode::from(1)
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
        Cli::command().debug_assert();
    }

    #[test]
    fn every_subcommand_has_an_example_in_its_help() {
        let mut cmd = Cli::command();
        cmd.build();
        for sub in cmd.get_subcommands().filter(|s| s.get_name() != "help") {
            let after = sub.get_after_help().map(|s| s.to_string()).unwrap_or_default();
            assert!(
                after.contains("Examples:") && after.contains("beadtrack "),
                "{} --help has no example",
                sub.get_name()
            );
            assert!(sub.get_about().is_some(), "{} has no description", sub.get_name());
        }
    }
}
