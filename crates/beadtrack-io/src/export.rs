//! Writing a sequence of frames (issue #6): a folder of PNGs, a multi-page
//! TIFF, or a MATLAB v5 `.mat` file that MATLAB and `scipy.io.loadmat` read
//! (one H×W×N variable, uncompressed). Each round-trips with
//! [`crate::recording`].

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use beadtrack_core::{AnyFrame, Frame};

use crate::{FrameIoError, io_err};

fn encode_err(path: &Path, e: impl std::fmt::Display) -> FrameIoError {
    FrameIoError::Encode { path: path.to_path_buf(), message: e.to_string() }
}

fn check_same(path: &Path, frames: &[AnyFrame]) -> Result<(), FrameIoError> {
    let Some(first) = frames.first() else { return Err(encode_err(path, "no frames to write")) };
    for (k, f) in frames.iter().enumerate() {
        if (f.width(), f.height(), f.kind()) != (first.width(), first.height(), first.kind()) {
            return Err(encode_err(
                path,
                format!(
                    "frame {k} is {}x{} {}, frame 0 is {}x{} {}: a stack needs one size and sample type",
                    f.width(),
                    f.height(),
                    f.kind(),
                    first.width(),
                    first.height(),
                    first.kind()
                ),
            ));
        }
    }
    Ok(())
}

/// Writes `frame_00000.png`, ... into `dir` (created): 8- and 16-bit frames
/// as they are; float frames as 16-bit `round((v - offset) × scale)`,
/// clamped, when `float_scale` is given, else an error.
pub fn write_png_folder(
    dir: &Path,
    frames: &[AnyFrame],
    float_scale: Option<(f64, f64)>,
) -> Result<Vec<PathBuf>, FrameIoError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let mut out = Vec::with_capacity(frames.len());
    for (k, f) in frames.iter().enumerate() {
        let p = dir.join(format!("frame_{k:05}.png"));
        let to16 = |v: f64, (scale, offset): (f64, f64)| ((v - offset) * scale).round().clamp(0.0, 65535.0) as u16;
        match (f, float_scale) {
            (AnyFrame::U8(x), _) => crate::write_png_u8(&p, x)?,
            (AnyFrame::U16(x), _) => crate::write_png_u16(&p, x)?,
            (AnyFrame::F32(x), Some(s)) => {
                let px = x.as_slice().iter().map(|&v| to16(f64::from(v), s)).collect();
                crate::write_png_u16(&p, &Frame::from_vec(x.width(), x.height(), px).map_err(|e| encode_err(&p, e))?)?
            }
            (AnyFrame::F64(x), Some(s)) => {
                let px = x.as_slice().iter().map(|&v| to16(v, s)).collect();
                crate::write_png_u16(&p, &Frame::from_vec(x.width(), x.height(), px).map_err(|e| encode_err(&p, e))?)?
            }
            (AnyFrame::F32(_) | AnyFrame::F64(_), None) => {
                return Err(encode_err(
                    &p,
                    "float frames need a scale to become 16-bit PNG (or write a TIFF or .mat, which keep floats)",
                ));
            }
        }
        out.push(p);
    }
    Ok(out)
}

/// Writes a multi-page TIFF, one page per frame, samples as they are.
pub fn write_tiff_stack(path: &Path, frames: &[AnyFrame]) -> Result<(), FrameIoError> {
    use tiff::encoder::{TiffEncoder, colortype};
    check_same(path, frames)?;
    let file = std::fs::File::create(path).map_err(|e| io_err(path, e))?;
    let mut enc = TiffEncoder::new(BufWriter::new(file)).map_err(|e| encode_err(path, e))?;
    for f in frames {
        let (w, h) = (f.width() as u32, f.height() as u32);
        match f {
            AnyFrame::U8(x) => enc.write_image::<colortype::Gray8>(w, h, x.as_slice()),
            AnyFrame::U16(x) => enc.write_image::<colortype::Gray16>(w, h, x.as_slice()),
            AnyFrame::F32(x) => enc.write_image::<colortype::Gray32Float>(w, h, x.as_slice()),
            AnyFrame::F64(x) => enc.write_image::<colortype::Gray64Float>(w, h, x.as_slice()),
        }
        .map_err(|e| encode_err(path, e))?;
    }
    Ok(())
}

/// Appends a MAT v5 data element: tag, bytes, padding to 8.
fn element(out: &mut Vec<u8>, ty: u32, bytes: &[u8]) {
    out.extend_from_slice(&ty.to_le_bytes());
    out.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(bytes);
    out.resize(out.len().div_ceil(8) * 8, 0);
}

/// Writes a MATLAB v5 file holding `name` = the frames as an H×W×N array
/// (H×W for one frame) of their class: uint8, uint16, single or double.
pub fn write_mat(path: &Path, name: &str, frames: &[AnyFrame]) -> Result<(), FrameIoError> {
    check_same(path, frames)?;
    let valid = name.len() <= 63
        && name.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !valid {
        return Err(encode_err(path, format!("`{name}` is not a MATLAB variable name")));
    }
    let (w, h, n) = (frames[0].width(), frames[0].height(), frames.len());
    // MATLAB's classes and data types: (mxCLASS, miTYPE, bytes per sample).
    let (class, ty, size) = match &frames[0] {
        AnyFrame::U8(_) => (9u32, 2u32, 1usize),
        AnyFrame::U16(_) => (11, 4, 2),
        AnyFrame::F32(_) => (7, 7, 4),
        AnyFrame::F64(_) => (6, 9, 8),
    };
    let total = w * h * n * size;
    if total > u32::MAX as usize - 4096 {
        return Err(encode_err(path, format!("{total} bytes of samples: more than a MAT v5 element holds (use TIFF)")));
    }
    // Column-major: (row r, column c, frame k) at r + h (c + w k).
    let mut data = vec![0u8; total];
    for (k, f) in frames.iter().enumerate() {
        for r in 0..h {
            for c in 0..w {
                let at = (r + h * (c + w * k)) * size;
                let i = r * w + c;
                match f {
                    AnyFrame::U8(x) => data[at] = x.as_slice()[i],
                    AnyFrame::U16(x) => data[at..at + 2].copy_from_slice(&x.as_slice()[i].to_le_bytes()),
                    AnyFrame::F32(x) => data[at..at + 4].copy_from_slice(&x.as_slice()[i].to_le_bytes()),
                    AnyFrame::F64(x) => data[at..at + 8].copy_from_slice(&x.as_slice()[i].to_le_bytes()),
                }
            }
        }
    }
    let mut body = Vec::with_capacity(total + 256);
    let flags: Vec<u8> = [class, 0].iter().flat_map(|v| v.to_le_bytes()).collect();
    element(&mut body, 6, &flags); // miUINT32 array flags
    let dims: Vec<i32> = if n == 1 { vec![h as i32, w as i32] } else { vec![h as i32, w as i32, n as i32] };
    let dims: Vec<u8> = dims.iter().flat_map(|v| v.to_le_bytes()).collect();
    element(&mut body, 5, &dims); // miINT32 dimensions
    element(&mut body, 1, name.as_bytes()); // miINT8 name
    element(&mut body, ty, &data);
    let mut file = Vec::with_capacity(body.len() + 136);
    let mut text = format!("MATLAB 5.0 MAT-file, written by beadtrack {}", env!("CARGO_PKG_VERSION")).into_bytes();
    text.resize(116, b' ');
    file.extend_from_slice(&text);
    file.extend_from_slice(&[0u8; 8]); // subsystem data offset
    file.extend_from_slice(&0x0100u16.to_le_bytes());
    file.extend_from_slice(b"IM");
    element(&mut file, 14, &body); // miMATRIX
    let f = std::fs::File::create(path).map_err(|e| io_err(path, e))?;
    let mut w = BufWriter::new(f);
    w.write_all(&file).and_then(|_| w.flush()).map_err(|e| io_err(path, e))
}
