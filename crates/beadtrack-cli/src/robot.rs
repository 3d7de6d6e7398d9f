//! `--robot` for `beadtrack track`, and `beadtrack robot-emulator` (issue #7):
//! the simulated robot, or a streaming link to a controller (ABB EGM), and a
//! controller emulator to run that link against on one machine.

use std::net::{SocketAddr, ToSocketAddrs};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use beadtrack_core::{Move, Pose, RobotError, RobotLink};
use beadtrack_robot::egm::{Egm, EgmMode};
use beadtrack_robot::emulator::{self, EgmController, EmulatorConfig, Faults, RobotProgram};
use beadtrack_robot::rapid::RapidLink;
use beadtrack_robot::rsi::{Rsi, RsiController};
use beadtrack_robot::{EventTap, LinkConfig, LinkStats, Mode, StreamLink};
use beadtrack_sim::SimRobot;
use clap::{Args, ValueEnum};

/// Where the corrections go.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotArg {
    /// The simulator's robot (execution error, lag and working area from the scenario).
    Sim,
    /// ABB EGM: beadtrack listens on this UDP address for the controller.
    Egm(SocketAddr),
    /// KUKA RSI: beadtrack listens on this UDP address (the controller's `IP_NUMBER`/`PORT`).
    Rsi(SocketAddr),
    /// RAPID socket messaging: beadtrack listens on this TCP address; the RAPID module connects.
    Rapid(SocketAddr),
}

/// Parses `sim` or `egm://HOST:PORT`.
pub fn parse_robot(s: &str) -> Result<RobotArg, String> {
    if s == "sim" {
        return Ok(RobotArg::Sim);
    }
    let (scheme, rest) =
        s.split_once("://").ok_or_else(|| format!("`{s}`: expected sim, egm://, rsi:// or rapid://HOST:PORT"))?;
    let addr = || -> Result<SocketAddr, String> {
        rest.to_socket_addrs()
            .map_err(|e| format!("`{rest}`: not a HOST:PORT ({e})"))?
            .next()
            .ok_or_else(|| format!("`{rest}`: no address"))
    };
    match scheme {
        "egm" => Ok(RobotArg::Egm(addr()?)),
        "rsi" => Ok(RobotArg::Rsi(addr()?)),
        "rapid" => Ok(RobotArg::Rapid(addr()?)),
        other => Err(format!("`{other}://`: unknown robot link; use sim, egm://, rsi:// or rapid://HOST:PORT")),
    }
}

/// EGM reply type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EgmModeArg {
    /// `EgmSensor` with a target pose (`MSGTYPE_CORRECTION`): the camera goes where the tracker says.
    Pose,
    /// `EgmSensorPathCorr` (`MSGTYPE_PATH_CORRECTION`): the robot runs its program; beadtrack
    /// sends the lateral correction, capped at `[robot.safety] max_path_correction_mm`.
    Path,
}

impl EgmModeArg {
    fn mode(self) -> Mode {
        match self {
            EgmModeArg::Pose => Mode::Pose,
            EgmModeArg::Path => Mode::Path,
        }
    }
}

/// The robot of a run.
pub enum JobRobot {
    /// Simulated.
    Sim(Box<SimRobot>),
    /// A streaming link.
    Link(Box<StreamLink>),
    /// The RAPID socket link.
    Rapid(Box<RapidLink>),
}

impl std::fmt::Debug for JobRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            JobRobot::Sim(_) => f.write_str("JobRobot::Sim"),
            JobRobot::Link(l) => write!(f, "JobRobot::Link({})", l.local_addr()),
            JobRobot::Rapid(_) => f.write_str("JobRobot::Rapid"),
        }
    }
}

impl RobotLink for JobRobot {
    fn current_pose(&mut self) -> Result<Pose, RobotError> {
        match self {
            JobRobot::Sim(r) => r.current_pose(),
            JobRobot::Link(l) => l.current_pose(),
            JobRobot::Rapid(l) => l.current_pose(),
        }
    }
    fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
        match self {
            JobRobot::Sim(r) => r.send_move(m),
            JobRobot::Link(l) => l.send_move(m),
            JobRobot::Rapid(l) => l.send_move(m),
        }
    }
    fn bead_axis(&mut self, axis_mm: [f64; 2], heading_deg: f64) {
        if let JobRobot::Link(l) = self {
            l.bead_axis(axis_mm, heading_deg);
        }
    }
    fn hold(&mut self, why: &str) {
        if let JobRobot::Link(l) = self {
            RobotLink::hold(l.as_mut(), why);
        }
    }
}

impl JobRobot {
    /// Opens the link `arg` names.
    pub fn connect(arg: &RobotArg, egm_mode: EgmModeArg, config: &LinkConfig, sim: SimRobot) -> Result<JobRobot> {
        if let RobotArg::Egm(a) | RobotArg::Rsi(a) | RobotArg::Rapid(a) = arg
            && a.ip().is_unspecified()
            && config.controller.is_none()
        {
            tracing::warn!(
                "listening on every interface ({a}) and taking the first host that speaks as the controller; \
                 bind the robot network's address, or set [robot] controller = \"IP\""
            );
        }
        match arg {
            RobotArg::Sim => Ok(JobRobot::Sim(Box::new(sim))),
            RobotArg::Egm(addr) => {
                let mode = match egm_mode {
                    EgmModeArg::Pose => EgmMode::PoseGuidance,
                    EgmModeArg::Path => EgmMode::PathCorrection,
                };
                let link = StreamLink::bind(*addr, egm_mode.mode(), config.clone(), Egm::new(mode))
                    .with_context(|| format!("cannot listen for the EGM controller on {addr}"))?;
                eprintln!(
                    "beadtrack: EGM link ({}) listening on {}; waiting for the controller",
                    match egm_mode {
                        EgmModeArg::Pose => "pose guidance",
                        EgmModeArg::Path => "path correction",
                    },
                    link.local_addr()
                );
                Ok(JobRobot::Link(Box::new(link)))
            }
            RobotArg::Rapid(addr) => {
                let link = RapidLink::bind(*addr, config.safety, config.connect_timeout_s)
                    .map(|l| l.only_from(config.controller).with_camera_offset(config.cell.camera_offset_mm))
                    .with_context(|| format!("cannot listen for the RAPID module on {addr}"))?;
                eprintln!(
                    "beadtrack: RAPID socket link listening on {}; waiting for the robot",
                    link.local_addr().map_or_else(|_| addr.to_string(), |a| a.to_string())
                );
                Ok(JobRobot::Rapid(Box::new(link)))
            }
            RobotArg::Rsi(addr) => {
                let link = StreamLink::bind(
                    *addr,
                    Mode::Pose,
                    config.clone(),
                    Rsi::new(config.rsi.clone(), config.safety.max_speed_mm_s * config.cycle_s),
                )
                .with_context(|| format!("cannot listen for the RSI controller on {addr}"))?;
                eprintln!(
                    "beadtrack: RSI link ({:?} RKorr, Sen Type {}) listening on {}; waiting for the controller",
                    config.rsi.correction,
                    config.rsi.sen_type,
                    link.local_addr()
                );
                Ok(JobRobot::Link(Box::new(link)))
            }
        }
    }

    /// The link's event tap, when it is a streaming link.
    pub fn event_tap(&self) -> Option<EventTap> {
        match self {
            JobRobot::Link(l) => Some(l.event_tap()),
            JobRobot::Sim(_) | JobRobot::Rapid(_) => None,
        }
    }

    /// Events of a link that is not streamed (RAPID), taken.
    pub fn take_step_events(&mut self) -> Vec<beadtrack_robot::LinkEvent> {
        match self {
            JobRobot::Rapid(l) => l.take_events(),
            _ => Vec::new(),
        }
    }

    /// Holds or stops the robot at the end of a run, and returns the link's counters.
    pub fn finish(&mut self, reason: &str) -> Option<LinkStats> {
        match self {
            JobRobot::Link(l) => {
                l.hold();
                // Let the controller see the hold for a few cycles.
                std::thread::sleep(std::time::Duration::from_millis(50));
                Some(l.stats())
            }
            JobRobot::Rapid(l) => {
                l.stop(reason);
                Some(LinkStats {
                    packets: l.frames,
                    replies: l.frames,
                    malformed: l.malformed,
                    foreign: l.foreign,
                    ..Default::default()
                })
            }
            JobRobot::Sim(_) => None,
        }
    }
}

/// The protocol an emulator speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EmulatedProtocol {
    /// ABB EGM (UDP, protobuf), 4 ms cycle.
    Egm,
    /// KUKA RSI (UDP, XML with an IPOC echo), 4 ms cycle; RKorr as `[robot.rsi]` says.
    Rsi,
    /// The RAPID module's TCP line protocol, one exchange per frame (the robot moves at once).
    Rapid,
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack track --robot egm://127.0.0.1:6510 &
  beadtrack robot-emulator egm --sensor 127.0.0.1:6510 --scenario seq1a

  beadtrack robot-emulator egm --sensor 127.0.0.1:6510 --mode path --path-length-mm 150 --drop 0.2

The emulator plays the controller: every cycle it sends the robot's pose to
the sensor, waits for the reply within the cycle, applies it to a simulated
robot and counts late, missing and malformed replies. It stops after
--cycles, or when the sensor has answered and then stayed silent for
--quit-when-silent-s, and prints its report as JSON. Start it after the
sensor; the robot starts at the scenario's start pose (or --start).")]
pub struct EmulatorArgs {
    /// The controller protocol.
    #[arg(value_enum)]
    protocol: EmulatedProtocol,
    /// The sensor's address (where beadtrack's link listens).
    #[arg(long, value_name = "HOST:PORT")]
    sensor: String,
    /// The emulator's own address (port 0: any).
    #[arg(long, value_name = "HOST:PORT", default_value = "127.0.0.1:0")]
    listen: String,
    /// Pose guidance or path correction.
    #[arg(long, value_enum, default_value = "pose")]
    mode: EgmModeArg,
    /// Start at this built-in scenario's start pose (with --seed), as `beadtrack track` does.
    #[arg(long, value_name = "NAME", default_value = crate::track::DEFAULT_SCENARIO)]
    scenario: String,
    /// Seed of the scenario's start jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Start pose X,Y,THETA (mm, mm, degrees) instead of the scenario's.
    #[arg(long, value_name = "X,Y,THETA", allow_hyphen_values = true)]
    start: Option<String>,
    /// Controller cycle, ms.
    #[arg(long, default_value_t = 4.0)]
    cycle_ms: f64,
    /// Stop after this many cycles.
    #[arg(long)]
    cycles: Option<u64>,
    /// Stop when the sensor has answered and then stayed silent this long, s.
    #[arg(long, default_value_t = 2.0)]
    quit_when_silent_s: f64,
    /// Fastest the robot follows a pose target, mm/s.
    #[arg(long, default_value_t = 250.0)]
    max_speed_mm_s: f64,
    /// Path correction: programmed speed, mm/s.
    #[arg(long, default_value_t = 20.0)]
    path_speed_mm_s: f64,
    /// Path correction: programmed path length from the start, mm.
    #[arg(long, default_value_t = 200.0)]
    path_length_mm: f64,
    /// Path correction: direction of the programmed path, degrees from +x
    /// (default: the scenario's bead at the start, as a taught path would be).
    #[arg(long, allow_hyphen_values = true)]
    path_heading_deg: Option<f64>,
    /// Fault: probability of losing a packet.
    #[arg(long, default_value_t = 0.0)]
    drop: f64,
    /// Fault: probability of sending a packet twice.
    #[arg(long, default_value_t = 0.0)]
    duplicate: f64,
    /// Fault: probability of holding a packet back behind the next.
    #[arg(long, default_value_t = 0.0)]
    reorder: f64,
    /// Fault: probability of sending a garbage datagram too.
    #[arg(long, default_value_t = 0.0)]
    garbage: f64,
    /// Fault: fall silent after this many cycles.
    #[arg(long)]
    silent_after: Option<u64>,
    /// Fault: restart the sequence numbers at this cycle.
    #[arg(long)]
    restart_at: Option<u64>,
    /// Cell frames and limits: a job config whose [robot.cell], and whose
    /// [calibration] camera_offset_mm (the camera off the tool point), to use.
    #[arg(long, value_name = "FILE")]
    config: Option<std::path::PathBuf>,
}

fn addr(s: &str, what: &str) -> Result<SocketAddr> {
    s.to_socket_addrs()
        .with_context(|| format!("{what} `{s}`: not a HOST:PORT"))?
        .next()
        .with_context(|| format!("{what} `{s}`: no address"))
}

/// Runs `beadtrack robot-emulator`.
pub fn emulate(a: EmulatorArgs) -> Result<ExitCode> {
    let (start, bead_heading) = match &a.start {
        Some(s) => {
            let v: Vec<f64> = s
                .split(',')
                .map(|t| t.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .with_context(|| format!("--start `{s}`"))?;
            let [x, y, t] = v[..] else { bail!("--start `{s}`: expected X,Y,THETA") };
            (Pose::new(x, y, t), t)
        }
        None => {
            let sc = crate::sim::load_scenario(Some(&a.scenario), None)?;
            let sim = beadtrack_sim::Simulator::new(sc);
            let start = sim.start_pose(a.seed);
            let truth = sim.truth(start);
            let heading = truth.beads.get(truth.bead).map_or(start.theta_deg, |b| b.heading_deg);
            (start, heading)
        }
    };
    for (name, p) in
        [("--drop", a.drop), ("--duplicate", a.duplicate), ("--reorder", a.reorder), ("--garbage", a.garbage)]
    {
        if !(0.0..=1.0).contains(&p) {
            bail!("{name} {p}: a probability, 0 to 1");
        }
    }
    if !(a.cycle_ms >= 0.5 && a.cycle_ms <= 1000.0) {
        bail!("--cycle-ms {}: 0.5 to 1000", a.cycle_ms);
    }
    let cfg = crate::track::JobConfig::load(a.config.as_deref())?;
    let config = EmulatorConfig {
        listen: addr(&a.listen, "--listen")?,
        sensor: addr(&a.sensor, "--sensor")?,
        cycle_s: a.cycle_ms / 1000.0,
        cycles: a.cycles,
        program: RobotProgram {
            start,
            max_speed_mm_s: a.max_speed_mm_s,
            path_speed_mm_s: a.path_speed_mm_s,
            path_length_mm: a.path_length_mm,
            path_heading_deg: a.path_heading_deg.unwrap_or(bead_heading),
            path: a.mode == EgmModeArg::Path,
        },
        cell: cfg.robot.cell,
        faults: Faults {
            drop: a.drop,
            duplicate: a.duplicate,
            reorder: a.reorder,
            garbage: a.garbage,
            silent_after: a.silent_after,
            restart_at: a.restart_at,
            seed: a.seed.wrapping_add(1),
        },
        quit_when_silent_s: Some(a.quit_when_silent_s),
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let s = Arc::clone(&stop);
        let _ = ctrlc::set_handler(move || s.store(true, Ordering::Relaxed));
    }
    if a.protocol == EmulatedProtocol::Rapid {
        eprintln!("beadtrack: RAPID robot emulator connecting to {}", config.sensor);
    } else {
        let name = if a.protocol == EmulatedProtocol::Egm { "ABB EGM" } else { "KUKA RSI" };
        eprintln!("beadtrack: {name} controller emulator sending to {} every {} ms", config.sensor, a.cycle_ms);
    }
    let report = match a.protocol {
        EmulatedProtocol::Egm => {
            let mut c = EgmController { path: a.mode == EgmModeArg::Path };
            emulator::run(&config, &mut c, &stop).with_context(|| format!("emulator on {}", config.listen))?
        }
        EmulatedProtocol::Rapid => {
            // The RAPID robot speaks its tool point; the camera is the calibration's offset off it.
            let offset = config.cell.camera_offset_mm;
            let (frames, tool) = beadtrack_robot::rapid::emulate_robot(
                config.sensor,
                start.camera_to_tool(offset),
                a.cycles.unwrap_or(100_000),
            )
            .with_context(|| format!("RAPID robot connecting to {}", config.sensor))?;
            let pose = tool.tool_to_camera(offset);
            println!("{}", serde_json::json!({ "frames": frames, "final_pose": pose, "final_tool_pose": tool }));
            return Ok(ExitCode::SUCCESS);
        }
        EmulatedProtocol::Rsi => {
            if a.mode == EgmModeArg::Path {
                bail!("--mode path is EGM's; RSI corrects the pose");
            }
            let step = (a.cycle_ms.round() as u64).max(1);
            let mut c = RsiController::new(cfg.robot.rsi.clone(), step);
            emulator::run(&config, &mut c, &stop).with_context(|| format!("emulator on {}", config.listen))?
        }
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(ExitCode::SUCCESS)
}
