//! The simulated robot: carries the camera over the plate, executes relative
//! moves in the workobject frame with Gaussian error and a lag of k frames,
//! and refuses moves that leave the working area. It implements
//! [`RobotLink`], the trait the real robot links implement.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use beadtrack_core::{Move, Pose, RobotError, RobotLink};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

use crate::scenario::{RobotSim, Scenario};

/// A simulated robot.
#[derive(Debug, Clone)]
pub struct SimRobot {
    pose: Pose,
    /// Where the camera will be once every queued move is done (no error).
    commanded: Pose,
    queue: VecDeque<(u64, Move)>,
    frame: u64,
    cfg: RobotSim,
    area: [f64; 4],
    rng: SmallRng,
    report_rng: SmallRng,
    report_error: ReportError,
}

/// The error of the pose the robot last reported (`robot.report_error_mm`),
/// shared with whoever renders the frame at the true pose.
#[derive(Debug, Clone, Default)]
pub struct ReportError(Arc<[AtomicU64; 2]>);

impl ReportError {
    /// The last error, mm (x, y): the reported pose less the true one.
    pub fn get(&self) -> [f64; 2] {
        [f64::from_bits(self.0[0].load(Ordering::Relaxed)), f64::from_bits(self.0[1].load(Ordering::Relaxed))]
    }

    fn set(&self, e: [f64; 2]) {
        self.0[0].store(e[0].to_bits(), Ordering::Relaxed);
        self.0[1].store(e[1].to_bits(), Ordering::Relaxed);
    }
}

impl SimRobot {
    /// A robot at `start` over the scenario's plate; `seed` draws the errors.
    pub fn new(sc: &Scenario, start: Pose, seed: u64) -> SimRobot {
        let m = sc.robot.margin_mm;
        SimRobot {
            pose: start,
            commanded: start,
            queue: VecDeque::new(),
            frame: 0,
            cfg: sc.robot.clone(),
            area: [-m, sc.plate.width_mm + m, -m, sc.plate.height_mm + m],
            rng: SmallRng::seed_from_u64(seed ^ 0x0b07_0000),
            report_rng: SmallRng::seed_from_u64(seed ^ 0x7e90_0000),
            report_error: ReportError::default(),
        }
    }

    /// The error of the last reported pose, as it changes.
    pub fn report_error(&self) -> ReportError {
        self.report_error.clone()
    }

    /// The true pose now, without advancing a frame.
    pub fn true_pose(&self) -> Pose {
        self.pose
    }

    /// Frames seen so far.
    pub fn frames(&self) -> u64 {
        self.frame
    }

    /// The working area `[x_min, x_max, y_min, y_max]` (mm).
    pub fn work_area(&self) -> [f64; 4] {
        self.area
    }
}

impl RobotLink for SimRobot {
    /// Advances one frame: moves whose lag has passed are carried out first.
    fn current_pose(&mut self) -> Result<Pose, RobotError> {
        self.frame += 1;
        while let Some(&(due, m)) = self.queue.front() {
            if due > self.frame {
                break;
            }
            self.queue.pop_front();
            self.pose = self.pose.moved(m);
        }
        let s = self.cfg.report_error_mm;
        if s > 0.0 {
            let e = [
                s * self.report_rng.sample::<f64, _>(StandardNormal),
                s * self.report_rng.sample::<f64, _>(StandardNormal),
            ];
            self.report_error.set(e);
            return Ok(Pose::new(self.pose.x_mm + e[0], self.pose.y_mm + e[1], self.pose.theta_deg));
        }
        Ok(self.pose)
    }

    fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
        if !m.is_finite() {
            return Err(RobotError::NonFinite(m));
        }
        let target = self.commanded.moved(m);
        let [x0, x1, y0, y1] = self.area;
        if !(x0..=x1).contains(&target.x_mm) || !(y0..=y1).contains(&target.y_mm) {
            return Err(RobotError::OutsideWorkArea { target, area: self.area });
        }
        self.commanded = target;
        let n = |rng: &mut SmallRng| rng.sample::<f64, _>(StandardNormal);
        let executed = Move::new(
            m.dx_mm + self.cfg.error_mm * n(&mut self.rng),
            m.dy_mm + self.cfg.error_mm * n(&mut self.rng),
            m.dtheta_deg + self.cfg.error_deg * n(&mut self.rng),
        );
        self.queue.push_back((self.frame + 1 + self.cfg.lag_frames as u64, executed));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::library;

    #[test]
    fn moves_land_after_the_lag_and_outside_moves_are_refused() {
        let mut sc = library::get("seq1a").unwrap();
        sc.robot.lag_frames = 2;
        sc.robot.error_mm = 0.0;
        let start = Pose::new(50.0, 50.0, 0.0);
        let mut r = SimRobot::new(&sc, start, 1);
        assert_eq!(r.current_pose().unwrap(), start);
        r.send_move(Move::new(1.0, 0.0, 0.0)).unwrap();
        assert_eq!(r.current_pose().unwrap(), start, "lag 1");
        assert_eq!(r.current_pose().unwrap(), start, "lag 2");
        assert_eq!(r.current_pose().unwrap().x_mm, 51.0);
        let e = r.send_move(Move::new(1000.0, 0.0, 0.0)).unwrap_err();
        assert!(e.to_string().contains("working area"), "{e}");
        assert!(r.send_move(Move::new(f64::NAN, 0.0, 0.0)).is_err());
    }

    #[test]
    fn execution_error_has_the_configured_spread() {
        let mut sc = library::get("seq1a").unwrap();
        sc.robot.error_mm = 0.5;
        let mut r = SimRobot::new(&sc, Pose::new(100.0, 50.0, 0.0), 7);
        let mut errs = Vec::new();
        for _ in 0..2000 {
            let before = r.current_pose().unwrap();
            r.send_move(Move::new(0.0, 0.0, 0.0)).unwrap();
            let after = r.current_pose().unwrap();
            errs.push(after.x_mm - before.x_mm);
        }
        let sd = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        assert!((sd - 0.5).abs() < 0.05, "σ = {sd}");
    }
}
