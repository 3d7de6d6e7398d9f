//! Per-stage cost of detection on the bench frames, for profiling (`perf`,
//! or callgrind with `--toggle-collect=*measured_frame*`) without building
//! the CLI. The committed instruction-count check is
//! `scripts/callgrind_check.sh`, on `beadtrack bench --callgrind-case`.
//!
//! `cargo run --release -p beadtrack-vision --example frame_cost -- [general|straight] [WxH] [frames]`
#![allow(missing_docs)]
use std::time::Instant;

use beadtrack_core::{AnyFrame, BeadDetection, DetectionMode};
use beadtrack_vision::{DetectConfig, Detector};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mode = match args.first().map(String::as_str) {
        Some("straight") => DetectionMode::Straight,
        _ => DetectionMode::General,
    };
    let (w, h) = args
        .get(1)
        .and_then(|s| s.split_once('x'))
        .map(|(w, h)| (w.parse().expect("width"), h.parse().expect("height")))
        .unwrap_or((320usize, 256usize));
    let n: usize = args.get(2).map(|s| s.parse().expect("frames")).unwrap_or(2000);
    let mut cfg = DetectConfig::from_toml(include_str!("../../../configs/opencv-bench.toml")).expect("bench config");
    cfg.mode = mode;
    let mut det = Detector::new(cfg).expect("detector");
    let frames: Vec<AnyFrame> = (0..8).map(|i| AnyFrame::U16(beadtrack_sim::synthetic::bench_frame(w, h, i))).collect();
    let mut out: BeadDetection = det.detect(&frames[0]).expect("detect");
    det.set_timing(true);
    let mut sums = [0.0f64; 11];
    let mut totals = Vec::with_capacity(n);
    for i in 0..n {
        let t = Instant::now();
        measured_frame(&mut det, &frames[i % frames.len()], &mut out);
        totals.push(t.elapsed().as_secs_f64() * 1e3);
        for (s, (_, t)) in sums.iter_mut().zip(det.stage_times().named()) {
            *s += t * 1e3;
        }
    }
    totals.sort_by(f64::total_cmp);
    let names = det.stage_times().named();
    for (s, (name, _)) in sums.iter().zip(names) {
        println!("{name:<8} {:8.4} ms (mean)", s / n as f64);
    }
    println!("median total {:.4} ms, min {:.4} ms, found {}", totals[n / 2], totals[0], out.found);
}

/// One detection; callgrind collects only inside this function
/// (`--toggle-collect=*measured_frame*`).
#[inline(never)]
fn measured_frame(det: &mut Detector, frame: &AnyFrame, out: &mut BeadDetection) {
    det.detect_into(frame, out).expect("detect");
}
