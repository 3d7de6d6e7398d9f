//! Live cameras on the command line (issue #11): the `--camera` spec,
//! `beadtrack cameras`, `beadtrack capture`, the frame source that feeds
//! `track` from the capture thread (a frame taken after the robot reported
//! its pose, a hold while none comes), and the recorder of every frame the
//! camera sends (`capture`, `track --record all`) with its disk-rate check.
//! The thesis had no live acquisition (section 3.1: LabVIEW into `.mat`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use beadtrack_camera::synthetic::SyntheticCamera;
use beadtrack_camera::{Camera, CameraError, CameraFrame, Capture, CaptureStats};
use beadtrack_core::{AnyFrame, Pose};
use beadtrack_sim::Simulator;
use beadtrack_track::run::{CaptureError, FrameSource};
use clap::Args;
use serde::Serialize;
use serde_json::json;

use crate::track::{RunRecorder, write_run_file};

/// Which camera: `synthetic[:KEY=V,...]`, `aravis[:ID]`, `v4l:PATH`.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSpec {
    /// The simulated IR camera over the simulated plate, on its own thread.
    Synthetic {
        /// Frames a second.
        fps: f64,
        /// Unplugged after this many frames.
        unplug_after: Option<u64>,
        /// Every n-th frame lost.
        lose_every: u64,
    },
    /// A GenICam camera through Aravis: its id or IP address, or the first found.
    Aravis(Option<String>),
    /// A V4L2 device node.
    V4l(PathBuf),
}

impl FromStr for CameraSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, rest) = s.split_once(':').unwrap_or((s, ""));
        match kind {
            "synthetic" => {
                let (mut fps, mut unplug_after, mut lose_every) = (25.0, None, 0);
                for kv in rest.split(',').filter(|p| !p.is_empty()) {
                    let (k, v) = kv.split_once('=').unwrap_or(("fps", kv));
                    let bad = || format!("--camera {s}: `{kv}`: expected fps=HZ, unplug_after=N or lose_every=N");
                    match k {
                        "fps" => fps = v.parse().ok().filter(|f: &f64| *f > 0.0 && *f <= 10_000.0).ok_or_else(bad)?,
                        "unplug_after" => unplug_after = Some(v.parse().map_err(|_| bad())?),
                        "lose_every" => lose_every = v.parse().map_err(|_| bad())?,
                        _ => return Err(bad()),
                    }
                }
                Ok(CameraSpec::Synthetic { fps, unplug_after, lose_every })
            }
            "aravis" | "gige" | "genicam" => Ok(CameraSpec::Aravis((!rest.is_empty()).then(|| rest.to_string()))),
            "v4l" | "v4l2" if !rest.is_empty() => Ok(CameraSpec::V4l(if rest.bytes().all(|b| b.is_ascii_digit()) {
                PathBuf::from(format!("/dev/video{rest}"))
            } else {
                PathBuf::from(rest)
            })),
            _ => Err(format!(
                "--camera {s}: expected synthetic[:fps=HZ], aravis[:ID-or-IP] or v4l:/dev/videoN (see `beadtrack cameras`)"
            )),
        }
    }
}

impl std::fmt::Display for CameraSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CameraSpec::Synthetic { fps, .. } => write!(f, "synthetic:fps={fps}"),
            CameraSpec::Aravis(Some(id)) => write!(f, "aravis:{id}"),
            CameraSpec::Aravis(None) => f.write_str("aravis"),
            CameraSpec::V4l(p) => write!(f, "v4l:{}", p.display()),
        }
    }
}

/// The camera flags shared by `capture`, `detect` and `track`.
#[derive(Debug, Clone, Args)]
pub struct CameraArgs {
    /// A live camera: `aravis:ID` (a GenICam / GigE Vision camera by its
    /// Aravis id or IP address; `aravis` alone: the first found), `v4l:/dev/videoN`
    /// (a V4L2 device), or `synthetic[:fps=HZ]` (the simulated IR camera,
    /// no hardware). `beadtrack cameras` lists what is reachable.
    #[arg(long, value_name = "SPEC", value_parser = CameraSpec::from_str)]
    pub camera: Option<CameraSpec>,
    /// Pixel format to set: Mono8, Mono10, Mono12, Mono14, Mono16 (GenICam) or GREY, Y16, YUYV (V4L2).
    #[arg(long, value_name = "NAME", requires = "camera")]
    pub pixel_format: Option<String>,
    /// Region of interest to set, pixels: X,Y,W,H (V4L2: the size W,H only).
    #[arg(long, value_name = "X,Y,W,H", value_parser = parse_roi, requires = "camera")]
    pub roi: Option<[u32; 4]>,
    /// Exposure (integration) time to set, µs.
    #[arg(long, value_name = "US", requires = "camera")]
    pub exposure_us: Option<f64>,
    /// Frame rate to set, frames a second.
    #[arg(long, value_name = "HZ", requires = "camera")]
    pub fps: Option<f64>,
    /// How long to wait for a frame before the robot holds (track) or the capture counts a timeout.
    #[arg(long, value_name = "MS", default_value_t = 2000, requires = "camera")]
    pub frame_timeout_ms: u64,
}

fn parse_roi(s: &str) -> Result<[u32; 4], String> {
    let v: Vec<u32> = s
        .split(',')
        .map(|p| p.trim().parse::<u32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--roi {s}: expected X,Y,W,H in whole pixels"))?;
    match v[..] {
        [x, y, w, h] if w > 0 && h > 0 => Ok([x, y, w, h]),
        _ => Err(format!("--roi {s}: expected X,Y,W,H, width and height above 0")),
    }
}

/// The simulated plate a synthetic camera looks at.
pub enum Scene {
    /// The camera rides on the robot: it renders the pose the tracker last
    /// asked a frame for (`track --camera synthetic`).
    Follow { sim: Simulator, seed: u64, pose: Arc<Mutex<Pose>> },
    /// The camera travels along the plate's first bead at `step_mm` a frame
    /// (`capture` and `detect` without a robot).
    Walk { sim: Simulator, seed: u64, step_mm: f64 },
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

#[cfg_attr(all(feature = "aravis", feature = "v4l"), allow(dead_code))]
fn feature_missing(feature: &str, packages: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "this beadtrack was built without `{feature}`: rebuild with \
         `cargo build --release -p beadtrack-cli --features {feature}` (needs {packages}); see README, Live cameras"
    )
}

/// Opens the camera `args` names; `scene` makes the synthetic camera's plate.
pub fn open(args: &CameraArgs, scene: impl FnOnce(f64) -> Result<Scene>) -> Result<Box<dyn Camera>> {
    let spec = args.camera.as_ref().context("no --camera given")?;
    match spec {
        CameraSpec::Synthetic { fps, unplug_after, lose_every } => {
            let scene = scene(args.fps.unwrap_or(*fps))?;
            let render: Box<dyn FnMut(u64) -> AnyFrame + Send> = match scene {
                Scene::Follow { mut sim, seed, pose } => {
                    Box::new(move |k| AnyFrame::U16(sim.render(*lock(&pose), seed, k)))
                }
                Scene::Walk { mut sim, seed, step_mm } => {
                    let start = sim.start_pose(seed);
                    let path = sim.paths().first().cloned();
                    Box::new(move |k| {
                        let pose = match &path {
                            Some(p) => {
                                let at = p.point_at((k as f64 * step_mm) % p.length_mm().max(1.0));
                                Pose { x_mm: at[0], y_mm: at[1], ..start }
                            }
                            None => start,
                        };
                        AnyFrame::U16(sim.render(pose, seed, k))
                    })
                }
            };
            let mut cam = SyntheticCamera::new(args.fps.unwrap_or(*fps), render);
            cam.unplug_after = *unplug_after;
            cam.lose_every = *lose_every;
            Ok(Box::new(cam))
        }
        CameraSpec::Aravis(id) => open_aravis(id.as_deref(), args),
        CameraSpec::V4l(path) => open_v4l(path, args),
    }
}

#[cfg(feature = "aravis")]
fn open_aravis(id: Option<&str>, args: &CameraArgs) -> Result<Box<dyn Camera>> {
    let settings = beadtrack_camera::aravis::AravisSettings {
        pixel_format: args.pixel_format.clone(),
        region_px: args.roi,
        exposure_us: args.exposure_us,
        frame_rate_hz: args.fps,
        buffers: None,
        packet_resend: None,
    };
    Ok(Box::new(beadtrack_camera::aravis::AravisCamera::open(id, &settings)?))
}

#[cfg(not(feature = "aravis"))]
fn open_aravis(_: Option<&str>, _: &CameraArgs) -> Result<Box<dyn Camera>> {
    Err(feature_missing("aravis", "libaravis-dev and libusb-1.0-0-dev"))
}

#[cfg(feature = "v4l")]
fn open_v4l(path: &Path, args: &CameraArgs) -> Result<Box<dyn Camera>> {
    let fourcc = match args.pixel_format.as_deref() {
        None => None,
        Some(f) => {
            let padded = format!("{f:<4}");
            let code: [u8; 4] = padded
                .as_bytes()
                .try_into()
                .map_err(|_| anyhow::anyhow!("--pixel-format {f}: a V4L2 fourcc has 4 characters (GREY, Y16, YUYV)"))?;
            beadtrack_camera::pixels::PixelFormat::from_fourcc(code)?;
            Some(code)
        }
    };
    if args.exposure_us.is_some() || args.fps.is_some() {
        tracing::warn!("--exposure-us and --fps are not set on V4L2 devices; use v4l2-ctl");
    }
    let size = args.roi.map(|[_, _, w, h]| (w, h));
    Ok(Box::new(beadtrack_camera::v4l::V4lCamera::open(path, size, fourcc)?))
}

#[cfg(not(feature = "v4l"))]
fn open_v4l(_: &Path, _: &CameraArgs) -> Result<Box<dyn Camera>> {
    Err(feature_missing("v4l", "libclang-dev and the kernel headers"))
}

/// What the run log keeps of the camera, per frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrameMeta {
    /// The camera's frame id.
    pub frame_id: u64,
    /// The camera's timestamp, ns.
    pub timestamp_ns: u64,
    /// From the capture request to the frame, ms.
    pub wait_ms: f64,
}

/// The camera's part of each log line: the frame's id and timestamp, and
/// the holds before it.
#[derive(Debug, Default)]
struct Tap {
    last: Option<FrameMeta>,
    holds: Vec<String>,
}

/// A handle on the camera's log entries and counters, for the recorder.
#[derive(Clone)]
pub struct CameraTap {
    tap: Arc<Mutex<Tap>>,
    stats: Arc<dyn Fn() -> CaptureStats + Send + Sync>,
}

impl CameraTap {
    /// The camera's entry for the frame just captured, and the holds before it.
    pub fn take(&self) -> (Option<FrameMeta>, Vec<String>) {
        let mut t = lock(&self.tap);
        (t.last.take(), std::mem::take(&mut t.holds))
    }
    /// The capture counters (zero once the source is dropped).
    pub fn stats(&self) -> CaptureStats {
        (self.stats)()
    }
}

/// The capture thread as the tracker's frame source.
pub struct LiveSource {
    capture: Arc<Capture>,
    timeout: Duration,
    /// Frames let pass after the pose before one is taken.
    pub settle_frames: u32,
    follow: Option<Arc<Mutex<Pose>>>,
    tap: Arc<Mutex<Tap>>,
    size: Option<(usize, usize)>,
    description: String,
}

impl LiveSource {
    /// Feeds the tracker from `capture`; `follow` is the synthetic camera's pose.
    pub fn new(capture: Capture, timeout: Duration, follow: Option<Arc<Mutex<Pose>>>) -> (LiveSource, CameraTap) {
        let description = capture.name().to_string();
        let capture = Arc::new(capture);
        let tap = Arc::new(Mutex::new(Tap::default()));
        // Weak: dropping the source stops the capture thread.
        let c = Arc::downgrade(&capture);
        let handle =
            CameraTap { tap: tap.clone(), stats: Arc::new(move || c.upgrade().map(|c| c.stats()).unwrap_or_default()) };
        (LiveSource { capture, timeout, settle_frames: 1, follow, tap, size: None, description }, handle)
    }
}

impl FrameSource for LiveSource {
    fn capture(&mut self, pose: Pose, _index: u64) -> Result<AnyFrame, CaptureError> {
        if let Some(p) = &self.follow {
            *lock(p) = pose;
        }
        // A frame that arrived before the pose was read may predate the last move.
        let asked = Instant::now();
        let mut got = self.capture.next_after(Some(asked), self.timeout);
        // The first frame after the pose may have been exposed before it.
        for _ in 0..self.settle_frames {
            if got.is_err() {
                break;
            }
            got = self.capture.next_after(Some(Instant::now()), self.timeout);
        }
        match got {
            Ok(f) => {
                let size = (f.frame.width(), f.frame.height());
                match self.size {
                    None => self.size = Some(size),
                    Some(s) if s != size => {
                        return Err(CaptureError::Failed(format!(
                            "camera frame {} is {}x{}, the run's frames are {}x{}: the camera's region changed",
                            f.frame_id, size.0, size.1, s.0, s.1
                        )));
                    }
                    Some(_) => {}
                }
                lock(&self.tap).last = Some(FrameMeta {
                    frame_id: f.frame_id,
                    timestamp_ns: f.timestamp_ns,
                    wait_ms: asked.elapsed().as_secs_f64() * 1e3,
                });
                Ok(f.frame)
            }
            Err(CameraError::Timeout(t)) => {
                let why = format!("no frame from {} within {} ms", self.description, t.as_millis());
                tracing::warn!("{why}: the robot holds");
                lock(&self.tap).holds.push(why.clone());
                Err(CaptureError::Missed(why))
            }
            Err(e) => Err(CaptureError::Failed(format!("{}: {e}", self.description))),
        }
    }
}

/// Writes every frame the camera sends, on its own thread, with the
/// disk-rate check: when writing falls behind the camera, a warning says so
/// once, with the rates; the frames left out are counted by the capture.
pub struct AllFrames {
    thread: Option<std::thread::JoinHandle<Result<RecordStats, String>>>,
}

/// What [`AllFrames`] wrote.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RecordStats {
    /// Frames written.
    pub written: u64,
    /// Mean time to write one, ms.
    pub mean_write_ms: f64,
    /// Bytes of pixels written per second of writing, MB/s.
    pub write_rate_mb_s: f64,
}

impl AllFrames {
    /// Writes the frames of `rx` to `frames` with their lines in `log`,
    /// up to `limit` frames; `done` is set when the limit is reached.
    pub fn start(
        rx: Receiver<CameraFrame>,
        log: &Path,
        frames: &Path,
        limit: Option<u64>,
        done: Arc<AtomicBool>,
    ) -> Result<AllFrames> {
        let mut recorder = RunRecorder::create_in(log, frames)?;
        let thread = std::thread::Builder::new()
            .name("beadtrack-record".into())
            .spawn(move || {
                let started = Instant::now();
                let (mut written, mut busy, mut bytes, mut warned) = (0u64, Duration::ZERO, 0u64, false);
                let mut first_ts: Option<u64> = None;
                while let Ok(f) = rx.recv() {
                    if limit.is_some_and(|n| written >= n) {
                        break;
                    }
                    let t = Instant::now();
                    let ts0 = *first_ts.get_or_insert(f.timestamp_ns);
                    let line = json!({
                        "index": written,
                        "frame_id": f.frame_id,
                        "timestamp_ns": f.timestamp_ns,
                        "camera_s": f.timestamp_ns.saturating_sub(ts0) as f64 * 1e-9,
                        "host_s": started.elapsed().as_secs_f64(),
                        "width": f.frame.width(),
                        "height": f.frame.height(),
                        "sample": f.frame.kind(),
                    });
                    recorder.record(written, Some(&f.frame), &line)?;
                    written += 1;
                    busy += t.elapsed();
                    let sample_bytes = match f.frame.kind() {
                        beadtrack_core::PixelKind::U8 => 1,
                        beadtrack_core::PixelKind::U16 => 2,
                        beadtrack_core::PixelKind::F32 => 4,
                        beadtrack_core::PixelKind::F64 => 8,
                    };
                    bytes += (f.frame.width() * f.frame.height() * sample_bytes) as u64;
                    // The disk-rate check: after 16 frames, writing one must
                    // take less than the camera's period (from its timestamps).
                    if !warned && written == 16 {
                        let per_frame = busy.as_secs_f64() / 16.0;
                        let camera_period = f.timestamp_ns.saturating_sub(ts0) as f64 * 1e-9 / 15.0;
                        if camera_period > 0.0 && per_frame > 0.9 * camera_period {
                            warned = true;
                            tracing::warn!(
                                "the disk does not keep up with the camera: writing a frame takes {:.1} ms, the camera \
                                 sends one every {:.1} ms; frames the writer cannot take are left out of the record \
                                 and counted (record_dropped)",
                                per_frame * 1e3,
                                camera_period * 1e3
                            );
                        }
                    }
                    if limit.is_some_and(|n| written >= n) {
                        done.store(true, Ordering::Relaxed);
                        break;
                    }
                }
                let secs = busy.as_secs_f64().max(1e-9);
                Ok(RecordStats {
                    written,
                    mean_write_ms: if written > 0 { secs * 1e3 / written as f64 } else { 0.0 },
                    write_rate_mb_s: bytes as f64 / secs / 1e6,
                })
            })
            .context("cannot start the recording thread")?;
        Ok(AllFrames { thread: Some(thread) })
    }

    /// Waits for the writer (its queue closed when the capture stops).
    pub fn finish(mut self) -> Result<RecordStats, String> {
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err("the recording thread failed".into()),
            None => Ok(RecordStats::default()),
        }
    }
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack cameras
  beadtrack cameras --json

GenICam cameras (GigE Vision, USB3 Vision) come through Aravis, in a build
with `--features aravis`; V4L2 devices in a build with `--features v4l`.
GigE Vision discovery broadcasts on every network interface and takes about
a second. The synthetic camera is always there.")]
pub struct CamerasArgs {
    /// One JSON object per camera.
    #[arg(long)]
    json: bool,
}

/// Runs `beadtrack cameras`.
#[allow(clippy::vec_init_then_push)] // a note per feature left out of the build
pub fn list(a: CamerasArgs) -> Result<ExitCode> {
    #[cfg_attr(not(any(feature = "aravis", feature = "v4l")), allow(unused_mut))]
    let mut rows = vec![json!({ "camera": "synthetic", "what": "the simulated IR camera over a simulated plate" })];
    let mut notes: Vec<String> = Vec::new();
    #[cfg(feature = "aravis")]
    match beadtrack_camera::aravis::list() {
        Ok(found) => rows.extend(found.into_iter().map(|c| {
            json!({ "camera": format!("aravis:{}", c.id), "what": format!("{} {} ({}, {})", c.vendor, c.model, c.protocol, c.address) })
        })),
        Err(e) => notes.push(format!("GenICam: {e}")),
    }
    #[cfg(not(feature = "aravis"))]
    notes.push(
        "GenICam / GigE Vision: not in this build (cargo build --features aravis; needs libaravis-dev)".to_string(),
    );
    #[cfg(feature = "v4l")]
    rows.extend(
        beadtrack_camera::v4l::list()
            .into_iter()
            .map(|d| json!({ "camera": format!("v4l:{}", d.path), "what": d.name })),
    );
    #[cfg(not(feature = "v4l"))]
    notes.push("V4L2: not in this build (cargo build --features v4l; needs libclang-dev)".to_string());
    for r in &rows {
        if a.json {
            println!("{r}");
        } else {
            println!("{:<40} {}", r["camera"].as_str().unwrap_or(""), r["what"].as_str().unwrap_or(""));
        }
    }
    for n in notes {
        tracing::info!("{n}");
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, Args)]
#[command(after_help = "Examples:
  beadtrack capture --camera synthetic --frames 50 -o captures/demo
  beadtrack capture --camera aravis:192.168.10.20 --pixel-format Mono16 --fps 50 --frames 500 -o captures/plate7
  beadtrack capture --camera v4l:/dev/video0 --pixel-format GREY --frames 100 -o captures/usb
  beadtrack detect --overlay captures/demo/overlay captures/demo/frames
  beadtrack replay captures/demo                     the tracker over the captured frames

Records every frame the camera sends, without tracking: DIR/frames/frame_NNNNN.png
(at the camera's depth, 8 or 16 bits), DIR/capture.jsonl (a line per frame: the
camera's frame id and timestamp, the host time), DIR/capture.json (the camera,
the counters: frames lost by the camera, incomplete, left out because the disk
did not keep up) and DIR/run.json. Ctrl-C stops cleanly; an unplugged camera
stops the capture with every frame so far recorded.")]
pub struct CaptureArgs {
    #[command(flatten)]
    camera: CameraArgs,
    /// Frames to record.
    #[arg(long, value_name = "N", default_value_t = 100)]
    frames: u64,
    /// The capture directory (a fresh one: `DIR-2`, ... when it exists).
    #[arg(short, long, value_name = "DIR")]
    out: PathBuf,
    /// Frames the writer may fall behind the camera before frames are left out of the record.
    #[arg(long, value_name = "N", default_value_t = 64)]
    queue: usize,
    /// Print the capture's summary as one JSON object.
    #[arg(long)]
    json: bool,
}

/// The simulated plate of the synthetic camera when no robot moves it:
/// the default scenario, the camera walking along its bead.
pub fn walk_scene(fps: f64) -> Result<Scene> {
    let sc = crate::sim::load_scenario(Some(crate::track::DEFAULT_SCENARIO), None)?;
    // 20 mm/s along the bead.
    Ok(Scene::Walk { sim: Simulator::new(sc), seed: 0, step_mm: 20.0 / fps.max(0.1) })
}

/// Runs `beadtrack capture`.
pub fn capture(a: CaptureArgs) -> Result<ExitCode> {
    let spec = a.camera.camera.clone().context("`beadtrack capture` needs --camera (see `beadtrack cameras`)")?;
    if a.frames == 0 {
        bail!("--frames 0: nothing to capture");
    }
    let camera = open(&a.camera, walk_scene)?;
    let description = camera.describe();
    let dir = crate::track::fresh_dir(a.out.clone())?;
    write_run_file(
        &dir.join("run.json"),
        json!({ "kind": "capture", "camera": spec.to_string(), "description": description,
                "version": env!("CARGO_PKG_VERSION") })
        .to_string(),
    )?;
    tracing::info!("capturing {} frames from {description} into {}", a.frames, dir.display());
    let (capture, rx) = Capture::start_recording(camera, a.queue);
    let done = Arc::new(AtomicBool::new(false));
    let writer = AllFrames::start(rx, &dir.join("capture.jsonl"), &dir.join("frames"), Some(a.frames), done.clone())?;
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let c = cancel.clone();
        let _ = ctrlc::set_handler(move || c.store(true, Ordering::Relaxed));
    }
    let bar = crate::progress(Some(a.frames), "{bar:40} {pos}/{len} frames  {msg}", a.json);
    let patience = Duration::from_millis(a.camera.frame_timeout_ms.max(1)) * 5;
    let (mut last_received, mut last_change) = (0, Instant::now());
    let stop = loop {
        std::thread::sleep(Duration::from_millis(20));
        let s = capture.stats();
        bar.set_position(s.received.min(a.frames));
        if s.received != last_received {
            (last_received, last_change) = (s.received, Instant::now());
        }
        if done.load(Ordering::Relaxed) {
            break "frames".to_string();
        }
        if cancel.load(Ordering::Relaxed) {
            break "cancelled".to_string();
        }
        if let Some(e) = capture.ended() {
            break format!("camera_lost: {e}");
        }
        if last_change.elapsed() > patience {
            break format!(
                "no_frames: nothing from the camera for {:.1} s (unplugged, powered off, or its network is down)",
                patience.as_secs_f64()
            );
        }
    };
    let stats = capture.stats();
    drop(capture); // ends the queue: the writer records what is queued, then stops
    let record = writer.finish();
    bar.finish_and_clear();
    let (record, record_error) = match record {
        Ok(r) => (r, None),
        Err(e) => (RecordStats::default(), Some(e)),
    };
    let summary = json!({
        "camera": spec.to_string(),
        "description": description,
        "frames": record.written,
        "asked": a.frames,
        "stop": stop,
        // Nothing takes the newest frame here: `stale` and `delivered` would mean nothing.
        "capture": { "received": stats.received, "camera_dropped": stats.camera_dropped,
                     "incomplete": stats.incomplete, "timeouts": stats.timeouts,
                     "record_dropped": stats.record_dropped },
        "record": record,
        "record_error": record_error,
        "dir": dir.display().to_string(),
    });
    write_run_file(&dir.join("capture.json"), serde_json::to_string_pretty(&summary)?)?;
    if a.json {
        println!("{summary}");
    } else {
        println!(
            "{} frames from {description} into {}; the camera lost {}, {} incomplete, {} left out of the record (the disk); writing {:.1} ms a frame",
            record.written,
            dir.display(),
            stats.camera_dropped,
            stats.incomplete,
            stats.record_dropped,
            record.mean_write_ms
        );
    }
    if stats.record_dropped > 0 {
        tracing::warn!(
            "{} frames were left out of the record: the disk did not keep up ({:.1} MB/s written)",
            stats.record_dropped,
            record.write_rate_mb_s
        );
    }
    if let Some(e) = record_error {
        bail!("recording stopped: {e}; {} holds every frame up to the last line of its capture.jsonl", dir.display());
    }
    if stop != "frames" && stop != "cancelled" {
        bail!(
            "the capture stopped after {} of {} frames: {}; {} holds them",
            record.written,
            a.frames,
            stop.split_once(": ").map_or(stop.as_str(), |(_, m)| m),
            dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]
    use super::*;
    use beadtrack_core::Frame;

    #[test]
    fn specs_parse_and_print() {
        assert_eq!(
            "synthetic".parse::<CameraSpec>().unwrap(),
            CameraSpec::Synthetic { fps: 25.0, unplug_after: None, lose_every: 0 }
        );
        assert_eq!(
            "synthetic:fps=50,unplug_after=9".parse::<CameraSpec>().unwrap(),
            CameraSpec::Synthetic { fps: 50.0, unplug_after: Some(9), lose_every: 0 }
        );
        assert_eq!("aravis".parse::<CameraSpec>().unwrap(), CameraSpec::Aravis(None));
        assert_eq!("aravis:192.168.10.20".parse::<CameraSpec>().unwrap().to_string(), "aravis:192.168.10.20");
        assert_eq!("v4l:2".parse::<CameraSpec>().unwrap(), CameraSpec::V4l("/dev/video2".into()));
        for bad in ["v4l", "usb:0", "synthetic:fps=0", "synthetic:speed=3", ""] {
            assert!(bad.parse::<CameraSpec>().is_err(), "{bad}");
        }
        assert_eq!(parse_roi("0,8,320,240").unwrap(), [0, 8, 320, 240]);
        assert!(parse_roi("0,8,0,240").is_err() && parse_roi("a,b,c,d").is_err());
    }

    #[test]
    fn a_frame_of_another_size_stops_the_run_and_a_silent_camera_is_a_hold() {
        // 4x4 frames, then 5x4 from the fourth on (the camera's region changed).
        let cam = SyntheticCamera::new(200.0, |k| {
            let w = if k < 3 { 4 } else { 5 };
            AnyFrame::U16(Frame::from_vec(w, 4, vec![k as u16; w * 4]).unwrap())
        });
        let (mut src, tap) = LiveSource::new(Capture::start(Box::new(cam)), Duration::from_secs(2), None);
        src.settle_frames = 0;
        let mut sizes = Vec::new();
        let err = loop {
            match src.capture(Pose::default(), 0) {
                Ok(f) => sizes.push(f.width()),
                Err(e) => break e,
            }
        };
        assert!(sizes.iter().all(|&w| w == 4) && !sizes.is_empty(), "{sizes:?}");
        assert!(
            matches!(err, CaptureError::Failed(ref m) if m.contains("is 5x4, the run's frames are 4x4")),
            "{err:?}"
        );
        assert!(tap.take().0.is_some());

        // A camera that sends nothing within the timeout: a miss, logged as a hold.
        let cam = SyntheticCamera::new(1.0, |_| AnyFrame::U8(Frame::from_vec(2, 2, vec![0; 4]).unwrap()));
        let (mut src, tap) = LiveSource::new(Capture::start(Box::new(cam)), Duration::from_millis(50), None);
        src.settle_frames = 0;
        src.capture(Pose::default(), 0).unwrap(); // the first frame comes at once
        let e = src.capture(Pose::default(), 1).unwrap_err();
        assert!(matches!(e, CaptureError::Missed(ref m) if m.contains("within 50 ms")), "{e:?}");
        assert_eq!(tap.take().1.len(), 1);
    }
}
