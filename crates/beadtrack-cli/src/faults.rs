//! `beadtrack eval --faults` (issue #10): the closed loop on the simulated
//! plates under each injected fault — dropped, duplicated, stale and late
//! frames, moves executed with errors, a refused move — with the accuracy,
//! how each run ended, and whether every move stayed within the per-frame
//! caps of `[robot.safety]`, which a fault run enforces as a real link does;
//! then the EGM link against its emulator with lost, reordered, duplicated
//! and garbage packets, and a controller that falls silent.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use beadtrack_core::{Move, Pose, RobotError, RobotLink};
use beadtrack_robot::Safety;
use beadtrack_robot::emulator::Faults;
use beadtrack_track::faults::{FaultEvent, FaultKind, FaultLog, LoopFaults};
use serde::Serialize;
use serde_json::json;

use crate::robot::JobRobot;
use crate::track::{EvalArgs, JobConfig, TrackerArg, build_job, run_job, summarise};

/// A robot behind the per-frame caps of a real link
/// ([`Safety::limit_move`]: move length and turn).
pub(crate) struct Capped<R> {
    pub(crate) inner: R,
    pub(crate) safety: Safety,
    /// Where each shortened move is logged.
    pub(crate) log: FaultLog,
    pub(crate) moves: u64,
}

impl<R: RobotLink> RobotLink for Capped<R> {
    fn current_pose(&mut self) -> Result<Pose, RobotError> {
        self.inner.current_pose()
    }
    fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
        let mut events = Vec::new();
        let sent = self.safety.limit_move(m, &mut events);
        // One event a move, however many of its limits it met.
        if !events.is_empty() {
            let detail = events.iter().map(|e| e.message.as_str()).collect::<Vec<_>>().join("; ");
            self.log.push(FaultEvent { at: self.moves, kind: FaultKind::Clamped, detail });
        }
        self.moves += 1;
        self.inner.send_move(sent)
    }
    fn bead_axis(&mut self, axis_mm: [f64; 2], heading_deg: f64) {
        self.inner.bead_axis(axis_mm, heading_deg);
    }
    fn hold(&mut self, why: &str) {
        self.inner.hold(why);
    }
}

/// The fault cases of the table, each with its name.
pub(crate) fn cases() -> Vec<(&'static str, LoopFaults)> {
    let f = LoopFaults::default();
    vec![
        ("none", f),
        ("drop 10 %", LoopFaults { drop: 0.1, ..f }),
        ("drop 20 %", LoopFaults { drop: 0.2, ..f }),
        ("duplicate 10 %", LoopFaults { duplicate: 0.1, ..f }),
        ("stale 10 %, 1 frame", LoopFaults { stale: 0.1, late_frames: 1, ..f }),
        ("late 10 %, 3 frames", LoopFaults { stale: 0.1, late_frames: 3, ..f }),
        ("move error 10 % + 0.2 mm", LoopFaults { move_error: 0.1, move_error_mm: 0.2, ..f }),
        ("refused move 10", LoopFaults { refuse_move: Some(10), ..f }),
        (
            "all at once",
            LoopFaults { drop: 0.1, duplicate: 0.05, stale: 0.05, move_error: 0.05, move_error_mm: 0.1, ..f },
        ),
    ]
}

/// The link fault cases: the EGM link (pose guidance) against its emulator
/// on loopback, with the emulator's faults.
pub(crate) fn link_cases() -> Vec<(&'static str, Faults)> {
    let f = Faults::default();
    vec![
        ("link: none", f),
        ("link: 20 % packets lost", Faults { drop: 0.2, ..f }),
        ("link: reordered, duplicated 10 %", Faults { reorder: 0.1, duplicate: 0.1, ..f }),
        ("link: garbage 10 %", Faults { garbage: 0.1, ..f }),
        ("link: stops after 2 s", Faults { silent_after: Some(500), ..f }),
    ]
}

/// One run through the EGM link against the emulator with `faults`.
fn link_run(
    cfg: &JobConfig,
    sc: &beadtrack_sim::Scenario,
    seed: u64,
    case: &'static str,
    faults: Faults,
) -> Result<FaultRun> {
    use beadtrack_robot::emulator::{self, EgmController, EmulatorConfig, RobotProgram};
    let mut job = build_job(sc.clone(), cfg, seed, TrackerArg::Beadtrack)?;
    let start = job.sim().start_pose(seed);
    let loopback: std::net::SocketAddr = "127.0.0.1:0".parse()?;
    let link = beadtrack_robot::StreamLink::bind(
        loopback,
        beadtrack_robot::Mode::Pose,
        // The emulator speaks from 127.0.0.1: a configured controller address is not it.
        beadtrack_robot::LinkConfig { controller: None, ..cfg.robot.clone() },
        beadtrack_robot::egm::Egm::new(beadtrack_robot::egm::EgmMode::PoseGuidance),
    )?;
    let sensor = link.local_addr();
    job.robot = JobRobot::Link(Box::new(link));
    let emu_config = EmulatorConfig {
        listen: loopback,
        sensor,
        cycle_s: cfg.robot.cycle_s,
        cycles: None,
        program: RobotProgram { start, ..RobotProgram::default() },
        cell: cfg.robot.cell,
        faults: Faults { seed: seed.wrapping_add(1), ..faults },
        quit_when_silent_s: Some(0.5),
    };
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let emu = {
        let stop = stop.clone();
        std::thread::spawn(move || emulator::run(&emu_config, &mut EgmController { path: false }, &stop))
    };
    let tap = job.robot.event_tap();
    let mut events: BTreeMap<String, usize> = BTreeMap::new();
    let cancel = AtomicBool::new(false);
    let (steps, outcome) = run_job(&mut job, &cancel, |_, _, _| {
        for e in tap.as_ref().map(beadtrack_robot::EventTap::take).unwrap_or_default() {
            *events.entry(e.kind.to_string()).or_default() += 1;
        }
        Ok(())
    });
    let stats = job.robot.finish(outcome.stop.name());
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let report = emu.join().map_err(|_| anyhow::anyhow!("emulator thread panicked"))??;
    for e in tap.as_ref().map(beadtrack_robot::EventTap::take).unwrap_or_default() {
        *events.entry(e.kind.to_string()).or_default() += 1;
    }
    let summary = summarise(&sc.name, seed, TrackerArg::Beadtrack, job.sim(), &steps, &outcome);
    let cap = cfg.robot.safety.max_speed_mm_s * cfg.robot.cycle_s;
    let mut injected = BTreeMap::new();
    if let Some(st) = &stats {
        for (k, v) in
            [("malformed", st.malformed), ("stale", st.stale), ("skipped", st.skipped), ("restarts", st.restarts)]
        {
            if v > 0 {
                injected.insert(k.to_string(), v as usize);
            }
        }
    }
    Ok(FaultRun {
        largest_move_mm: report.max_step_mm,
        over_cap: usize::from(report.max_step_mm > cap + 1e-9),
        link_events: Some(events),
        cap_mm: cap,
        ..FaultRun::of(case, summary, injected)
    })
}

/// One run under one fault.
#[derive(Debug, Serialize)]
struct FaultRun {
    case: &'static str,
    scenario: String,
    tracker: TrackerArg,
    seed: u64,
    images: u64,
    mean_offset_mm: f64,
    max_offset_mm: f64,
    end_error_mm: f64,
    stop_reason: String,
    /// Faults injected, by kind.
    injected: BTreeMap<String, usize>,
    /// Missed captures the log records (`missed_before`), to match `injected.dropped`.
    missed_logged: u64,
    /// The longest move the tracker asked for (loop faults), or the largest
    /// correction step the controller received in a cycle (link faults), mm.
    largest_move_mm: f64,
    /// Moves asked beyond the caps (length or turn), and moves the caps cut (logged).
    over_cap: usize,
    clamped: usize,
    /// Link events logged by kind (link cases).
    #[serde(skip_serializing_if = "Option::is_none")]
    link_events: Option<BTreeMap<String, usize>>,
    /// The cap the moves are held to: per frame (loop faults) or per controller cycle (link faults), mm.
    cap_mm: f64,
}

impl FaultRun {
    /// A run's summary, with no move, cap or link figures yet.
    fn of(case: &'static str, s: crate::track::Summary, injected: BTreeMap<String, usize>) -> FaultRun {
        FaultRun {
            case,
            scenario: s.scenario,
            tracker: s.tracker,
            seed: s.seed,
            images: s.images,
            mean_offset_mm: s.mean_offset_mm,
            max_offset_mm: s.max_offset_mm,
            end_error_mm: s.end_error_mm,
            stop_reason: s.stop_reason,
            injected,
            missed_logged: 0,
            largest_move_mm: 0.0,
            over_cap: 0,
            clamped: 0,
            link_events: None,
            cap_mm: 0.0,
        }
    }
}

/// Runs `beadtrack eval --faults`.
pub fn eval(a: &EvalArgs) -> Result<ExitCode> {
    let cfg = JobConfig::load(a.config.as_deref())?;
    let names: Vec<String> =
        if a.scenarios.is_empty() { vec!["seq1a".into(), "seq2a".into(), "seq3".into()] } else { a.scenarios.clone() };
    let scenarios: Vec<beadtrack_sim::Scenario> =
        names.iter().map(|n| beadtrack_sim::library::get(n)).collect::<Result<_, _>>()?;
    if a.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let cases = cases();
    let mut jobs = Vec::new();
    for (c, _) in cases.iter().enumerate() {
        for s in 0..scenarios.len() {
            for seed in 0..a.seeds {
                for &t in &a.trackers {
                    jobs.push((c, s, seed, t));
                }
            }
        }
    }
    let bar =
        crate::progress(Some(jobs.len() as u64), "{bar:40} {pos}/{len} runs under faults  {elapsed_precise}", a.json);
    let cancel = AtomicBool::new(false);
    let safety = cfg.robot.safety;
    use rayon::prelude::*;
    let runs: Vec<FaultRun> = jobs
        .par_iter()
        .map(|&(c, s, seed, tracker)| -> Result<FaultRun> {
            let (case, faults) = cases[c];
            let mut job = build_job(scenarios[s].clone(), &cfg, seed, tracker)?;
            job.faults = Some((LoopFaults { seed, ..faults }, safety));
            let log = job.fault_log.clone();
            let (steps, outcome) = run_job(&mut job, &cancel, |_, _, _| Ok(()));
            bar.inc(1);
            let summary = summarise(&scenarios[s].name, seed, tracker, job.sim(), &steps, &outcome);
            let asked: Vec<beadtrack_core::Move> =
                steps.iter().filter(|(st, _)| st.decision.action.sends()).map(|(st, _)| st.decision.command).collect();
            let over = |m: &beadtrack_core::Move| {
                m.dx_mm.hypot(m.dy_mm) > safety.max_move_per_frame_mm || m.dtheta_deg.abs() > safety.max_turn_deg_s
            };
            let mut injected = BTreeMap::new();
            for kind in
                [FaultKind::Dropped, FaultKind::Duplicated, FaultKind::Stale, FaultKind::MoveError, FaultKind::Refused]
            {
                let n = log.count(kind);
                if n > 0 {
                    injected.insert(serde_json::to_value(kind)?.as_str().unwrap_or("?").to_string(), n);
                }
            }
            Ok(FaultRun {
                missed_logged: steps.iter().map(|(st, _)| u64::from(st.missed_before)).sum(),
                largest_move_mm: asked.iter().map(|m| m.dx_mm.hypot(m.dy_mm)).fold(0.0, f64::max),
                over_cap: asked.iter().filter(|m| over(m)).count(),
                clamped: log.count(FaultKind::Clamped),
                cap_mm: safety.max_move_per_frame_mm,
                ..FaultRun::of(case, summary, injected)
            })
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    // Link faults: real time, one run at a time, seed 0 of each scenario.
    let mut runs = runs;
    // The link runs use the beadtrack tracker.
    let link_cases = if a.no_link || !a.trackers.contains(&TrackerArg::Beadtrack) { Vec::new() } else { link_cases() };
    let bar = crate::progress(
        Some((link_cases.len() * scenarios.len()) as u64),
        "{bar:40} {pos}/{len} runs through the EGM link under faults  {elapsed_precise}",
        a.json,
    );
    for &(case, faults) in &link_cases {
        for sc in &scenarios {
            runs.push(link_run(&cfg, sc, 0, case, faults)?);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let cases: Vec<(&str, ())> = cases.iter().map(|c| (c.0, ())).chain(link_cases.iter().map(|c| (c.0, ()))).collect();
    let mut rows = Vec::new();
    for (case, _) in &cases {
        for &tracker in &a.trackers {
            let rs: Vec<&FaultRun> = runs.iter().filter(|r| r.case == *case && r.tracker == tracker).collect();
            if rs.is_empty() {
                continue;
            }
            let n = rs.len().max(1) as f64;
            let finite_mean = |f: fn(&FaultRun) -> f64| {
                let v: Vec<f64> = rs.iter().map(|r| f(r)).filter(|v| v.is_finite()).collect();
                if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 }
            };
            let mut stops: BTreeMap<&str, usize> = BTreeMap::new();
            let mut injected: BTreeMap<&str, usize> = BTreeMap::new();
            for r in &rs {
                *stops.entry(&r.stop_reason).or_default() += 1;
                for (k, v) in &r.injected {
                    *injected.entry(k).or_default() += v;
                }
            }
            rows.push(json!({
                "case": case,
                "tracker": tracker,
                "runs": rs.len(),
                "images": rs.iter().map(|r| r.images as f64).sum::<f64>() / n,
                "mean_offset_mm": finite_mean(|r| r.mean_offset_mm),
                "max_offset_mm": rs.iter().map(|r| r.max_offset_mm).fold(f64::NAN, f64::max),
                "end_error_mm": finite_mean(|r| r.end_error_mm),
                "stops": stops,
                "injected": injected,
                "missed_logged": rs.iter().map(|r| r.missed_logged).sum::<u64>(),
                "largest_move_mm": rs.iter().map(|r| r.largest_move_mm).fold(0.0, f64::max),
                "clamped": rs.iter().map(|r| r.clamped).sum::<usize>(),
                "over_cap": rs.iter().map(|r| r.over_cap).sum::<usize>(),
                "cap_mm": rs.iter().map(|r| r.cap_mm).fold(0.0, f64::max),
                "link_events": rs.iter().filter_map(|r| r.link_events.as_ref()).fold(BTreeMap::<String, usize>::new(), |mut m, e| {
                    for (k, v) in e {
                        *m.entry(k.clone()).or_default() += v;
                    }
                    m
                }),
            }));
        }
    }
    let report = json!({ "scenarios": names, "seeds": a.seeds, "rows": rows, "runs": runs });
    crate::track::write_run_file(&a.out.join("faults.json"), serde_json::to_string_pretty(&report)?)?;
    if a.json {
        println!("{}", json!({ "scenarios": names, "seeds": a.seeds, "rows": rows }));
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{} x {} seeds per loop fault (seed 0 per link fault); offsets in mm, first image excluded; moves capped at {} mm \
         per frame, link corrections at {:.2} mm per controller cycle (move mm: the largest asked, or sent per cycle)\n",
        names.join(", "),
        a.seeds,
        safety.max_move_per_frame_mm,
        safety.max_speed_mm_s * cfg.robot.cycle_s
    );
    println!(
        "{:<33} {:<9} {:>6} {:>6} {:>6} {:>7} {:>6} {:>7}  {:<17} stops",
        "fault", "tracker", "images", "mean", "max", "end mm", "faults", "move mm", "caps"
    );
    for r in &rows {
        let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        let injected: usize =
            r["injected"].as_object().map_or(0, |o| o.values().filter_map(|v| v.as_u64()).sum::<u64>() as usize);
        let stops: Vec<String> =
            r["stops"].as_object().map(|o| o.iter().map(|(k, v)| format!("{k} {v}")).collect()).unwrap_or_default();
        println!(
            "{:<33} {:<9} {:>6.1} {:>6.2} {:>6.2} {:>7.1} {:>6} {:>7.2}  {:<17} {}",
            r["case"].as_str().unwrap_or(""),
            r["tracker"].as_str().unwrap_or(""),
            f("images"),
            f("mean_offset_mm"),
            f("max_offset_mm"),
            f("end_error_mm"),
            injected,
            f("largest_move_mm"),
            if r["clamped"].as_u64().unwrap_or(0) > 0 {
                format!("{} moves capped", r["clamped"])
            } else {
                String::new()
            },
            stops.join(", ")
        );
    }
    println!("\nwrote {}/faults.json (every run, its faults and its stop)", a.out.display());
    Ok(ExitCode::SUCCESS)
}
