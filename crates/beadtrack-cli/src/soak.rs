//! `beadtrack soak` (issue #10): long runs kept out of the test suite. `loop`
//! runs the closed loop on the simulated plates for N frames (run after run,
//! every built-in scenario, both trackers), keeping nothing, and samples the
//! resident memory; `link` runs a robot link against its emulator for N
//! controller cycles and counts late and missing replies.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::{Args, Subcommand};
use serde_json::{Value, json};

use crate::track::{JobConfig, TrackerArg, build_job, run_job_each};

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack soak loop --frames 100000       closed-loop frames, memory sampled (4 minutes here)
  beadtrack soak link --cycles 100000       EGM link against its emulator, 4 ms cycles (7 minutes)
  beadtrack soak link --protocol rsi --cycles 25000 --json

Prints a summary (JSON with --json): frames or cycles, time per frame, the
resident memory at the start, its largest and its last sample, and for the
link the late and missing replies with the reply latency.")]
pub struct SoakArgs {
    #[command(subcommand)]
    what: Soak,
    /// Print the summary as one JSON object.
    #[arg(long, global = true)]
    json: bool,
}

#[derive(Debug, Subcommand)]
enum Soak {
    /// The closed loop on the simulated plates, run after run, keeping nothing.
    Loop {
        /// Frames in all.
        #[arg(long, default_value_t = 100_000)]
        frames: u64,
    },
    /// A robot link against its emulator on loopback.
    Link {
        /// Controller cycles (4 ms each).
        #[arg(long, default_value_t = 100_000)]
        cycles: u64,
        /// `egm` or `rsi`.
        #[arg(long, default_value = "egm")]
        protocol: String,
    },
}

/// Resident memory of this process, kB (Linux; 0 elsewhere).
pub(crate) fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmRSS:")).and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

/// Runs `beadtrack soak`.
pub fn run(a: SoakArgs) -> Result<ExitCode> {
    let summary = match a.what {
        Soak::Loop { frames } => soak_loop(frames, a.json)?,
        Soak::Link { cycles, protocol } => {
            if !matches!(protocol.as_str(), "egm" | "rsi") {
                bail!("--protocol {protocol}: egm or rsi");
            }
            if cycles == 0 {
                bail!("--cycles must be at least 1");
            }
            let rss_start = rss_kb();
            let started = Instant::now();
            let mut v = crate::bench::time_link(&protocol, cycles)?;
            v["seconds"] = json!(started.elapsed().as_secs_f64());
            v["rss_start_kb"] = json!(rss_start);
            v["rss_end_kb"] = json!(rss_kb());
            v
        }
    };
    if a.json {
        println!("{summary}");
    } else {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(ExitCode::SUCCESS)
}

fn soak_loop(frames: u64, quiet: bool) -> Result<Value> {
    if frames == 0 {
        bail!("--frames must be at least 1");
    }
    let cfg = JobConfig::load(None)?;
    let scenarios = beadtrack_sim::library::all()?;
    let cancel = AtomicBool::new(false);
    // Every per-frame time, in memory written before the first sample (pages
    // only reserved would be counted as they fill: 4 bytes a frame).
    let mut times_ms: Vec<f32> = vec![f32::NAN; frames as usize];
    let mut stops: BTreeMap<String, u64> = BTreeMap::new();
    let mut samples: Vec<(u64, u64)> = Vec::with_capacity(1024);
    let bar = crate::progress(Some(frames), "{bar:40} {pos}/{len} frames  {elapsed_precise}  {msg}", quiet);
    let started = Instant::now();
    let (mut done, mut runs, mut worst_offset_mm) = (0u64, 0u64, 0f64);
    let every = (frames / 100).max(1);
    samples.push((0, rss_kb()));
    while done < frames {
        let sc = &scenarios[runs as usize % scenarios.len()];
        let kind =
            if (runs / scenarios.len() as u64).is_multiple_of(2) { TrackerArg::Beadtrack } else { TrackerArg::Thesis };
        let seed = runs / (2 * scenarios.len() as u64);
        let mut job = build_job(sc.clone(), &cfg, seed, kind)?;
        let mut last = Instant::now();
        let outcome = run_job_each(&mut job, &cancel, |_, _, truth| {
            let now = Instant::now();
            if let Some(t) = times_ms.get_mut(done as usize) {
                *t = (now - last).as_secs_f64() as f32 * 1e3;
            }
            last = now;
            done += 1;
            if done == frames {
                cancel.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            if kind == TrackerArg::Beadtrack {
                worst_offset_mm = worst_offset_mm.max(truth.offset_mm);
            }
            if done % every == 0 {
                samples.push((done, rss_kb()));
                bar.set_position(done);
                bar.set_message(format!("{} MB", samples.last().map_or(0, |s| s.1) / 1024));
            }
            Ok(())
        });
        *stops.entry(format!("{:?} {}", kind, outcome.stop.name()).to_lowercase()).or_default() += 1;
        runs += 1;
    }
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let mut sorted: Vec<f32> = times_ms.iter().copied().filter(|t| !t.is_nan()).collect();
    sorted.sort_unstable_by(f32::total_cmp);
    let q = |p: f64| sorted.get(((sorted.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f32::NAN);
    // Memory after the first tenth (allocators and caches warm) against the end.
    let warm = samples.iter().find(|s| s.0 >= frames / 10).map_or(0, |s| s.1);
    Ok(json!({
        "what": "closed loop on the simulated plates, run after run (every built-in scenario, both trackers), nothing kept",
        "frames": done,
        "runs": runs,
        "seconds": secs,
        "frame_ms": { "p50": q(0.5), "p99": q(0.99), "max": q(1.0), "mean": secs * 1e3 / done as f64 },
        "stops": stops,
        "rss_kb": { "start": samples[0].1, "after_10_percent": warm, "max": samples.iter().map(|s| s.1).max(), "end": samples.last().map(|s| s.1) },
        "rss_growth_after_10_percent_kb": samples.last().map_or(0, |s| s.1) as i64 - warm as i64,
        "rss_samples": samples,
        "worst_beadtrack_offset_mm": worst_offset_mm,
    }))
}
