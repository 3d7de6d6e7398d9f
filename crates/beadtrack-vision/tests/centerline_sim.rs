//! The centreline estimator on simulated frames of a curved, spattered bead.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use beadtrack_core::{AnyFrame, Pose};
use beadtrack_sim::{Simulator, library};
use beadtrack_vision::centerline::{CenterlineScratch, centerline};
use beadtrack_vision::{DetectConfig, Detector};

#[test]
fn centreline_samples_lie_on_the_true_curved_axis() {
    let mut sim = Simulator::new(library::get("seq2b").unwrap());
    let mut cfg = DetectConfig::default();
    cfg.crop.x0 = 0.2;
    cfg.crop.x1 = 0.97;
    cfg.crop.y0 = 0.03;
    cfg.crop.y1 = 0.97;
    let mut det = Detector::new(cfg).unwrap();
    let m = sim.scenario().camera.mm_per_px;
    let path = sim.paths()[0].clone();
    let mut hull_worst = Vec::new();
    let mut centre_worst = Vec::new();
    // Poses on the bead at every 10 mm, bends included.
    for k in 2..25 {
        let p = path.point_at(10.0 * k as f64);
        let pose = Pose::new(p[0], p[1], 0.0);
        let frame = AnyFrame::U16(sim.render(pose, 0, k));
        let d = det.detect_with_stages(&frame).unwrap();
        let mask = &det.stage_images().morph;
        let c = centerline(mask, 4.0, 2.0, 3.0, &mut CenterlineScratch::default());
        assert!(c.samples.len() > 10, "pose {k}: {} samples", c.samples.len());
        let to_plate = |x: f64, y: f64| {
            let (u, v) = (x + d.roi.x as f64 - 159.5, y + d.roi.y as f64 - 127.5);
            [pose.x_mm + u * m, pose.y_mm + v * m]
        };
        let mut errs: Vec<f64> =
            c.samples.iter().map(|s| path.nearest(to_plate(s.point.x, s.point.y)).distance_mm).collect();
        errs.sort_by(f64::total_cmp);
        centre_worst.push(errs[errs.len() / 2]);
        // The thesis's target, the middle of side 1-2, for comparison.
        if let Some(r) = d.rect {
            let t = r.mid_12();
            hull_worst.push(path.nearest(to_plate(t.x, t.y)).distance_mm);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (c, h) = (mean(&centre_worst), mean(&hull_worst));
    eprintln!("median centreline error {c:.3} mm; thesis target error {h:.3} mm");
    assert!(c < 0.25, "the centreline stays on the axis: {c:.3} mm");
    assert!(c < h, "and closer than the thesis's rectangle target ({h:.3} mm)");
}
