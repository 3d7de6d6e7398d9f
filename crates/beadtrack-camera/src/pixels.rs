//! Camera buffers to frames: GenICam `Mono8` and `Mono10/12/14/16` (one
//! sample in a little-endian 16-bit word), V4L2 `GREY`, `Y16` (little-endian
//! 16 bits) and `YUYV` (the luminance of each pixel pair is taken). Every
//! size is checked against the buffer: a short or odd buffer is an error,
//! never a read past its end.

use beadtrack_core::{AnyFrame, Frame};

use crate::CameraError;

/// A pixel format a camera delivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PixelFormat {
    /// 8 bits a pixel (GenICam Mono8, V4L2 GREY).
    Mono8,
    /// `bits` significant bits in a little-endian 16-bit word (GenICam
    /// Mono10/12/14/16, V4L2 Y16).
    Mono16 {
        /// Significant bits, 9..=16.
        bits: u8,
    },
    /// YUV 4:2:2, Y0 U Y1 V (V4L2 YUYV): the luminance is kept.
    Yuyv,
}

impl PixelFormat {
    /// Bytes of one pixel in the buffer.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Mono8 => 1,
            PixelFormat::Mono16 { .. } | PixelFormat::Yuyv => 2,
        }
    }

    /// From a GenICam name (`Mono8`, `Mono10`, `Mono12`, `Mono14`, `Mono16`).
    pub fn from_genicam(name: &str) -> Result<PixelFormat, CameraError> {
        Ok(match name {
            "Mono8" => PixelFormat::Mono8,
            "Mono10" => PixelFormat::Mono16 { bits: 10 },
            "Mono12" => PixelFormat::Mono16 { bits: 12 },
            "Mono14" => PixelFormat::Mono16 { bits: 14 },
            "Mono16" => PixelFormat::Mono16 { bits: 16 },
            other => {
                return Err(CameraError::Format(format!(
                    "pixel format `{other}`: beadtrack takes Mono8, Mono10, Mono12, Mono14 or Mono16 (unpacked)"
                )));
            }
        })
    }

    /// From a V4L2 fourcc (`GREY`, `Y16 `, `YUYV`).
    pub fn from_fourcc(fourcc: [u8; 4]) -> Result<PixelFormat, CameraError> {
        Ok(match &fourcc {
            b"GREY" => PixelFormat::Mono8,
            b"Y16 " => PixelFormat::Mono16 { bits: 16 },
            b"YUYV" => PixelFormat::Yuyv,
            other => {
                return Err(CameraError::Format(format!(
                    "fourcc `{}`: beadtrack takes GREY, Y16 or YUYV",
                    String::from_utf8_lossy(other)
                )));
            }
        })
    }
}

/// The frame in `data`: `width × height` pixels of `format`, rows `stride`
/// bytes apart (0: packed). A sample over `bits` (a corrupt Mono12 word,
/// say) is an error.
pub fn to_frame(
    data: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    format: PixelFormat,
) -> Result<AnyFrame, CameraError> {
    if width == 0 || height == 0 || width > 32768 || height > 32768 {
        return Err(CameraError::Format(format!("frame size {width}x{height} is outside 1..32768 a side")));
    }
    let row = width * format.bytes_per_pixel();
    let stride = if stride == 0 { row } else { stride };
    if stride < row {
        return Err(CameraError::Format(format!("a row stride of {stride} bytes is less than a {row}-byte row")));
    }
    if format == PixelFormat::Yuyv && width % 2 == 1 {
        return Err(CameraError::Format(format!("YUYV of odd width {width}: pixels come in pairs")));
    }
    let need = stride * (height - 1) + row;
    if data.len() < need {
        return Err(CameraError::Format(format!(
            "a buffer of {} bytes for {width}x{height} {format:?} (stride {stride}) needs {need}",
            data.len()
        )));
    }
    let rows = (0..height).map(|y| &data[y * stride..y * stride + row]);
    let bad = |e: beadtrack_core::FrameError| CameraError::Format(e.to_string());
    Ok(match format {
        PixelFormat::Mono8 => {
            AnyFrame::U8(Frame::from_vec(width, height, rows.flatten().copied().collect()).map_err(bad)?)
        }
        PixelFormat::Yuyv => AnyFrame::U8(
            Frame::from_vec(width, height, rows.flat_map(|r| r.iter().step_by(2).copied()).collect()).map_err(bad)?,
        ),
        PixelFormat::Mono16 { bits } => {
            if !(9..=16).contains(&bits) {
                return Err(CameraError::Format(format!("{bits} significant bits: 9 to 16")));
            }
            let max = if bits == 16 { u16::MAX } else { (1u16 << bits) - 1 };
            let px: Vec<u16> = rows.flat_map(|r| r.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]]))).collect();
            if let Some(v) = px.iter().find(|&&v| v > max) {
                return Err(CameraError::Format(format!("a sample of {v} in a {bits}-bit format")));
            }
            AnyFrame::U16(Frame::from_vec(width, height, px).map_err(bad)?)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_format_converts_and_keeps_the_rows() {
        // 3 x 2 Mono8 with 1 byte of row padding.
        let f = to_frame(&[1, 2, 3, 0, 4, 5, 6, 0], 3, 2, 4, PixelFormat::Mono8).unwrap();
        let AnyFrame::U8(f) = f else { panic!() };
        assert_eq!(f.as_slice(), &[1, 2, 3, 4, 5, 6]);
        // Y16, little-endian.
        let AnyFrame::U16(f) = to_frame(&[0x34, 0x12, 0xff, 0xff], 2, 1, 0, PixelFormat::Mono16 { bits: 16 }).unwrap()
        else {
            panic!()
        };
        assert_eq!(f.as_slice(), &[0x1234, 0xffff]);
        // YUYV: Y0 U Y1 V -> Y0, Y1.
        let AnyFrame::U8(f) = to_frame(&[10, 128, 20, 129, 30, 127, 40, 126], 4, 1, 0, PixelFormat::Yuyv).unwrap()
        else {
            panic!()
        };
        assert_eq!(f.as_slice(), &[10, 20, 30, 40]);
    }

    #[test]
    fn bad_buffers_are_errors_not_reads_past_the_end() {
        for (data, w, h, stride, fmt, want) in [
            (vec![0u8; 5], 3, 2, 0, PixelFormat::Mono8, "needs 6"),
            (vec![0u8; 6], 3, 2, 2, PixelFormat::Mono8, "less than a 3-byte row"),
            (vec![0u8; 6], 3, 1, 0, PixelFormat::Yuyv, "odd width"),
            (vec![0u8; 4], 0, 1, 0, PixelFormat::Mono8, "outside 1..32768"),
            (vec![0x00, 0x10], 1, 1, 0, PixelFormat::Mono16 { bits: 12 }, "a sample of 4096"),
            (vec![0u8; 2], 1, 1, 0, PixelFormat::Mono16 { bits: 4 }, "9 to 16"),
        ] {
            let e = to_frame(&data, w, h, stride, fmt).unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
        // 0x0fff is 4095: fine in 12 bits; 0x1000 is not.
        assert!(to_frame(&[0xff, 0x0f], 1, 1, 0, PixelFormat::Mono16 { bits: 12 }).is_ok());
        assert!(to_frame(&[0x00, 0x10], 1, 1, 0, PixelFormat::Mono16 { bits: 12 }).is_err());
    }

    #[test]
    fn format_names_map_and_unknown_ones_are_named() {
        assert_eq!(PixelFormat::from_genicam("Mono14").unwrap(), PixelFormat::Mono16 { bits: 14 });
        assert_eq!(PixelFormat::from_fourcc(*b"Y16 ").unwrap(), PixelFormat::Mono16 { bits: 16 });
        assert!(PixelFormat::from_genicam("BayerRG8").unwrap_err().to_string().contains("BayerRG8"));
        assert!(PixelFormat::from_fourcc(*b"MJPG").unwrap_err().to_string().contains("MJPG"));
    }
}
