//! Recordings: sequences of IR frames in the files labs bring (issue #6).
//! The thesis's frames were MATLAB `.mat` sequences saved by a LabVIEW
//! front end (section 3.1); a FLIR SC5000 user has ResearchIR/Altair files.
//!
//! | format | how it is recognised | samples |
//! |---|---|---|
//! | Cedip/FLIR `.ptw` | bytes 0..3 `CED` | u16 counts |
//! | FLIR ResearchIR `.sfmov` | a `Key Value` text header ending in a `DATA` line | f32 (°C) or u16 |
//! | MATLAB `.mat` v5 | text header `MATLAB 5.0 MAT-file` | uint8, uint16, single, double; H×W or H×W×N |
//! | MATLAB `.mat` v7.3 (feature `mat73`) | text header `MATLAB 7.3 MAT-file`, then HDF5 | as v5 |
//! | multi-page TIFF | `II*\0` or `MM\0*` | as [`crate::read_frame`], one frame per page |
//! | a folder of PNG/TIFF frames, or one such file | | one frame per file, natural order |
//!
//! Every reader checks the declared sizes against the file's length before it
//! allocates, and every error names the file and, for the binary formats, the
//! byte offset.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use beadtrack_core::{AnyFrame, Frame};

use crate::{FrameIoError, MAX_SIDE, decode_err, io_err};

/// Largest accepted frame, in pixels (a hostile header cannot make us allocate more).
pub const MAX_FRAME_PIXELS: usize = 1 << 28;

/// One frame of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedFrame {
    /// The pixels.
    pub frame: AnyFrame,
    /// Seconds from the start of the recording, when the file says.
    pub timestamp_s: Option<f64>,
}

/// A sequence of frames, read by index.
pub trait Recording: Send {
    /// The file or folder.
    fn path(&self) -> &Path;
    /// A short name of the format (`"ptw"`, `"sfmov"`, `"mat"`, `"tiff"`, `"frames"`).
    fn format(&self) -> &'static str;
    /// Number of frames.
    fn len(&self) -> usize;
    /// Whether there are no frames.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Frame `index`, from 0.
    fn read(&mut self, index: usize) -> Result<RecordedFrame, FrameIoError>;
}

/// How to open a recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OpenOptions {
    /// The `.mat` variable to read; default: the largest 2-D or 3-D numeric array.
    pub mat_var: Option<String>,
}

fn format_err(path: &Path, offset: u64, message: impl Into<String>) -> FrameIoError {
    FrameIoError::Format { path: path.to_path_buf(), offset, message: message.into() }
}

/// Whether a path is a recording (a multi-frame format) by its content or extension.
pub fn is_recording(path: &Path) -> bool {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    matches!(ext.as_deref(), Some("ptw" | "sfmov" | "mat"))
}

/// Opens a recording: a `.ptw`, `.sfmov`, `.mat` or TIFF file, one PNG, or a folder of frames.
pub fn open_recording(path: &Path, opts: &OpenOptions) -> Result<Box<dyn Recording>, FrameIoError> {
    if path.is_dir() {
        let files = crate::expand_inputs(&[path.to_path_buf()])?;
        if files.is_empty() {
            return Err(decode_err(path, "the folder holds no PNG or TIFF frames"));
        }
        return Ok(Box::new(FrameFiles { path: path.to_path_buf(), files }));
    }
    let mut head = [0u8; 128];
    let n = {
        let mut f = File::open(path).map_err(|e| io_err(path, e))?;
        read_up_to(&mut f, &mut head).map_err(|e| io_err(path, e))?
    };
    let head = &head[..n];
    if n == 0 {
        return Err(decode_err(path, "the file is empty"));
    }
    if head.starts_with(b"CED") {
        return Ok(Box::new(Ptw::open(path)?));
    }
    if head.starts_with(b"MATLAB 5.0 MAT-file") {
        return Ok(Box::new(Mat::open(path, opts)?));
    }
    if head.starts_with(b"MATLAB 7.3 MAT-file") {
        #[cfg(feature = "mat73")]
        return Ok(Box::new(crate::mat73::Mat73::open(path, opts)?));
        #[cfg(not(feature = "mat73"))]
        return Err(FrameIoError::Unsupported {
            path: path.to_path_buf(),
            what: "MATLAB v7.3 (HDF5) files in this build; rebuild with `--features mat73` (needs libhdf5-dev), \
                   or save with `save(..., '-v7')`"
                .into(),
        });
    }
    if head.starts_with(b"II*\0") || head.starts_with(b"MM\0*") {
        return Ok(Box::new(TiffStack::open(path)?));
    }
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    if ext.as_deref() == Some("sfmov") || head.windows(6).any(|w| w == b"xPixls") {
        return Ok(Box::new(Sfmov::open(path)?));
    }
    match ext.as_deref() {
        Some("mat") => return Err(format_err(path, 0, "no `MATLAB 5.0 MAT-file` header: not a MATLAB v5 file")),
        Some("ptw") => return Err(format_err(path, 0, "no `CED` signature: not a PTW file")),
        _ => {}
    }
    // One frame file.
    Ok(Box::new(FrameFiles { path: path.to_path_buf(), files: vec![path.to_path_buf()] }))
}

fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

fn check_size(path: &Path, offset: u64, w: usize, h: usize) -> Result<(), FrameIoError> {
    if w == 0 || h == 0 || w > MAX_SIDE as usize || h > MAX_SIDE as usize || w * h > MAX_FRAME_PIXELS {
        return Err(format_err(path, offset, format!("frame size {w}x{h} is outside 1..{MAX_SIDE} a side")));
    }
    Ok(())
}

fn file_len(path: &Path) -> Result<u64, FrameIoError> {
    std::fs::metadata(path).map(|m| m.len()).map_err(|e| io_err(path, e))
}

/// Reads exactly `len` bytes at `offset`, or says where the file ends.
fn read_at(file: &mut BufReader<File>, path: &Path, offset: u64, len: usize) -> Result<Vec<u8>, FrameIoError> {
    file.seek(SeekFrom::Start(offset)).map_err(|e| io_err(path, e))?;
    let mut buf = vec![0u8; len];
    let n = read_up_to(file, &mut buf).map_err(|e| io_err(path, e))?;
    if n < len {
        return Err(format_err(path, offset + n as u64, format!("the file ends {} bytes early", len - n)));
    }
    Ok(buf)
}

/// A folder of frame files, or one file.
struct FrameFiles {
    path: PathBuf,
    files: Vec<PathBuf>,
}

impl Recording for FrameFiles {
    fn path(&self) -> &Path {
        &self.path
    }
    fn format(&self) -> &'static str {
        "frames"
    }
    fn len(&self) -> usize {
        self.files.len()
    }
    fn read(&mut self, index: usize) -> Result<RecordedFrame, FrameIoError> {
        let f = self.files.get(index).ok_or_else(|| decode_err(&self.path, format!("no frame {index}")))?;
        Ok(RecordedFrame { frame: crate::read_frame(f)?, timestamp_s: None })
    }
}

/// Cedip/FLIR PTW: a main header, then per frame a frame header and u16
/// little-endian pixels, rows top first. Offsets as observed in files that
/// Altair wrote (`shared/data/ir/README.md`) and as pyradi's `ryptw`
/// documents them: main header size (u32 at 11), frame header size (u32 at
/// 15), frame plus header in 16-bit words (u32 at 19), frames (u32 at 27),
/// columns (u16 at 377), rows (u16 at 379). Each frame header holds the
/// time of day it was taken (pyradi's `GetPTWFrameFromFile`): minute at 80,
/// hour at 81, hundredths at 82, second at 83, thousandths at 160.
struct Ptw {
    path: PathBuf,
    file: BufReader<File>,
    main: u64,
    frame_header: u64,
    stride: u64,
    frames: usize,
    w: usize,
    h: usize,
    /// Frame 0's time of day, in ms, when its header holds a valid one.
    t0_ms: Option<i64>,
}

/// The time of day in a PTW frame header, in ms; `None` when the header is
/// too short for it or a field is out of range.
fn ptw_time_of_day_ms(header: &[u8]) -> Option<i64> {
    let (minute, hour, hundredths, second, thousandths) =
        (*header.get(80)?, *header.get(81)?, *header.get(82)?, *header.get(83)?, *header.get(160)?);
    if hour > 23 || minute > 59 || second > 59 || hundredths > 99 || thousandths > 9 {
        return None;
    }
    let s = i64::from(hour) * 3600 + i64::from(minute) * 60 + i64::from(second);
    Some(s * 1000 + i64::from(hundredths) * 10 + i64::from(thousandths))
}

impl Ptw {
    fn open(path: &Path) -> Result<Ptw, FrameIoError> {
        let mut file = BufReader::new(File::open(path).map_err(|e| io_err(path, e))?);
        let head = read_at(&mut file, path, 0, 381)?;
        let u32_at = |o: usize| u32::from_le_bytes([head[o], head[o + 1], head[o + 2], head[o + 3]]);
        let u16_at = |o: usize| u16::from_le_bytes([head[o], head[o + 1]]);
        let main = u64::from(u32_at(11));
        let frame_header = u64::from(u32_at(15));
        let stride = 2 * u64::from(u32_at(19));
        let frames = u32_at(27) as usize;
        let (w, h) = (usize::from(u16_at(377)), usize::from(u16_at(379)));
        check_size(path, 377, w, h)?;
        if main < 381 {
            return Err(format_err(path, 11, format!("main header size {main} is below the 381 bytes of its fields")));
        }
        if stride != frame_header + 2 * (w * h) as u64 {
            return Err(format_err(
                path,
                19,
                format!(
                    "a frame of {stride} bytes does not hold a {frame_header}-byte header and {w}x{h} 16-bit pixels"
                ),
            ));
        }
        if frames == 0 {
            return Err(format_err(path, 27, "the header declares no frames"));
        }
        let len = file_len(path)?;
        let need = main.saturating_add(stride.saturating_mul(frames as u64));
        if len < need {
            return Err(format_err(
                path,
                len,
                format!("the header declares {frames} frames ({need} bytes); the file ends at byte {len} (truncated)"),
            ));
        }
        let mut ptw = Ptw { path: path.to_path_buf(), file, main, frame_header, stride, frames, w, h, t0_ms: None };
        // A zero time of day in frame 0 means the recorder did not set it.
        ptw.t0_ms = ptw.time_of_day_ms(0)?.filter(|&t| t > 0);
        Ok(ptw)
    }

    fn time_of_day_ms(&mut self, index: usize) -> Result<Option<i64>, FrameIoError> {
        if self.frame_header < 161 {
            return Ok(None);
        }
        let at = self.main + index as u64 * self.stride;
        Ok(ptw_time_of_day_ms(&read_at(&mut self.file, &self.path, at, 161)?))
    }
}

impl Recording for Ptw {
    fn path(&self) -> &Path {
        &self.path
    }
    fn format(&self) -> &'static str {
        "ptw"
    }
    fn len(&self) -> usize {
        self.frames
    }
    fn read(&mut self, index: usize) -> Result<RecordedFrame, FrameIoError> {
        if index >= self.frames {
            return Err(decode_err(&self.path, format!("no frame {index}: the file has {}", self.frames)));
        }
        let at = self.main + index as u64 * self.stride + self.frame_header;
        let bytes = read_at(&mut self.file, &self.path, at, 2 * self.w * self.h)?;
        let px = bytes.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
        let frame = Frame::from_vec(self.w, self.h, px).map_err(|e| decode_err(&self.path, e))?;
        // Seconds after frame 0, across midnight if need be.
        let timestamp_s = match (self.t0_ms, self.time_of_day_ms(index)?) {
            (Some(t0), Some(t)) => Some((t - t0).rem_euclid(86_400_000) as f64 / 1000.0),
            _ => None,
        };
        Ok(RecordedFrame { frame: AnyFrame::U16(frame), timestamp_s })
    }
}

/// FLIR ResearchIR `.sfmov`: `Key Value` lines up to a `DATA` line, then the
/// frames one after another, rows top first (`Multi NoHeaders`).
struct Sfmov {
    path: PathBuf,
    file: BufReader<File>,
    data: u64,
    frames: usize,
    w: usize,
    h: usize,
    float: bool,
    little: bool,
}

impl Sfmov {
    fn open(path: &Path) -> Result<Sfmov, FrameIoError> {
        let mut file = BufReader::new(File::open(path).map_err(|e| io_err(path, e))?);
        let mut head = vec![0u8; 1 << 16];
        let n = read_up_to(&mut file, &mut head).map_err(|e| io_err(path, e))?;
        head.truncate(n);
        // The header ends with a line `DATA`.
        let mut data = None;
        let mut start = 0usize;
        let mut fields = std::collections::HashMap::new();
        for (i, &b) in head.iter().enumerate() {
            if b != b'\n' {
                continue;
            }
            let line = String::from_utf8_lossy(&head[start..i]);
            let line = line.trim_end_matches('\r');
            if line == "DATA" {
                data = Some(i as u64 + 1);
                break;
            }
            let mut parts = line.splitn(2, ' ');
            if let (Some(k), Some(v)) = (parts.next(), parts.next()) {
                fields.entry(k.to_string()).or_insert_with(|| (start as u64, v.trim().to_string()));
            }
            start = i + 1;
        }
        let Some(data) = data else {
            return Err(format_err(path, n as u64, "no `DATA` line in the first 64 KiB: not an sfmov header"));
        };
        let field =
            |k: &str| fields.get(k).cloned().ok_or_else(|| format_err(path, 0, format!("the header has no `{k}`")));
        let num = |k: &str| -> Result<usize, FrameIoError> {
            let (at, v) = field(k)?;
            v.parse().map_err(|_| format_err(path, at, format!("`{k} {v}` is not a count")))
        };
        let (w, h) = (num("xPixls")?, num("yPixls")?);
        check_size(path, field("xPixls")?.0, w, h)?;
        let (at, ty) = field("DaType")?;
        let float = match ty.as_str() {
            "Flt32" => true,
            "U16" | "Int16" | "UInt16" => false,
            other => return Err(format_err(path, at, format!("data type `{other}`; beadtrack reads Flt32 and U16"))),
        };
        let little = match fields.get("BytOrd").map(|f| f.1.as_str()) {
            None | Some("LH") => true,
            Some("HL") => false,
            Some(other) => return Err(format_err(path, 0, format!("byte order `{other}`; expected LH or HL"))),
        };
        if let Some((at, m)) = fields.get("Multi")
            && m != "NoHeaders"
        {
            return Err(format_err(path, *at, format!("`Multi {m}`: only files without frame headers are read")));
        }
        let frame_bytes = (w * h * if float { 4 } else { 2 }) as u64;
        let len = file_len(path)?;
        let present = (len - data.min(len)) / frame_bytes;
        let frames = match fields.get("NumDPs") {
            Some(_) => num("NumDPs")?,
            None => present as usize,
        };
        // A hostile count must not overflow (it would wrap to a file that fits).
        let Some(need) = (frames as u64).checked_mul(frame_bytes).and_then(|b| b.checked_add(data)) else {
            return Err(format_err(path, 0, format!("the header declares {frames} frames: more than any file holds")));
        };
        if frames == 0 || len != need {
            return Err(format_err(
                path,
                len.min(need),
                format!(
                    "the header declares {frames} frames of {w}x{h} ({need} bytes in all) but the file has {len} bytes"
                ),
            ));
        }
        Ok(Sfmov { path: path.to_path_buf(), file, data, frames, w, h, float, little })
    }
}

impl Recording for Sfmov {
    fn path(&self) -> &Path {
        &self.path
    }
    fn format(&self) -> &'static str {
        "sfmov"
    }
    fn len(&self) -> usize {
        self.frames
    }
    fn read(&mut self, index: usize) -> Result<RecordedFrame, FrameIoError> {
        if index >= self.frames {
            return Err(decode_err(&self.path, format!("no frame {index}: the file has {}", self.frames)));
        }
        let size = if self.float { 4 } else { 2 };
        let at = self.data + (index * self.w * self.h * size) as u64;
        let bytes = read_at(&mut self.file, &self.path, at, self.w * self.h * size)?;
        let little = self.little;
        let frame = if self.float {
            let px: Vec<f32> = bytes
                .chunks_exact(4)
                .map(|b| {
                    let a = [b[0], b[1], b[2], b[3]];
                    if little { f32::from_le_bytes(a) } else { f32::from_be_bytes(a) }
                })
                .collect();
            AnyFrame::F32(Frame::from_vec(self.w, self.h, px).map_err(|e| decode_err(&self.path, e))?)
        } else {
            let px: Vec<u16> = bytes
                .chunks_exact(2)
                .map(|b| if little { u16::from_le_bytes([b[0], b[1]]) } else { u16::from_be_bytes([b[0], b[1]]) })
                .collect();
            AnyFrame::U16(Frame::from_vec(self.w, self.h, px).map_err(|e| decode_err(&self.path, e))?)
        };
        Ok(RecordedFrame { frame, timestamp_s: None })
    }
}

/// A multi-page TIFF: one frame per page.
struct TiffStack {
    path: PathBuf,
    pages: usize,
}

impl TiffStack {
    fn decoder(path: &Path) -> Result<tiff::decoder::Decoder<BufReader<File>>, FrameIoError> {
        let file = File::open(path).map_err(|e| io_err(path, e))?;
        let mut limits = tiff::decoder::Limits::default();
        limits.decoding_buffer_size = 4 << 30;
        Ok(tiff::decoder::Decoder::new(BufReader::new(file)).map_err(|e| decode_err(path, e))?.with_limits(limits))
    }

    fn open(path: &Path) -> Result<TiffStack, FrameIoError> {
        let mut dec = Self::decoder(path)?;
        let mut pages = 1;
        while dec.more_images() {
            dec.next_image().map_err(|e| decode_err(path, format!("page {}: {e}", pages + 1)))?;
            pages += 1;
            if pages > 1_000_000 {
                return Err(decode_err(path, "more than a million pages"));
            }
        }
        Ok(TiffStack { path: path.to_path_buf(), pages })
    }
}

impl Recording for TiffStack {
    fn path(&self) -> &Path {
        &self.path
    }
    fn format(&self) -> &'static str {
        "tiff"
    }
    fn len(&self) -> usize {
        self.pages
    }
    fn read(&mut self, index: usize) -> Result<RecordedFrame, FrameIoError> {
        if index >= self.pages {
            return Err(decode_err(&self.path, format!("no page {index}: the file has {}", self.pages)));
        }
        let mut dec = Self::decoder(&self.path)?;
        for k in 0..index {
            dec.next_image().map_err(|e| decode_err(&self.path, format!("page {}: {e}", k + 2)))?;
        }
        let frame = crate::decode_tiff_page(&self.path, &mut dec)?;
        Ok(RecordedFrame { frame, timestamp_s: None })
    }
}

/// MATLAB v5: one numeric variable, H×W (one frame) or H×W×N, column-major.
struct Mat {
    path: PathBuf,
    frames: Vec<AnyFrame>,
}

impl Mat {
    fn open(path: &Path, opts: &OpenOptions) -> Result<Mat, FrameIoError> {
        let len = file_len(path)?;
        if len > 8 << 30 {
            return Err(decode_err(path, format!("{len} bytes: larger than the 8 GiB beadtrack reads at once")));
        }
        Self::check_elements(path)?;
        // matfile 0.5 multiplies hostile dimension fields unchecked (an
        // overflow panic in debug builds); the walk above refuses them, and
        // anything it missed is contained as a decode error. The file is read
        // again so that the walk's copy is gone by then.
        let file = File::open(path).map_err(|e| io_err(path, e))?;
        let parsed = std::panic::catch_unwind(move || matfile::MatFile::parse(BufReader::new(file)))
            .map_err(|_| decode_err(path, "malformed MATLAB data (dimensions overflow)"))?;
        let mat = parsed.map_err(|e| decode_err(path, format!("not a readable MATLAB v5 file: {e:?}")))?;
        let array = match &opts.mat_var {
            Some(name) => mat.find_by_name(name).ok_or_else(|| {
                let names: Vec<&str> = mat.arrays().iter().map(|a| a.name()).collect();
                decode_err(
                    path,
                    format!(
                        "no numeric array `{name}` (numeric arrays: {names:?}; structs, cells, chars and sparse arrays are not read)"
                    ),
                )
            })?,
            None => mat
                .arrays()
                .iter()
                .filter(|a| matches!(a.size().len(), 2 | 3))
                .max_by_key(|a| a.size().iter().fold(1usize, |p, &d| p.saturating_mul(d)))
                .ok_or_else(|| decode_err(path, "no 2-D or 3-D numeric array (structs, cells, chars and sparse arrays are not read)"))?,
        };
        let size = array.size().clone();
        let name = array.name().to_string();
        let (h, w, n) = match size.as_slice() {
            [h, w] => (*h, *w, 1),
            [h, w, n] => (*h, *w, *n),
            _ => return Err(decode_err(path, format!("`{name}` is {}-D; beadtrack reads H×W or H×W×N", size.len()))),
        };
        if h == 0 || w == 0 || n == 0 {
            return Err(decode_err(path, format!("`{name}` is empty ({size:?})")));
        }
        use matfile::NumericData as D;
        let count = match array.data() {
            D::UInt8 { real, .. } => real.len(),
            D::UInt16 { real, .. } => real.len(),
            D::Single { real, .. } => real.len(),
            D::Double { real, .. } => real.len(),
            _ => h.saturating_mul(w).saturating_mul(n),
        };
        if Some(count) != h.checked_mul(w).and_then(|p| p.checked_mul(n)) {
            return Err(decode_err(path, format!("`{name}` declares {size:?} but holds {count} values")));
        }
        check_size(path, 0, w, h)?;
        // Column-major: element (row r, column c, frame k) is at r + h (c + w k).
        fn frames<T: beadtrack_core::Pixel>(data: &[T], w: usize, h: usize, n: usize) -> Vec<Frame<T>> {
            (0..n)
                .map(|k| {
                    let mut px = Vec::with_capacity(w * h);
                    for r in 0..h {
                        for c in 0..w {
                            px.push(data[r + h * (c + w * k)]);
                        }
                    }
                    Frame::from_vec(w, h, px).expect("w * h samples")
                })
                .collect()
        }
        let complex = |name: &str| decode_err(path, format!("`{name}` is complex; beadtrack reads real arrays"));
        let frames = match array.data() {
            D::UInt8 { real, imag: None } => frames(real, w, h, n).into_iter().map(AnyFrame::U8).collect(),
            D::UInt16 { real, imag: None } => frames(real, w, h, n).into_iter().map(AnyFrame::U16).collect(),
            D::Single { real, imag: None } => frames(real, w, h, n).into_iter().map(AnyFrame::F32).collect(),
            D::Double { real, imag: None } => frames(real, w, h, n).into_iter().map(AnyFrame::F64).collect(),
            D::UInt8 { .. } | D::UInt16 { .. } | D::Single { .. } | D::Double { .. } => return Err(complex(&name)),
            _ => {
                return Err(FrameIoError::Unsupported {
                    path: path.to_path_buf(),
                    what: format!("`{name}` is of an integer class other than uint8 and uint16"),
                });
            }
        };
        Ok(Mat { path: path.to_path_buf(), frames })
    }
}

impl Mat {
    /// Walks every data element, into matrices and through compressed
    /// elements (inflated with a limit), checking each size against what
    /// holds it and each matrix's dimensions, before matfile 0.5 parses the
    /// file: matfile multiplies hostile sizes unchecked and inflates without
    /// a limit (a zlib bomb).
    fn check_elements(path: &Path) -> Result<(), FrameIoError> {
        let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
        if bytes.len() < 128 {
            return Err(format_err(path, bytes.len() as u64, "shorter than the 128-byte MATLAB header"));
        }
        let little = match &bytes[126..128] {
            b"IM" => true,
            b"MI" => false,
            _ => return Err(format_err(path, 126, "no `IM`/`MI` endian indicator: not a MATLAB v5 file")),
        };
        let mut walk = MatWalk { little, inflated: 0, limit: MAT_MAX_INFLATED, elements: 0 };
        walk.elements(&bytes[128..], 0, true).map_err(|(at, m)| format_err(path, 128 + at, m))?;
        if walk.elements == 0 {
            return Err(format_err(path, 128, "no data elements after the header"));
        }
        Ok(())
    }
}

/// The walk of [`Mat::check_elements`].
struct MatWalk {
    little: bool,
    /// Bytes inflated so far, at most `limit` ([`MAT_MAX_INFLATED`]).
    inflated: u64,
    limit: u64,
    /// Top-level elements seen.
    elements: usize,
}

/// The most a MATLAB v5 file may inflate to, in all.
const MAT_MAX_INFLATED: u64 = 4 << 30;

impl MatWalk {
    fn u32_at(&self, b: &[u8]) -> u32 {
        let a = [b[0], b[1], b[2], b[3]];
        if self.little { u32::from_le_bytes(a) } else { u32::from_be_bytes(a) }
    }

    /// The elements that fill `data`; errors carry the offset in `data`.
    /// `top`: the file's own level (compressed elements allowed, counted).
    fn elements(&mut self, data: &[u8], depth: usize, top: bool) -> Result<(), (u64, String)> {
        if depth > 16 {
            return Err((0, "matrices nested more than 16 deep".into()));
        }
        let mut at = 0usize;
        while at < data.len() {
            let err = |m: String| Err((at as u64, m));
            if data.len() - at < 8 {
                return err(format!("{} stray bytes at the end (a data element tag is 8)", data.len() - at));
            }
            let ty = self.u32_at(&data[at..]);
            if ty >> 16 != 0 {
                // Small data element: tag and up to 4 bytes of data in 8.
                if ty >> 16 > 4 {
                    return err(format!("a small data element of {} bytes (at most 4)", ty >> 16));
                }
                at += 8;
                continue;
            }
            let size = self.u32_at(&data[at + 4..]) as usize;
            let body = at + 8;
            let padded = if ty == 15 { size } else { size.div_ceil(8) * 8 };
            if size > data.len() - body {
                return err(format!(
                    "a data element of {size} bytes starts here; what holds it ends {} bytes on (truncated, or a hostile size)",
                    data.len() - body
                ));
            }
            let inner = &data[body..body + size];
            match ty {
                14 => self.matrix(inner, depth).map_err(|(o, m)| (body as u64 + o, m))?,
                15 if top => {
                    use std::io::Read;
                    let room = self.limit - self.inflated;
                    let mut out = Vec::new();
                    let mut z = libflate::zlib::Decoder::new(inner)
                        .map_err(|e| (at as u64, format!("a compressed element that is not zlib: {e}")))?;
                    z.by_ref()
                        .take(room + 1)
                        .read_to_end(&mut out)
                        .map_err(|e| (at as u64, format!("a compressed element that does not inflate: {e}")))?;
                    if out.len() as u64 > room {
                        return err(format!("compressed data that inflates past {} MiB", self.limit >> 20));
                    }
                    self.inflated += out.len() as u64;
                    self.elements(&out, depth + 1, false)
                        .map_err(|(o, m)| (at as u64, format!("inflated, at byte {o}: {m}")))?;
                }
                15 => return err("a compressed element inside another".into()),
                _ => {}
            }
            if top {
                self.elements += 1;
            }
            // The last element may end without its padding.
            at = (body + padded).min(data.len());
        }
        Ok(())
    }

    /// A matrix's sub-elements: flags, dimensions, name, data; cells and
    /// structs hold matrices.
    fn matrix(&mut self, data: &[u8], depth: usize) -> Result<(), (u64, String)> {
        self.elements(data, depth + 1, false)?;
        // The dimensions are the second sub-element (miINT32); their product must fit.
        let first = if data.len() >= 8 && self.u32_at(data) >> 16 == 0 {
            8 + (self.u32_at(&data[4..]) as usize).div_ceil(8) * 8
        } else {
            8
        };
        if data.len() >= first + 8 && self.u32_at(&data[first..]) & 0xffff == 5 {
            let ty = self.u32_at(&data[first..]);
            let dims = if ty >> 16 != 0 {
                data.get(first + 4..first + 4 + (ty >> 16) as usize) // small data element
            } else {
                let n = self.u32_at(&data[first + 4..]) as usize;
                data.get(first + 8..first + 8 + n)
            }
            .unwrap_or_default();
            let mut product: u64 = 1;
            for d in dims.chunks_exact(4) {
                let d = i64::from(self.u32_at(d) as i32);
                if d < 0 {
                    return Err((first as u64, format!("a negative dimension {d}")));
                }
                // matfile multiplies them as an i32.
                product = product
                    .checked_mul(d as u64)
                    .filter(|&p| p <= i32::MAX as u64)
                    .ok_or((first as u64, "dimensions whose product passes 2^31 elements".to_string()))?;
            }
        }
        Ok(())
    }
}

impl Recording for Mat {
    fn path(&self) -> &Path {
        &self.path
    }
    fn format(&self) -> &'static str {
        "mat"
    }
    fn len(&self) -> usize {
        self.frames.len()
    }
    fn read(&mut self, index: usize) -> Result<RecordedFrame, FrameIoError> {
        let frame = self.frames.get(index).cloned().ok_or_else(|| {
            decode_err(&self.path, format!("no frame {index}: the variable has {}", self.frames.len()))
        })?;
        Ok(RecordedFrame { frame, timestamp_s: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tag(ty: u32, size: u32) -> Vec<u8> {
        [ty.to_le_bytes(), size.to_le_bytes()].concat()
    }

    fn walk(limit: u64, data: &[u8]) -> Result<(), (u64, String)> {
        MatWalk { little: true, inflated: 0, limit, elements: 0 }.elements(data, 0, true)
    }

    #[test]
    fn a_zlib_bomb_is_refused_at_the_limit() {
        use std::io::Write;
        // A matrix element of 2 MiB of zeros, compressed to a few kB.
        let mut plain = tag(14, 2 << 20);
        plain.resize(8 + (2 << 20), 0);
        let mut z = libflate::zlib::Encoder::new(Vec::new()).unwrap();
        z.write_all(&plain).unwrap();
        let packed = z.finish().into_result().unwrap();
        assert!(packed.len() < 64 << 10);
        let file = [tag(15, packed.len() as u32), packed].concat();
        let e = walk(1 << 20, &file).unwrap_err();
        assert!(e.1.contains("inflates past 1 MiB"), "{e:?}");
        // Under a larger limit it inflates and is walked: zeros are empty elements.
        assert_eq!(walk(4 << 20, &file), Ok(()));
    }

    #[test]
    fn hostile_sizes_inside_a_matrix_are_refused() {
        // A matrix holding flags, then dimensions claiming u32::MAX bytes.
        let mut m = tag(6, 8);
        m.extend([0; 8]);
        m.extend(tag(5, u32::MAX));
        let file = [tag(14, m.len() as u32), m].concat();
        let e = walk(1 << 20, &file).unwrap_err();
        assert!(e.1.contains("truncated"), "{e:?}");
        // Dimensions whose product overflows.
        let mut m = tag(6, 8);
        m.extend([0; 8]);
        m.extend(tag(5, 12));
        for d in [1u32 << 30; 3] {
            m.extend(d.to_le_bytes());
        }
        m.extend([0; 4]);
        let file = [tag(14, m.len() as u32), m].concat();
        let e = walk(1 << 20, &file).unwrap_err();
        assert!(e.1.contains("2^31"), "{e:?}");
    }
}
