//! `beadtrack track`, `eval`, `replay` and `calibrate`: the closed loop on the
//! simulated plate, its evaluation as in thesis chapter 5, and run replay.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use beadtrack_core::{AnyFrame, Pose};
use beadtrack_sim::{GroundTruth, SimRobot, Simulator};
use beadtrack_track::faults::{FaultLog, FaultyRobot, FaultySource, LoopFaults};
use beadtrack_track::run::{self, CaptureError, FrameSource, ReplayRobot, Step};
use beadtrack_track::{BeadConfig, BeadTracker, Calibration, StopReason, ThesisTracker, Tracker, TrackerConfig};
use beadtrack_vision::{DetectConfig, Detector};
use clap::{Args, ValueEnum};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::robot::{EgmModeArg, JobRobot, RobotArg};
use crate::sim::load_scenario;

/// The default job config (commented).
pub const TRACK_TOML: &str = include_str!("../../../configs/track.toml");

/// The default scenario of `beadtrack track`.
pub const DEFAULT_SCENARIO: &str = "seq1a";

/// The job config: detection, tracker and calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JobConfig {
    /// The vision pipeline.
    #[serde(default)]
    pub detect: DetectConfig,
    /// The thesis tracker.
    #[serde(default)]
    pub tracker: TrackerConfig,
    /// beadtrack's own tracker.
    #[serde(default)]
    pub beadtrack: BeadConfig,
    /// Pixel ↔ mm; the simulated camera's own when absent.
    #[serde(default)]
    pub calibration: Option<Calibration>,
    /// Robot links (`--robot egm://...`): cell frames, safety limits, control law.
    #[serde(default)]
    pub robot: beadtrack_robot::LinkConfig,
    /// The bead map (`beadtrack map`, `track --map`).
    #[serde(default)]
    pub map: crate::map::MapConfig,
}

impl JobConfig {
    /// Loads a job config file, or the shipped defaults.
    pub fn load(path: Option<&Path>) -> Result<JobConfig> {
        let (text, origin) = match path {
            Some(p) => (
                std::fs::read_to_string(p).with_context(|| format!("cannot read config {}", p.display()))?,
                p.display().to_string(),
            ),
            None => (TRACK_TOML.to_string(), "configs/track.toml".to_string()),
        };
        // Parsed alone first, so that errors carry the user's line numbers;
        // then laid over the shipped job config, so that a key left out takes
        // configs/track.toml's value (its lamp crop, say), not a bare default.
        let user: toml::Table = toml::from_str(&text).with_context(|| format!("in config {origin}"))?;
        if user.get("robot").and_then(|r| r.get("cell")).and_then(|c| c.get("camera_offset_mm")).is_some() {
            bail!(
                "in config {origin}: camera_offset_mm is a [calibration] key (the image centre off the TCP, \
                 which the robot links apply), not a [robot.cell] one"
            );
        }
        let _: JobConfig = toml::from_str(&text).with_context(|| format!("in config {origin}"))?;
        let mut merged: toml::Table = toml::from_str(TRACK_TOML).context("configs/track.toml")?;
        merge_tables(&mut merged, user);
        let mut cfg: JobConfig =
            merged.try_into().with_context(|| format!("in config {origin} (over configs/track.toml)"))?;
        cfg.robot.validate().map_err(|e| anyhow::anyhow!("in config {origin}: {e}"))?;
        cfg.detect.validate().with_context(|| format!("in config {origin}"))?;
        cfg.tracker.validate().map_err(anyhow::Error::msg).with_context(|| format!("in config {origin}"))?;
        cfg.beadtrack.validate().map_err(anyhow::Error::msg).with_context(|| format!("in config {origin}"))?;
        cfg.map.validate().map_err(anyhow::Error::msg).with_context(|| format!("in config {origin}"))?;
        if let Some(c) = &cfg.calibration {
            c.validate().with_context(|| format!("in config {origin}: [calibration]"))?;
        }
        // The robot links place the camera by the calibration's offset from the tool point.
        cfg.robot.cell.camera_offset_mm = cfg.calibration.as_ref().map_or([0.0; 2], |c| c.camera_offset_mm);
        Ok(cfg)
    }
}

/// Lays `over` onto `base`, table by table; other values, and tagged enum
/// tables (with a `rule` or `kind` key), replace what they meet.
fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o))
                if !o.contains_key("rule") && !o.contains_key("kind") =>
            {
                merge_tables(b, o)
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Which tracker.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackerArg {
    /// The thesis's push tracker (sections 4.2.3, 4.2.4), faithfully.
    Thesis,
    /// beadtrack's own: reads across the predicted axis, filters, gates jumps, searches, stops at the end.
    Beadtrack,
}

impl TrackerArg {
    /// The detection config this tracker runs with: the job's, with the
    /// beadtrack tracker's own mask flattening.
    pub(crate) fn detect_config(self, cfg: &JobConfig) -> DetectConfig {
        match self {
            TrackerArg::Thesis => cfg.detect.clone(),
            TrackerArg::Beadtrack => cfg.beadtrack.detect_config(&cfg.detect),
        }
    }

    pub(crate) fn build(self, cfg: &JobConfig, calibration: Calibration) -> Box<dyn Tracker + Send> {
        match self {
            TrackerArg::Thesis => Box::new(ThesisTracker::new(cfg.tracker.clone(), calibration)),
            TrackerArg::Beadtrack => Box::new(BeadTracker::new(cfg.beadtrack.clone(), calibration)),
        }
    }
}

/// The simulator as a frame source: the frame is taken where the camera
/// is, the reported pose less the robot's report error.
struct SimSource<'a> {
    sim: &'a mut Simulator,
    seed: u64,
    report: Option<beadtrack_sim::ReportError>,
}

/// The camera's true pose for a reported one.
fn true_pose(pose: Pose, report: Option<&beadtrack_sim::ReportError>) -> Pose {
    let e = report.map_or([0.0; 2], |r| r.get());
    Pose::new(pose.x_mm - e[0], pose.y_mm - e[1], pose.theta_deg)
}

impl FrameSource for SimSource<'_> {
    fn capture(&mut self, pose: Pose, index: u64) -> Result<AnyFrame, CaptureError> {
        Ok(AnyFrame::U16(self.sim.render(true_pose(pose, self.report.as_ref()), self.seed, index)))
    }
}

/// Recorded frames as a frame source.
struct DirSource {
    dir: PathBuf,
}

impl FrameSource for DirSource {
    fn capture(&mut self, _pose: Pose, index: u64) -> Result<AnyFrame, CaptureError> {
        beadtrack_io::read_frame(&run_frame_path(&self.dir, index)).map_err(|e| e.to_string().into())
    }
}

pub(crate) fn frame_name(index: u64) -> String {
    format!("frame_{index:05}.png")
}

/// Where [`RunRecorder`] writes frame `index` before its log line.
fn pending_frame_path(frames: &Path, index: u64) -> PathBuf {
    frames.join(format!(".{}.tmp", frame_name(index)))
}

/// The image of logged frame `index` in a run's `frames` folder: its own
/// name, or the temporary one of a run killed between the frame's log line
/// and the rename ([`RunRecorder`]).
pub(crate) fn run_frame_path(frames: &Path, index: u64) -> PathBuf {
    let path = frames.join(frame_name(index));
    let pending = pending_frame_path(frames, index);
    if !path.exists() && pending.exists() { pending } else { path }
}

/// Offsets and outcome of one run, as in thesis chapter 5.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Tracker name.
    pub tracker: TrackerArg,
    /// Seed.
    pub seed: u64,
    /// Images taken.
    pub images: u64,
    /// Mean offset (mm), the first image excluded as in the thesis.
    pub mean_offset_mm: f64,
    /// Largest offset (mm), first image excluded.
    pub max_offset_mm: f64,
    /// Fraction of images with an offset below 1 mm.
    pub frac_below_1mm: f64,
    /// Below 2 mm.
    pub frac_below_2mm: f64,
    /// Below 5 mm.
    pub frac_below_5mm: f64,
    /// Why the run stopped.
    pub stop_reason: String,
    /// The stop reason in full.
    pub stop: StopReason,
    /// Distance from the final image centre to the end of the bead it was on (mm).
    pub end_error_mm: f64,
    /// Length the camera travelled (mm).
    pub travelled_mm: f64,
    /// Offset per image (mm), the first included.
    pub offsets_mm: Vec<f64>,
    /// The camera centre of each image, workobject mm.
    pub centres_mm: Vec<[f64; 2]>,
    /// The run directory, when one was written.
    pub run_dir: Option<String>,
}

pub(crate) fn summarise(
    scenario: &str,
    seed: u64,
    tracker: TrackerArg,
    sim: &Simulator,
    steps: &[(Step, GroundTruth)],
    outcome: &run::Outcome,
) -> Summary {
    let offsets: Vec<f64> = steps.iter().map(|(_, t)| t.offset_mm).collect();
    let rest = if offsets.len() > 1 { &offsets[1..] } else { &offsets[..] };
    let n = rest.len().max(1) as f64;
    let frac = |lim: f64| rest.iter().filter(|&&o| o < lim).count() as f64 / n;
    let end_error_mm = steps
        .last()
        .map(|(s, t)| {
            let path = &sim.paths()[t.bead];
            let end = path.point_at(path.length_mm());
            (s.pose.x_mm - end[0]).hypot(s.pose.y_mm - end[1])
        })
        .unwrap_or(f64::NAN);
    Summary {
        scenario: scenario.into(),
        tracker,
        seed,
        images: outcome.frames,
        mean_offset_mm: if rest.is_empty() { f64::NAN } else { rest.iter().sum::<f64>() / n },
        max_offset_mm: rest.iter().copied().fold(f64::NAN, f64::max),
        frac_below_1mm: frac(1.0),
        frac_below_2mm: frac(2.0),
        frac_below_5mm: frac(5.0),
        stop_reason: outcome.stop.name().into(),
        stop: outcome.stop.clone(),
        end_error_mm,
        travelled_mm: steps.last().map(|(s, _)| s.decision.travelled_mm).unwrap_or(0.0),
        offsets_mm: offsets,
        centres_mm: steps.iter().map(|(s, _)| [s.pose.x_mm, s.pose.y_mm]).collect(),
        run_dir: None,
    }
}

/// Everything one run needs.
pub(crate) struct Job {
    sim: Simulator,
    detector: Detector,
    tracker: Box<dyn Tracker + Send>,
    tracker_kind: TrackerArg,
    pub(crate) robot: JobRobot,
    seed: u64,
    pub(crate) calibration: Calibration,
    /// Faults to inject (`--faults`, `eval --faults`), within `[robot.safety]`'s per-frame caps.
    pub(crate) faults: Option<(LoopFaults, beadtrack_robot::Safety)>,
    /// The faults injected.
    pub(crate) fault_log: FaultLog,
    /// A live camera instead of the simulator's frames (`--camera`).
    pub(crate) camera: Option<crate::camera::LiveSource>,
}

impl Job {
    /// The simulator of the run.
    pub(crate) fn sim(&self) -> &Simulator {
        &self.sim
    }
}

pub(crate) fn build_job(sc: beadtrack_sim::Scenario, cfg: &JobConfig, seed: u64, kind: TrackerArg) -> Result<Job> {
    let calibration = cfg.calibration.clone().unwrap_or_else(|| Calibration::with_scale(sc.camera.mm_per_px));
    calibration.validate()?;
    let sim = Simulator::new(sc);
    let start = sim.start_pose(seed);
    let robot = SimRobot::new(sim.scenario(), start, seed);
    let detector = Detector::new(kind.detect_config(cfg)).context("invalid detection config")?;
    let tracker = kind.build(cfg, calibration.clone());
    Ok(Job {
        sim,
        detector,
        tracker,
        tracker_kind: kind,
        robot: JobRobot::Sim(Box::new(robot)),
        seed,
        calibration,
        faults: None,
        fault_log: FaultLog::default(),
        camera: None,
    })
}

/// Runs one job; `record` also sees the ground truth. Every step is kept.
pub(crate) fn run_job(
    job: &mut Job,
    cancel: &AtomicBool,
    mut record: impl FnMut(&Step, &AnyFrame, &GroundTruth) -> Result<(), String>,
) -> (Vec<(Step, GroundTruth)>, run::Outcome) {
    let mut steps = Vec::new();
    let outcome = run_job_each(job, cancel, |step, frame, truth| {
        record(step, frame, &truth)?;
        steps.push((step.clone(), truth));
        Ok(())
    });
    (steps, outcome)
}

/// Runs one job, handing each step and its ground truth to `each` and
/// keeping nothing (`beadtrack soak`).
pub(crate) fn run_job_each(
    job: &mut Job,
    cancel: &AtomicBool,
    mut each: impl FnMut(&Step, &AnyFrame, GroundTruth) -> Result<(), String>,
) -> run::Outcome {
    let Job { sim, detector, tracker, robot, seed, faults, fault_log, camera, .. } = job;
    let tracker: &mut dyn Tracker = tracker.as_mut();
    // The simulator renders through a mutable borrow; truth needs a shared one,
    // so truths are computed from a clone of the (immutable) scenario geometry.
    let truth_sim = sim.clone();
    let report = match robot {
        JobRobot::Sim(r) if camera.is_none() && sim.scenario().robot.report_error_mm > 0.0 => Some(r.report_error()),
        _ => None,
    };
    let truth_report = report.clone();
    let mut each =
        |step: &Step, frame: &AnyFrame| each(step, frame, truth_sim.truth(true_pose(step.pose, truth_report.as_ref())));
    let faults = faults.as_ref().map(|(f, s)| (*f, *s, fault_log.clone()));
    match camera {
        Some(live) => drive(live, detector, tracker, robot, faults, cancel, &mut each),
        None => drive(&mut SimSource { sim, seed: *seed, report }, detector, tracker, robot, faults, cancel, &mut each),
    }
}

/// The loop from `source`, through the fault injectors when there are faults.
fn drive<S: FrameSource>(
    source: &mut S,
    detector: &mut Detector,
    tracker: &mut dyn Tracker,
    robot: &mut JobRobot,
    faults: Option<(LoopFaults, beadtrack_robot::Safety, FaultLog)>,
    cancel: &AtomicBool,
    each: &mut impl FnMut(&Step, &AnyFrame) -> Result<(), String>,
) -> run::Outcome {
    match faults {
        None => run::run_loop(source, detector, tracker, robot, cancel, each),
        Some((f, safety, log)) => {
            let mut source = FaultySource::new(source, f, log.clone());
            // The cap holds what the tracker sends; the faulty robot then
            // executes it (with its error) or refuses it.
            let mut robot =
                crate::faults::Capped { inner: FaultyRobot::new(robot, f, log.clone()), safety, log, moves: 0 };
            run::run_loop(&mut source, detector, tracker, &mut robot, cancel, each)
        }
    }
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack track                                    the default plate (seq1a), seed 0
  beadtrack track --report                           ... and its HTML report (report.html)
  beadtrack track --scenario seq2a --seed 3 --json
  beadtrack track --scenario-file my-plate.toml --config my-track.toml --out runs/plate7
  beadtrack track --plate-image plate.png --mm-per-px 0.1 --start 24,50 --heading 0 --truth axis.csv
  beadtrack track --camera synthetic --record all      a live (simulated) camera on its own thread
  beadtrack track --camera aravis:192.168.10.20 --robot egm://192.168.125.10:6510 --mm-per-px 0.1

A run directory holds frames/frame_NNNNN.png (16-bit), log.jsonl (one line per
frame: pose, detection, decision, command, ground truth), config.toml,
scenario.toml, run.json and summary.json; with --report, report.html. Ctrl-C
stops cleanly after the current frame.
`beadtrack replay DIR` recomputes a run from its frames.

With --camera, frames come from a live camera on its own thread: each log
line has the camera's frame_id and timestamp_ns, camera.json its counters;
--record all adds every frame it sent (camera/, camera.jsonl). When no frame
comes within --frame-timeout-ms the robot holds (logged as camera_holds). A
real camera's plate has no ground truth, so no offsets nor scenario.toml.")]
pub struct TrackArgs {
    /// A built-in scenario (see `beadtrack scenarios`); default seq1a.
    #[arg(long, value_name = "NAME")]
    scenario: Option<String>,
    /// A scenario file.
    #[arg(long, value_name = "FILE", conflicts_with = "scenario")]
    scenario_file: Option<PathBuf>,
    /// Seed of noise, start jitter and robot error.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Tracker.
    #[arg(long, value_enum, default_value = "beadtrack")]
    tracker: TrackerArg,
    /// Job config (TOML: [detect], [tracker], [beadtrack], [calibration]); default configs/track.toml.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Run directory (default: target/runs/<scenario>-seed<N>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
    /// Track over a real plate image instead of a simulated plate: the camera
    /// is a window moving over it (PNG/TIFF, 8- or 16-bit).
    #[arg(long, value_name = "IMG", conflicts_with_all = ["scenario", "scenario_file"], requires_all = ["mm_per_px", "start"])]
    plate_image: Option<PathBuf>,
    /// The plate image's scale (mm per pixel).
    #[arg(long, value_name = "S", requires = "plate_image")]
    mm_per_px: Option<f64>,
    /// Start of the camera centre: X,Y mm from the plate image's top-left corner, x right, y down.
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true, requires = "plate_image")]
    start: Option<String>,
    /// Direction of travel at the start, degrees from +x (y down).
    #[arg(long, value_name = "DEG", default_value_t = 0.0, allow_hyphen_values = true)]
    heading: f64,
    /// Camera window on the plate image, WxH pixels.
    #[arg(long, value_name = "WxH", default_value = "320x256")]
    window: String,
    /// The camera's scale (mm per pixel).
    #[arg(long, value_name = "S", default_value_t = 0.1)]
    camera_mm_per_px: f64,
    /// Gaussian noise added to each camera frame (grey levels of the plate image); 0 = none.
    #[arg(long, value_name = "SIGMA", default_value_t = 0.0)]
    noise: f64,
    /// Ground-truth bead axis for offsets: CSV `x_px,y_px`, one vertex per row, plate-image pixels.
    #[arg(long, value_name = "FILE", requires = "plate_image")]
    truth: Option<PathBuf>,
    /// With --plate-image: write the picture of the plate and the camera's
    /// path here (default: path.png in the run directory).
    #[arg(long, value_name = "PNG", requires = "plate_image")]
    overlay: Option<PathBuf>,
    /// Where corrections go: `sim` (the simulated robot); `egm://HOST:PORT` to
    /// listen there for an ABB controller's EGM packets (UDP, e.g.
    /// egm://192.168.125.10:6510, the PC's address on the robot network and
    /// the port of the controller's UDPUC device; set `[robot] controller`
    /// to accept packets from the controller's address only);
    /// `rsi://HOST:PORT` for a KUKA controller's RSI packets (UDP, the
    /// IP_NUMBER/PORT of its RSI_EthernetConfig.xml); `rapid://HOST:PORT` for
    /// the RAPID module in robot/rapid/ (TCP). See docs/robot.md.
    #[arg(long, value_name = "LINK", default_value = "sim", value_parser = crate::robot::parse_robot, conflicts_with = "plate_image")]
    robot: RobotArg,
    /// With egm://: reply with a target pose (`pose`, the default) or a lateral path correction (`path`).
    #[arg(long, value_enum)]
    egm_mode: Option<EgmModeArg>,
    /// Take the controller's first pose to be the scenario's start pose,
    /// instead of placing the workobject by `[robot.cell]`.
    #[arg(long)]
    anchor_start: bool,
    /// Write the run's HTML report (report.html in the run directory) at the end.
    #[arg(long)]
    report: bool,
    /// Also make the run's bead map (`beadtrack map`: map/ in the run
    /// directory) at the end, before the report, which then shows it.
    #[arg(long)]
    map: bool,
    /// Inject faults into the loop, e.g. `drop=0.2,stale=0.1,late_frames=2`:
    /// drop, duplicate, stale (probabilities per frame), late_frames,
    /// move_error (fraction of the move), move_error_mm, refuse_move (its
    /// number), seed. Moves are then capped by `[robot.safety]` as a real link
    /// caps them; each fault is logged (log.jsonl `faults`, faults.json).
    #[arg(long, value_name = "SPEC", value_parser = parse_faults, conflicts_with_all = ["plate_image", "robot"])]
    faults: Option<LoopFaults>,
    /// Live camera: its spec and settings (see `beadtrack cameras`).
    #[command(flatten)]
    live: crate::camera::CameraArgs,
    /// Live camera: frames let pass after the robot reports its pose before
    /// one is taken (the first may have been exposed during the move).
    #[arg(long, value_name = "N", default_value_t = 1, requires = "camera")]
    settle_frames: u32,
    /// What the run directory keeps: `used`, the frames the tracker used
    /// (frames/); `all`, also every frame the camera sent (camera/ and
    /// camera.jsonl), with a warning when the disk cannot keep up.
    #[arg(long, value_enum, default_value = "used")]
    record: RecordArg,
}

/// What a run records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RecordArg {
    /// The frames the tracker used.
    Used,
    /// Also every frame the camera sent (a live camera).
    All,
}

fn parse_faults(s: &str) -> Result<LoopFaults, String> {
    LoopFaults::parse(s)
}

pub(crate) fn fresh_dir(base: PathBuf) -> Result<PathBuf> {
    let mut dir = base.clone();
    let mut k = 2;
    while dir.exists() {
        dir = PathBuf::from(format!("{}-{k}", base.display()));
        k += 1;
    }
    std::fs::create_dir_all(dir.join("frames")).with_context(|| format!("cannot create {}", dir.display()))?;
    Ok(dir)
}

/// The frames of a run's log: each one's step and its whole line; and a
/// note when the last line was cut off.
pub(crate) type RunLog = (Vec<(Step, Value)>, Option<String>);

/// Reads a run's log.jsonl. A cut-off last line (a run killed mid-write) is
/// left out, with a note saying so; any other bad line is an error naming it.
pub(crate) fn read_run_log(path: &Path) -> Result<RunLog> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let mut out = Vec::new();
    let mut note = None;
    for (i, line) in lines.iter().enumerate() {
        let parsed = serde_json::from_str::<Value>(line)
            .map_err(anyhow::Error::from)
            .and_then(|v| Ok((serde_json::from_value::<Step>(v["step"].clone())?, v)));
        match parsed {
            Ok(step) => out.push(step),
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {
                note =
                    Some(format!("line {} of log.jsonl is cut off (the run was stopped mid-write) and left out", i + 1))
            }
            Err(e) => return Err(e.context(format!("{} line {}", path.display(), i + 1))),
        }
    }
    if out.is_empty() {
        bail!("{}: no frame is logged", path.display());
    }
    Ok((out, note))
}

/// Writes one file of a run directory atomically (issue #10: a run killed at
/// any moment leaves no half-written file).
pub(crate) fn write_run_file(path: &Path, text: impl AsRef<[u8]>) -> Result<()> {
    Ok(beadtrack_io::write_bytes_atomic(path, text.as_ref())?)
}

/// Records a run's frames and log.jsonl (issue #10). A frame is recorded
/// when its line is in the log: its image is written first under a temporary
/// name (`.frame_NNNNN.png.tmp`), then the line appended in one unbuffered
/// write, then the image renamed to `frame_NNNNN.png`. A process killed at any
/// moment therefore leaves every named image with its log line, and every
/// logged frame with its image: named, or, when the kill came between the
/// line and the rename, still under the temporary name, which the readers
/// take ([`run_frame_path`]). If the line cannot be written (a full disk),
/// the log is cut back to its last whole line and the image removed.
pub(crate) struct RunRecorder {
    log: std::fs::File,
    log_path: PathBuf,
    log_len: u64,
    frames: PathBuf,
}

impl RunRecorder {
    /// Starts `dir/log.jsonl` (a fresh run directory, see [`fresh_dir`]).
    pub(crate) fn create(dir: &Path) -> Result<RunRecorder> {
        RunRecorder::create_in(&dir.join("log.jsonl"), &dir.join("frames"))
    }

    /// Starts the log `log_path` for images in `frames` (made if missing).
    pub(crate) fn create_in(log_path: &Path, frames: &Path) -> Result<RunRecorder> {
        std::fs::create_dir_all(frames).with_context(|| format!("cannot create {}", frames.display()))?;
        let log = std::fs::OpenOptions::new()
            .create_new(true)
            .append(true)
            .open(log_path)
            .with_context(|| format!("cannot create {}", log_path.display()))?;
        Ok(RunRecorder { log, log_path: log_path.to_path_buf(), log_len: 0, frames: frames.to_path_buf() })
    }

    /// Records frame `index`: its image, when it has one (a PNG of its own
    /// depth, 8 or 16 bits), then its log line.
    pub(crate) fn record(&mut self, index: u64, image: Option<&AnyFrame>, line: &Value) -> Result<(), String> {
        let path = self.frames.join(frame_name(index));
        let pending = pending_frame_path(&self.frames, index);
        let written = match image {
            Some(AnyFrame::U8(f)) => beadtrack_io::write_png_u8(&pending, f),
            Some(AnyFrame::U16(f)) => beadtrack_io::write_png_u16(&pending, f),
            Some(other) => return Err(format!("frame {index}: {:?} frames are not recorded as PNG", other.kind())),
            None => Ok(()),
        };
        if let Err(e) = written {
            let _ = std::fs::remove_file(&pending);
            return Err(e.to_string());
        }
        let mut text = line.to_string();
        text.push('\n');
        if let Err(e) = self.log.write_all(text.as_bytes()) {
            let _ = self.log.set_len(self.log_len);
            let _ = std::fs::remove_file(&pending);
            return Err(format!("cannot append frame {index} to {}: {e}", self.log_path.display()));
        }
        self.log_len += text.len() as u64;
        if image.is_some() {
            std::fs::rename(&pending, &path)
                .map_err(|e| format!("frame {index} is logged, but its image stays {}: {e}", pending.display()))?;
        }
        Ok(())
    }
}

/// Writes summary.json; when the run already stopped on an error, a failure
/// here is told with it, not instead of it.
pub(crate) fn write_summary(dir: &Path, summary: &impl Serialize, stop: &StopReason) -> Result<()> {
    let result = write_run_file(&dir.join("summary.json"), serde_json::to_string_pretty(summary)?);
    match (result, stop) {
        (Err(e), StopReason::FrameError { message }) => Err(anyhow::anyhow!(
            "the run stopped early: {message}; and summary.json could not be written ({e:#}); \
             {} holds every frame up to the last line of its log.jsonl",
            dir.display()
        )),
        (r, _) => r,
    }
}

/// Runs `beadtrack track`.
pub fn track(a: TrackArgs) -> Result<ExitCode> {
    if let Some(image) = &a.plate_image {
        let cfg = JobConfig::load(a.config.as_deref())?;
        let parse2 = |s: &str, sep: char, what: &str| -> Result<(f64, f64)> {
            let (x, y) = s.split_once(sep).with_context(|| format!("{what} `{s}`: expected two numbers"))?;
            Ok((
                x.trim().parse().with_context(|| format!("{what} `{s}`"))?,
                y.trim().parse().with_context(|| format!("{what} `{s}`"))?,
            ))
        };
        let (sx, sy) = parse2(a.start.as_deref().unwrap_or_default(), ',', "--start")?;
        let (cw, ch) = parse2(&a.window, 'x', "--window")?;
        if !(cw >= 16.0 && ch >= 16.0 && cw <= 8192.0 && ch <= 8192.0 && cw.fract() == 0.0 && ch.fract() == 0.0) {
            anyhow::bail!("--window {}: whole pixels, 16..8192 a side", a.window);
        }
        let plate = crate::plate::PlateArgs {
            image: image.clone(),
            mm_per_px: a.mm_per_px.unwrap_or(f64::NAN),
            start_mm: [sx, sy],
            heading_deg: a.heading,
            camera: (cw as usize, ch as usize),
            camera_mm_per_px: a.camera_mm_per_px,
            noise: a.noise,
            truth: a.truth.clone(),
            seed: a.seed,
            overlay: a.overlay.clone(),
        };
        let (code, dir) = crate::plate::run(&plate, a.tracker, &cfg, a.out.clone(), a.json)?;
        if a.map {
            write_map(&dir, a.json)?;
        }
        if a.report {
            write_report(&dir, a.json)?;
        }
        return Ok(code);
    }
    let name = a.scenario.clone().unwrap_or_else(|| DEFAULT_SCENARIO.into());
    let sc = if a.scenario_file.is_some() {
        load_scenario(None, a.scenario_file.as_deref())?
    } else {
        load_scenario(Some(&name), None)?
    };
    let scenario_toml = toml::to_string(&sc).unwrap_or_default();
    let cfg = JobConfig::load(a.config.as_deref())?;
    let scenario = sc.name.clone();
    let mut job = build_job(sc, &cfg, a.seed, a.tracker)?;
    if a.egm_mode.is_some() && !matches!(a.robot, RobotArg::Egm(_)) {
        bail!("--egm-mode is for --robot egm://HOST:PORT");
    }
    if a.robot != RobotArg::Sim {
        let sim = SimRobot::new(job.sim.scenario(), job.sim.start_pose(a.seed), a.seed);
        let mut link = cfg.robot.clone();
        if a.anchor_start {
            link.anchor = Some(job.sim.start_pose(a.seed));
        }
        job.robot = JobRobot::connect(&a.robot, a.egm_mode.unwrap_or(EgmModeArg::Pose), &link, sim)?;
    }
    if let Some(f) = a.faults {
        job.faults = Some((LoopFaults { seed: f.seed ^ a.seed, ..f }, cfg.robot.safety));
    }
    if a.live.camera.is_some() && a.plate_image.is_some() {
        bail!("--camera is a live camera; --plate-image moves a window over a picture: give one");
    }
    if a.record == RecordArg::All && a.live.camera.is_none() {
        bail!("--record all keeps every frame a live camera sends: give --camera");
    }
    let dir =
        fresh_dir(a.out.clone().unwrap_or_else(|| PathBuf::from(format!("target/runs/{scenario}-seed{}", a.seed))))?;
    let mut camera_tap = None;
    let mut all_frames = None;
    let live_truth = matches!(a.live.camera, None | Some(crate::camera::CameraSpec::Synthetic { .. }));
    if let Some(spec) = &a.live.camera {
        use crate::camera::{AllFrames, CameraSpec, LiveSource, Scene};
        let follow = matches!(spec, CameraSpec::Synthetic { .. })
            .then(|| Arc::new(std::sync::Mutex::new(job.sim.start_pose(a.seed))));
        if follow.is_none() && a.robot == RobotArg::Sim {
            bail!(
                "--camera {spec}: a real camera rides on a real robot: give --robot egm://..., rsi://... or rapid://... \
                 (with the simulated robot, use --camera synthetic)"
            );
        }
        let scene = |_fps: f64| match &follow {
            Some(p) => Ok(Scene::Follow { sim: job.sim.clone(), seed: a.seed, pose: p.clone() }),
            None => bail!("the synthetic camera needs a simulated plate"),
        };
        let cam = crate::camera::open(&a.live, scene)?;
        tracing::info!("camera: {}", cam.describe());
        let capture = if a.record == RecordArg::All {
            let (capture, rx) = beadtrack_camera::Capture::start_recording(cam, 64);
            let never = Arc::new(AtomicBool::new(false));
            all_frames = Some(AllFrames::start(rx, &dir.join("camera.jsonl"), &dir.join("camera"), None, never)?);
            capture
        } else {
            beadtrack_camera::Capture::start(cam)
        };
        let timeout = std::time::Duration::from_millis(a.live.frame_timeout_ms.max(1));
        let (mut source, tap) = LiveSource::new(capture, timeout, follow);
        source.settle_frames = a.settle_frames;
        job.camera = Some(source);
        camera_tap = Some(tap);
    }
    let fault_log = job.fault_log.clone();
    let mut faults_logged = 0;
    let robot_events = job.robot.event_tap();
    let used = JobConfig { calibration: Some(job.calibration.clone()), ..cfg };
    write_run_file(&dir.join("config.toml"), toml::to_string(&used).unwrap_or_default())?;
    if live_truth {
        // A real camera's plate is not the simulated one: no scenario, so no report draws its axis as the truth.
        write_run_file(&dir.join("scenario.toml"), scenario_toml)?;
    }
    write_run_file(
        &dir.join("run.json"),
        json!({ "scenario": scenario, "seed": a.seed, "tracker": a.tracker, "version": env!("CARGO_PKG_VERSION"),
                "camera": a.live.camera.as_ref().map(|c| c.to_string()), "ground_truth": live_truth })
        .to_string(),
    )?;
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let c = cancel.clone();
        // A second Ctrl-C while stopping is ignored; the run ends after the current frame.
        let _ = ctrlc::set_handler(move || c.store(true, Ordering::Relaxed));
    }
    let bar = crate::progress(None, "{spinner} {pos} frames  {msg}", a.json);
    tracing::info!(
        "tracking {scenario} (seed {}) with the {} tracker into {}",
        a.seed,
        format!("{:?}", a.tracker).to_lowercase(),
        dir.display()
    );
    let mut recorder = RunRecorder::create(&dir)?;
    let (steps, outcome) = run_job(&mut job, &cancel, |step, frame, truth| {
        let mut line = json!({ "step": step, "truth": if live_truth { json!(truth) } else { Value::Null } });
        if let Some(tap) = &camera_tap {
            let (meta, holds) = tap.take();
            line["camera"] = json!(meta);
            if !holds.is_empty() {
                line["camera_holds"] = json!(holds);
            }
        }
        let events = robot_events.as_ref().map(beadtrack_robot::EventTap::take).unwrap_or_default();
        if !events.is_empty() {
            line["robot_events"] = json!(events);
        }
        let faults = fault_log.since(faults_logged);
        if !faults.is_empty() {
            faults_logged += faults.len();
            line["faults"] = json!(faults);
        }
        recorder.record(step.index, Some(frame), &line)?;
        bar.set_position(step.index + 1);
        if live_truth {
            bar.set_message(format!("offset {:.2} mm  {}", truth.offset_mm, step.decision.action));
        } else {
            bar.set_message(step.decision.action.to_string());
        }
        tracing::debug!(
            frame = step.index,
            x_mm = step.pose.x_mm,
            y_mm = step.pose.y_mm,
            offset_mm = truth.offset_mm,
            action = %step.decision.action,
            rejected = step.decision.rejected.len(),
            "frame"
        );
        for r in &step.decision.rejected {
            tracing::trace!(frame = step.index, "rejected: {r}");
        }
        Ok(())
    });
    bar.finish_and_clear();
    // A file that cannot be written here (a full disk) is told after why the
    // run stopped, not instead of it.
    let mut unwritten: Option<anyhow::Error> = None;
    let mut keep_error = |r: Result<()>| {
        if let Err(e) = r {
            tracing::error!("{e:#}");
            unwritten.get_or_insert(e);
        }
    };
    if let Some(stats) = job.robot.finish(outcome.stop.name()) {
        let mut events = robot_events.as_ref().map(beadtrack_robot::EventTap::take).unwrap_or_default();
        events.extend(job.robot.take_step_events());
        keep_error(write_run_file(
            &dir.join("link.json"),
            serde_json::to_string_pretty(&json!({ "stats": stats, "events": events }))?,
        ));
        tracing::info!(
            "link: {} packets, {} replies, {} malformed, {} stale, {} skipped; reply latency p50 {} us, p99 {} us, max {} us",
            stats.packets,
            stats.replies,
            stats.malformed,
            stats.stale,
            stats.skipped,
            stats.latency.p50_us,
            stats.latency.p99_us,
            stats.latency.max_us
        );
        if !stats.realtime && used.robot.realtime_priority > 0 {
            tracing::warn!(
                "link: the reply thread ran at normal priority (real-time priority needs root or CAP_SYS_NICE); \
                 replies may wait for a scheduler time slice while the PC is busy"
            );
        }
    }
    if let Some(tap) = &camera_tap {
        let stats = tap.stats();
        job.camera = None; // stops the capture thread, which ends the queue of --record all
        let record = all_frames.take().map(crate::camera::AllFrames::finish);
        let (record, record_error) = match record {
            Some(Ok(r)) => (Some(r), None),
            Some(Err(e)) => (None, Some(e)),
            None => (None, None),
        };
        tracing::info!(
            "camera: {} frames received, {} used, the rest let pass (taken during a move, or older than a newer one); \
             {} lost by the camera, {} incomplete, {} timeouts",
            stats.received,
            outcome.frames,
            stats.camera_dropped,
            stats.incomplete,
            stats.timeouts
        );
        if stats.record_dropped > 0 {
            tracing::warn!(
                "--record all: {} camera frames were left out of camera/: the disk did not keep up",
                stats.record_dropped
            );
        }
        if let Some(e) = &record_error {
            tracing::error!("--record all: {e}");
        }
        keep_error(write_run_file(
            &dir.join("camera.json"),
            serde_json::to_string_pretty(&json!({ "camera": a.live.camera.as_ref().map(|c| c.to_string()),
                "stats": stats, "record_all": record, "record_error": record_error }))?,
        ));
    }
    let mut summary = summarise(&scenario, a.seed, job.tracker_kind, &job.sim, &steps, &outcome);
    summary.run_dir = Some(dir.display().to_string());
    if !live_truth {
        // A live camera over a real plate: the simulated plate's bead is no ground truth.
        summary.offsets_mm.clear();
        for v in [
            &mut summary.mean_offset_mm,
            &mut summary.max_offset_mm,
            &mut summary.frac_below_1mm,
            &mut summary.frac_below_2mm,
            &mut summary.frac_below_5mm,
            &mut summary.end_error_mm,
        ] {
            *v = f64::NAN;
        }
    }
    if job.faults.is_some() {
        // Every injected fault, with those after the last logged frame (a refused move).
        keep_error(write_run_file(&dir.join("faults.json"), serde_json::to_string_pretty(&fault_log.events())?));
    }
    write_summary(&dir, &summary, &outcome.stop)?;
    if outcome.frames == 0 {
        bail!("the run took no frame: {}; {} holds its config and an empty log", outcome.stop, dir.display());
    }
    if a.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else if !live_truth {
        println!("{} images from a live camera (no ground truth); stopped: {}", summary.images, outcome.stop);
        println!("run directory: {}", dir.display());
    } else {
        println!(
            "{} (seed {}): {} images, offset mean {:.2} mm, max {:.2} mm; {:.0} % < 1 mm, {:.0} % < 2 mm, {:.0} % < 5 mm",
            summary.scenario,
            summary.seed,
            summary.images,
            summary.mean_offset_mm,
            summary.max_offset_mm,
            100.0 * summary.frac_below_1mm,
            100.0 * summary.frac_below_2mm,
            100.0 * summary.frac_below_5mm
        );
        println!(
            "stopped: {}; {:.1} mm from the bead's end; travelled {:.1} mm",
            outcome.stop, summary.end_error_mm, summary.travelled_mm
        );
        println!("run directory: {}", dir.display());
    }
    if a.map {
        write_map(&dir, a.json)?;
    }
    if a.report {
        write_report(&dir, a.json)?;
    }
    if matches!(outcome.stop, StopReason::RobotRefused { .. } | StopReason::FrameError { .. }) {
        bail!(
            "the run stopped early: {}; the run directory {} is complete up to its last frame",
            outcome.stop,
            dir.display()
        );
    }
    if let Some(e) = unwritten {
        return Err(e);
    }
    Ok(ExitCode::SUCCESS)
}

/// Makes the bead map of a run directory and says where.
fn write_map(dir: &Path, json: bool) -> Result<()> {
    crate::map::run(crate::map::MapArgs::quiet_defaults(dir))?;
    if json {
        tracing::info!("bead map: {}", dir.join("map").display());
    } else {
        println!("bead map: {} (map.png, bead.csv)", dir.join("map").display());
    }
    Ok(())
}

/// Writes the HTML report of a run or eval directory and says where.
fn write_report(dir: &Path, json: bool) -> Result<()> {
    let path = crate::report::write(dir, None, 8)?;
    if json {
        tracing::info!("report: {}", path.display());
    } else {
        println!("report: {}", path.display());
    }
    Ok(())
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack replay target/runs/seq1a-seed0
  beadtrack replay captures/plate7                  a `beadtrack capture` directory
  beadtrack replay --json --mm-per-px 0.12 captures/plate7

A run directory (`beadtrack track`): recomputes every detection and decision
from the stored frames and poses, with the stored config, and reports each
difference. Exit status 0 when the replay matches the recording exactly, 1
otherwise.

A capture directory (`beadtrack capture`): runs the tracker over the captured
frames in order and prints for each frame what it found and the move it would
send (--json: a JSON line per frame). A capture has no poses: the camera is
taken to stand still, so beadtrack's tracker, which waits for the robot to
carry out its move, holds after its first one; `--tracker thesis` judges each
frame alone. Exit status 0 when every frame was read.")]
pub struct ReplayArgs {
    /// A run directory written by `beadtrack track`, or a capture directory written by `beadtrack capture`.
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// A capture: the job config (default configs/track.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// A capture: the tracker.
    #[arg(long, value_enum, default_value = "beadtrack")]
    tracker: TrackerArg,
    /// A capture: the camera's scale on the plate, mm per pixel, when the config has no [calibration].
    #[arg(long, value_name = "S")]
    mm_per_px: Option<f64>,
    /// A capture: one JSON line per frame.
    #[arg(long)]
    json: bool,
}

/// Whether `dir` was written by `beadtrack capture`.
pub(crate) fn is_capture_dir(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join("run.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .is_some_and(|v| v["kind"] == "capture")
}

/// `beadtrack replay` of a capture directory: the tracker over its frames.
fn replay_capture(a: &ReplayArgs) -> Result<ExitCode> {
    let cfg = JobConfig::load(a.config.as_deref())?;
    let calibration = match (&cfg.calibration, a.mm_per_px) {
        (_, Some(s)) if !(s.is_finite() && s > 0.0) => bail!("--mm-per-px {s}: a positive number of mm"),
        (_, Some(s)) => Calibration::with_scale(s),
        (Some(c), None) => c.clone(),
        (None, None) => bail!("a capture has no calibration: give --mm-per-px, or a --config with [calibration]"),
    };
    let log = a.dir.join("capture.jsonl");
    let text = std::fs::read_to_string(&log).with_context(|| format!("cannot read {}", log.display()))?;
    let lines: Vec<Value> = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    if lines.is_empty() {
        bail!("{}: no frame is logged", log.display());
    }
    let mut detector = Detector::new(a.tracker.detect_config(&cfg))?;
    let mut tracker = a.tracker.build(&cfg, calibration);
    let source = DirSource { dir: a.dir.join("frames") };
    let mut step = Step::empty();
    let mut found = 0usize;
    let mut first_stop: Option<(u64, StopReason)> = None;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for (k, line) in lines.iter().enumerate() {
        let k = k as u64;
        let frame = beadtrack_io::read_frame(&run_frame_path(&source.dir, k))
            .with_context(|| format!("{}: frame {k}", a.dir.display()))?;
        run::process_frame(&mut detector, tracker.as_mut(), &frame, Pose::default(), k, &mut step)
            .with_context(|| format!("frame {k}"))?;
        // The thesis tracker judges each frame's detection; beadtrack's tracks the bead in its own profiles.
        let bead = step.detection.found
            || step.decision.state.as_ref().is_some_and(|s| s.mode == beadtrack_track::bead::TrackMode::Track);
        found += usize::from(bead);
        if let Some(stop) = step.decision.stop.take()
            && first_stop.is_none()
        {
            first_stop = Some((k, stop));
        }
        let m = step.decision.command;
        if a.json {
            writeln!(
                out,
                "{}",
                json!({ "index": k, "frame_id": line["frame_id"], "timestamp_ns": line["timestamp_ns"],
                        "found": bead, "action": step.decision.action.as_str(),
                        "move_mm": [m.dx_mm, m.dy_mm], "rotate_deg": m.dtheta_deg })
            )?;
        } else {
            writeln!(
                out,
                "frame {k:>5} (camera id {}): {}; {} {:+.2}, {:+.2} mm",
                line["frame_id"],
                if bead { "bead" } else { "no bead" },
                step.decision.action.as_str(),
                m.dx_mm,
                m.dy_mm
            )?;
        }
    }
    out.flush()?;
    let stop = match &first_stop {
        Some((k, r)) => format!("the tracker would stop at frame {k}: {r}"),
        None => "the tracker would not stop".into(),
    };
    tracing::info!("replay of capture {}: {} frames, bead found in {found}; {stop}", a.dir.display(), lines.len());
    Ok(ExitCode::SUCCESS)
}

/// Runs `beadtrack replay`.
pub fn replay(a: ReplayArgs) -> Result<ExitCode> {
    if is_capture_dir(&a.dir) {
        return replay_capture(&a);
    }
    let log = a.dir.join("log.jsonl");
    if !log.is_file() {
        bail!("{} is not a run directory (no log.jsonl)", a.dir.display());
    }
    let cfg = JobConfig::load(Some(&a.dir.join("config.toml")))?;
    let (lines, cut) = read_run_log(&log)?;
    if let Some(note) = &cut {
        eprintln!("{note}: replaying the {} complete frames", lines.len());
    }
    let recorded: Vec<Step> = lines.into_iter().map(|(step, _)| step).collect();
    let calibration = cfg.calibration.clone().context("config.toml has no [calibration]")?;
    // The tracker that recorded the run: replaying with another one would
    // report differences, not an error.
    let run_json = a.dir.join("run.json");
    let run_info: Value =
        std::fs::read_to_string(&run_json).ok().and_then(|t| serde_json::from_str(&t).ok()).with_context(|| {
            format!("{} is missing or not JSON: cannot tell which tracker recorded the run", run_json.display())
        })?;
    let kind: TrackerArg = serde_json::from_value(run_info["tracker"].clone())
        .with_context(|| format!("{}: no known `tracker`", run_json.display()))?;
    let mut detector = Detector::new(kind.detect_config(&cfg))?;
    let mut tracker = kind.build(&cfg, calibration);
    let mut robot = ReplayRobot::new(recorded.iter().map(|s| s.pose).collect());
    let mut source = DirSource { dir: a.dir.join("frames") };
    let cancel = AtomicBool::new(false);
    let mut differences = 0usize;
    let mut replayed = 0usize;
    let outcome = run::run_loop(&mut source, &mut detector, tracker.as_mut(), &mut robot, &cancel, |step, _| {
        let i = step.index as usize;
        replayed += 1;
        match recorded.get(i) {
            // Missed captures before a frame are the camera's, not the tracker's.
            Some(r) if r.missed_before == step.missed_before && r == step => {}
            Some(r) if *r == Step { missed_before: r.missed_before, ..step.clone() } => {}
            Some(r) => {
                differences += 1;
                let what = if r.detection != step.detection { "detection" } else { "decision" };
                eprintln!("frame {i}: the {what} differs from the recording");
            }
            None => {
                differences += 1;
                eprintln!("frame {i}: not in the recording");
            }
        }
        Ok(())
    });
    if replayed != recorded.len() {
        differences += 1;
        eprintln!("the replay took {replayed} frames, the recording has {} ({})", recorded.len(), outcome.stop);
    }
    if differences == 0 {
        println!("replay of {}: {replayed} frames, identical to the recording", a.dir.display());
        Ok(ExitCode::SUCCESS)
    } else {
        println!("replay of {}: {differences} differences in {replayed} frames", a.dir.display());
        Ok(ExitCode::from(1))
    }
}

/// The thesis's figures for a plate (chapter 5), where it has a matching one.
/// Fractions and maxima are often given per sequence (1, 2), not per run:
/// `per_sequence` says so.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ThesisFigures {
    /// Mean offset (mm).
    pub mean_offset_mm: Option<f64>,
    /// Largest offset (mm).
    pub max_offset_mm: Option<f64>,
    /// Share of offsets below 1 mm.
    pub frac_below_1mm: Option<f64>,
    /// Below 2 mm.
    pub frac_below_2mm: Option<f64>,
    /// Below 5 mm.
    pub frac_below_5mm: Option<f64>,
    /// Images to the end of the bead.
    pub images: Option<f64>,
    /// The fractions and maximum are the whole sequence's.
    pub per_sequence: bool,
}

/// The thesis's figures (sections 5.1 to 5.3) for a built-in scenario.
pub fn thesis_figures(scenario: &str) -> Option<ThesisFigures> {
    let f = ThesisFigures::default();
    Some(match scenario {
        "seq1a" => ThesisFigures {
            mean_offset_mm: Some(0.46),
            frac_below_1mm: Some(0.95),
            images: Some(20.0),
            per_sequence: true,
            ..f
        },
        "seq1b" => ThesisFigures {
            mean_offset_mm: Some(0.53),
            frac_below_1mm: Some(0.95),
            images: Some(10.0),
            per_sequence: true,
            ..f
        },
        "seq1c" => ThesisFigures { mean_offset_mm: Some(0.36), frac_below_1mm: Some(0.95), per_sequence: true, ..f },
        "seq2a" => ThesisFigures {
            mean_offset_mm: Some(3.43),
            max_offset_mm: Some(7.0),
            frac_below_5mm: Some(0.80),
            per_sequence: true,
            ..f
        },
        "seq2b" => ThesisFigures {
            mean_offset_mm: Some(3.26),
            max_offset_mm: Some(7.0),
            frac_below_5mm: Some(0.80),
            per_sequence: true,
            ..f
        },
        "seq2c" => ThesisFigures {
            mean_offset_mm: Some(2.71),
            max_offset_mm: Some(7.0),
            frac_below_5mm: Some(0.80),
            per_sequence: true,
            ..f
        },
        "seq3" => {
            ThesisFigures { mean_offset_mm: Some(1.73), frac_below_1mm: Some(0.67), frac_below_5mm: Some(0.92), ..f }
        }
        "seq4" => {
            ThesisFigures { mean_offset_mm: Some(2.99), max_offset_mm: Some(12.0), frac_below_2mm: Some(0.77), ..f }
        }
        _ => return None,
    })
}

/// The thesis's mean offset (section 5.2), where it has a matching plate.
fn thesis_mean_mm(scenario: &str) -> Option<f64> {
    thesis_figures(scenario).and_then(|f| f.mean_offset_mm)
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack eval                              every built-in scenario, 5 seeds
  beadtrack eval --report                     ... and the HTML report, target/eval/report.html
  beadtrack eval --seeds 10 --scenarios seq1a,seq2a --out target/eval
  beadtrack eval --faults --seeds 3           accuracy under each injected fault (faults.json)
  beadtrack eval --random 1000 --seed 1       the default tracker on 1000 random plates (random.json)

Prints one row per scenario with the thesis's mean offset beside ours, and
writes eval.json, eval.csv and an offset-per-image plot per scenario
(<scenario>.svg, the Appendix A graphs) to --out. The first image of each run
is excluded, as in the thesis. Runs in parallel on all cores.")]
pub struct EvalArgs {
    /// Seeds per scenario (0..N).
    #[arg(long, default_value_t = 5)]
    pub(crate) seeds: u64,
    /// Scenarios (default: every built-in one).
    #[arg(long, value_delimiter = ',')]
    pub(crate) scenarios: Vec<String>,
    /// Job config; default configs/track.toml.
    #[arg(long, value_name = "FILE")]
    pub(crate) config: Option<PathBuf>,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "target/eval")]
    pub(crate) out: PathBuf,
    /// Print the table as JSON instead.
    #[arg(long)]
    pub(crate) json: bool,
    /// Trackers to compare.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "thesis,beadtrack")]
    pub(crate) trackers: Vec<TrackerArg>,
    /// Write the HTML report (report.html in --out) at the end.
    #[arg(long)]
    pub(crate) report: bool,
    /// Instead of the accuracy table, the accuracy under injected faults:
    /// dropped, duplicated, stale and late frames, moves executed with
    /// errors, a refused move, and the EGM link's packet faults (one row each).
    #[arg(long)]
    pub(crate) faults: bool,
    /// With --faults: leave out the link faults (real-time runs through the EGM link and its emulator).
    #[arg(long, requires = "faults")]
    pub(crate) no_link: bool,
    /// Instead of the built-in scenarios, N random plates (docs/scenarios.md,
    /// "Random plates") with the default tracker: each passes with a mean
    /// offset <= 0.5 mm, a worst < 2.5 mm, a stop within 2 mm of its bead's
    /// end and no jump to another bead. Writes random.json and the failing
    /// plates' scenario files (failures/) to --out.
    #[arg(long, value_name = "N", conflicts_with_all = ["faults", "scenarios"])]
    pub(crate) random: Option<u64>,
    /// With --random: the block of plates (the same seed gives the same plates).
    #[arg(long, value_name = "S", default_value_t = 0, requires = "random")]
    pub(crate) seed: u64,
}

/// The closed-loop runs of an evaluation, `(scenario index, seed, tracker)`
/// each, in parallel on all cores; `done` is called after each run.
pub fn run_closed_loops(
    scenarios: &[beadtrack_sim::Scenario],
    cfg: &JobConfig,
    jobs: &[(usize, u64, TrackerArg)],
    cancel: &AtomicBool,
    done: impl Fn() + Sync,
) -> Result<Vec<Summary>> {
    use rayon::prelude::*;
    let results: Vec<Result<Summary>> = jobs
        .par_iter()
        .map(|&(i, seed, kind)| {
            let mut job = build_job(scenarios[i].clone(), cfg, seed, kind)?;
            let (steps, outcome) = run_job(&mut job, cancel, |_, _, _| Ok(()));
            done();
            tracing::debug!(scenario = %scenarios[i].name, seed, tracker = ?kind, frames = outcome.frames, stop = outcome.stop.name(), "run done");
            Ok(summarise(&scenarios[i].name, seed, kind, &job.sim, &steps, &outcome))
        })
        .collect();
    results.into_iter().collect()
}

/// Runs `beadtrack eval`.
pub fn eval(a: EvalArgs) -> Result<ExitCode> {
    if a.faults {
        return crate::faults::eval(&a);
    }
    if let Some(n) = a.random {
        return crate::random::eval(&a, n);
    }
    let cfg = JobConfig::load(a.config.as_deref())?;
    let names: Vec<String> = if a.scenarios.is_empty() {
        beadtrack_sim::library::BUILT_IN.iter().map(|(n, _)| n.to_string()).collect()
    } else {
        a.scenarios.clone()
    };
    let scenarios: Vec<beadtrack_sim::Scenario> =
        names.iter().map(|n| beadtrack_sim::library::get(n)).collect::<Result<_, _>>()?;
    if a.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let trackers = a.trackers.clone();
    let jobs: Vec<(usize, u64, TrackerArg)> = (0..scenarios.len())
        .flat_map(|i| {
            (0..a.seeds).flat_map({
                let t = trackers.clone();
                move |s| t.clone().into_iter().map(move |k| (i, s, k))
            })
        })
        .collect();
    let bar = crate::progress(Some(jobs.len() as u64), "{bar:40} {pos}/{len} runs  {elapsed_precise}", a.json);
    tracing::info!(
        "{} runs: {} scenarios x {} seeds x {} trackers",
        jobs.len(),
        scenarios.len(),
        a.seeds,
        trackers.len()
    );
    let cancel = AtomicBool::new(false);
    let runs = run_closed_loops(&scenarios, &cfg, &jobs, &cancel, || bar.inc(1))?;
    bar.finish_and_clear();
    let mut rows = Vec::new();
    for sc in &scenarios {
        for kind in &trackers {
            let rs: Vec<&Summary> = runs.iter().filter(|r| r.scenario == sc.name && r.tracker == *kind).collect();
            let n = rs.len() as f64;
            let mean = |f: fn(&Summary) -> f64| rs.iter().map(|r| f(r)).filter(|v| v.is_finite()).sum::<f64>() / n;
            let mut stops: Vec<&str> = rs.iter().map(|r| r.stop_reason.as_str()).collect();
            stops.sort();
            stops.dedup();
            let stop_counts: Vec<String> =
                stops.iter().map(|s| format!("{s} {}", rs.iter().filter(|r| r.stop_reason == *s).count())).collect();
            rows.push(json!({
                "scenario": sc.name,
                "tracker": kind,
                "runs": rs.len(),
                "images": mean(|r| r.images as f64),
                "mean_offset_mm": mean(|r| r.mean_offset_mm),
                "max_offset_mm": rs.iter().map(|r| r.max_offset_mm).fold(f64::NAN, f64::max),
                "frac_below_1mm": mean(|r| r.frac_below_1mm),
                "frac_below_2mm": mean(|r| r.frac_below_2mm),
                "frac_below_5mm": mean(|r| r.frac_below_5mm),
                "end_error_mm": mean(|r| r.end_error_mm),
                "stops": stop_counts.join(", "),
                "thesis_mean_offset_mm": thesis_mean_mm(&sc.name),
            }));
        }
        let all: Vec<&Summary> = runs.iter().filter(|r| r.scenario == sc.name && r.seed == 0).collect();
        plot_offsets(&a.out.join(format!("{}.svg", sc.name)), &sc.name, &all)?;
    }
    let report = json!({ "trackers": trackers, "seeds": a.seeds, "rows": rows, "runs": runs });
    write_run_file(&a.out.join("eval.json"), serde_json::to_string_pretty(&report)?)?;
    write_run_file(&a.out.join("config.toml"), toml::to_string(&cfg).unwrap_or_default())?;
    let mut csv = String::from(
        "scenario,tracker,runs,images,mean_offset_mm,max_offset_mm,frac_below_1mm,frac_below_2mm,frac_below_5mm,end_error_mm,thesis_mean_offset_mm,stops\n",
    );
    for r in &rows {
        let f = |k: &str| r[k].as_f64().map(|v| format!("{v:.4}")).unwrap_or_default();
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},\"{}\"\n",
            r["scenario"].as_str().unwrap_or(""),
            r["tracker"].as_str().unwrap_or(""),
            r["runs"],
            f("images"),
            f("mean_offset_mm"),
            f("max_offset_mm"),
            f("frac_below_1mm"),
            f("frac_below_2mm"),
            f("frac_below_5mm"),
            f("end_error_mm"),
            f("thesis_mean_offset_mm"),
            r["stops"].as_str().unwrap_or("")
        ));
    }
    write_run_file(&a.out.join("eval.csv"), csv)?;
    if a.json {
        println!("{}", json!({ "trackers": trackers, "seeds": a.seeds, "rows": rows }));
        if a.report {
            write_report(&a.out, true)?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    println!("{} seeds per scenario; offsets in mm, first image excluded\n", a.seeds);
    println!(
        "{:<13} {:<9} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>7} {:>7}  stops",
        "scenario", "tracker", "images", "mean", "max", "<1mm", "<2mm", "<5mm", "end mm", "thesis"
    );
    for r in &rows {
        let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        println!(
            "{:<13} {:<9} {:>6.1} {:>6.2} {:>6.2} {:>5.0}% {:>5.0}% {:>5.0}% {:>7.1} {:>7}  {}",
            r["scenario"].as_str().unwrap_or(""),
            r["tracker"].as_str().unwrap_or(""),
            f("images"),
            f("mean_offset_mm"),
            f("max_offset_mm"),
            100.0 * f("frac_below_1mm"),
            100.0 * f("frac_below_2mm"),
            100.0 * f("frac_below_5mm"),
            f("end_error_mm"),
            r["thesis_mean_offset_mm"].as_f64().map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into()),
            r["stops"].as_str().unwrap_or("")
        );
    }
    println!("\nwrote {}/eval.json, eval.csv, config.toml and one <scenario>.svg plot per scenario", a.out.display());
    if a.report {
        write_report(&a.out, false)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The offset per image of every run of a scenario (Appendix A's graphs).
fn plot_offsets(path: &Path, name: &str, runs: &[&Summary]) -> Result<()> {
    let labels: Vec<String> = runs.iter().map(|r| format!("{:?} seed {}", r.tracker, r.seed).to_lowercase()).collect();
    let series: Vec<(&str, &[f64])> = labels.iter().zip(runs).map(|(l, r)| (l.as_str(), &r.offsets_mm[..])).collect();
    crate::plot::write_offsets(path, &format!("{name}: offset per image"), &series)
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack calibrate --mm-per-px 0.1 -o calib.toml
  beadtrack calibrate --lines 412:40,205:20 -o calib.toml        paper lines: length_px:length_mm
  beadtrack calibrate --points pts.csv -o calib.toml             u,v,x_mm,y_mm per line
  beadtrack calibrate --mm-per-px 0.1 --camera-offset 0,45 -o calib.toml   image centre 45 mm off the TCP

Writes a [calibration] section for a job config (--config), or a file of its own.")]
pub struct CalibrateArgs {
    /// A known scale.
    #[arg(long, value_name = "MM")]
    mm_per_px: Option<f64>,
    /// Lines of known length: LENGTH_PX:LENGTH_MM, comma-separated.
    #[arg(long, value_delimiter = ',', value_name = "PX:MM")]
    lines: Vec<String>,
    /// Point correspondences, CSV lines u_px,v_px,x_mm,y_mm (a header line is skipped).
    #[arg(long, value_name = "FILE")]
    points: Option<PathBuf>,
    /// Where the image centre lies off the robot's TCP, X,Y mm (X along the
    /// image columns, Y along its rows, the camera at angle 0). The robot
    /// links apply it to every pose and move; 0,0 when the TCP is the image centre.
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true)]
    camera_offset: Option<String>,
    /// Output file (default: stdout).
    #[arg(short = 'o', long, value_name = "FILE")]
    output: Option<PathBuf>,
}

/// Runs `beadtrack calibrate`.
pub fn calibrate(a: CalibrateArgs) -> Result<ExitCode> {
    let nums = |s: &str, sep: char, n: usize| -> Result<Vec<f64>> {
        let v: Vec<f64> = s
            .split(sep)
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{s:?} is not {n} numbers separated by {sep:?}"))?;
        if v.len() != n {
            bail!("{s:?} is not {n} numbers separated by {sep:?}");
        }
        Ok(v)
    };
    let mut cal = match (a.mm_per_px, a.lines.is_empty(), &a.points) {
        (Some(s), true, None) => Calibration::with_scale(s),
        (None, false, None) => {
            let lines: Vec<(f64, f64)> =
                a.lines.iter().map(|l| nums(l, ':', 2).map(|v| (v[0], v[1]))).collect::<Result<_>>()?;
            Calibration::with_scale(Calibration::scale_from_lines(&lines)?)
        }
        (None, true, Some(f)) => {
            let text = std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
            let (mut img, mut wob) = (Vec::new(), Vec::new());
            for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                match nums(line, ',', 4) {
                    Ok(v) => {
                        img.push([v[0], v[1]]);
                        wob.push([v[2], v[3]]);
                    }
                    Err(_) if i == 0 => {}
                    Err(e) => return Err(e.context(format!("{} line {}", f.display(), i + 1))),
                }
            }
            Calibration::from_points(&img, &wob)?
        }
        _ => bail!("give exactly one of --mm-per-px, --lines or --points"),
    };
    if let Some(o) = &a.camera_offset {
        let v = nums(o, ',', 2)?;
        cal.camera_offset_mm = [v[0], v[1]];
    }
    cal.validate()?;
    // A fit leaves 1e-16 where a zero is meant: round to 1e-12.
    for v in cal.axes.iter_mut().flatten().chain(cal.camera_offset_mm.iter_mut()) {
        *v = (*v * 1e12).round() / 1e12 + 0.0;
    }
    let text = format!("[calibration]\n{}", cal.to_toml());
    match &a.output {
        Some(p) => {
            std::fs::write(p, &text).with_context(|| format!("cannot write {}", p.display()))?;
            tracing::info!("wrote {} (mm_per_px = {:.6})", p.display(), cal.mm_per_px);
        }
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}
