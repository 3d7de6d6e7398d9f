//! MATLAB v7.3 `.mat` files (issue #6): HDF5 files with a 512-byte text
//! header, as `save(..., '-v7.3')` writes them for recordings over 2 GB.
//! Behind the `mat73` cargo feature, because it links the system HDF5
//! library (Debian: `libhdf5-dev`).
//!
//! Layout read (MATLAB's own, checked against h5py files built to it by
//! `scripts/golden/make_mat73.py`): each variable is a root dataset with a
//! `MATLAB_class` attribute; its dimensions are stored reversed, so an
//! H×W×N MATLAB array is an N×W×H dataset. Frames are read one at a time by
//! hyperslab, so a recording larger than memory can be tracked.

use std::path::{Path, PathBuf};

use beadtrack_core::{AnyFrame, Frame, Pixel};
use hdf5::types::{FixedAscii, FloatSize, IntSize, TypeDescriptor};
use hdf5::{Dataset, Hyperslab, Selection, SliceOrIndex};
use hdf5_metno as hdf5;

use crate::recording::{MAX_FRAME_PIXELS, OpenOptions, RecordedFrame, Recording};
use crate::{FrameIoError, MAX_SIDE, decode_err};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Sample {
    U8,
    U16,
    F32,
    F64,
}

/// An open v7.3 variable: frames are read on demand.
pub(crate) struct Mat73 {
    path: PathBuf,
    dataset: Dataset,
    sample: Sample,
    width: usize,
    height: usize,
    frames: usize,
    /// Whether the dataset is N×W×H (a stack) rather than W×H.
    stacked: bool,
}

fn h5_err(path: &Path, what: &str, e: hdf5::Error) -> FrameIoError {
    decode_err(path, format!("{what}: {e}"))
}

fn matlab_class(ds: &Dataset) -> Option<String> {
    let attr = ds.attr("MATLAB_class").ok()?;
    let s: FixedAscii<64> = attr.read_scalar().ok()?;
    Some(s.as_str().to_string())
}

/// A root variable and why it can or cannot be read.
struct Candidate {
    name: String,
    dataset: Option<Dataset>,
    /// Why it is not a readable frame array, if it is not.
    refusal: Option<String>,
    elements: usize,
}

fn describe(file: &hdf5::File, name: &str) -> Candidate {
    let refuse = |why: String| Candidate { name: name.to_string(), dataset: None, refusal: Some(why), elements: 0 };
    let Ok(ds) = file.dataset(name) else {
        let class = file.group(name).ok().and_then(|g| {
            let attr = g.attr("MATLAB_class").ok()?;
            attr.read_scalar::<FixedAscii<64>>().ok().map(|s| s.as_str().to_string())
        });
        return refuse(format!(
            "`{name}` is a {} (a group), not a numeric array",
            class.as_deref().unwrap_or("struct")
        ));
    };
    let class = matlab_class(&ds).unwrap_or_default();
    if ds.attr("MATLAB_empty").is_ok() {
        return refuse(format!("`{name}` is empty"));
    }
    if ds.attr("MATLAB_sparse").is_ok() {
        return refuse(format!("`{name}` is sparse"));
    }
    let shape = ds.shape();
    let elements = shape.iter().fold(1usize, |p, &d| p.saturating_mul(d));
    let descriptor = match ds.dtype().and_then(|t| t.to_descriptor()) {
        Ok(d) => d,
        Err(e) => return refuse(format!("`{name}` has an unreadable type: {e}")),
    };
    let why = match (&descriptor, class.as_str()) {
        (_, "cell") => Some("is a cell array".to_string()),
        (_, "char") => Some("is a char array".to_string()),
        (_, "logical") => Some("is a logical array".to_string()),
        (TypeDescriptor::Compound(_), _) => Some("is complex; beadtrack reads real arrays".to_string()),
        (TypeDescriptor::Unsigned(IntSize::U1 | IntSize::U2), _)
        | (TypeDescriptor::Float(FloatSize::U4 | FloatSize::U8), _) => None,
        (d, _) => {
            Some(format!("is of class {} ({d}); beadtrack reads uint8, uint16, single and double", display(&class)))
        }
    };
    if let Some(why) = why {
        return refuse(format!("`{name}` {why}"));
    }
    Candidate { name: name.to_string(), dataset: Some(ds), refusal: None, elements }
}

fn display(class: &str) -> &str {
    if class.is_empty() { "unknown" } else { class }
}

impl Mat73 {
    pub(crate) fn open(path: &Path, opts: &OpenOptions) -> Result<Mat73, FrameIoError> {
        let file = hdf5::File::open(path).map_err(|e| h5_err(path, "not a readable MATLAB v7.3 (HDF5) file", e))?;
        let names = file.member_names().map_err(|e| h5_err(path, "cannot list the variables", e))?;
        let names: Vec<String> = names.into_iter().filter(|n| !n.starts_with('#')).collect();
        let candidate = match &opts.mat_var {
            Some(var) => {
                if !names.contains(var) {
                    return Err(decode_err(path, format!("no variable `{var}` (variables: {names:?})")));
                }
                describe(&file, var)
            }
            None => {
                let all: Vec<Candidate> = names.iter().map(|n| describe(&file, n)).collect();
                let refusals: Vec<String> = all.iter().filter_map(|c| c.refusal.clone()).collect();
                match all
                    .into_iter()
                    .filter(|c| c.refusal.is_none() && matches!(c.dataset.as_ref().map(|d| d.ndim()), Some(2 | 3)))
                    .max_by_key(|c| c.elements)
                {
                    Some(c) => c,
                    None => {
                        return Err(decode_err(
                            path,
                            format!(
                                "no 2-D or 3-D numeric array (structs, cells, chars and sparse arrays are not read): {refusals:?}"
                            ),
                        ));
                    }
                }
            }
        };
        if let Some(why) = candidate.refusal {
            return Err(decode_err(path, why));
        }
        let name = candidate.name;
        let dataset = candidate.dataset.expect("a readable candidate has its dataset");
        let shape = dataset.shape();
        // Reversed: [W, H] or [N, W, H].
        let (frames, width, height, stacked) = match shape.as_slice() {
            [w, h] => (1, *w, *h, false),
            [n, w, h] => (*n, *w, *h, true),
            _ => return Err(decode_err(path, format!("`{name}` is {}-D; beadtrack reads H×W or H×W×N", shape.len()))),
        };
        if width == 0 || height == 0 || frames == 0 {
            return Err(decode_err(path, format!("`{name}` is empty ({height}×{width}×{frames})")));
        }
        if width > MAX_SIDE as usize || height > MAX_SIDE as usize || width * height > MAX_FRAME_PIXELS {
            return Err(decode_err(
                path,
                format!("`{name}`: frame size {width}x{height} is outside 1..{MAX_SIDE} a side"),
            ));
        }
        // Only the exact native types are read: HDF5 1.10 converts other
        // layouts without checking them, and a crafted float type (zero
        // exponent size, found by the fuzz target) crashes it.
        let dtype = dataset.dtype().map_err(|e| h5_err(path, "unreadable type", e))?;
        let is = |t: hdf5::Result<hdf5::Datatype>| t.is_ok_and(|t| t == dtype);
        let sample = if is(hdf5::Datatype::from_type::<u8>()) {
            Sample::U8
        } else if is(hdf5::Datatype::from_type::<u16>()) {
            Sample::U16
        } else if is(hdf5::Datatype::from_type::<f32>()) {
            Sample::F32
        } else if is(hdf5::Datatype::from_type::<f64>()) {
            Sample::F64
        } else {
            return Err(decode_err(
                path,
                format!(
                    "`{name}` is stored in a non-standard HDF5 type; beadtrack reads native uint8, uint16, single and double"
                ),
            ));
        };
        Ok(Mat73 { path: path.to_path_buf(), dataset, sample, width, height, frames, stacked })
    }

    fn read_frame<T: Pixel + hdf5::H5Type>(&self, index: usize) -> Result<Frame<T>, FrameIoError> {
        let selection: Selection = if self.stacked {
            Hyperslab::from(vec![SliceOrIndex::Index(index), SliceOrIndex::from(..), SliceOrIndex::from(..)]).into()
        } else {
            Selection::All
        };
        let what = format!("frame {index} cannot be read");
        let block = self.dataset.read_slice_2d::<T, _>(selection).map_err(|e| h5_err(&self.path, &what, e))?;
        // block[c][r] is pixel (row r, column c): transpose to row-major.
        if block.dim() != (self.width, self.height) {
            return Err(decode_err(&self.path, format!("frame {index} has shape {:?}", block.dim())));
        }
        let px = block.t().iter().copied().collect();
        Frame::from_vec(self.width, self.height, px)
            .map_err(|source| FrameIoError::Frame { path: self.path.clone(), source })
    }
}

impl Recording for Mat73 {
    fn path(&self) -> &Path {
        &self.path
    }
    fn format(&self) -> &'static str {
        "mat73"
    }
    fn len(&self) -> usize {
        self.frames
    }
    fn read(&mut self, index: usize) -> Result<RecordedFrame, FrameIoError> {
        if index >= self.frames {
            return Err(decode_err(&self.path, format!("no frame {index}: the variable has {}", self.frames)));
        }
        let frame = match self.sample {
            Sample::U8 => AnyFrame::U8(self.read_frame(index)?),
            Sample::U16 => AnyFrame::U16(self.read_frame(index)?),
            Sample::F32 => AnyFrame::F32(self.read_frame(index)?),
            Sample::F64 => AnyFrame::F64(self.read_frame(index)?),
        };
        Ok(RecordedFrame { frame, timestamp_s: None })
    }
}
