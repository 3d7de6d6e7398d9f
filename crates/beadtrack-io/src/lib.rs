//! Reading and writing frames.
//!
//! - PNG: 8- and 16-bit grey (with or without alpha, which is dropped);
//!   colour PNGs are converted to luma.
//! - TIFF: 8-, 16-bit, 32- and 64-bit float grey, any compression the `tiff`
//!   crate decodes (LZW, Deflate, PackBits, with predictors). The first page.
//! - Folders: every PNG/TIFF inside, in natural order (`f2` before `f10`).
//! - Recordings (multi-frame files: `.ptw`, `.sfmov`, `.mat`, multi-page
//!   TIFF): [`recording`].
//!
//! Decoding is bounded (at most [`MAX_SIDE`] pixels a side), so a hostile
//! header cannot make us allocate gigabytes. Every error names the file.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use beadtrack_core::{AnyFrame, Frame, FrameError};

pub mod export;
#[cfg(feature = "mat73")]
mod mat73;
pub mod radiometry;
pub mod recording;

pub use export::{write_mat, write_png_folder, write_tiff_stack};
pub use recording::{OpenOptions, RecordedFrame, Recording, open_recording};

/// Largest accepted frame side, in pixels.
pub const MAX_SIDE: u32 = 32768;

/// Why a frame file could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FrameIoError {
    /// The file could not be opened, read or created.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The bytes are not a valid image of a supported format.
    #[error("{path}: not a readable image: {message}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        message: String,
    },
    /// A valid image of a kind beadtrack does not take.
    #[error("{path}: unsupported image: {what}")]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is unsupported.
        what: String,
    },
    /// A frame whose size does not match its samples.
    #[error("{path}: {source}")]
    Frame {
        /// The file.
        path: PathBuf,
        /// The inconsistency.
        source: FrameError,
    },
    /// A recording whose bytes contradict its own header, or end early.
    #[error("{path}: at byte {offset}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// Where (bytes from the start of the file).
        offset: u64,
        /// What is wrong.
        message: String,
    },
    /// The image could not be encoded.
    #[error("{path}: cannot write image: {message}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// What the encoder said.
        message: String,
    },
}

pub(crate) fn decode_err(path: &Path, e: impl std::fmt::Display) -> FrameIoError {
    FrameIoError::Decode { path: path.to_path_buf(), message: e.to_string() }
}

pub(crate) fn io_err(path: &Path, source: std::io::Error) -> FrameIoError {
    FrameIoError::Io { path: path.to_path_buf(), source }
}

/// Image formats by content.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Png,
    Tiff,
}

fn sniff(path: &Path) -> Result<Format, FrameIoError> {
    use std::io::Read;
    let mut f = File::open(path).map_err(|e| io_err(path, e))?;
    let mut magic = [0u8; 8];
    let n = f.read(&mut magic).map_err(|e| io_err(path, e))?;
    let m = &magic[..n];
    if m.starts_with(b"\x89PNG\r\n\x1a\n") {
        Ok(Format::Png)
    } else if m.starts_with(b"II*\0") || m.starts_with(b"MM\0*") || m.starts_with(b"II+\0") || m.starts_with(b"MM\0+") {
        Ok(Format::Tiff)
    } else if n == 0 {
        Err(decode_err(path, "the file is empty"))
    } else {
        Err(decode_err(path, "neither PNG nor TIFF (unknown magic bytes)"))
    }
}

/// Reads a frame from a PNG or TIFF file (recognised by content, not name).
pub fn read_frame(path: &Path) -> Result<AnyFrame, FrameIoError> {
    match sniff(path)? {
        Format::Png => read_png(path),
        Format::Tiff => read_tiff(path),
    }
}

fn frame<T: beadtrack_core::Pixel>(path: &Path, w: u32, h: u32, v: Vec<T>) -> Result<Frame<T>, FrameIoError> {
    Frame::from_vec(w as usize, h as usize, v)
        .map_err(|source| FrameIoError::Frame { path: path.to_path_buf(), source })
}

fn read_png(path: &Path) -> Result<AnyFrame, FrameIoError> {
    use image::{DynamicImage, ImageReader, Limits};
    let mut reader = ImageReader::open(path).map_err(|e| io_err(path, e))?;
    reader.set_format(image::ImageFormat::Png);
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(4 << 30);
    reader.limits(limits);
    let img = reader.decode().map_err(|e| decode_err(path, e))?;
    let (w, h) = (img.width(), img.height());
    Ok(match img {
        DynamicImage::ImageLuma8(b) => AnyFrame::U8(frame(path, w, h, b.into_raw())?),
        DynamicImage::ImageLuma16(b) => AnyFrame::U16(frame(path, w, h, b.into_raw())?),
        DynamicImage::ImageLumaA8(_) | DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_) => {
            AnyFrame::U8(frame(path, w, h, img.to_luma8().into_raw())?)
        }
        DynamicImage::ImageLumaA16(_) | DynamicImage::ImageRgb16(_) | DynamicImage::ImageRgba16(_) => {
            AnyFrame::U16(frame(path, w, h, img.to_luma16().into_raw())?)
        }
        other => {
            return Err(FrameIoError::Unsupported {
                path: path.to_path_buf(),
                what: format!("{:?} pixels", other.color()),
            });
        }
    })
}

fn read_tiff(path: &Path) -> Result<AnyFrame, FrameIoError> {
    use tiff::decoder::{Decoder, Limits};
    let file = File::open(path).map_err(|e| io_err(path, e))?;
    let mut limits = Limits::default();
    limits.decoding_buffer_size = 4 << 30;
    let mut dec = Decoder::new(BufReader::new(file)).map_err(|e| decode_err(path, e))?.with_limits(limits);
    decode_tiff_page(path, &mut dec)
}

/// Decodes the decoder's current TIFF page as one grey frame.
pub(crate) fn decode_tiff_page(
    path: &Path,
    dec: &mut tiff::decoder::Decoder<BufReader<File>>,
) -> Result<AnyFrame, FrameIoError> {
    use tiff::ColorType;
    use tiff::decoder::DecodingResult;
    let (w, h) = dec.dimensions().map_err(|e| decode_err(path, e))?;
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(decode_err(path, format!("frame size {w}x{h} is outside 1..{MAX_SIDE}")));
    }
    let color = dec.colortype().map_err(|e| decode_err(path, e))?;
    match color {
        ColorType::Gray(8) | ColorType::Gray(16) | ColorType::Gray(32) | ColorType::Gray(64) => {}
        other => {
            return Err(FrameIoError::Unsupported {
                path: path.to_path_buf(),
                what: format!("TIFF colour type {other:?}; beadtrack reads single-channel grey TIFF"),
            });
        }
    }
    let data = dec.read_image().map_err(|e| decode_err(path, e))?;
    Ok(match data {
        DecodingResult::U8(v) => AnyFrame::U8(frame(path, w, h, v)?),
        DecodingResult::U16(v) => AnyFrame::U16(frame(path, w, h, v)?),
        DecodingResult::F32(v) => AnyFrame::F32(frame(path, w, h, v)?),
        DecodingResult::F64(v) => AnyFrame::F64(frame(path, w, h, v)?),
        _ => {
            return Err(FrameIoError::Unsupported {
                path: path.to_path_buf(),
                what: "TIFF sample format (signed or 32/64-bit integer)".into(),
            });
        }
    })
}

/// Writes `path` so that it is never seen half-written: `write` fills a
/// temporary file beside it (`.NAME.tmp`), which is then renamed over
/// `path`. A process killed at any moment (issue #10) leaves the whole old
/// file, the whole new one, or none, plus at most a stray temporary file.
/// (Not synced to disk: a power cut may still lose the last files.)
pub fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<(), FrameIoError>) -> Result<(), FrameIoError> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io_err(path, e)
    })
}

/// [`write_atomic`] of bytes.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), FrameIoError> {
    write_atomic(path, |tmp| std::fs::write(tmp, bytes).map_err(|e| io_err(tmp, e)))
}

/// Writes an 8-bit grey PNG.
pub fn write_png_u8(path: &Path, f: &Frame<u8>) -> Result<(), FrameIoError> {
    let img = image::GrayImage::from_raw(f.width() as u32, f.height() as u32, f.as_slice().to_vec())
        .ok_or_else(|| FrameIoError::Encode { path: path.to_path_buf(), message: "size mismatch".into() })?;
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| FrameIoError::Encode { path: path.to_path_buf(), message: e.to_string() })
}

/// Writes a 16-bit grey PNG.
pub fn write_png_u16(path: &Path, f: &Frame<u16>) -> Result<(), FrameIoError> {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
        f.width() as u32,
        f.height() as u32,
        f.as_slice().to_vec(),
    )
    .ok_or_else(|| FrameIoError::Encode { path: path.to_path_buf(), message: "size mismatch".into() })?;
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| FrameIoError::Encode { path: path.to_path_buf(), message: e.to_string() })
}

/// Writes a grey TIFF of 8/16-bit or 32/64-bit float samples.
pub fn write_tiff(path: &Path, f: &AnyFrame) -> Result<(), FrameIoError> {
    use tiff::encoder::{TiffEncoder, colortype};
    let file = File::create(path).map_err(|e| io_err(path, e))?;
    let mut enc = TiffEncoder::new(BufWriter::new(file))
        .map_err(|e| FrameIoError::Encode { path: path.to_path_buf(), message: e.to_string() })?;
    let (w, h) = (f.width() as u32, f.height() as u32);
    let r = match f {
        AnyFrame::U8(x) => enc.write_image::<colortype::Gray8>(w, h, x.as_slice()),
        AnyFrame::U16(x) => enc.write_image::<colortype::Gray16>(w, h, x.as_slice()),
        AnyFrame::F32(x) => enc.write_image::<colortype::Gray32Float>(w, h, x.as_slice()),
        AnyFrame::F64(x) => enc.write_image::<colortype::Gray64Float>(w, h, x.as_slice()),
    };
    r.map_err(|e| FrameIoError::Encode { path: path.to_path_buf(), message: e.to_string() })
}

fn with_suffix(base: &Path, ext: &str) -> PathBuf {
    let mut s = base.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

/// Writes a frame at its own depth: PNG for 8/16-bit, TIFF for floats.
/// `base` gets `.png` or `.tiff` appended; returns the path written.
pub fn write_frame(base: &Path, f: &AnyFrame) -> Result<PathBuf, FrameIoError> {
    match f {
        AnyFrame::U8(x) => {
            let p = with_suffix(base, "png");
            write_png_u8(&p, x).map(|_| p)
        }
        AnyFrame::U16(x) => {
            let p = with_suffix(base, "png");
            write_png_u16(&p, x).map(|_| p)
        }
        AnyFrame::F32(_) | AnyFrame::F64(_) => {
            let p = with_suffix(base, "tiff");
            write_tiff(&p, f).map(|_| p)
        }
    }
}

/// Whether a path names a frame file by extension (png, tif, tiff).
pub fn is_frame_file(path: &Path) -> bool {
    matches!(
        path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(),
        Some("png" | "tif" | "tiff")
    )
}

/// Natural-order key: digit runs compare as numbers.
fn natural_key(s: &str) -> Vec<(u8, u128, String)> {
    let mut out = Vec::new();
    let mut chars = s.chars().peekable();
    while let Some(&c) = chars.peek() {
        let mut run = String::new();
        let digit = c.is_ascii_digit();
        while let Some(&d) = chars.peek() {
            if d.is_ascii_digit() != digit {
                break;
            }
            run.push(d);
            chars.next();
        }
        if digit {
            out.push((0, run.parse::<u128>().unwrap_or(u128::MAX), run));
        } else {
            out.push((1, 0, run.to_lowercase()));
        }
    }
    out
}

/// Expands files and folders into frame files: a folder gives its PNG/TIFF
/// files (not recursive) in natural order; a file is kept as given.
pub fn expand_inputs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, FrameIoError> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| io_err(p, e))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.is_file() && is_frame_file(f))
                .collect();
            files.sort_by_key(|f| {
                natural_key(&f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default())
            });
            out.extend(files);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_and_tiff_round_trip_at_every_depth() {
        let dir = tempfile::tempdir().unwrap();
        let u8f = Frame::from_vec(5, 3, (0..15).map(|i| i as u8 * 17).collect()).unwrap();
        let u16f = Frame::from_vec(5, 3, (0..15).map(|i| 16383 - i as u16 * 1000).collect()).unwrap();
        let f32f = Frame::from_vec(5, 3, (0..15).map(|i| i as f32 * 0.25 - 1.0).collect()).unwrap();
        let f64f = Frame::from_vec(5, 3, (0..15).map(|i| i as f64 * 1e-3 + 20.0).collect()).unwrap();
        for f in [AnyFrame::U8(u8f), AnyFrame::U16(u16f), AnyFrame::F32(f32f), AnyFrame::F64(f64f)] {
            let p = write_frame(&dir.path().join("a.crop"), &f).unwrap();
            assert!(p.to_string_lossy().contains("a.crop."), "{}", p.display());
            assert_eq!(read_frame(&p).unwrap(), f, "{}", p.display());
            if matches!(f, AnyFrame::U8(_) | AnyFrame::U16(_)) {
                let t = dir.path().join("b.tif");
                write_tiff(&t, &f).unwrap();
                assert_eq!(read_frame(&t).unwrap(), f);
            }
        }
    }

    #[test]
    fn an_atomic_write_leaves_the_old_file_or_the_new_one_never_a_part() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("summary.json");
        write_bytes_atomic(&path, b"old").unwrap();
        // A writer that fails half-way leaves the old file and no temporary.
        let failed = write_atomic(&path, |tmp| {
            std::fs::write(tmp, b"ne").unwrap();
            Err(FrameIoError::Encode { path: tmp.to_path_buf(), message: "disk full".into() })
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        write_bytes_atomic(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["summary.json"], "no temporary file is left");
        // A directory that does not exist is a clear error naming the file.
        let err = write_bytes_atomic(&dir.path().join("no/such.json"), b"x").unwrap_err();
        assert!(err.to_string().contains("such.json"), "{err}");
    }

    #[test]
    fn bad_files_give_errors_that_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let empty = dir.path().join("empty.png");
        std::fs::write(&empty, b"").unwrap();
        let junk = dir.path().join("junk.png");
        std::fs::write(&junk, b"hello, not an image").unwrap();
        let f = Frame::from_vec(64, 64, vec![7u16; 4096]).unwrap();
        let good = dir.path().join("good.png");
        write_png_u16(&good, &f).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let trunc = dir.path().join("trunc.png");
        std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
        let trunc_tif = dir.path().join("trunc.tif");
        write_tiff(&trunc_tif, &AnyFrame::U16(f)).unwrap();
        let tb = std::fs::read(&trunc_tif).unwrap();
        std::fs::write(&trunc_tif, &tb[..40]).unwrap();
        for p in [&empty, &junk, &trunc, &trunc_tif, &dir.path().join("missing.png")] {
            let err = read_frame(p).unwrap_err().to_string();
            assert!(err.contains(&*p.file_name().unwrap().to_string_lossy()), "{err}");
        }
    }

    #[test]
    fn folders_expand_in_natural_order() {
        let dir = tempfile::tempdir().unwrap();
        for n in ["f10.png", "f2.png", "f1.tif", "notes.txt"] {
            std::fs::write(dir.path().join(n), b"x").unwrap();
        }
        let got = expand_inputs(&[dir.path().to_path_buf()]).unwrap();
        let names: Vec<_> = got.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["f1.tif", "f2.png", "f10.png"]);
    }
}
