//! `beadtrack bench`: per-stage timings of the detection pipeline, and the
//! OpenCV reference (`shared/bench/bench_opencv.py`) on the same frames in
//! the same run.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use beadtrack_core::{AnyFrame, DetectionMode, Frame};
use beadtrack_track::run::Step;
use beadtrack_vision::{DetectConfig, Detector};
use clap::{Args, ValueEnum};
use serde_json::{Value, json};

use crate::detect::ModeArg;

/// The bench pipeline: the stages and parameters of the OpenCV script.
pub const OPENCV_BENCH_TOML: &str = include_str!("../../../configs/opencv-bench.toml");

/// Frames per size handed to the OpenCV script (it loads exactly eight).
const OPENCV_FRAMES_PER_SIZE: usize = 8;

/// Whether to run the OpenCV reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OpencvMode {
    /// When Python with cv2 and the script are found.
    Auto,
    /// Always; fail if it cannot run.
    Always,
    /// Never.
    Never,
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack bench                                   text table, OpenCV beside it if found
  beadtrack bench --json --n 1000 > bench.json
  beadtrack bench --frames target/bench-frames --python target/cv-venv/bin/python

Timings are single-threaded wall times per frame, median and min over --n
frames. The pipeline is configs/opencv-bench.toml unless --config is given:
the same stages and parameters as shared/bench/bench_opencv.py. OpenCV's
figures for the general-mode stages are its total minus morph and houghp;
straight mode is compared with its whole chain, HoughLinesP included.

The output ends with issue #9's targets, each with its measured value and
limit (the `targets` array in --json). The machine's load moves the times;
compare ratios from one run, and see scripts/callgrind_check.sh for
instruction counts, which do not move.")]
pub struct BenchArgs {
    /// Sizes of the synthetic frames, WxH, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "320x256,640x512,1280x1024")]
    sizes: Vec<String>,
    /// Time on the frames in this folder (cycled, grouped by size) instead.
    #[arg(long, value_name = "DIR")]
    frames: Option<PathBuf>,
    /// Timed frames per size and mode.
    #[arg(long, default_value_t = 300)]
    n: usize,
    /// Untimed frames first.
    #[arg(long, default_value_t = 30)]
    warmup: usize,
    /// Modes to time.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "general,straight")]
    modes: Vec<ModeArg>,
    /// Detection config to time instead of the OpenCV-equivalent one.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Run the OpenCV reference script on the same frames.
    #[arg(long, value_enum, default_value = "auto")]
    opencv: OpencvMode,
    /// Python with opencv-python-headless (default: target/cv-venv/bin/python, then python3).
    #[arg(long, value_name = "EXE")]
    python: Option<PathBuf>,
    /// The reference script (default: $BEADTRACK_SHARED/bench or ../shared/bench).
    #[arg(long, value_name = "FILE")]
    opencv_script: Option<PathBuf>,
    /// Built-in scenarios whose frame rendering is timed too (the simulator's
    /// cost); empty to skip.
    #[arg(long, value_delimiter = ',', default_value = "seq1a,seq2a,seq3,vga-640")]
    render: Vec<String>,
    /// Built-in scenarios on whose frames the beadtrack tracker's cost is
    /// timed beside the vision core's (the job config, configs/track.toml);
    /// empty to skip.
    #[arg(long, value_delimiter = ',', default_value = "seq1a,seq2a,seq3,vga-640")]
    tracking: Vec<String>,
    /// Controller cycles of the robot-link latency run (EGM and RSI against
    /// their emulators on loopback, with closed-loop evaluation runs loading
    /// both cores); 0 to skip.
    #[arg(long, default_value_t = 1250)]
    link_cycles: u64,
    /// Seeds per built-in scenario for the closed-loop evaluation timing
    /// (every scenario, both trackers, on all cores); 0 to skip.
    #[arg(long, default_value_t = 10)]
    eval_seeds: u64,
    /// Skip the peak-memory probe (a child process detecting at 1280x1024).
    #[arg(long)]
    no_memory: bool,
    /// Internal: run as the memory probe at WxH and print its peak RSS.
    #[arg(long, hide = true, value_name = "WxH")]
    memory_probe: Option<String>,
    /// Internal: run N frames of a case (general-WxH, straight-WxH,
    /// track-SCENARIO or acquire-SCENARIO) through a marked function, for callgrind
    /// (scripts/callgrind_check.sh) to count instructions per frame.
    #[arg(long, hide = true, value_name = "CASE")]
    callgrind_case: Option<String>,
}

/// Robot-link timing (issues #7, #9): a link against its controller
/// emulator for `cycles` cycles on loopback, while closed-loop evaluation
/// runs load both cores and the main thread commands small moves as a
/// tracker would. Reports packet-to-reply and command-to-reply latencies.
pub(crate) fn time_link(protocol: &str, cycles: u64) -> Result<Value> {
    use beadtrack_core::{Move, RobotLink};
    use beadtrack_robot::emulator::{self, EgmController, EmulatorConfig, RobotProgram};
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    let loopback: std::net::SocketAddr = "127.0.0.1:0".parse()?;
    let config = beadtrack_robot::LinkConfig::default();
    let mut link = match protocol {
        "egm" => beadtrack_robot::StreamLink::bind(
            loopback,
            beadtrack_robot::Mode::Pose,
            config.clone(),
            beadtrack_robot::egm::Egm::new(beadtrack_robot::egm::EgmMode::PoseGuidance),
        )?,
        _ => beadtrack_robot::StreamLink::bind(
            loopback,
            beadtrack_robot::Mode::Pose,
            config.clone(),
            beadtrack_robot::rsi::Rsi::new(config.rsi.clone(), config.safety.max_speed_mm_s * config.cycle_s),
        )?,
    };
    let emu_config = EmulatorConfig {
        listen: loopback,
        sensor: link.local_addr(),
        cycle_s: 0.004,
        cycles: Some(cycles),
        program: RobotProgram::default(),
        cell: config.cell,
        faults: Default::default(),
        quit_when_silent_s: None,
    };
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let rsi = config.rsi.clone();
    let emu = {
        let stop = stop.clone();
        let p = protocol.to_string();
        std::thread::spawn(move || {
            let stop_emu = std::sync::Arc::new(AtomicBool::new(false));
            let r = if p == "egm" {
                emulator::run(&emu_config, &mut EgmController { path: false }, &stop_emu)
            } else {
                emulator::run(&emu_config, &mut beadtrack_robot::rsi::RsiController::new(rsi, 4), &stop_emu)
            };
            stop.store(true, Ordering::Relaxed);
            r
        })
    };
    // The load: closed-loop evaluation runs (every built-in scenario, both
    // trackers) on all cores, again and again until the emulator is done.
    let runs_done = std::sync::Arc::new(AtomicU64::new(0));
    let load = {
        let (stop, runs_done) = (stop.clone(), runs_done.clone());
        std::thread::spawn(move || -> Result<()> {
            let cfg = crate::track::JobConfig::load(None)?;
            let (scenarios, jobs) = evaluation(1)?;
            while !stop.load(Ordering::Relaxed) {
                crate::track::run_closed_loops(&scenarios, &cfg, &jobs, &stop, || {
                    runs_done.fetch_add(1, Ordering::Relaxed);
                })?;
            }
            Ok(())
        })
    };
    let started = std::time::Instant::now();
    let mut commands = 0u64;
    let mut sign = 1.0;
    while !stop.load(Ordering::Relaxed) {
        if link.current_pose().is_err() {
            break;
        }
        sign = -sign;
        if link.send_move(Move::new(0.5 * sign, 0.25, 0.0)).is_err() {
            break;
        }
        commands += 1;
    }
    let report = emu.join().map_err(|_| anyhow::anyhow!("emulator thread panicked"))??;
    load.join().map_err(|_| anyhow::anyhow!("load thread panicked"))??;
    let secs = started.elapsed().as_secs_f64();
    let stats = link.stats();
    Ok(json!({
        "protocol": protocol,
        "cycles": report.cycles,
        "replies": stats.replies,
        "missing": report.missing,
        "late": report.late,
        "commands": commands,
        "packet_to_reply_us": stats.latency,
        "command_to_reply_us": stats.command_to_reply,
        "load": "closed-loop eval runs on all cores",
        "load_runs_per_s": runs_done.load(Ordering::Relaxed) as f64 / secs,
        "realtime": stats.realtime,
    }))
}

/// Per-frame cost of tracking on a scenario's frames: the vision core alone
/// (`general` detection, as the thesis tracker runs it) beside what the
/// beadtrack tracker runs (detection, with every stage image when it asks,
/// plus its step).
/// The frames and poses come from one closed-loop beadtrack run; each pass
/// replays them through a fresh tracker.
fn time_tracking(names: &[String], n: usize, warmup: usize) -> Result<Vec<Value>> {
    use crate::track::{JobConfig, TrackerArg};
    let cfg = JobConfig::load(None)?;
    let mut out = Vec::new();
    for name in names.iter().filter(|n| !n.is_empty()) {
        let (frames, calibration) = recorded_run(name, &cfg, usize::MAX)?;
        let mut core = Detector::new(TrackerArg::Thesis.detect_config(&cfg))?;
        let mut full = Detector::new(TrackerArg::Beadtrack.detect_config(&cfg))?;
        let (mut t_core, mut t_bead, mut t_step) = (Vec::new(), Vec::new(), Vec::new());
        let mut k = 0usize;
        // Detection (as much as the tracker asks for) and decision into
        // reused memory, as in the closed loop (`run::process_frame`), timed apart.
        let (mut core_out, mut step) = (Step::empty().detection, Step::empty());
        while t_core.len() < n {
            let mut tracker = TrackerArg::Beadtrack.build(&cfg, calibration.clone());
            for (frame, pose) in &frames {
                let t = Instant::now();
                core.detect_into(frame, &mut core_out)?;
                let a = t.elapsed().as_secs_f64() * 1e3;
                std::hint::black_box(&core_out);
                let t = Instant::now();
                beadtrack_track::run::detect_for(&mut full, tracker.as_ref(), frame, &mut step.detection)?;
                let mid = t.elapsed().as_secs_f64() * 1e3;
                let (w, h) = (frame.width(), frame.height());
                tracker.decide_into(&step.detection, full.stage_images(), w, h, *pose, &mut step.decision);
                let b = t.elapsed().as_secs_f64() * 1e3;
                std::hint::black_box(&step);
                if k >= warmup && t_core.len() < n {
                    t_core.push(a);
                    t_bead.push(b);
                    t_step.push(b - mid);
                }
                k += 1;
            }
        }
        // Acquisition (issue #23): the first frame, detection and decision,
        // by a fresh tracker each time.
        let mut t_acq = Vec::new();
        let (frame, pose) = &frames[0];
        for k in 0..(n / 10).max(10) + warmup.min(3) {
            let mut tracker = TrackerArg::Beadtrack.build(&cfg, calibration.clone());
            let t = Instant::now();
            beadtrack_track::run::detect_for(&mut full, tracker.as_ref(), frame, &mut step.detection)?;
            tracker.decide_into(
                &step.detection,
                full.stage_images(),
                frame.width(),
                frame.height(),
                *pose,
                &mut step.decision,
            );
            std::hint::black_box(&step);
            if k >= warmup.min(3) {
                t_acq.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        let (core_ms, bead_ms) = (median(&mut t_core), median(&mut t_bead));
        out.push(json!({
            "scenario": name, "width": frames[0].0.width(), "height": frames[0].0.height(), "frames": n,
            "run_frames": frames.len(),
            "vision_core_ms": core_ms, "beadtrack_total_ms": bead_ms, "beadtrack_step_ms": median(&mut t_step),
            "acquisition_ms": median(&mut t_acq),
            "ratio": bead_ms / core_ms,
        }));
    }
    Ok(out)
}

/// Render time per frame of the simulator, per scenario at its start pose.
fn time_render(names: &[String], n: usize, warmup: usize) -> Result<Vec<Value>> {
    let mut out = Vec::new();
    for name in names.iter().filter(|n| !n.is_empty()) {
        let mut sim = beadtrack_sim::Simulator::new(beadtrack_sim::library::get(name)?);
        let pose = sim.start_pose(0);
        let mut times = Vec::with_capacity(n);
        for k in 0..warmup + n {
            let t = Instant::now();
            let f = sim.render(pose, 0, k as u64);
            let dt = t.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(f);
            if k >= warmup {
                times.push(dt);
            }
        }
        let c = &sim.scenario().camera;
        out.push(json!({
            "scenario": name, "width": c.width_px, "height": c.height_px,
            "min_ms": times.iter().copied().fold(f64::INFINITY, f64::min), "median_ms": median(&mut times), "frames": n,
        }));
    }
    Ok(out)
}

/// Peak resident memory of this process (Linux `VmHWM`), in MiB.
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 =
        status.lines().find_map(|l| l.strip_prefix("VmHWM:"))?.trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kb / 1024.0)
}

/// The memory probe's own work: both modes on a WxH frame, then its peak RSS
/// as JSON on stdout.
fn memory_probe(size: &str) -> Result<ExitCode> {
    let (w, h) = parse_size(size)?;
    let frame = AnyFrame::U16(beadtrack_sim::synthetic::bench_frame(w, h, 0));
    let before = peak_rss_mib();
    let mut found = 0;
    for mode in [DetectionMode::General, DetectionMode::Straight] {
        let mut cfg = DetectConfig::from_toml(OPENCV_BENCH_TOML)?;
        cfg.mode = mode;
        let mut det = Detector::new(cfg)?;
        let mut out = det.detect(&frame)?;
        for _ in 0..20 {
            det.detect_into(&frame, &mut out)?;
        }
        found += usize::from(out.found);
    }
    println!(
        "{}",
        json!({ "width": w, "height": h, "peak_rss_mib": peak_rss_mib(), "rss_before_frames_mib": before, "found": found })
    );
    Ok(ExitCode::SUCCESS)
}

/// Runs the memory probe as a child process, so that its peak RSS is that of
/// detection alone (plus the program itself), not of the whole bench.
fn measure_memory(size: &str) -> Result<Value> {
    let exe = std::env::current_exe().context("cannot find the beadtrack executable")?;
    let out =
        Command::new(exe).args(["bench", "--memory-probe", size]).output().context("cannot run the memory probe")?;
    if !out.status.success() {
        bail!("memory probe failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    Ok(serde_json::from_slice(&out.stdout)?)
}

/// One frame of a callgrind case; collection is switched on only inside
/// this function (`--toggle-collect=*callgrind_frame*`).
#[inline(never)]
fn callgrind_frame(det: &mut Detector, frame: &AnyFrame, out: &mut beadtrack_core::BeadDetection) -> Result<()> {
    det.detect_into(frame, out)?;
    Ok(())
}

/// One tracker step (detection and decision) of the `track-` case.
#[inline(never)]
fn callgrind_step(
    det: &mut Detector,
    tracker: &mut dyn beadtrack_track::Tracker,
    frame: &AnyFrame,
    pose: beadtrack_core::Pose,
    step: &mut Step,
) -> Result<()> {
    beadtrack_track::run::process_frame(det, tracker, frame, pose, 0, step)?;
    std::hint::black_box(step);
    Ok(())
}

/// The frames and poses of a closed-loop beadtrack run of a built-in
/// scenario (seed 0), at most `limit` of them, and the run's calibration.
fn recorded_run(
    name: &str,
    cfg: &crate::track::JobConfig,
    limit: usize,
) -> Result<(Vec<(AnyFrame, beadtrack_core::Pose)>, beadtrack_track::Calibration)> {
    use crate::track::{TrackerArg, build_job, run_job};
    let mut job = build_job(beadtrack_sim::library::get(name)?, cfg, 0, TrackerArg::Beadtrack)?;
    let mut frames = Vec::new();
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let _ = run_job(&mut job, &cancel, |step, frame, _| {
        frames.push((frame.clone(), step.pose));
        if frames.len() >= limit {
            cancel.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        Ok(())
    });
    if frames.is_empty() {
        bail!("{name}: the run took no frames");
    }
    Ok((frames, job.calibration.clone()))
}

/// Runs `n` frames of a callgrind case (see `BenchArgs::callgrind_case`).
fn callgrind_case(case: &str, n: usize) -> Result<ExitCode> {
    if let Some(name) = case.strip_prefix("acquire-") {
        // The first frame of a run, `n` times, each by a fresh tracker.
        use crate::track::{JobConfig, TrackerArg};
        let cfg = JobConfig::load(None)?;
        let (frames, calibration) = recorded_run(name, &cfg, 1)?;
        let mut det = Detector::new(TrackerArg::Beadtrack.detect_config(&cfg))?;
        let mut step = Step::empty();
        let (frame, pose) = &frames[0];
        for _ in 0..n {
            let mut tracker = TrackerArg::Beadtrack.build(&cfg, calibration.clone());
            callgrind_step(&mut det, tracker.as_mut(), frame, *pose, &mut step)?;
        }
        println!("{n}");
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(name) = case.strip_prefix("track-") {
        use crate::track::{JobConfig, TrackerArg};
        let cfg = JobConfig::load(None)?;
        let (frames, calibration) = recorded_run(name, &cfg, n)?;
        let mut det = Detector::new(TrackerArg::Beadtrack.detect_config(&cfg))?;
        let mut tracker = TrackerArg::Beadtrack.build(&cfg, calibration);
        let mut step = Step::empty();
        for (frame, pose) in frames.iter().take(n) {
            callgrind_step(&mut det, tracker.as_mut(), frame, *pose, &mut step)?;
        }
        println!("{}", frames.len().min(n));
        return Ok(ExitCode::SUCCESS);
    }
    let (mode, size) =
        case.split_once('-').context("case is general-WxH, straight-WxH, track-SCENARIO or acquire-SCENARIO")?;
    let (w, h) = parse_size(size)?;
    let mut cfg = DetectConfig::from_toml(OPENCV_BENCH_TOML)?;
    cfg.mode = match mode {
        "general" => DetectionMode::General,
        "straight" => DetectionMode::Straight,
        _ => bail!("unknown callgrind case {case:?}"),
    };
    let mut det = Detector::new(cfg)?;
    // Two frames, one at 1280x1024: synthesising them dominates a run under
    // valgrind, and the count needs repeatability, not variety.
    let distinct = if w * h > 640 * 512 { 1 } else { 2 };
    let frames: Vec<AnyFrame> =
        (0..distinct).map(|i| AnyFrame::U16(beadtrack_sim::synthetic::bench_frame(w, h, i))).collect();
    let mut out = det.detect(&frames[0])?;
    for i in 0..n {
        callgrind_frame(&mut det, &frames[i % frames.len()], &mut out)?;
    }
    println!("{n}");
    Ok(ExitCode::SUCCESS)
}

/// The runs of `beadtrack eval --seeds N`: every built-in scenario, seeds
/// `0..seeds`, both trackers.
type EvalJobs = (Vec<beadtrack_sim::Scenario>, Vec<(usize, u64, crate::track::TrackerArg)>);
fn evaluation(seeds: u64) -> Result<EvalJobs> {
    use crate::track::TrackerArg;
    let scenarios: Vec<beadtrack_sim::Scenario> = beadtrack_sim::library::BUILT_IN
        .iter()
        .map(|(n, _)| beadtrack_sim::library::get(n))
        .collect::<Result<_, _>>()?;
    let jobs = (0..scenarios.len())
        .flat_map(|i| (0..seeds).flat_map(move |s| [TrackerArg::Thesis, TrackerArg::Beadtrack].map(move |k| (i, s, k))))
        .collect();
    Ok((scenarios, jobs))
}

/// Wall time of every built-in scenario × `seeds` seeds × both trackers,
/// closed loop, on all cores (what `beadtrack eval --seeds N` runs).
fn time_eval(seeds: u64) -> Result<Value> {
    let cfg = crate::track::JobConfig::load(None)?;
    let (scenarios, jobs) = evaluation(seeds)?;
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let t = Instant::now();
    let runs = crate::track::run_closed_loops(&scenarios, &cfg, &jobs, &cancel, || {})?;
    let secs = t.elapsed().as_secs_f64();
    let frames: u64 = runs.iter().map(|r| r.images).sum();
    Ok(json!({
        "scenarios": scenarios.len(), "seeds": seeds, "runs": runs.len(), "frames": frames,
        "wall_s": secs, "threads": rayon::current_num_threads(),
    }))
}

fn parse_size(s: &str) -> Result<(usize, usize)> {
    let (w, h) = s.split_once('x').with_context(|| format!("size {s:?} is not WxH"))?;
    let (w, h): (usize, usize) = (w.trim().parse()?, h.trim().parse()?);
    if w < 8 || h < 8 || w > 16384 || h > 16384 {
        bail!("size {s} is outside 8..16384 per side");
    }
    Ok((w, h))
}

struct SizeSet {
    width: usize,
    height: usize,
    frames: Vec<Frame<u16>>,
}

fn load_frames(args: &BenchArgs) -> Result<Vec<SizeSet>> {
    let mut sets: Vec<SizeSet> = Vec::new();
    match &args.frames {
        None => {
            for s in &args.sizes {
                let (w, h) = parse_size(s)?;
                let frames =
                    (0..OPENCV_FRAMES_PER_SIZE).map(|i| beadtrack_sim::synthetic::bench_frame(w, h, i)).collect();
                sets.push(SizeSet { width: w, height: h, frames });
            }
        }
        Some(dir) => {
            let files = beadtrack_io::expand_inputs(std::slice::from_ref(dir))?;
            for f in files {
                match beadtrack_io::read_frame(&f)? {
                    AnyFrame::U16(fr) => {
                        let (w, h) = (fr.width(), fr.height());
                        match sets.iter_mut().find(|s| s.width == w && s.height == h) {
                            Some(s) => s.frames.push(fr),
                            None => sets.push(SizeSet { width: w, height: h, frames: vec![fr] }),
                        }
                    }
                    other => tracing::warn!(
                        "bench: skipping {} ({} frame; the bench takes 16-bit)",
                        f.display(),
                        other.kind()
                    ),
                }
            }
            if sets.is_empty() {
                bail!("no 16-bit PNG/TIFF frames in {}", dir.display());
            }
        }
    }
    Ok(sets)
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

fn stages_of(mode: DetectionMode) -> &'static [&'static str] {
    match mode {
        DetectionMode::General => &["crop", "stretch", "median", "otsu", "canny", "hull", "rect", "moments", "total"],
        DetectionMode::Straight => {
            &["crop", "stretch", "median", "otsu", "morph", "canny", "hull", "hough", "rect", "moments", "total"]
        }
    }
}

fn time_set(cfg: &DetectConfig, mode: DetectionMode, set: &SizeSet, n: usize, warmup: usize) -> Result<Vec<Value>> {
    let mut cfg = cfg.clone();
    cfg.mode = mode;
    let mut det = Detector::new(cfg)?;
    det.set_timing(true);
    for i in 0..warmup {
        det.detect_u16(&set.frames[i % set.frames.len()])?;
    }
    let names = stages_of(mode);
    let mut samples: Vec<Vec<f64>> = vec![Vec::with_capacity(n); names.len()];
    for i in 0..n {
        let frame = &set.frames[i % set.frames.len()];
        let t0 = Instant::now();
        det.detect_u16(frame)?;
        let total = t0.elapsed().as_secs_f64();
        let times = det.stage_times();
        for (k, name) in names.iter().enumerate() {
            let v = if *name == "total" {
                total
            } else {
                times.named().iter().find(|(s, _)| s == name).map(|(_, t)| *t).unwrap_or(0.0)
            };
            samples[k].push(v * 1e3);
        }
    }
    Ok(names
        .iter()
        .zip(samples.iter_mut())
        .map(|(name, s)| {
            let min = s.iter().copied().fold(f64::INFINITY, f64::min);
            let med = median(s);
            json!({
                "tool": "beadtrack", "mode": mode.to_string(), "width": set.width, "height": set.height,
                "stage": name, "median_ms": med, "min_ms": min, "frames": n,
                "ns_per_pixel": med * 1e6 / (set.width * set.height) as f64,
            })
        })
        .collect())
}

fn find_script(args: &BenchArgs) -> Option<PathBuf> {
    if let Some(p) = &args.opencv_script {
        return Some(p.clone());
    }
    let mut candidates = Vec::new();
    if let Ok(s) = std::env::var("BEADTRACK_SHARED") {
        candidates.push(Path::new(&s).join("bench/bench_opencv.py"));
    }
    candidates.push(PathBuf::from("../shared/bench/bench_opencv.py"));
    candidates.into_iter().find(|p| p.is_file())
}

fn find_python(args: &BenchArgs) -> PathBuf {
    if let Some(p) = &args.python {
        return p.clone();
    }
    let venv = PathBuf::from("target/cv-venv/bin/python");
    if venv.is_file() { venv } else { PathBuf::from("python3") }
}

fn has_cv2(python: &Path) -> bool {
    Command::new(python).args(["-c", "import cv2, numpy"]).output().map(|o| o.status.success()).unwrap_or(false)
}

/// Runs the OpenCV script on exactly our frames: it reads `images/` beside
/// itself, so it runs from a copy in a scratch folder holding our frames.
fn run_opencv(args: &BenchArgs, sets: &[SizeSet], python: &Path, script: &Path) -> Result<Value> {
    let work = std::env::temp_dir().join(format!("beadtrack-bench-opencv-{}", std::process::id()));
    let images = work.join("images");
    std::fs::create_dir_all(&images).with_context(|| format!("cannot create {}", images.display()))?;
    let dir = script.parent().unwrap_or(Path::new("."));
    for name in ["bench_opencv.py", "gen_images.py"] {
        let src = dir.join(name);
        std::fs::copy(&src, work.join(name)).with_context(|| format!("cannot copy {}", src.display()))?;
    }
    for s in sets {
        for i in 0..OPENCV_FRAMES_PER_SIZE {
            let f = &s.frames[i % s.frames.len()];
            beadtrack_io::write_png_u16(&images.join(format!("weld_{}x{}_{i:02}_u16.png", s.width, s.height)), f)?;
        }
    }
    let sizes: Vec<String> = sets.iter().map(|s| format!("{}x{}", s.width, s.height)).collect();
    let out_json = work.join("opencv.json");
    let out = Command::new(python)
        .arg(work.join("bench_opencv.py"))
        .args(["--sizes", &sizes.join(","), "--frames", &args.n.to_string(), "--warmup", &args.warmup.to_string()])
        .args(["--rounds", "1", "--configs", "1T", "--json"])
        .arg(&out_json)
        .output()
        .with_context(|| format!("cannot run {}", python.display()))?;
    if !out.status.success() {
        bail!("OpenCV bench failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let text = std::fs::read_to_string(&out_json)?;
    let v: Value = serde_json::from_str(&text)?;
    let _ = std::fs::remove_dir_all(&work);
    Ok(v)
}

/// OpenCV's median time for the general-mode stages: total − morph − houghp.
fn opencv_general_ms(res: &Value) -> Option<f64> {
    let m = &res["median_ms"];
    Some(m["total"].as_f64()? - m["morph"].as_f64()? - m["houghp"].as_f64()?)
}

/// Runs `beadtrack bench`.
pub fn run(args: BenchArgs) -> Result<ExitCode> {
    if let Some(size) = &args.memory_probe {
        return memory_probe(size);
    }
    if let Some(case) = &args.callgrind_case {
        return callgrind_case(case, args.n);
    }
    let cfg = match &args.config {
        Some(p) => crate::load_config(Some(p))?,
        None => DetectConfig::from_toml(OPENCV_BENCH_TOML)?,
    };
    if args.n == 0 {
        bail!("--n must be at least 1");
    }
    let sets = load_frames(&args)?;
    let mut results = Vec::new();
    for set in &sets {
        for m in &args.modes {
            let mode = match m {
                ModeArg::General => DetectionMode::General,
                ModeArg::Straight => DetectionMode::Straight,
            };
            if !args.json {
                tracing::info!("bench: timing {mode} mode at {}x{} ({} frames)...", set.width, set.height, args.n);
            }
            results.extend(time_set(&cfg, mode, set, args.n, args.warmup)?);
        }
    }
    if !args.json && !args.render.is_empty() {
        tracing::info!("bench: timing the simulator's rendering ({} frames per scenario)...", args.n.min(200));
    }
    let render = time_render(&args.render, args.n.min(200), args.warmup.min(10))?;
    if !args.json && !args.tracking.is_empty() {
        tracing::info!("bench: timing tracking on simulated runs ({} frames per scenario)...", args.n);
    }
    let tracking = time_tracking(&args.tracking, args.n, args.warmup)?;
    if !args.json && args.link_cycles > 0 {
        tracing::info!("bench: timing the robot links ({} cycles each, under a detection load)...", args.link_cycles);
    }
    let links = if args.link_cycles > 0 {
        ["egm", "rsi"].iter().map(|p| time_link(p, args.link_cycles)).collect::<Result<Vec<_>>>()?
    } else {
        Vec::new()
    };
    let memory = if args.no_memory {
        None
    } else {
        if !args.json {
            tracing::info!("bench: peak memory of detection at 1280x1024 (a child process)...");
        }
        Some(measure_memory("1280x1024")?)
    };
    let eval = if args.eval_seeds > 0 {
        if !args.json {
            tracing::info!("bench: timing the closed-loop evaluation ({} seeds per scenario)...", args.eval_seeds);
        }
        Some(time_eval(args.eval_seeds)?)
    } else {
        None
    };
    let python = find_python(&args);
    let script = find_script(&args);
    let opencv = match (args.opencv, &script) {
        (OpencvMode::Never, _) => None,
        (OpencvMode::Always, None) => bail!("bench_opencv.py not found; pass --opencv-script"),
        (OpencvMode::Auto, None) => None,
        (mode, Some(script)) => {
            if has_cv2(&python) {
                if !args.json {
                    tracing::info!("bench: timing OpenCV ({}) on the same frames...", script.display());
                }
                Some(run_opencv(&args, &sets, &python, script)?)
            } else if mode == OpencvMode::Always {
                bail!("{} cannot import cv2; pip install opencv-python-headless numpy", python.display());
            } else {
                None
            }
        }
    };
    let mut ratios = Vec::new();
    if let Some(cv) = &opencv {
        for set in &sets {
            let size = format!("{}x{}", set.width, set.height);
            let cv_res = cv["results"]
                .as_array()
                .and_then(|a| a.iter().find(|r| r["size"] == size.as_str() && r["config"] == "1T"));
            let ours = results.iter().find(|r| {
                r["mode"] == "general" && r["stage"] == "total" && r["width"] == set.width && r["height"] == set.height
            });
            let straight = results.iter().find(|r| {
                r["mode"] == "straight" && r["stage"] == "total" && r["width"] == set.width && r["height"] == set.height
            });
            if let (Some(c), Some(o)) = (cv_res.and_then(opencv_general_ms), ours.and_then(|o| o["median_ms"].as_f64()))
            {
                let cv_all = cv_res.and_then(|r| r["median_ms"]["total"].as_f64());
                let ours_straight = straight.and_then(|r| r["median_ms"].as_f64());
                ratios.push(json!({
                    "width": set.width, "height": set.height, "beadtrack_general_ms": o,
                    "opencv_general_ms": c, "ratio": o / c,
                    "opencv_all_stages_ms": cv_all,
                    "beadtrack_straight_ms": ours_straight,
                    "straight_ratio": ours_straight.zip(cv_all).map(|(a, b)| a / b),
                }));
            }
        }
    }
    let targets = targets(&results, &ratios, &tracking, &links, memory.as_ref(), eval.as_ref());
    let report = json!({
        "targets": targets,
        "memory": memory,
        "eval": eval,
        "tool": "beadtrack",
        "version": env!("CARGO_PKG_VERSION"),
        "threads": 1,
        "frames_source": args.frames.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "synthetic".into()),
        "results": results,
        "opencv": opencv,
        "ratios": ratios,
        "render": render,
        "tracking": tracking,
        "links": links,
    });
    if args.json {
        println!("{report}");
    } else {
        print_table(&report);
    }
    Ok(ExitCode::SUCCESS)
}

/// One target of issue #9: the measured value beside its limit.
fn target(name: &str, value: Option<f64>, limit: f64, unit: &str) -> Value {
    json!({ "target": name, "value": value, "limit": limit, "unit": unit, "met": value.map(|v| v <= limit) })
}

/// Every target of issue #9 that this run measured.
fn targets(
    results: &[Value],
    ratios: &[Value],
    tracking: &[Value],
    links: &[Value],
    memory: Option<&Value>,
    eval: Option<&Value>,
) -> Vec<Value> {
    let mut out = Vec::new();
    let total = |mode: &str, w: u64, h: u64| {
        results
            .iter()
            .find(|r| r["mode"] == mode && r["stage"] == "total" && r["width"] == w && r["height"] == h)
            .and_then(|r| r["median_ms"].as_f64())
    };
    if let Some(v) = total("general", 320, 256) {
        out.push(target("general detection, 320x256, one thread (median)", Some(v), 0.25, "ms/frame"));
    }
    for r in ratios {
        let size = format!("{}x{}", r["width"], r["height"]);
        out.push(target(&format!("general detection / OpenCV, {size}"), r["ratio"].as_f64(), 0.5, "ratio"));
        if let Some(v) = r["straight_ratio"].as_f64() {
            out.push(target(
                &format!("straight mode with Hough / OpenCV with HoughLinesP, {size}"),
                Some(v),
                0.5,
                "ratio",
            ));
        }
    }
    let at = |t: &&Value, w: u64, h: u64| t["width"] == w && t["height"] == h;
    if let Some(worst) =
        tracking.iter().filter(|t| at(t, 320, 256)).filter_map(|t| t["beadtrack_total_ms"].as_f64()).reduce(f64::max)
    {
        out.push(target(
            "tracker step (detection + beadtrack decision), 320x256, worst scenario (median)",
            Some(worst),
            0.5,
            "ms/frame",
        ));
    }
    for (w, h, limit) in [(320u64, 256u64, 5.0), (640, 512, 20.0)] {
        if let Some(worst) =
            tracking.iter().filter(|t| at(t, w, h)).filter_map(|t| t["acquisition_ms"].as_f64()).reduce(f64::max)
        {
            out.push(target(
                &format!("acquisition frame (detection + ridge search + decision), {w}x{h}, worst scenario (median)"),
                Some(worst),
                limit,
                "ms/frame",
            ));
        }
    }
    let per_px: Vec<f64> = results
        .iter()
        .filter(|r| r["mode"] == "general" && r["stage"] == "total")
        .filter_map(|r| r["ns_per_pixel"].as_f64())
        .collect();
    if per_px.len() >= 2 {
        let (lo, hi) = per_px.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        // Linear in the pixel count: ns/pixel within a factor 1.5 across sizes.
        out.push(target(
            "general detection, largest / smallest ns per pixel across sizes",
            Some(hi / lo),
            1.5,
            "ratio",
        ));
    }
    if let Some(m) = memory {
        out.push(target("peak resident memory, detection at 1280x1024", m["peak_rss_mib"].as_f64(), 32.0, "MiB"));
    }
    if let Some(e) = eval {
        let name = format!("closed-loop eval, {} scenarios x {} seeds x 2 trackers", e["scenarios"], e["seeds"]);
        out.push(target(&name, e["wall_s"].as_f64(), 60.0, "s"));
    }
    for l in links {
        let name = format!("{} link packet-to-reply p99 under eval load", l["protocol"].as_str().unwrap_or("?"));
        out.push(target(&name, l["packet_to_reply_us"]["p99_us"].as_f64(), 1000.0, "us"));
    }
    out.push(json!({
        "target": "heap allocations per frame in steady state",
        "measured_by": "cargo test -p beadtrack-vision --test alloc (detection) and -p beadtrack-track --test alloc (tracking)",
    }));
    out
}

fn print_table(report: &Value) {
    let empty = Vec::new();
    let results = report["results"].as_array().unwrap_or(&empty);
    let mut last = String::new();
    for r in results {
        let key = format!("{} mode, {}x{}", r["mode"].as_str().unwrap_or("?"), r["width"], r["height"]);
        if key != last {
            println!("\n{key} (ms per frame, median / min over {} frames)", r["frames"]);
            last = key;
        }
        if r["stage"] == "total" {
            println!(
                "  {:<8} {:>8.4} {:>8.4}   ({:.2} ns/pixel)",
                "total",
                r["median_ms"].as_f64().unwrap_or(f64::NAN),
                r["min_ms"].as_f64().unwrap_or(f64::NAN),
                r["ns_per_pixel"].as_f64().unwrap_or(f64::NAN)
            );
            continue;
        }
        println!(
            "  {:<8} {:>8.4} {:>8.4}",
            r["stage"].as_str().unwrap_or("?"),
            r["median_ms"].as_f64().unwrap_or(f64::NAN),
            r["min_ms"].as_f64().unwrap_or(f64::NAN)
        );
    }
    match report["ratios"].as_array() {
        Some(rs) if !rs.is_empty() => {
            println!("\nbeside OpenCV {} (same frames, one thread, general-mode stages):", report["opencv"]["cv2"]);
            for r in rs {
                println!(
                    "  {}x{}: beadtrack {:.3} ms, OpenCV {:.3} ms, ratio {:.2}",
                    r["width"],
                    r["height"],
                    r["beadtrack_general_ms"].as_f64().unwrap_or(f64::NAN),
                    r["opencv_general_ms"].as_f64().unwrap_or(f64::NAN),
                    r["ratio"].as_f64().unwrap_or(f64::NAN)
                );
            }
        }
        _ => println!("\n(OpenCV reference not run: needs python3 with opencv-python-headless and bench_opencv.py)"),
    }
    if let Some(rs) = report["tracking"].as_array().filter(|r| !r.is_empty()) {
        println!("\ntracking, ms per frame (median; the vision core is general detection alone):");
        println!(
            "  {:<13} {:>9} {:>11} {:>13} {:>6} {:>12}",
            "scenario", "size", "vision core", "beadtrack all", "ratio", "acquisition"
        );
        for r in rs {
            println!(
                "  {:<13} {:>9} {:>11.3} {:>13.3} {:>6.2} {:>12.3}   (of which the tracker's step {:.3})",
                r["scenario"].as_str().unwrap_or("?"),
                format!("{}x{}", r["width"], r["height"]),
                r["vision_core_ms"].as_f64().unwrap_or(f64::NAN),
                r["beadtrack_total_ms"].as_f64().unwrap_or(f64::NAN),
                r["ratio"].as_f64().unwrap_or(f64::NAN),
                r["acquisition_ms"].as_f64().unwrap_or(f64::NAN),
                r["beadtrack_step_ms"].as_f64().unwrap_or(f64::NAN)
            );
        }
    }
    if let Some(ts) = report["targets"].as_array() {
        println!("\ntargets (issues #9, #23):");
        for t in ts {
            let name = t["target"].as_str().unwrap_or("?");
            match t["value"].as_f64() {
                Some(v) => println!(
                    "  {:<4} {name}: {v:.3} {} (limit {})",
                    if t["met"] == true { "met" } else { "MISS" },
                    t["unit"].as_str().unwrap_or(""),
                    t["limit"]
                ),
                None if t["measured_by"].is_string() => {
                    println!("  ---- {name}: measured by {}", t["measured_by"].as_str().unwrap_or(""))
                }
                None => println!("  ---- {name}: not measured"),
            }
        }
    }
    if let Some(rs) = report["render"].as_array().filter(|r| !r.is_empty()) {
        println!("\nsimulator, ms per rendered frame (median / min):");
        for r in rs {
            println!(
                "  {:<13} {}x{}  {:8.3} {:8.3}",
                r["scenario"].as_str().unwrap_or("?"),
                r["width"],
                r["height"],
                r["median_ms"].as_f64().unwrap_or(f64::NAN),
                r["min_ms"].as_f64().unwrap_or(f64::NAN)
            );
        }
    }
}
