//! GenICam / GigE Vision (and USB3 Vision) cameras through Aravis (issue
//! #11; cargo feature `aravis`, system library `libaravis-dev`). A camera is
//! opened by its Aravis id (`vendor-model-serial`), its IP address, or as the
//! first one found; pixel format, region, exposure and frame rate are set
//! where the camera offers them, and the stream runs on a pool of buffers
//! that are pushed back after each frame. Frames carry the camera's frame id
//! (16 bits on GigE Vision) and timestamp; buffers that arrive incomplete
//! (missing packets, a timeout) are counted, never handed out.

use std::sync::Arc;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use aravis::prelude::*;
use aravis::{AcquisitionMode, Aravis, BufferStatus};
use serde::Serialize;

use crate::pixels::{PixelFormat, to_frame};
use crate::{Camera, CameraError, CameraFrame, Grab};

/// Aravis's global state is taken once per process.
static ARAVIS: OnceLock<Option<Aravis>> = OnceLock::new();

fn aravis() -> Result<&'static Aravis, CameraError> {
    ARAVIS
        .get_or_init(|| Aravis::initialize().ok())
        .as_ref()
        .ok_or_else(|| CameraError::NotFound("Aravis could not be initialised".into()))
}

/// A camera Aravis can reach.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct CameraInfo {
    /// Aravis's id (`vendor-model-serial`): `--camera aravis:ID`.
    pub id: String,
    /// Vendor.
    pub vendor: String,
    /// Model.
    pub model: String,
    /// `GigEVision`, `USB3Vision`, ...
    pub protocol: String,
    /// Its address (IP for GigE Vision).
    pub address: String,
}

/// The GenICam cameras on every interface (GigE Vision discovery broadcasts
/// on each network interface and waits about a second).
pub fn list() -> Result<Vec<CameraInfo>, CameraError> {
    let s = |c: std::ffi::CString| c.to_string_lossy().into_owned();
    Ok(aravis()?
        .get_device_list()
        .into_iter()
        .map(|d| CameraInfo {
            id: s(d.id),
            vendor: s(d.vendor),
            model: s(d.model),
            protocol: s(d.protocol),
            address: s(d.address),
        })
        .collect())
}

/// What to set on a camera; `None` leaves the camera's own setting.
#[derive(Debug, Clone, PartialEq, Default, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AravisSettings {
    /// GenICam pixel format: Mono8, Mono10, Mono12, Mono14 or Mono16.
    pub pixel_format: Option<String>,
    /// Region of interest, pixels: `[x, y, width, height]`.
    pub region_px: Option<[u32; 4]>,
    /// Exposure (integration) time, µs.
    pub exposure_us: Option<f64>,
    /// Frame rate, frames a second.
    pub frame_rate_hz: Option<f64>,
    /// Buffers in the stream's pool (default 8).
    pub buffers: Option<usize>,
    /// GigE Vision: ask the camera to resend lost packets (Aravis's default,
    /// `None`); `Some(false)` takes a frame with a lost packet as incomplete
    /// at once, without the resend's latency.
    pub packet_resend: Option<bool>,
}

/// A camera streaming through Aravis.
pub struct AravisCamera {
    camera: aravis::Camera,
    stream: aravis::Stream,
    format: PixelFormat,
    format_name: String,
    description: String,
    lost: Arc<AtomicBool>,
    acquiring: bool,
}

fn err<E: std::fmt::Display>(what: &str) -> impl Fn(E) -> CameraError + '_ {
    move |e| CameraError::Format(format!("{what}: {e}"))
}

impl AravisCamera {
    /// Opens the camera `id` (an Aravis id or an IP address; `None`: the
    /// first found), applies `settings`, and starts streaming.
    pub fn open(id: Option<&str>, settings: &AravisSettings) -> Result<AravisCamera, CameraError> {
        aravis()?;
        let name = id.unwrap_or("the first camera found").to_string();
        let camera = aravis::Camera::new(id).map_err(|e| CameraError::NotFound(format!("{name}: {e}")))?;
        let vendor = camera.vendor_name().map(|s| s.to_string()).unwrap_or_default();
        let model = camera.model_name().map(|s| s.to_string()).unwrap_or_default();
        let device = camera.device_id().map(|s| s.to_string()).unwrap_or_default();
        if let Some(f) = &settings.pixel_format {
            PixelFormat::from_genicam(f)?;
            let offered = camera.dup_available_pixel_formats_as_strings().unwrap_or_default();
            if !offered.iter().any(|o| o.as_str() == f) {
                let offered: Vec<&str> = offered.iter().map(|o| o.as_str()).collect();
                return Err(CameraError::Format(format!(
                    "{vendor} {model} does not offer pixel format {f}; it offers {}",
                    offered.join(", ")
                )));
            }
            camera.set_pixel_format_from_string(f).map_err(err("setting the pixel format"))?;
        }
        if let Some([x, y, w, h]) = settings.region_px {
            let i = |v: u32| i32::try_from(v).unwrap_or(i32::MAX);
            let (wmin, wmax) = camera.width_bounds().map_err(err("reading the width bounds"))?;
            let (hmin, hmax) = camera.height_bounds().map_err(err("reading the height bounds"))?;
            if !(wmin..=wmax).contains(&i(w)) || !(hmin..=hmax).contains(&i(h)) {
                return Err(CameraError::Format(format!(
                    "region {w}x{h}: the camera takes {wmin}..{wmax} x {hmin}..{hmax} pixels"
                )));
            }
            camera.set_region(i(x), i(y), i(w), i(h)).map_err(err("setting the region"))?;
        }
        if let Some(us) = settings.exposure_us {
            if camera.is_exposure_time_available().unwrap_or(false) {
                let (lo, hi) = camera.exposure_time_bounds().map_err(err("reading the exposure bounds"))?;
                if !(lo..=hi).contains(&us) {
                    return Err(CameraError::Format(format!("exposure {us} µs: the camera takes {lo}..{hi} µs")));
                }
                camera.set_exposure_time(us).map_err(err("setting the exposure"))?;
            } else {
                tracing::warn!("{vendor} {model} has no exposure time to set; exposure_us is ignored");
            }
        }
        if let Some(hz) = settings.frame_rate_hz {
            if camera.is_frame_rate_available().unwrap_or(false) {
                let (lo, hi) = camera.frame_rate_bounds().map_err(err("reading the frame-rate bounds"))?;
                if !(lo..=hi).contains(&hz) {
                    return Err(CameraError::Format(format!(
                        "frame rate {hz} /s: the camera takes {lo}..{hi} frames a second"
                    )));
                }
                camera.set_frame_rate(hz).map_err(err("setting the frame rate"))?;
            } else {
                tracing::warn!("{vendor} {model} has no frame rate to set; frame_rate_hz is ignored");
            }
        }
        let format_name = camera.pixel_format_as_string().map_err(err("reading the pixel format"))?.to_string();
        let format = PixelFormat::from_genicam(&format_name)?;
        camera.set_acquisition_mode(AcquisitionMode::Continuous).map_err(err("setting continuous acquisition"))?;
        let payload = camera.payload().map_err(err("reading the payload size"))? as usize;
        let stream = camera.create_stream().map_err(|e| CameraError::Lost(format!("opening the stream: {e}")))?;
        if let Some(resend) = settings.packet_resend {
            use glib::prelude::Cast;
            match stream.downcast_ref::<aravis::GvStream>() {
                Some(gv) => gv.set_packet_resend(if resend {
                    aravis::GvStreamPacketResend::Always
                } else {
                    aravis::GvStreamPacketResend::Never
                }),
                None => tracing::warn!("packet_resend is for GigE Vision streams; ignored"),
            }
        }
        for _ in 0..settings.buffers.unwrap_or(8).clamp(2, 256) {
            stream.push_buffer(aravis::Buffer::new_allocate(payload));
        }
        let lost = Arc::new(AtomicBool::new(false));
        if let Some(d) = camera.device() {
            let flag = lost.clone();
            d.connect_control_lost(move |_| flag.store(true, Ordering::Relaxed));
        }
        camera.start_acquisition().map_err(err("starting the acquisition"))?;
        let (_, _, w, h) = camera.region().unwrap_or_default();
        Ok(AravisCamera {
            camera,
            stream,
            format,
            description: format!("{vendor} {model} ({device}), {w}x{h} {format_name}"),
            format_name,
            lost,
            acquiring: true,
        })
    }

    /// The pixel format it streams.
    pub fn pixel_format(&self) -> &str {
        &self.format_name
    }
}

impl Camera for AravisCamera {
    fn describe(&self) -> String {
        self.description.clone()
    }

    fn grab(&mut self, timeout: Duration) -> Result<Grab, CameraError> {
        if self.lost.load(Ordering::Relaxed) {
            return Err(CameraError::Lost(format!("{}: the control connection was lost", self.description)));
        }
        let us = u64::try_from(timeout.as_micros()).unwrap_or(u64::MAX);
        let Some(buffer) = self.stream.timeout_pop_buffer(us) else {
            if self.lost.load(Ordering::Relaxed) {
                return Err(CameraError::Lost(format!("{}: the control connection was lost", self.description)));
            }
            return Err(CameraError::Timeout(timeout));
        };
        let frame_id = buffer.frame_id();
        let grab = match buffer.status() {
            BufferStatus::Success => {
                let (w, h) = (buffer.image_width(), buffer.image_height());
                let got = buffer.image_pixel_format();
                let expected = aravis_format(self.format);
                let data = buffer.image_data();
                let timestamp_ns = buffer.timestamp();
                if expected.is_some_and(|e| e != got.raw()) {
                    Err(CameraError::Format(format!(
                        "the camera sent pixel format 0x{:08x}, not the {} it was set to",
                        got.raw(),
                        self.format_name
                    )))
                } else {
                    let (w, h) = (usize::try_from(w).unwrap_or(0), usize::try_from(h).unwrap_or(0));
                    match to_frame(&data, w, h, w * self.format.bytes_per_pixel(), self.format) {
                        Ok(frame) => Ok(Grab::Frame(CameraFrame { frame, frame_id, timestamp_ns })),
                        Err(e) => Ok(Grab::Incomplete { frame_id: Some(frame_id), reason: e.to_string() }),
                    }
                }
            }
            status => Ok(Grab::Incomplete { frame_id: Some(frame_id), reason: format!("{status:?}") }),
        };
        self.stream.push_buffer(buffer);
        grab
    }
}

/// The GenICam PFNC code a [`PixelFormat`] arrives as.
fn aravis_format(f: PixelFormat) -> Option<u32> {
    Some(match f {
        PixelFormat::Mono8 => aravis::PixelFormat::MONO_8.raw(),
        PixelFormat::Mono16 { bits: 10 } => aravis::PixelFormat::MONO_10.raw(),
        PixelFormat::Mono16 { bits: 12 } => aravis::PixelFormat::MONO_12.raw(),
        PixelFormat::Mono16 { bits: 14 } => aravis::PixelFormat::MONO_14.raw(),
        PixelFormat::Mono16 { bits: 16 } => aravis::PixelFormat::MONO_16.raw(),
        _ => return None,
    })
}

impl Drop for AravisCamera {
    fn drop(&mut self) {
        if self.acquiring && !self.lost.load(Ordering::Relaxed) {
            let _ = self.camera.stop_acquisition();
        }
    }
}
