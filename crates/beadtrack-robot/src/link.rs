//! The timing architecture shared by the streaming links (issue #7): the
//! tracker writes its newest command into one slot, once per frame; a link
//! thread answers every controller packet at once from that slot, through
//! the [`Governor`], and records the controller's feedback pose for the
//! tracker to read. Counters, packet-to-reply latencies and events are kept
//! for the run log.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use beadtrack_core::{Move, Pose, RobotError, RobotLink};
use serde::Serialize;

use crate::cell::{BasePose, Cell};
use crate::governor::{Control, Governor, Output, Safety};

/// The tracker's newest wish, written once per frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Increases with every command.
    pub seq: u64,
    /// When the tracker wrote it.
    pub at: Instant,
    /// Pose guidance: the camera's target pose, workobject frame.
    pub target: Pose,
    /// Path correction: the lateral offset wanted from the programmed path, mm.
    pub lateral_mm: f64,
    /// The bead's direction relative to the programmed path, degrees, when known (feed-forward).
    pub bead_angle_deg: Option<f64>,
    /// The tracker asks the robot to hold (end of bead, stop).
    pub hold: bool,
}

impl Command {
    /// True when every value is finite.
    pub fn is_finite(&self) -> bool {
        self.target.is_finite() && self.lateral_mm.is_finite() && self.bead_angle_deg.is_none_or(f64::is_finite)
    }
}

/// Something the run log must show.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkEvent {
    /// `malformed`, `stale`, `restart`, `lost`, `watchdog`, `capped`, `clamped`, `rejected`, `late`.
    pub kind: &'static str,
    /// What happened.
    pub message: String,
    /// Seconds since the link started; set when the event is stored.
    pub t_s: f64,
}

impl LinkEvent {
    fn new(kind: &'static str, message: String) -> LinkEvent {
        LinkEvent { kind, message, t_s: 0.0 }
    }
    /// A rejected command or packet value.
    pub fn rejected(message: String) -> LinkEvent {
        Self::new("rejected", message)
    }
    /// The watchdog held or released.
    pub fn watchdog(message: String) -> LinkEvent {
        Self::new("watchdog", message)
    }
    /// A correction reached a cap.
    pub fn capped(message: String) -> LinkEvent {
        Self::new("capped", message)
    }
    /// A move shortened to the per-frame limit.
    pub fn clamped(message: String) -> LinkEvent {
        Self::new("clamped", message)
    }
    /// A packet that could not be decoded.
    pub fn malformed(message: String) -> LinkEvent {
        Self::new("malformed", message)
    }
    /// Any other kind.
    pub fn other(kind: &'static str, message: String) -> LinkEvent {
        Self::new(kind, message)
    }
}

/// Packet-to-reply latencies in 1 µs buckets up to 100 ms (beyond: the last bucket).
#[derive(Debug, Clone)]
pub struct Latency {
    buckets: Vec<u64>,
    count: u64,
    max_us: u64,
}

impl Default for Latency {
    fn default() -> Self {
        Latency { buckets: vec![0; 100_001], count: 0, max_us: 0 }
    }
}

/// A latency summary, µs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LatencySummary {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50_us: u64,
    /// 99th percentile.
    pub p99_us: u64,
    /// Largest.
    pub max_us: u64,
}

impl Latency {
    /// Adds one sample.
    pub fn record(&mut self, d: Duration) {
        let us = u64::try_from(d.as_micros()).unwrap_or(u64::MAX);
        let i = usize::try_from(us).unwrap_or(usize::MAX).min(self.buckets.len() - 1);
        self.buckets[i] += 1;
        self.count += 1;
        self.max_us = self.max_us.max(us);
    }

    fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return i as u64;
            }
        }
        self.max_us
    }

    /// p50, p99 and max.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count,
            p50_us: self.quantile(0.5),
            p99_us: self.quantile(0.99),
            max_us: self.max_us,
        }
    }
}

/// Counters of a link, for the run log and the tests.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LinkStats {
    /// Controller packets received and decoded.
    pub packets: u64,
    /// Replies sent.
    pub replies: u64,
    /// Packets that could not be decoded (truncated, invalid, oversized).
    pub malformed: u64,
    /// Packets older than one already seen (reordered or duplicated).
    pub stale: u64,
    /// Sequence numbers skipped (packets lost on the way).
    pub skipped: u64,
    /// Times the controller restarted its sequence.
    pub restarts: u64,
    /// Packets from a host other than the controller's, ignored.
    pub foreign: u64,
    /// Cycles answered while holding.
    pub held_cycles: u64,
    /// Packet-to-reply latency.
    pub latency: LatencySummary,
    /// From the tracker's command to the first reply that carries it.
    pub command_to_reply: LatencySummary,
    /// Events dropped because the event log was full.
    pub events_dropped: u64,
    /// The reply thread runs at real-time priority (see `LinkConfig::realtime_priority`).
    pub realtime: bool,
}

const MAX_EVENTS: usize = 10_000;

/// The state shared between the tracker and the link thread.
#[derive(Debug)]
pub(crate) struct Shared {
    pub started: Instant,
    pub command: Mutex<Option<Command>>,
    /// The newest feedback pose, when it came, and the path correction in force then.
    pub feedback: Mutex<Option<(Pose, Instant, f64)>>,
    pub fresh: Condvar,
    pub stats: Mutex<(LinkStats, Latency, Latency)>,
    pub events: Mutex<Vec<LinkEvent>>,
    pub stop: AtomicBool,
    pub lost: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking holder cannot leave these plain values half-written.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Shared {
    pub fn new() -> Arc<Shared> {
        Arc::new(Shared {
            started: Instant::now(),
            command: Mutex::new(None),
            feedback: Mutex::new(None),
            fresh: Condvar::new(),
            stats: Mutex::new((LinkStats::default(), Latency::default(), Latency::default())),
            events: Mutex::new(Vec::new()),
            stop: AtomicBool::new(false),
            lost: AtomicBool::new(false),
        })
    }

    pub fn push_events(&self, new: &mut Vec<LinkEvent>) {
        if new.is_empty() {
            return;
        }
        let t_s = self.started.elapsed().as_secs_f64();
        let mut events = lock(&self.events);
        for mut e in new.drain(..) {
            if events.len() < MAX_EVENTS {
                e.t_s = t_s;
                events.push(e);
            } else {
                lock(&self.stats).0.events_dropped += 1;
            }
        }
    }

    pub fn with_stats(&self, f: impl FnOnce(&mut LinkStats, &mut Latency)) {
        let mut g = lock(&self.stats);
        let (s, l, _) = &mut *g;
        f(s, l);
    }

    pub fn set_feedback(&self, pose: Pose, lateral_mm: f64) {
        *lock(&self.feedback) = Some((pose, Instant::now(), lateral_mm));
        self.fresh.notify_all();
    }

    pub fn command(&self) -> Option<Command> {
        *lock(&self.command)
    }
}

/// Takes a link's events while the tracker owns the link.
#[derive(Debug, Clone)]
pub struct EventTap {
    shared: Arc<Shared>,
}

impl EventTap {
    /// Events so far (each is returned once).
    pub fn take(&self) -> Vec<LinkEvent> {
        std::mem::take(&mut *lock(&self.shared.events))
    }
}

/// Mode of a streaming link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The controller follows a target pose (ABB `MSGTYPE_CORRECTION`, KUKA RSI).
    Pose,
    /// The controller runs its programmed path; the link sends the lateral correction
    /// in the path frame (ABB `EgmSensorPathCorr`).
    Path,
}

/// Settings of the streaming links (`[robot]` in a job config).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// The cell's frames.
    pub cell: Cell,
    /// Safety limits.
    pub safety: Safety,
    /// Control law.
    pub control: Control,
    /// Pose guidance: how close the feedback must come to the target before the next frame, mm.
    pub settle_mm: f64,
    /// Pose guidance: longest wait for the robot to settle, s.
    pub settle_timeout_s: f64,
    /// Longest wait for the controller's first packet, s.
    pub connect_timeout_s: f64,
    /// The controller's cycle, s (4 ms for EGM and RSI; 12 ms on some RSI setups).
    pub cycle_s: f64,
    /// Path correction: the camera's frame period, s (the robot moves on its own between frames).
    pub frame_period_s: f64,
    /// Place the workobject so that the controller's first pose is this
    /// workobject pose (the start of the bead, as touched up on the robot);
    /// `[cell]`'s origin and rotation are then ignored.
    #[serde(skip)]
    pub anchor: Option<Pose>,
    /// KUKA RSI element names and correction mode.
    pub rsi: crate::rsi::RsiConfig,
    /// Real-time priority (Linux `SCHED_FIFO`, 1..99) asked for the thread
    /// that answers the controller, so that image processing on the same
    /// cores cannot delay a reply by a scheduler time slice; 0 to leave the
    /// thread at normal priority. Needs root or `CAP_SYS_NICE`; without it
    /// the thread runs at normal priority and the link says so
    /// (`LinkStats::realtime`).
    pub realtime_priority: u8,
    /// The controller's IP address. When set, packets (and RAPID
    /// connections) from any other address are ignored and counted
    /// (`LinkStats::foreign`), from the first one on; when absent, the first
    /// host to send a valid packet is taken as the controller.
    #[schemars(with = "Option<String>")]
    pub controller: Option<std::net::IpAddr>,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            cell: Cell::default(),
            safety: Safety::default(),
            control: Control::default(),
            settle_mm: 0.02,
            settle_timeout_s: 5.0,
            connect_timeout_s: 10.0,
            cycle_s: 0.004,
            frame_period_s: 0.04,
            anchor: None,
            rsi: crate::rsi::RsiConfig::default(),
            realtime_priority: 50,
            controller: None,
        }
    }
}

impl LinkConfig {
    /// Checks every value, so that the link thread cannot meet a NaN, a
    /// negative limit or an absurd time.
    pub fn validate(&self) -> Result<(), String> {
        let s = &self.safety;
        let c = &self.control;
        let positive = [
            ("safety.max_move_per_frame_mm", s.max_move_per_frame_mm),
            ("safety.max_speed_mm_s", s.max_speed_mm_s),
            ("safety.max_turn_deg_s", s.max_turn_deg_s),
            ("safety.max_path_correction_mm", s.max_path_correction_mm),
            ("safety.max_distance_from_start_mm", s.max_distance_from_start_mm),
            ("safety.link_lost_s", s.link_lost_s),
            ("settle_mm", self.settle_mm),
            ("settle_timeout_s", self.settle_timeout_s),
            ("connect_timeout_s", self.connect_timeout_s),
            ("cycle_s", self.cycle_s),
            ("frame_period_s", self.frame_period_s),
            ("control.kp_per_s", c.kp_per_s),
            ("control.path_speed_mm_s", c.path_speed_mm_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0 && v <= 1e6) {
                return Err(format!("[robot] {name} = {v}: must be a positive number (at most 1e6)"));
            }
        }
        for (name, v) in [("control.ki_per_s2", c.ki_per_s2), ("control.kd", c.kd)] {
            if !(v.is_finite() && (0.0..=1e6).contains(&v)) {
                return Err(format!("[robot] {name} = {v}: must be 0 or a positive number"));
            }
        }
        for (name, v) in [("cycle_s", self.cycle_s), ("safety.link_lost_s", s.link_lost_s)] {
            if v > 3600.0 || (name == "cycle_s" && !(0.0005..=1.0).contains(&v)) {
                return Err(format!("[robot] {name} = {v}: out of range"));
            }
        }
        if self.realtime_priority > 99 {
            return Err(format!(
                "[robot] realtime_priority = {}: 1 to 99 (SCHED_FIFO), or 0 for normal priority",
                self.realtime_priority
            ));
        }
        if s.watchdog_cycles == 0 {
            return Err("[robot] safety.watchdog_cycles = 0: must be at least 1".into());
        }
        // RSI names are written into the reply XML: plain XML names only.
        let r = &self.rsi;
        for (name, v) in [
            ("rsi.sen_type", &r.sen_type),
            ("rsi.pose_element", &r.pose_element),
            ("rsi.correction_element", &r.correction_element),
            ("rsi.ipoc_element", &r.ipoc_element),
        ] {
            let mut chars = v.chars();
            let ok = v.len() <= 64
                && chars.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                && chars.all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
            if !ok {
                return Err(format!(
                    "[robot] {name} = {v:?}: must be an XML name (a letter or _, then letters, digits, _ - .)"
                ));
            }
        }
        let cell = &self.cell;
        if !(cell.workobject_origin_mm.iter().all(|v| v.is_finite() && v.abs() < 1e5)
            && cell.workobject_rz_deg.is_finite()
            && cell.camera_height_mm.is_finite()
            && cell.camera_height_mm.abs() < 1e5)
        {
            return Err("[robot.cell]: every value must be a finite number, positions within 100 m".into());
        }
        Ok(())
    }
}

/// One decoded controller packet.
#[derive(Debug, Clone, PartialEq)]
pub struct Packet {
    /// Sequence number (EGM `seqno`, RSI `IPOC`).
    pub seq: u64,
    /// The robot's feedback pose, base frame.
    pub pose: BasePose,
}

/// A controller protocol: decodes its packets and encodes replies.
pub trait Protocol: Send + 'static {
    /// Decodes a datagram.
    fn decode(&mut self, bytes: &[u8]) -> Result<Packet, String>;
    /// Encodes the reply to `packet`; `age_ms` is the age of the command behind `out`.
    fn encode(&mut self, packet: &Packet, out: Output, cell: &Cell, age_ms: u32, buf: &mut Vec<u8>);
    /// Whether `seq` after `last` is a restart (a new sequence) rather than a stale packet.
    fn is_restart(&self, last: u64, seq: u64) -> bool {
        last.saturating_sub(seq) > 1000
    }

    /// Called when the controller restarts its sequence: forget per-session state.
    fn on_restart(&mut self) {}
}

/// Largest datagram accepted; a bigger one is refused as oversized.
pub const MAX_DATAGRAM: usize = 8192;

/// A streaming link: a UDP socket answered by a thread, and the tracker's side.
pub struct StreamLink {
    shared: Arc<Shared>,
    config: LinkConfig,
    mode: Mode,
    local: SocketAddr,
    thread: Option<JoinHandle<()>>,
    seq: u64,
    /// The programmed path for path correction: start and heading.
    path: Option<Pose>,
    last_pose: Option<Pose>,
    last_frame: Option<Instant>,
    last_lateral_mm: f64,
    /// The path correction in force when the last frame's pose was reported.
    frame_lateral_mm: f64,
    /// The tracker's newest bead axis point and heading (path correction).
    axis: Option<([f64; 2], f64)>,
}

impl std::fmt::Debug for StreamLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamLink").field("local", &self.local).field("mode", &self.mode).finish_non_exhaustive()
    }
}

impl StreamLink {
    /// Binds `addr` (port 0 picks one) and answers the controller with `protocol`.
    pub fn bind(
        addr: SocketAddr,
        mode: Mode,
        config: LinkConfig,
        protocol: impl Protocol,
    ) -> std::io::Result<StreamLink> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_read_timeout(Some(Duration::from_millis(50)))?;
        let local = socket.local_addr()?;
        let shared = Shared::new();
        let thread = {
            let shared = Arc::clone(&shared);
            let config = config.clone();
            std::thread::Builder::new()
                .name("beadtrack-link".into())
                .spawn(move || serve(socket, protocol, &shared, mode, config))?
        };
        Ok(StreamLink {
            shared,
            config,
            mode,
            local,
            thread: Some(thread),
            seq: 0,
            path: None,
            last_pose: None,
            last_frame: None,
            last_lateral_mm: 0.0,
            frame_lateral_mm: 0.0,
            axis: None,
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Counters so far.
    pub fn stats(&self) -> LinkStats {
        let g = lock(&self.shared.stats);
        let mut s = g.0.clone();
        s.latency = g.1.summary();
        s.command_to_reply = g.2.summary();
        s
    }

    /// Events so far (taken: each is returned once).
    pub fn take_events(&self) -> Vec<LinkEvent> {
        std::mem::take(&mut *lock(&self.shared.events))
    }

    /// A handle that takes this link's events from elsewhere (the run log).
    pub fn event_tap(&self) -> EventTap {
        EventTap { shared: Arc::clone(&self.shared) }
    }

    fn write(&mut self, target: Pose, lateral_mm: f64, bead_angle_deg: Option<f64>, hold: bool) {
        self.seq += 1;
        *lock(&self.shared.command) =
            Some(Command { seq: self.seq, at: Instant::now(), target, lateral_mm, bead_angle_deg, hold });
    }

    /// Asks the robot to hold where it is (the run's end).
    pub fn hold(&mut self) {
        let target = self.last_pose.unwrap_or_default();
        let lateral = self.last_lateral_mm;
        self.write(target, lateral, None, true);
    }

    /// Waits for feedback newer than `after`, for at most `timeout`.
    fn wait_feedback(&self, after: Option<Instant>, timeout: Duration) -> Option<(Pose, Instant, f64)> {
        let deadline = Instant::now() + timeout;
        let mut fb = lock(&self.shared.feedback);
        loop {
            if let Some(f) = *fb
                && after.is_none_or(|a| f.1 > a)
            {
                return Some(f);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            fb = self.shared.fresh.wait_timeout(fb, left).unwrap_or_else(std::sync::PoisonError::into_inner).0;
        }
    }
}

impl Drop for StreamLink {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl RobotLink for StreamLink {
    fn hold(&mut self, why: &str) {
        let mut e = vec![LinkEvent::other("hold", format!("{why}: holding, no new correction"))];
        self.shared.push_events(&mut e);
        StreamLink::hold(self);
    }

    fn current_pose(&mut self) -> Result<Pose, RobotError> {
        let first = self.last_pose.is_none();
        let timeout =
            Duration::from_secs_f64(if first { self.config.connect_timeout_s } else { self.config.settle_timeout_s });
        if self.shared.lost.load(Ordering::Relaxed) {
            return Err(RobotError::Link(format!(
                "no packet from the controller for {} s: the link to {} is lost",
                self.config.safety.link_lost_s, self.local
            )));
        }
        if self.mode == Mode::Path
            && let Some(t) = self.last_frame
        {
            // The next frame comes at the camera's rate, not the tracker's.
            let due = t + Duration::from_secs_f64(self.config.frame_period_s);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
        let Some(mut fb) = self.wait_feedback(None, timeout) else {
            return Err(RobotError::Link(format!(
                "no packet from the controller within {timeout:?} on {}; check that the controller sends to this host and port",
                self.local
            )));
        };
        if self.mode == Mode::Pose
            && let Some(Command { target, .. }) = self.shared.command()
        {
            // Wait for the robot to reach the target (step-and-look, thesis section 3.1).
            let deadline = Instant::now() + timeout;
            loop {
                let (p, _, _) = fb;
                let off = (p.x_mm - target.x_mm).hypot(p.y_mm - target.y_mm);
                let turn = ((p.theta_deg - target.theta_deg + 180.0).rem_euclid(360.0) - 180.0).abs();
                if off <= self.config.settle_mm && turn <= 0.05 {
                    break;
                }
                if Instant::now() >= deadline {
                    let mut e = vec![LinkEvent::other(
                        "late",
                        format!("the robot did not settle within {timeout:?}: {off:.3} mm from the target"),
                    )];
                    self.shared.push_events(&mut e);
                    break;
                }
                // Waiting on the robot is not a silent tracker: keep the command fresh.
                if let Some(c) = lock(&self.shared.command).as_mut() {
                    c.at = Instant::now();
                }
                match self.wait_feedback(Some(fb.1), Duration::from_secs_f64(self.config.safety.link_lost_s)) {
                    Some(f) => fb = f,
                    None => return Err(RobotError::Link(format!("the controller stopped sending to {}", self.local))),
                }
            }
        }
        let pose = fb.0;
        self.frame_lateral_mm = fb.2;
        self.last_frame = Some(Instant::now());
        if first {
            self.path = Some(pose);
        }
        self.last_pose = Some(pose);
        Ok(pose)
    }

    fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
        if !m.is_finite() {
            let mut e = vec![LinkEvent::rejected(format!("move {m:?} is not finite: refused, holding"))];
            self.shared.push_events(&mut e);
            self.hold();
            return Err(RobotError::NonFinite(m));
        }
        let mut cuts = Vec::new();
        let m = self.config.safety.limit_move(m, &mut cuts);
        self.shared.push_events(&mut cuts);
        let from = self.last_pose.ok_or_else(|| RobotError::Link("a move before the first pose".into()))?;
        let target = from.moved(m);
        // Path correction: move the path sideways by the bead's offset from the
        // camera, across the bead (the tracker's axis point at the camera), on
        // top of the correction in force when the frame was taken. The path's
        // direction is taken from how the robot has moved since the start.
        let (lateral, angle) = match (self.mode, self.axis) {
            (Mode::Path, Some((axis, heading_deg))) => {
                let h = heading_deg.to_radians();
                let e = (axis[0] - from.x_mm) * -h.sin() + (axis[1] - from.y_mm) * h.cos();
                let angle = self.path.and_then(|p| {
                    let (dx, dy) = (from.x_mm - p.x_mm, from.y_mm - p.y_mm);
                    (dx.hypot(dy) > 5.0)
                        .then(|| (heading_deg - dy.atan2(dx).to_degrees() + 180.0).rem_euclid(360.0) - 180.0)
                });
                // The per-frame limit holds for path corrections too.
                let cap = self.config.safety.max_move_per_frame_mm;
                (self.frame_lateral_mm + e.clamp(-cap, cap), angle)
            }
            (Mode::Path, None) => {
                // No axis estimate yet: the move's sideways part, across the camera's heading.
                let h = from.theta_deg.to_radians();
                (self.frame_lateral_mm - m.dx_mm * h.sin() + m.dy_mm * h.cos(), None)
            }
            (Mode::Pose, _) => (0.0, None),
        };
        self.last_lateral_mm = lateral;
        self.write(target, lateral, angle, false);
        Ok(())
    }

    fn bead_axis(&mut self, axis_mm: [f64; 2], heading_deg: f64) {
        if axis_mm.iter().all(|v| v.is_finite()) && heading_deg.is_finite() {
            self.axis = Some((axis_mm, heading_deg));
        }
    }
}

/// Asks for real-time scheduling of the calling thread; whether it was granted.
fn raise_priority(priority: u8) -> bool {
    if priority == 0 {
        return false;
    }
    #[cfg(target_os = "linux")]
    {
        use thread_priority::{
            RealtimeThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy, set_thread_priority_and_policy,
            thread_native_id,
        };
        let Ok(value) = priority.min(99).try_into() else { return false };
        let policy = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
        set_thread_priority_and_policy(thread_native_id(), ThreadPriority::Crossplatform(value), policy).is_ok()
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

fn serve(socket: UdpSocket, mut protocol: impl Protocol, shared: &Shared, mode: Mode, mut config: LinkConfig) {
    lock(&shared.stats).0.realtime = raise_priority(config.realtime_priority);
    let mut cell = config.cell;
    let mut buf = vec![0u8; MAX_DATAGRAM + 1];
    let mut reply = Vec::with_capacity(1024);
    let mut events = Vec::new();
    let mut governor: Option<Governor> = None;
    let mut last_seq: Option<u64> = None;
    let mut seq_step: Option<u64> = None;
    let mut carried: Option<u64> = None;
    let mut peer: Option<std::net::IpAddr> = config.controller;
    let mut foreign_events = 0u32;
    let mut stale_run = 0u32;
    let mut last_packet = Instant::now();
    let mut last_cycle: Option<Instant> = None;
    while !shared.stop.load(Ordering::Relaxed) {
        // Lost: no fresh packet from the controller for link_lost_s, whatever else arrives.
        if governor.is_some()
            && last_packet.elapsed().as_secs_f64() > config.safety.link_lost_s
            && !shared.lost.swap(true, Ordering::Relaxed)
        {
            events.push(LinkEvent::other(
                "lost",
                format!("no fresh packet for {} s: link lost, the robot holds", config.safety.link_lost_s),
            ));
            shared.push_events(&mut events);
            shared.fresh.notify_all();
        }
        let (n, from) = match socket.recv_from(&mut buf) {
            Ok(r) => r,
            Err(_) => continue,
        };
        let arrived = Instant::now();
        // The configured controller, or else the first to speak, is the
        // controller: other hosts are ignored.
        match peer {
            // Canonical: an IPv4 sender on a dual-stack socket reads as ::ffff:a.b.c.d.
            Some(ip) if ip.to_canonical() != from.ip().to_canonical() => {
                shared.with_stats(|s, _| s.foreign += 1);
                if foreign_events < 10 {
                    foreign_events += 1;
                    events.push(LinkEvent::other(
                        "foreign",
                        format!("a packet from {from}, not the controller {ip}: ignored"),
                    ));
                    shared.push_events(&mut events);
                }
                continue;
            }
            _ => {}
        }
        if n > MAX_DATAGRAM {
            shared.with_stats(|s, _| s.malformed += 1);
            events.push(LinkEvent::malformed(format!("a datagram over {MAX_DATAGRAM} bytes from {from}: ignored")));
            shared.push_events(&mut events);
            continue;
        }
        let packet = match protocol.decode(&buf[..n]) {
            Ok(p) => p,
            Err(e) => {
                shared.with_stats(|s, _| s.malformed += 1);
                events.push(LinkEvent::malformed(format!("{n} bytes from {from}: {e}")));
                shared.push_events(&mut events);
                continue;
            }
        };
        peer.get_or_insert(from.ip());
        let fresh = match last_seq {
            None => true,
            Some(last) if packet.seq > last => {
                // The sequence's step is learned (EGM counts 1, 2, ...; RSI's IPOC
                // steps by the cycle in ms): the smallest step seen.
                let diff = packet.seq - last;
                let step = *seq_step.get_or_insert(diff);
                seq_step = Some(step.min(diff));
                let gap = diff / step.min(diff) - 1;
                if gap > 0 {
                    shared.with_stats(|s, _| s.skipped = s.skipped.saturating_add(gap));
                }
                true
            }
            // A big jump back, or a run of packets that all look old, is a new sequence.
            Some(last) if protocol.is_restart(last, packet.seq) || stale_run >= 25 => {
                shared.with_stats(|s, _| s.restarts += 1);
                events.push(LinkEvent::other("restart", format!("sequence restarted at {} (was {last})", packet.seq)));
                protocol.on_restart();
                governor = None;
                seq_step = None;
                true
            }
            Some(_) => {
                shared.with_stats(|s, _| s.stale += 1);
                false
            }
        };
        stale_run = if fresh { 0 } else { stale_run + 1 };
        if fresh {
            last_packet = arrived;
            if shared.lost.swap(false, Ordering::Relaxed) {
                events.push(LinkEvent::other("lost", "fresh packets again: link restored".into()));
            }
        }
        if let Some(anchor) = config.anchor.take() {
            cell = cell.anchored(&packet.pose, anchor);
        }
        let pose = cell.to_workobject(&packet.pose);
        let gov = governor.get_or_insert_with(|| {
            let out = match mode {
                Mode::Pose => Output::Pose(pose),
                Mode::Path => Output::Lateral(0.0),
            };
            Governor::new(config.safety, config.control, out, pose)
        });
        let command = shared.command();
        let out = if fresh {
            last_seq = Some(packet.seq);
            let dt = last_cycle.map_or(config.cycle_s, |t| arrived.duration_since(t).as_secs_f64());
            last_cycle = Some(arrived);
            let before = match gov.output() {
                Output::Lateral(l) => l,
                Output::Pose(_) => 0.0,
            };
            let out = gov.cycle(command.as_ref(), arrived, dt, config.cycle_s, &mut events);
            shared.set_feedback(pose, before);
            out
        } else {
            gov.output()
        };
        let age_ms = command
            .map_or(0, |c| u32::try_from(arrived.saturating_duration_since(c.at).as_millis()).unwrap_or(u32::MAX));
        reply.clear();
        protocol.encode(&packet, out, &cell, age_ms, &mut reply);
        let sent = socket.send_to(&reply, from).is_ok();
        let held = gov.holding();
        if sent
            && let Some(c) = command
            && carried != Some(c.seq)
        {
            carried = Some(c.seq);
            lock(&shared.stats).2.record(c.at.elapsed());
        }
        shared.with_stats(|s, l| {
            s.packets += 1;
            if sent {
                s.replies += 1;
                l.record(arrived.elapsed());
            }
            if held {
                s.held_cycles += 1;
            }
        });
        shared.push_events(&mut events);
    }
}
