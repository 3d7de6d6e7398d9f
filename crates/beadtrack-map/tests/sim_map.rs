//! The mosaic of simulated frames along a bead against the simulator's own
//! plate: a frame rendered at a pose between the placed ones lines up with
//! the mosaic where it was taken, and the bead's true axis runs along the
//! mosaic's warm ridge.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use beadtrack_core::{AnyFrame, Pose};
use beadtrack_map::{Mosaic, MosaicConfig, PlacedFrame};
use beadtrack_sim::Simulator;
use beadtrack_track::Calibration;

fn along_bead(name: &str, step_mm: f64) -> (Simulator, Vec<(AnyFrame, Pose)>) {
    let mut sim = Simulator::new(beadtrack_sim::library::get(name).unwrap());
    let path = sim.paths()[0].clone();
    let theta = sim.start_pose(0).theta_deg;
    let n = (path.length_mm() / step_mm) as usize;
    let frames = (0..=n)
        .map(|k| {
            let p = path.point_at(k as f64 * step_mm);
            let pose = Pose::new(p[0], p[1], theta);
            (AnyFrame::U16(sim.render(pose, 0, k as u64)), pose)
        })
        .collect();
    (sim, frames)
}

#[test]
fn a_frame_between_the_placed_ones_lines_up_with_the_mosaic() {
    let (mut sim, frames) = along_bead("seq1a", 8.0);
    let cal = Calibration::with_scale(sim.scenario().camera.mm_per_px);
    let placed: Vec<PlacedFrame> = frames.iter().map(|(frame, pose)| PlacedFrame { frame, pose: *pose }).collect();
    let m = Mosaic::build(&placed, &cal, &MosaicConfig::default()).unwrap();
    // A pose between frames 10 and 11, rendered with another noise seed.
    let (a, b) = (frames[10].1, frames[11].1);
    let mid = Pose::new((a.x_mm + b.x_mm) / 2.0 + 0.37, (a.y_mm + b.y_mm) / 2.0 - 0.21, a.theta_deg);
    let check = sim.render(mid, 7, 999);
    let (w, h) = (check.width(), check.height());
    let at = |u: usize, v: usize| {
        let d = cal.image_to_workobject(
            u as f64 - (w as f64 - 1.0) / 2.0,
            v as f64 - (h as f64 - 1.0) / 2.0,
            mid.theta_deg,
        );
        [mid.x_mm + d[0], mid.y_mm + d[1]]
    };
    // The lamp rides with the camera, so levels differ between frames; the
    // gradients (over 2 px) do not. The mismatch of gradients against a
    // shift of the mosaic: least where the frame was placed.
    let mismatch = |sx: f64, sy: f64| {
        let (mut sum, mut n) = (0.0, 0usize);
        for v in (10..h - 10).step_by(2) {
            for u in (10..w - 10).step_by(2) {
                let (p, px, py) = (at(u, v), at(u + 2, v), at(u, v + 2));
                let sh = |q: [f64; 2]| m.sample([q[0] + sx, q[1] + sy]);
                let f = |uu: usize, vv: usize| f64::from(check.get(uu, vv).unwrap());
                if let (Some(c), Some(x), Some(y)) = (sh(p), sh(px), sh(py)) {
                    sum += ((x - c) - (f(u + 2, v) - f(u, v))).abs() + ((y - c) - (f(u, v + 2) - f(u, v))).abs();
                    n += 1;
                }
            }
        }
        assert!(n > 3000, "{n} samples");
        sum / n as f64
    };
    let mut best = (f64::INFINITY, 0.0, 0.0);
    for i in -4..=4 {
        for j in -4..=4 {
            let (sx, sy) = (0.25 * i as f64, 0.25 * j as f64);
            let e = mismatch(sx, sy);
            if e < best.0 {
                best = (e, sx, sy);
            }
        }
    }
    eprintln!(
        "gradient mismatch {:.1} at no shift, {:.1} at 0.5 mm; least at ({}, {}) mm",
        mismatch(0.0, 0.0),
        mismatch(0.5, 0.0),
        best.1,
        best.2
    );
    assert!(best.1 == 0.0 && best.2 == 0.0, "the mosaic lines up best {} mm, {} mm off", best.1, best.2);
}

#[test]
fn the_true_axis_runs_along_the_mosaics_warm_ridge() {
    let (sim, frames) = along_bead("seq2a", 8.0);
    let cal = Calibration::with_scale(sim.scenario().camera.mm_per_px);
    let placed: Vec<PlacedFrame> = frames.iter().map(|(frame, pose)| PlacedFrame { frame, pose: *pose }).collect();
    let m = Mosaic::build(&placed, &cal, &MosaicConfig::default()).unwrap();
    let path = &sim.paths()[0];
    let (mut ridge, mut n) = (0, 0);
    let mut s = 5.0;
    while s < path.length_mm() - 5.0 {
        let (p, q) = (path.point_at(s - 0.5), path.point_at(s + 0.5));
        let c = path.point_at(s);
        let (tx, ty) = (q[0] - p[0], q[1] - p[1]);
        let len = tx.hypot(ty);
        let nrm = [-ty / len, tx / len];
        let off = |d: f64| m.sample([c[0] + d * nrm[0], c[1] + d * nrm[1]]);
        if let (Some(on), Some(l), Some(r)) = (off(0.0), off(-4.0), off(4.0)) {
            n += 1;
            ridge += usize::from(on > l && on > r);
        }
        s += 1.0;
    }
    eprintln!("on the ridge at {ridge} of {n} points");
    assert!(n > 100 && ridge as f64 >= 0.95 * n as f64, "{ridge} of {n}");
}

/// Poses logged with an error (a robot's reported pose is not where the
/// camera was, and frame and pose are matched by arrival time): registration
/// puts the frames back, to within a fraction of a pixel, and no frame
/// further than the bound.
#[test]
fn registration_undoes_pose_errors_within_its_bound() {
    let (sim, frames) = along_bead("seq1a", 6.0);
    let cal = Calibration::with_scale(sim.scenario().camera.mm_per_px);
    // A known error per frame, up to ±0.35 mm on each axis, drawn from a fixed sequence.
    let err: Vec<[f64; 2]> = (0..frames.len())
        .map(|k| {
            let a = (k as f64 * 2.399_963).sin();
            let b = (k as f64 * 1.618_034 + 0.5).cos();
            [0.35 * a, 0.35 * b]
        })
        .collect();
    let placed: Vec<PlacedFrame> = frames
        .iter()
        .zip(&err)
        .map(|((frame, pose), e)| PlacedFrame {
            frame,
            pose: Pose::new(pose.x_mm + e[0], pose.y_mm + e[1], pose.theta_deg),
        })
        .collect();
    let rms = |m: &Mosaic| {
        // The placed pose against the true one; the map as a whole may sit
        // off by the mean error (nothing in the frames tells where the
        // plate is), so that is taken out.
        let resid: Vec<[f64; 2]> =
            err.iter().zip(&m.placement).map(|(e, p)| [e[0] + p.correction_mm[0], e[1] + p.correction_mm[1]]).collect();
        let n = resid.len() as f64;
        let mean = [resid.iter().map(|r| r[0]).sum::<f64>() / n, resid.iter().map(|r| r[1]).sum::<f64>() / n];
        (resid.iter().map(|r| (r[0] - mean[0]).powi(2) + (r[1] - mean[1]).powi(2)).sum::<f64>() / n).sqrt()
    };
    let off = Mosaic::build(&placed, &cal, &MosaicConfig { register: false, ..Default::default() }).unwrap();
    let on = Mosaic::build(&placed, &cal, &MosaicConfig::default()).unwrap();
    let registered = on.placement.iter().filter(|p| p.registered).count();
    eprintln!(
        "placement error {:.3} mm RMS unregistered, {:.3} mm registered ({registered} of {} frames)",
        rms(&off),
        rms(&on),
        frames.len()
    );
    assert!(rms(&off) > 0.3, "{}", rms(&off));
    // Sub-pixel: the camera's pixel is 0.1 mm.
    assert!(rms(&on) < 0.1, "{}", rms(&on));
    assert!(registered + 1 >= frames.len() * 9 / 10, "{registered}");
    // A bound of 0.3 mm: no frame moves further, whatever the match says.
    let tight = Mosaic::build(&placed, &cal, &MosaicConfig { max_shift_mm: 0.3, ..Default::default() }).unwrap();
    let mean_c =
        |m: &Mosaic, a: usize| m.placement.iter().map(|p| p.correction_mm[a]).sum::<f64>() / m.placement.len() as f64;
    let worst = tight
        .placement
        .iter()
        .map(|p| (p.correction_mm[0] - mean_c(&tight, 0)).hypot(p.correction_mm[1] - mean_c(&tight, 1)))
        .fold(0.0, f64::max);
    assert!(worst <= 0.6 + 1e-9, "a frame moved {worst} mm under a 0.3 mm bound");
}
