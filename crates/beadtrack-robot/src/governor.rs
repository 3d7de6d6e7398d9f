//! Safety limits and the control law, applied on every controller cycle
//! between the tracker's newest command and the correction sent (issue #7).
//! The tracker writes one command per frame; the link answers every 4 ms.
//! The governor turns the first into the second: a P/PI/PID law per axis
//! with anti-windup (conditional integration) and a speed limit, optional
//! feed-forward of the bead's direction, NaN rejection, a cap on the path
//! correction, a leash on pose targets, and a watchdog that holds when
//! commands stop coming. The thesis discusses PID control in section 1.3.

use std::time::{Duration, Instant};

use beadtrack_core::Pose;
use serde::{Deserialize, Serialize};

use crate::link::{Command, LinkEvent};

/// Safety limits; every one is enforced on every cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Safety {
    /// Longest move the tracker may ask for in one frame, mm; longer ones are shortened.
    pub max_move_per_frame_mm: f64,
    /// Fastest correction, mm/s: the clamp per cycle is this times the cycle time.
    pub max_speed_mm_s: f64,
    /// Fastest turn about the optical axis, degrees/s.
    pub max_turn_deg_s: f64,
    /// Largest total path correction (path-correction mode), mm. ABB's seam-tracking guidance is 5 mm.
    pub max_path_correction_mm: f64,
    /// Largest distance of a pose target from the start pose (pose guidance), mm.
    pub max_distance_from_start_mm: f64,
    /// Cycles without a fresh command before the link holds.
    pub watchdog_cycles: u32,
    /// Seconds without a controller packet before the link counts as lost.
    pub link_lost_s: f64,
}

impl Default for Safety {
    fn default() -> Self {
        Safety {
            max_move_per_frame_mm: 10.0,
            max_speed_mm_s: 50.0,
            max_turn_deg_s: 45.0,
            max_path_correction_mm: 5.0,
            max_distance_from_start_mm: 1000.0,
            watchdog_cycles: 250,
            link_lost_s: 1.0,
        }
    }
}

impl Safety {
    /// `m` within the per-frame limits: shortened along its direction to
    /// `max_move_per_frame_mm`, its turn cut to `max_turn_deg_s`; each cut is an event.
    pub fn limit_move(&self, mut m: beadtrack_core::Move, events: &mut Vec<LinkEvent>) -> beadtrack_core::Move {
        let len = m.dx_mm.hypot(m.dy_mm);
        let cap = self.max_move_per_frame_mm;
        if len > cap {
            events.push(LinkEvent::clamped(format!("move of {len:.2} mm shortened to the {cap} mm per-frame limit")));
            m.dx_mm *= cap / len;
            m.dy_mm *= cap / len;
        }
        let turn = self.max_turn_deg_s;
        if m.dtheta_deg.abs() > turn {
            events.push(LinkEvent::clamped(format!("turn of {:.1} deg limited to {turn} deg per frame", m.dtheta_deg)));
            m.dtheta_deg = m.dtheta_deg.clamp(-turn, turn);
        }
        m
    }
}

/// The control law, per axis: velocity = kp e + ki ∫e + kd de/dt (+ feed-forward).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Control {
    /// Proportional gain, 1/s: the correction closes 1/kp seconds' worth of error per second.
    pub kp_per_s: f64,
    /// Integral gain, 1/s².
    pub ki_per_s2: f64,
    /// Derivative gain, dimensionless.
    pub kd: f64,
    /// Feed the bead's direction forward (path-correction mode): the lateral drift the
    /// bead's angle to the programmed path will cause, at the path speed.
    pub feed_forward: bool,
    /// Programmed path speed used by the feed-forward, mm/s.
    pub path_speed_mm_s: f64,
}

impl Default for Control {
    fn default() -> Self {
        Control { kp_per_s: 25.0, ki_per_s2: 0.0, kd: 0.0, feed_forward: false, path_speed_mm_s: 20.0 }
    }
}

/// One axis of the control law with conditional-integration anti-windup.
#[derive(Debug, Clone, Default)]
struct Pid {
    integral: f64,
    prev_error: Option<f64>,
}

impl Pid {
    /// The velocity for error `e`, before the speed clamp is applied by the caller.
    fn raw(&self, c: &Control, e: f64, dt_s: f64) -> f64 {
        let d = self.prev_error.map_or(0.0, |p| (e - p) / dt_s);
        c.kp_per_s * e + c.ki_per_s2 * (self.integral + e * dt_s) + c.kd * d
    }

    /// Commits the step: integrates only when the output was not clamped, or when
    /// integrating pulls it back from the clamp (anti-windup).
    fn commit(&mut self, e: f64, dt_s: f64, clamped: bool) {
        if !clamped || self.integral.signum() != e.signum() {
            self.integral += e * dt_s;
        }
        self.prev_error = Some(e);
    }

    fn reset(&mut self) {
        *self = Pid::default();
    }
}

/// What the link sends this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Output {
    /// Pose guidance: the camera's target pose in the workobject frame.
    Pose(Pose),
    /// Path correction: the lateral offset from the programmed path, mm (+ to the path's left).
    Lateral(f64),
}

/// Per-cycle state between the tracker's commands and the controller.
#[derive(Debug, Clone)]
pub struct Governor {
    safety: Safety,
    control: Control,
    out: Output,
    start: Pose,
    pid: [Pid; 3],
    last_command: Option<u64>,
    fresh_at: Option<Instant>,
    holding: bool,
    capped: bool,
}

fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

impl Governor {
    /// A governor starting from `out`; `start` is the robot's first pose (the leash's centre).
    pub fn new(safety: Safety, control: Control, out: Output, start: Pose) -> Governor {
        Governor {
            safety,
            control,
            out,
            start,
            pid: Default::default(),
            last_command: None,
            fresh_at: None,
            holding: false,
            capped: false,
        }
    }

    /// The correction last sent.
    pub fn output(&self) -> Output {
        self.out
    }

    /// Whether the watchdog holds.
    pub fn holding(&self) -> bool {
        self.holding
    }

    /// One controller cycle of `dt_s` seconds at `now`, given the newest command.
    /// `dt_s` is capped at the nominal cycle `cycle_s`, so that a late or lost
    /// packet never lets one step exceed the per-cycle clamp.
    pub fn cycle(
        &mut self,
        command: Option<&Command>,
        now: Instant,
        dt_s: f64,
        cycle_s: f64,
        events: &mut Vec<LinkEvent>,
    ) -> Output {
        let dt_s = dt_s.clamp(1e-4, cycle_s.max(1e-4));
        if let Some(c) = command {
            if self.last_command != Some(c.seq) {
                self.last_command = Some(c.seq);
                if !c.is_finite() {
                    events.push(LinkEvent::rejected(format!("command {} has a NaN or infinite value; holding", c.seq)));
                }
            }
            // `at` is the command's last refresh: the tracker writes it, and refreshes it
            // while it waits for the robot.
            if c.is_finite() {
                self.fresh_at = Some(c.at);
            }
        }
        let usable = command.filter(|c| c.is_finite() && !c.hold);
        let watchdog = Duration::from_secs_f64(cycle_s * f64::from(self.safety.watchdog_cycles));
        let stale = self.fresh_at.is_none_or(|t| now.saturating_duration_since(t) > watchdog);
        let hold = usable.is_none() || stale;
        if hold != self.holding {
            self.holding = hold;
            if hold && self.fresh_at.is_some() {
                let why = if command.is_some_and(|c| c.hold) {
                    "the tracker asked to hold".to_string()
                } else if command.is_some_and(|c| !c.is_finite()) {
                    "a non-finite command".to_string()
                } else {
                    format!("no fresh command for {} cycles", self.safety.watchdog_cycles)
                };
                events.push(LinkEvent::watchdog(format!("{why}: holding the correction")));
            } else if !hold {
                events.push(LinkEvent::watchdog("fresh commands again: correcting".into()));
            }
        }
        if hold {
            for p in &mut self.pid {
                p.reset();
            }
            return self.out;
        }
        let Some(c) = usable else { return self.out };
        let before = self.out;
        match self.out {
            Output::Pose(now_pose) => {
                let mut target = c.target;
                let (dx, dy) = (target.x_mm - self.start.x_mm, target.y_mm - self.start.y_mm);
                let far = dx.hypot(dy);
                if far > self.safety.max_distance_from_start_mm {
                    let k = self.safety.max_distance_from_start_mm / far;
                    target.x_mm = self.start.x_mm + dx * k;
                    target.y_mm = self.start.y_mm + dy * k;
                    self.note_cap(events, format!("target {far:.1} mm from the start: held on the leash"));
                }
                let e = [
                    target.x_mm - now_pose.x_mm,
                    target.y_mm - now_pose.y_mm,
                    wrap_deg(target.theta_deg - now_pose.theta_deg),
                ];
                let raw: Vec<f64> = (0..3).map(|i| self.pid[i].raw(&self.control, e[i], dt_s)).collect();
                let speed = raw[0].hypot(raw[1]);
                let k = if speed > self.safety.max_speed_mm_s { self.safety.max_speed_mm_s / speed } else { 1.0 };
                let turn = raw[2].clamp(-self.safety.max_turn_deg_s, self.safety.max_turn_deg_s);
                let v = [raw[0] * k, raw[1] * k, turn];
                let clamped = [k < 1.0, k < 1.0, turn != raw[2]];
                for i in 0..3 {
                    self.pid[i].commit(e[i], dt_s, clamped[i]);
                }
                // Never step past the target.
                let step = |v: f64, e: f64| if (v * dt_s).abs() > e.abs() { e } else { v * dt_s };
                self.out = Output::Pose(Pose::new(
                    now_pose.x_mm + step(v[0], e[0]),
                    now_pose.y_mm + step(v[1], e[1]),
                    now_pose.theta_deg + step(v[2], e[2]),
                ));
            }
            Output::Lateral(now_mm) => {
                let cap = self.safety.max_path_correction_mm;
                let mut want = c.lateral_mm;
                if want.abs() > cap {
                    self.note_cap(events, format!("path correction {want:.2} mm beyond the {cap} mm cap: capped"));
                    want = want.clamp(-cap, cap);
                }
                let e = want - now_mm;
                let ff = match (self.control.feed_forward, c.bead_angle_deg) {
                    (true, Some(a)) => self.control.path_speed_mm_s * a.to_radians().sin(),
                    _ => 0.0,
                };
                let raw = self.pid[1].raw(&self.control, e, dt_s) + ff;
                let v = raw.clamp(-self.safety.max_speed_mm_s, self.safety.max_speed_mm_s);
                self.pid[1].commit(e, dt_s, v != raw);
                let next = if ff == 0.0 && (v * dt_s).abs() > e.abs() { want } else { now_mm + v * dt_s };
                self.out = Output::Lateral(next.clamp(-cap, cap));
            }
        }
        let finite = match self.out {
            Output::Pose(p) => p.is_finite(),
            Output::Lateral(l) => l.is_finite(),
        };
        if !finite {
            // Cannot happen with validated limits and finite commands; never send it.
            events.push(LinkEvent::rejected("the control law produced a non-finite correction: held".into()));
            self.out = before;
        }
        self.out
    }

    fn note_cap(&mut self, events: &mut Vec<LinkEvent>, message: String) {
        if !self.capped {
            self.capped = true;
            events.push(LinkEvent::capped(message));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn command(seq: u64, at: Instant, target: Pose, lateral_mm: f64, bead_angle_deg: Option<f64>) -> Command {
        Command { seq, at, target, lateral_mm, bead_angle_deg, hold: false }
    }

    const DT: f64 = 0.004;

    proptest! {
        /// Whatever the commands (NaN, huge, jumping), every cycle's output is
        /// finite, moves at most the per-cycle clamp, and stays within the caps.
        #[test]
        fn outputs_stay_finite_and_within_every_cap(
            targets in proptest::collection::vec((-1e4f64..1e4, -1e4f64..1e4, -720f64..720.0, any::<bool>()), 1..40),
            lateral in proptest::collection::vec(-50f64..50.0, 1..40),
        ) {
            let safety = Safety::default();
            let t0 = Instant::now();
            let mut pose = Governor::new(safety, Control::default(), Output::Pose(Pose::default()), Pose::default());
            let mut path = Governor::new(safety, Control { ki_per_s2: 40.0, feed_forward: true, ..Control::default() }, Output::Lateral(0.0), Pose::default());
            let mut events = Vec::new();
            let (mut prev_p, mut prev_l) = (Pose::default(), 0.0);
            for (k, &(x, y, t, nan)) in targets.iter().enumerate() {
                let now = t0 + Duration::from_secs_f64(DT * k as f64);
                let x = if nan { f64::NAN } else { x };
                let c = command(k as u64, now, Pose::new(x, y, t), lateral[k % lateral.len()], Some(t));
                for _ in 0..5 {
                    let Output::Pose(p) = pose.cycle(Some(&c), now, DT, DT, &mut events) else { unreachable!() };
                    prop_assert!(p.is_finite());
                    let step = (p.x_mm - prev_p.x_mm).hypot(p.y_mm - prev_p.y_mm);
                    prop_assert!(step <= safety.max_speed_mm_s * DT + 1e-9, "step {step}");
                    prop_assert!((p.theta_deg - prev_p.theta_deg).abs() <= safety.max_turn_deg_s * DT + 1e-9);
                    prop_assert!(p.x_mm.hypot(p.y_mm) <= safety.max_distance_from_start_mm + 1e-6);
                    prev_p = p;
                    let Output::Lateral(l) = path.cycle(Some(&c), now, DT, DT, &mut events) else { unreachable!() };
                    prop_assert!(l.is_finite() && l.abs() <= safety.max_path_correction_mm + 1e-12);
                    prop_assert!((l - prev_l).abs() <= safety.max_speed_mm_s * DT + 1e-9);
                    prev_l = l;
                }
            }
        }
    }

    #[test]
    fn the_watchdog_holds_a_stale_command_and_lets_go_on_a_fresh_one() {
        let safety = Safety { watchdog_cycles: 10, ..Safety::default() };
        let mut g = Governor::new(safety, Control::default(), Output::Lateral(0.0), Pose::default());
        let t0 = Instant::now();
        let mut events = Vec::new();
        let c = command(1, t0, Pose::default(), 2.0, None);
        for k in 0..200 {
            g.cycle(Some(&c), t0 + Duration::from_secs_f64(DT * f64::from(k)), DT, DT, &mut events);
        }
        // Held after 10 cycles: it moved only 10 cycles' worth towards 2 mm.
        let Output::Lateral(l) = g.output() else { unreachable!() };
        assert!(g.holding() && l > 0.0 && l < 2.0, "{l}");
        assert_eq!(events.iter().filter(|e| e.kind == "watchdog").count(), 1, "{events:?}");
        let later = t0 + Duration::from_secs(1);
        let c = command(2, later, Pose::default(), 2.0, None);
        for k in 0..200 {
            g.cycle(Some(&c), later + Duration::from_secs_f64(DT * f64::from(k) / 20.0), DT, DT, &mut events);
        }
        assert!(!g.holding());
        assert_eq!(events.iter().filter(|e| e.kind == "watchdog").count(), 2);
    }

    /// Lateral error of a ramp (the bead drifting sideways at `rate` mm/s) after 2 s.
    fn ramp_error(control: Control, rate: f64) -> f64 {
        let safety = Safety { watchdog_cycles: 10_000, ..Safety::default() };
        let mut g = Governor::new(safety, control, Output::Lateral(0.0), Pose::default());
        let t0 = Instant::now();
        let angle = (rate / control.path_speed_mm_s).asin().to_degrees();
        let mut events = Vec::new();
        let mut out = 0.0;
        for k in 0..500u32 {
            let t = DT * f64::from(k);
            let now = t0 + Duration::from_secs_f64(t);
            let c = command(u64::from(k), now, Pose::default(), rate * t, Some(angle));
            if let Output::Lateral(l) = g.cycle(Some(&c), now, DT, DT, &mut events) {
                out = l;
            }
        }
        rate * DT * 499.0 - out
    }

    #[test]
    fn integral_and_feed_forward_remove_the_lag_on_a_ramp() {
        let p = Control::default();
        let lag_p = ramp_error(p, 1.0);
        // A P law lags a ramp by rate / kp.
        assert!((lag_p - 1.0 / p.kp_per_s).abs() < 0.01, "{lag_p}");
        let lag_pi = ramp_error(Control { ki_per_s2: 100.0, ..p }, 1.0);
        let lag_ff = ramp_error(Control { feed_forward: true, ..p }, 1.0);
        assert!(lag_pi.abs() < 0.2 * lag_p, "PI: {lag_pi} vs P {lag_p}");
        // Feed-forward leaves at most one cycle of the ramp (1 mm/s × 4 ms).
        assert!(lag_ff.abs() <= DT + 1e-9, "feed-forward: {lag_ff} vs P {lag_p}");
    }
}
