//! Grey frames and borrowed views of them.

use serde::{Deserialize, Serialize};

/// A pixel type a [`Frame`] may hold.
pub trait Pixel: Copy + Default + PartialOrd + Send + Sync + std::fmt::Debug + 'static {
    /// Which kind this is, for messages and dispatch.
    const KIND: PixelKind;
    /// The value as `f64`.
    fn to_f64(self) -> f64;
}

macro_rules! impl_pixel {
    ($t:ty, $kind:expr) => {
        impl Pixel for $t {
            const KIND: PixelKind = $kind;
            #[inline]
            fn to_f64(self) -> f64 {
                f64::from(self)
            }
        }
    };
}
impl_pixel!(u8, PixelKind::U8);
impl_pixel!(u16, PixelKind::U16);
impl_pixel!(f32, PixelKind::F32);
impl_pixel!(f64, PixelKind::F64);

/// The sample type of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelKind {
    /// 8-bit unsigned counts.
    U8,
    /// 16-bit unsigned counts (IR cameras: 14-bit counts in 16 bits).
    U16,
    /// 32-bit float values (for example temperatures).
    F32,
    /// 64-bit float values.
    F64,
}

impl std::fmt::Display for PixelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PixelKind::U8 => "8-bit",
            PixelKind::U16 => "16-bit",
            PixelKind::F32 => "32-bit float",
            PixelKind::F64 => "64-bit float",
        })
    }
}

/// Errors building frames or views.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// Width × height does not match the number of samples.
    #[error("frame size {width}x{height} needs {expected} samples, got {actual}")]
    SizeMismatch {
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
        /// width × height.
        expected: usize,
        /// Samples given.
        actual: usize,
    },
    /// A frame with no pixels.
    #[error("frame is empty ({width}x{height})")]
    Empty {
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
    },
    /// A region of interest that leaves the frame or has no pixels.
    #[error(
        "region of interest x={} y={} {}x{} does not fit in the {frame_width}x{frame_height} frame",
        roi.x, roi.y, roi.width, roi.height
    )]
    RoiOutside {
        /// The region asked for.
        roi: Roi,
        /// Frame columns.
        frame_width: usize,
        /// Frame rows.
        frame_height: usize,
    },
}

/// A rectangular region of interest in pixels: columns `x..x+width`, rows `y..y+height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Roi {
    /// First column.
    pub x: usize,
    /// First row.
    pub y: usize,
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
}

impl Roi {
    /// The whole of a `width`×`height` frame.
    pub fn full(width: usize, height: usize) -> Self {
        Roi { x: 0, y: 0, width, height }
    }

    /// Whether the region has pixels and lies inside a `width`×`height` frame.
    pub fn fits_in(&self, width: usize, height: usize) -> bool {
        self.width > 0
            && self.height > 0
            && self.x.checked_add(self.width).is_some_and(|e| e <= width)
            && self.y.checked_add(self.height).is_some_and(|e| e <= height)
    }
}

/// An owned grey frame, row-major, `width` × `height` samples.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

impl<T: Pixel> Frame<T> {
    /// A frame from row-major samples. Zero-sized frames are allowed here (a
    /// reusable buffer starts empty); the pipeline rejects them.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Result<Self, FrameError> {
        let expected = width.saturating_mul(height);
        if expected != data.len() {
            return Err(FrameError::SizeMismatch { width, height, expected, actual: data.len() });
        }
        Ok(Frame { width, height, data })
    }

    /// A frame filled with one value.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Frame { width, height, data: vec![value; width * height] }
    }

    /// Resizes in place, reusing the allocation; contents are unspecified afterwards.
    pub fn reshape(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.data.resize(width * height, T::default());
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.data.len()
    }
    /// Whether the frame has no pixels.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    /// Row-major samples.
    pub fn as_slice(&self) -> &[T] {
        &self.data
    }
    /// Row-major samples, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.data
    }
    /// Consumes the frame, giving its samples.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }
    /// One row.
    pub fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
    /// One row, mutable.
    pub fn row_mut(&mut self, y: usize) -> &mut [T] {
        &mut self.data[y * self.width..(y + 1) * self.width]
    }
    /// The sample at column `x`, row `y`, if inside.
    pub fn get(&self, x: usize, y: usize) -> Option<T> {
        (x < self.width && y < self.height).then(|| self.data[y * self.width + x])
    }
    /// The whole frame as a view.
    pub fn as_view(&self) -> FrameView<'_, T> {
        FrameView { data: &self.data, width: self.width, height: self.height, stride: self.width }
    }
    /// A borrowed view of a region, without copying.
    pub fn view(&self, roi: Roi) -> Result<FrameView<'_, T>, FrameError> {
        self.as_view().view(roi)
    }
}

/// A borrowed rectangular window of a frame (a crop that copies nothing).
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a, T> {
    data: &'a [T],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a, T: Pixel> FrameView<'a, T> {
    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Number of pixels in the view.
    pub fn pixel_count(&self) -> usize {
        self.width * self.height
    }
    /// One row of the view.
    pub fn row(&self, y: usize) -> &'a [T] {
        let start = y * self.stride;
        &self.data[start..start + self.width]
    }
    /// Rows, top to bottom.
    pub fn rows(&self) -> impl Iterator<Item = &'a [T]> + '_ {
        (0..self.height).map(move |y| self.row(y))
    }
    /// A sub-window of this view.
    pub fn view(&self, roi: Roi) -> Result<FrameView<'a, T>, FrameError> {
        if !roi.fits_in(self.width, self.height) {
            return Err(FrameError::RoiOutside { roi, frame_width: self.width, frame_height: self.height });
        }
        let start = roi.y * self.stride + roi.x;
        let end = (roi.y + roi.height - 1) * self.stride + roi.x + roi.width;
        Ok(FrameView { data: &self.data[start..end], width: roi.width, height: roi.height, stride: self.stride })
    }
    /// Copies the view into an owned frame.
    pub fn to_frame(&self) -> Frame<T> {
        let mut data = Vec::with_capacity(self.pixel_count());
        for r in self.rows() {
            data.extend_from_slice(r);
        }
        Frame { width: self.width, height: self.height, data }
    }
}

/// A frame of any supported sample type, as read from a file or camera.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyFrame {
    /// 8-bit counts.
    U8(Frame<u8>),
    /// 16-bit counts.
    U16(Frame<u16>),
    /// 32-bit floats.
    F32(Frame<f32>),
    /// 64-bit floats.
    F64(Frame<f64>),
}

impl AnyFrame {
    /// Columns.
    pub fn width(&self) -> usize {
        match self {
            AnyFrame::U8(f) => f.width(),
            AnyFrame::U16(f) => f.width(),
            AnyFrame::F32(f) => f.width(),
            AnyFrame::F64(f) => f.width(),
        }
    }
    /// Rows.
    pub fn height(&self) -> usize {
        match self {
            AnyFrame::U8(f) => f.height(),
            AnyFrame::U16(f) => f.height(),
            AnyFrame::F32(f) => f.height(),
            AnyFrame::F64(f) => f.height(),
        }
    }
    /// The sample type.
    pub fn kind(&self) -> PixelKind {
        match self {
            AnyFrame::U8(_) => PixelKind::U8,
            AnyFrame::U16(_) => PixelKind::U16,
            AnyFrame::F32(_) => PixelKind::F32,
            AnyFrame::F64(_) => PixelKind::F64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_mismatch_is_an_error() {
        let err = Frame::<u8>::from_vec(3, 3, vec![0; 8]).unwrap_err();
        assert!(matches!(err, FrameError::SizeMismatch { expected: 9, actual: 8, .. }));
    }

    #[test]
    fn huge_sizes_do_not_overflow() {
        assert!(Frame::<u8>::from_vec(usize::MAX, 2, vec![]).is_err());
        assert!(!Roi { x: usize::MAX, y: 0, width: 2, height: 1 }.fits_in(10, 10));
    }

    #[test]
    fn nested_views_address_the_right_pixels() {
        let f = Frame::<u16>::from_vec(5, 4, (0..20).collect()).unwrap();
        let v = f.view(Roi { x: 1, y: 1, width: 4, height: 3 }).unwrap();
        let w = v.view(Roi { x: 1, y: 1, width: 2, height: 2 }).unwrap();
        assert_eq!(w.row(0), &[12, 13]);
        assert_eq!(w.row(1), &[17, 18]);
        assert_eq!(w.to_frame().as_slice(), &[12, 13, 17, 18]);
    }

    #[test]
    fn roi_outside_is_an_error() {
        let f = Frame::<u8>::filled(4, 4, 0);
        assert!(f.view(Roi { x: 3, y: 0, width: 2, height: 1 }).is_err());
        assert!(f.view(Roi { x: 0, y: 0, width: 0, height: 1 }).is_err());
        assert!(f.view(Roi::full(4, 4)).is_ok());
    }
}
