//! V4L2 video devices (issue #11; cargo feature `v4l`): GREY, Y16 and YUYV
//! cameras streamed through memory-mapped buffers, with the driver's
//! sequence number as frame id and its timestamp. A buffer the driver flags
//! as erroneous, or shorter than its format, is counted incomplete. The
//! conversion itself is [`crate::pixels`], tested without a device.

use std::path::Path;
use std::time::Duration;

use serde::Serialize;
use v4l::buffer::{Flags, Type};
use v4l::io::traits::CaptureStream;
use v4l::video::Capture as _;

use crate::pixels::{PixelFormat, to_frame};
use crate::{Camera, CameraError, CameraFrame, Grab};

/// A V4L2 device node.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct DeviceInfo {
    /// Its path: `--camera v4l:PATH`.
    pub path: String,
    /// The driver's name for it.
    pub name: String,
}

/// The V4L2 device nodes present (`/dev/video*`).
pub fn list() -> Vec<DeviceInfo> {
    v4l::context::enum_devices()
        .into_iter()
        .map(|n| DeviceInfo { path: n.path().display().to_string(), name: n.name().unwrap_or_default() })
        .collect()
}

/// A V4L2 camera streaming.
pub struct V4lCamera {
    stream: v4l::io::mmap::Stream<'static>,
    format: PixelFormat,
    width: usize,
    height: usize,
    stride: usize,
    description: String,
    // The stream holds the device's handle; the device is kept for its lifetime.
    _device: v4l::Device,
}

impl V4lCamera {
    /// Opens `path`, optionally asking for a `size` (width, height) and a
    /// fourcc (`GREY`, `Y16 `, `YUYV`); the driver's answer is what streams.
    pub fn open(path: &Path, size: Option<(u32, u32)>, fourcc: Option<[u8; 4]>) -> Result<V4lCamera, CameraError> {
        let device =
            v4l::Device::with_path(path).map_err(|e| CameraError::NotFound(format!("{}: {e}", path.display())))?;
        let card = device.query_caps().map(|c| c.card).unwrap_or_default();
        let mut fmt = device.format().map_err(|e| CameraError::Format(format!("{}: {e}", path.display())))?;
        if size.is_some() || fourcc.is_some() {
            if let Some((w, h)) = size {
                (fmt.width, fmt.height) = (w, h);
            }
            if let Some(f) = fourcc {
                fmt.fourcc = v4l::FourCC::new(&f);
            }
            fmt = device
                .set_format(&fmt)
                .map_err(|e| CameraError::Format(format!("{}: setting the format: {e}", path.display())))?;
        }
        let format = PixelFormat::from_fourcc(fmt.fourcc.repr)?;
        let stream = v4l::io::mmap::Stream::with_buffers(&device, Type::VideoCapture, 4)
            .map_err(|e| CameraError::Lost(format!("{}: opening the stream: {e}", path.display())))?;
        let (width, height) = (fmt.width as usize, fmt.height as usize);
        Ok(V4lCamera {
            stream,
            format,
            width,
            height,
            stride: fmt.stride as usize,
            description: format!("{card} ({}), {width}x{height} {}", path.display(), fmt.fourcc),
            _device: device,
        })
    }
}

impl Camera for V4lCamera {
    fn describe(&self) -> String {
        self.description.clone()
    }

    fn grab(&mut self, timeout: Duration) -> Result<Grab, CameraError> {
        self.stream.set_timeout(timeout.clamp(Duration::from_millis(1), Duration::from_secs(3600)));
        match self.stream.next() {
            Ok((data, meta)) => {
                let frame_id = u64::from(meta.sequence);
                if meta.flags.contains(Flags::ERROR) {
                    return Ok(Grab::Incomplete {
                        frame_id: Some(frame_id),
                        reason: "the driver flags an error".into(),
                    });
                }
                let used = &data[..(meta.bytesused as usize).min(data.len())];
                let timestamp_ns = u64::try_from(meta.timestamp.sec)
                    .unwrap_or(0)
                    .saturating_mul(1_000_000_000)
                    .saturating_add(u64::try_from(meta.timestamp.usec).unwrap_or(0).saturating_mul(1000));
                Ok(match to_frame(used, self.width, self.height, self.stride, self.format) {
                    Ok(frame) => Grab::Frame(CameraFrame { frame, frame_id, timestamp_ns }),
                    Err(e) => Grab::Incomplete { frame_id: Some(frame_id), reason: e.to_string() },
                })
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => Err(CameraError::Timeout(timeout)),
            Err(e) => Err(CameraError::Lost(format!("{}: {e}", self.description))),
        }
    }
}
