//! Contrast stretch: MATLAB `stretchlim` then `imadjust` (thesis section 4.1.2).
//!
//! [`stretch_limits`] finds the sample values below which `low_fraction` and
//! above which `1 - high_fraction` of the pixels lie, from a histogram with
//! one bin per count for `u8`/`u16` (MATLAB uses 256 and 65536 bins), so a
//! 14-bit IR frame keeps its full precision. [`adjust_to_u8`] maps
//! `[low, high]` onto the 8-bit working range with a gamma curve.
//!
//! MATLAB rules kept: the low limit is the first value whose cumulative
//! fraction exceeds `low_fraction`; the high limit the first whose cumulative
//! fraction reaches `high_fraction`; when both coincide (a flat frame) the
//! limits are the full range of the type. Float frames have no fixed range,
//! so their histogram has 65536 bins spread over the frame's own min..max.

use beadtrack_core::{Frame, FrameView, Pixel, PixelKind};

use crate::config::StretchConfig;

/// Stretch limits in the frame's own sample units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StretchLimits {
    /// Values at or below this map to the output low end.
    pub low: f64,
    /// Values at or above this map to the output high end.
    pub high: f64,
}

/// Bins of the float-frame histogram.
const FLOAT_BINS: usize = 65536;

/// Reusable histogram memory for the stretch functions.
#[derive(Debug, Default, Clone)]
pub struct StretchScratch {
    hist: Vec<u32>,
    lut: Vec<u8>,
}

/// Bins of the integer histogram and lookup table: one per 16-bit value, so
/// that a sample indexes them directly with no bounds check.
const INT_BINS: usize = 65536;

impl StretchScratch {
    /// The histogram and the lookup table, one entry per 16-bit value.
    fn int_tables(&mut self) -> (&mut [u32; INT_BINS], &mut [u8; INT_BINS]) {
        if self.hist.len() != INT_BINS {
            self.hist = vec![0; INT_BINS];
        }
        if self.lut.len() != INT_BINS {
            self.lut = vec![0; INT_BINS];
        }
        let hist: &mut [u32; INT_BINS] = (&mut self.hist[..]).try_into().expect("sized above");
        let lut: &mut [u8; INT_BINS] = (&mut self.lut[..]).try_into().expect("sized above");
        (hist, lut)
    }
}

/// Finds the first bin where the cumulative fraction crosses each tolerance.
fn limits_from_hist(hist: &[u32], total: u64, low_fraction: f64, high_fraction: f64) -> Option<(usize, usize)> {
    let n = total as f64;
    let mut cum = 0u64;
    let mut low = None;
    let mut high = None;
    for (i, &c) in hist.iter().enumerate() {
        cum += u64::from(c);
        let cdf = cum as f64 / n;
        if low.is_none() && cdf > low_fraction {
            low = Some(i);
        }
        if cdf >= high_fraction {
            high = Some(i);
            break;
        }
    }
    Some((low?, high?))
}

/// MATLAB `stretchlim` on an integer frame. `offset` is the smallest value
/// in the view; `hist[i]` counts the value `offset + i`.
fn int_limits(hist: &[u32], offset: usize, total: u64, full_max: f64, cfg: &StretchConfig) -> StretchLimits {
    match limits_from_hist(hist, total, cfg.low_fraction, cfg.high_fraction) {
        Some((lo, hi)) if lo != hi => StretchLimits { low: (offset + lo) as f64, high: (offset + hi) as f64 },
        _ => StretchLimits { low: 0.0, high: full_max },
    }
}

/// Stretch limits of an 8- or 16-bit view, MATLAB `stretchlim` semantics.
///
/// The histogram is cleared and scanned only over the view's min..max, so a
/// 14-bit frame touches a few thousand bins rather than 65536.
pub fn stretch_limits_int<T: IntSample>(
    view: &FrameView<'_, T>,
    cfg: &StretchConfig,
    scratch: &mut StretchScratch,
) -> StretchLimits {
    let (min, max) = int_min_max(view);
    if min > max {
        return StretchLimits { low: 0.0, high: T::FULL_MAX };
    }
    int_limits_in_range(view, (min, max), cfg, scratch)
}

fn int_limits_in_range<T: IntSample>(
    view: &FrameView<'_, T>,
    (min, max): (usize, usize),
    cfg: &StretchConfig,
    scratch: &mut StretchScratch,
) -> StretchLimits {
    let (hist, _) = scratch.int_tables();
    hist[min..=max].fill(0);
    for row in view.rows() {
        for &v in row {
            hist[v.index() & (INT_BINS - 1)] += 1;
        }
    }
    int_limits(&hist[min..=max], min, view.pixel_count() as u64, T::FULL_MAX, cfg)
}

/// `imadjust(I, stretchlim(I))` of an 8- or 16-bit view into an 8-bit frame
/// in one call: the min..max scan is shared by the histogram and the lookup
/// table. Returns the limits.
pub fn stretch_int_to_u8<T: IntSample>(
    view: &FrameView<'_, T>,
    cfg: &StretchConfig,
    scratch: &mut StretchScratch,
    dst: &mut Frame<u8>,
) -> StretchLimits {
    let (min, max) = int_min_max(view);
    if min > max {
        dst.reshape(view.width(), view.height());
        return StretchLimits { low: 0.0, high: T::FULL_MAX };
    }
    let lim = int_limits_in_range(view, (min, max), cfg, scratch);
    adjust_in_range(view, (min, max), lim, cfg, scratch, dst);
    lim
}

/// Integer samples with a histogram bin per value.
pub trait IntSample: Pixel {
    /// Largest value of the type (MATLAB's full range).
    const FULL_MAX: f64;
    /// The value as a bin index.
    fn index(self) -> usize;
    /// Smallest and largest value of a row as indices (`(MAX, 0)` when empty).
    fn row_min_max(row: &[Self]) -> (usize, usize);
}

/// Separate min and max reductions in the native type: these vectorise,
/// where a fold over `usize` pairs compiled to a scalar cmov chain that took
/// a third of the stretch stage (measured with perf on the bench frames).
macro_rules! row_min_max {
    ($t:ty) => {
        fn row_min_max(row: &[$t]) -> (usize, usize) {
            let min = row.iter().copied().fold(<$t>::MAX, <$t>::min);
            let max = row.iter().copied().fold(0, <$t>::max);
            if row.is_empty() { (usize::MAX, 0) } else { (min as usize, max as usize) }
        }
    };
}
impl IntSample for u8 {
    const FULL_MAX: f64 = 255.0;
    row_min_max!(u8);
    #[inline]
    fn index(self) -> usize {
        self as usize
    }
}
impl IntSample for u16 {
    const FULL_MAX: f64 = 65535.0;
    row_min_max!(u16);
    #[inline]
    fn index(self) -> usize {
        self as usize
    }
}

fn int_min_max<T: IntSample>(view: &FrameView<'_, T>) -> (usize, usize) {
    let mut min = usize::MAX;
    let mut max = 0usize;
    for row in view.rows() {
        let (rmin, rmax) = T::row_min_max(row);
        min = min.min(rmin);
        max = max.max(rmax);
    }
    (min, max)
}

/// Float samples: finite check and min/max.
fn float_min_max<T: Pixel>(view: &FrameView<'_, T>) -> Result<(f64, f64), (usize, usize, usize)> {
    let mut min = f64::INFINITY;
    let mut max = f64::NEG_INFINITY;
    let mut bad = 0usize;
    let mut first = (0, 0);
    for (y, row) in view.rows().enumerate() {
        for (x, &v) in row.iter().enumerate() {
            let f = v.to_f64();
            if f.is_finite() {
                min = min.min(f);
                max = max.max(f);
            } else {
                if bad == 0 {
                    first = (x, y);
                }
                bad += 1;
            }
        }
    }
    if bad > 0 { Err((bad, first.0, first.1)) } else { Ok((min, max)) }
}

/// Stretch limits of a float view. Errors with (count, x, y) of non-finite samples.
pub fn stretch_limits_float<T: Pixel>(
    view: &FrameView<'_, T>,
    cfg: &StretchConfig,
    scratch: &mut StretchScratch,
) -> Result<StretchLimits, (usize, usize, usize)> {
    let (min, max) = float_min_max(view)?;
    if max <= min {
        return Ok(StretchLimits { low: min, high: min });
    }
    let scale = (FLOAT_BINS - 1) as f64 / (max - min);
    let hist = &mut scratch.hist;
    hist.clear();
    hist.resize(FLOAT_BINS, 0);
    for row in view.rows() {
        for &v in row {
            hist[((v.to_f64() - min) * scale).round() as usize] += 1;
        }
    }
    let step = (max - min) / (FLOAT_BINS - 1) as f64;
    Ok(match limits_from_hist(hist, view.pixel_count() as u64, cfg.low_fraction, cfg.high_fraction) {
        Some((lo, hi)) if lo != hi => StretchLimits { low: min + lo as f64 * step, high: min + hi as f64 * step },
        _ => StretchLimits { low: min, high: max },
    })
}

/// MATLAB's imadjust curve on a normalised value `x` (0..1 of the type's
/// range): clamp to `[low_in, high_in]`, rescale, raise to gamma, map onto
/// `[low_out, high_out]`.
#[inline]
pub fn imadjust_curve(x: f64, low_in: f64, high_in: f64, low_out: f64, high_out: f64, gamma: f64) -> f64 {
    let t = if high_in > low_in { (x.clamp(low_in, high_in) - low_in) / (high_in - low_in) } else { 0.0 };
    let t = if gamma == 1.0 { t } else { t.powf(gamma) };
    low_out + (high_out - low_out) * t
}

/// How the stretched value becomes an 8-bit sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum StretchRounding {
    /// MATLAB's chain `im2uint8(imadjust(I, ...))`: 16-bit frames are adjusted
    /// to 16 bits first (`round(65535 v)`), then `round(x / 257)`; halves away from zero.
    #[default]
    Matlab,
    /// One rounding, `round(255 v)`, halves away from zero.
    Direct,
    /// The OpenCV idiom `convertScaleAbs(subtract(I, lo), 255 / (hi - lo))`:
    /// float32 product, halves to even. Linear only (gamma 1, full output range).
    #[serde(rename = "opencv")]
    OpenCv,
}

#[inline]
fn round_to_u8(out: f64, full_max: f64, rounding: StretchRounding) -> u8 {
    match rounding {
        StretchRounding::Matlab if full_max > 255.0 => {
            let wide = (out * full_max).round().clamp(0.0, full_max);
            (wide / 257.0).round().clamp(0.0, 255.0) as u8
        }
        _ => (out * 255.0).round().clamp(0.0, 255.0) as u8,
    }
}

#[inline]
fn opencv_u8(v: f64, lim: StretchLimits) -> u8 {
    let span = if lim.high > lim.low { lim.high - lim.low } else { 1.0 };
    let alpha = (255.0 / span) as f32;
    let d = (v - lim.low).max(0.0) as f32;
    (d * alpha).round_ties_even().clamp(0.0, 255.0) as u8
}

/// The 8-bit value of one sample under a stretch.
#[inline]
fn stretch_sample(v: f64, lim: StretchLimits, full_max: f64, cfg: &StretchConfig) -> u8 {
    if cfg.rounding == StretchRounding::OpenCv {
        return opencv_u8(v, lim);
    }
    let out =
        imadjust_curve(v / full_max, lim.low / full_max, lim.high / full_max, cfg.out_low, cfg.out_high, cfg.gamma);
    round_to_u8(out, full_max, cfg.rounding)
}

/// `imadjust(I, stretchlim(I))` into an 8-bit frame, through a lookup table
/// over the view's value range.
pub fn adjust_int_to_u8<T: IntSample>(
    view: &FrameView<'_, T>,
    lim: StretchLimits,
    cfg: &StretchConfig,
    scratch: &mut StretchScratch,
    dst: &mut Frame<u8>,
) {
    let (min, max) = int_min_max(view);
    dst.reshape(view.width(), view.height());
    if min <= max {
        adjust_in_range(view, (min, max), lim, cfg, scratch, dst);
    }
}

fn adjust_in_range<T: IntSample>(
    view: &FrameView<'_, T>,
    (min, max): (usize, usize),
    lim: StretchLimits,
    cfg: &StretchConfig,
    scratch: &mut StretchScratch,
    dst: &mut Frame<u8>,
) {
    let (_, lut) = scratch.int_tables();
    fill_lut(&mut lut[..], (min, max), lim, T::FULL_MAX, cfg);
    dst.reshape(view.width(), view.height());
    let w = view.width();
    for (row, out) in view.rows().zip(dst.as_mut_slice().chunks_exact_mut(w.max(1))) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o = lut[v.index() & (INT_BINS - 1)];
        }
    }
}

/// The 8-bit value of every sample in `min..=max`, into `lut[min..=max]`.
/// Every curve clamps to the limits first, so the samples outside them take
/// the value at the limit: only the values between the limits (the middle
/// 98 % of a noisy frame's range, often far fewer than min..max) are
/// computed one by one.
fn fill_lut(lut: &mut [u8], (min, max): (usize, usize), lim: StretchLimits, full_max: f64, cfg: &StretchConfig) {
    let value = |v: f64| stretch_sample(v, lim, full_max, cfg);
    let lo = (lim.low.max(0.0).ceil() as usize).clamp(min, max + 1);
    let hi = (lim.high.max(0.0).floor() as usize).max(lo).min(max);
    if lo > min {
        lut[min..lo].fill(value(lim.low));
    }
    for (v, o) in (lo..=hi).zip(&mut lut[lo..=hi]) {
        *o = value(v as f64);
    }
    if hi < max {
        lut[hi + 1..=max].fill(value(lim.high));
    }
}

/// MATLAB `imadjust(I, [low_in high_in], [low_out high_out], gamma)` keeping
/// the sample type (limits normalised to 0..1 of the type's range).
pub fn imadjust<T: IntSample + FromIndex>(
    src: &Frame<T>,
    low_in: f64,
    high_in: f64,
    low_out: f64,
    high_out: f64,
    gamma: f64,
) -> Frame<T> {
    let full = T::FULL_MAX;
    let lut: Vec<T> = (0..=full as usize)
        .map(|v| {
            T::from_index(
                (imadjust_curve(v as f64 / full, low_in, high_in, low_out, high_out, gamma) * full)
                    .round()
                    .clamp(0.0, full) as usize,
            )
        })
        .collect();
    let data = src.as_slice().iter().map(|v| lut[v.index()]).collect();
    Frame::from_vec(src.width(), src.height(), data).unwrap_or_default()
}

/// Integer samples built from a bin index.
pub trait FromIndex {
    /// The sample for a bin index (saturating).
    fn from_index(i: usize) -> Self;
}
impl FromIndex for u8 {
    fn from_index(i: usize) -> Self {
        i.min(255) as u8
    }
}
impl FromIndex for u16 {
    fn from_index(i: usize) -> Self {
        i.min(65535) as u16
    }
}

/// MATLAB `imadjust` of a float view into an 8-bit frame.
pub fn adjust_float_to_u8<T: Pixel>(
    view: &FrameView<'_, T>,
    lim: StretchLimits,
    cfg: &StretchConfig,
    dst: &mut Frame<u8>,
) {
    dst.reshape(view.width(), view.height());
    let w = view.width();
    for (y, row) in view.rows().enumerate() {
        let out = &mut dst.as_mut_slice()[y * w..(y + 1) * w];
        for (o, &v) in out.iter_mut().zip(row) {
            *o = if cfg.rounding == StretchRounding::OpenCv {
                opencv_u8(v.to_f64(), lim)
            } else {
                let span = lim.high - lim.low;
                let x = if span > 0.0 { (v.to_f64() - lim.low) / span } else { 0.0 };
                round_to_u8(imadjust_curve(x, 0.0, 1.0, cfg.out_low, cfg.out_high, cfg.gamma), 255.0, cfg.rounding)
            };
        }
    }
}

/// MATLAB's normalised `stretchlim` output `[low high]` (0..1 of the type's range)
/// for integer kinds; for floats the limits are returned as they are.
pub fn normalised(lim: StretchLimits, kind: PixelKind) -> [f64; 2] {
    let full = match kind {
        PixelKind::U8 => 255.0,
        PixelKind::U16 => 65535.0,
        PixelKind::F32 | PixelKind::F64 => 1.0,
    };
    [lim.low / full, lim.high / full]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame16(w: usize, h: usize, f: impl Fn(usize) -> u16) -> Frame<u16> {
        Frame::from_vec(w, h, (0..w * h).map(f).collect()).unwrap()
    }

    #[test]
    fn limits_follow_the_cumulative_rule() {
        // Values 0..99, one each: 1 % lies at or below 0, so low is 1 (first cdf > 0.01);
        // cdf reaches 0.99 at value 98.
        let f = frame16(100, 1, |i| i as u16 + 5000);
        let mut s = StretchScratch::default();
        let lim = stretch_limits_int(&f.as_view(), &StretchConfig::default(), &mut s);
        assert_eq!(lim, StretchLimits { low: 5001.0, high: 5098.0 });
    }

    #[test]
    fn flat_frame_gets_the_full_range() {
        let f = frame16(8, 8, |_| 1234);
        let mut s = StretchScratch::default();
        let lim = stretch_limits_int(&f.as_view(), &StretchConfig::default(), &mut s);
        assert_eq!(lim, StretchLimits { low: 0.0, high: 65535.0 });
    }

    #[test]
    fn adjust_maps_limits_to_the_ends_without_losing_16_bit_steps() {
        // 14-bit counts 6000..6255: a 1-count step must survive to 8 bits.
        let f = frame16(256, 1, |i| 6000 + i as u16);
        let lim = StretchLimits { low: 6000.0, high: 6255.0 };
        let mut s = StretchScratch::default();
        let mut out = Frame::default();
        adjust_int_to_u8(&f.as_view(), lim, &StretchConfig::default(), &mut s, &mut out);
        let expect: Vec<u8> = (0..=255).collect();
        assert_eq!(out.as_slice(), &expect[..]);
    }

    #[test]
    fn the_lookup_table_equals_each_value_computed_for_every_rounding_and_gamma() {
        let configs = [
            StretchConfig::default(),
            StretchConfig { rounding: StretchRounding::Direct, ..Default::default() },
            StretchConfig { rounding: StretchRounding::OpenCv, ..Default::default() },
            StretchConfig { gamma: 0.6, out_low: 0.1, out_high: 0.9, ..Default::default() },
        ];
        let limits = [
            (5000.0, 5100.0),
            (4990.0, 5300.0),
            (5050.0, 5051.0),
            (0.0, 65535.0),
            (5200.0, 9000.0),
            (5400.0, 5500.0),
            (100.0, 200.0),
        ];
        let (min, max) = (5000usize, 5300usize);
        for cfg in &configs {
            for (low, high) in limits {
                let lim = StretchLimits { low, high };
                let mut lut = vec![7u8; 65536];
                fill_lut(&mut lut, (min, max), lim, 65535.0, cfg);
                for (v, &got) in lut.iter().enumerate().take(max + 1).skip(min) {
                    assert_eq!(got, stretch_sample(v as f64, lim, 65535.0, cfg), "{cfg:?} {lim:?} at {v}");
                }
            }
        }
    }

    #[test]
    fn gamma_bends_the_curve() {
        assert!((imadjust_curve(0.5, 0.0, 1.0, 0.0, 1.0, 2.0) - 0.25).abs() < 1e-12);
        assert!((imadjust_curve(0.25, 0.0, 1.0, 0.2, 0.6, 0.5) - (0.2 + 0.4 * 0.5)).abs() < 1e-12);
        // Clamped to the input range before gamma (MATLAB; Octave 7 gets this wrong).
        assert_eq!(imadjust_curve(0.1, 0.2, 0.8, 0.0, 1.0, 2.0), 0.0);
    }

    #[test]
    fn matlab_chain_equals_one_rounding() {
        // 65535 = 255 x 257 with 257 odd: rounding to 16 bits and then dividing
        // by 257 lands on the same byte as rounding once (halves map to halves).
        let direct = StretchConfig { rounding: StretchRounding::Direct, ..Default::default() };
        let matlab = StretchConfig::default();
        for (lo, hi) in [(0.0, 65535.0), (6000.0, 6999.0), (5123.0, 8191.0), (100.0, 357.0)] {
            let lim = StretchLimits { low: lo, high: hi };
            for v in (lo as u32)..=(hi as u32) {
                let v = f64::from(v);
                assert_eq!(
                    stretch_sample(v, lim, 65535.0, &direct),
                    stretch_sample(v, lim, 65535.0, &matlab),
                    "{v} in {lo}..{hi}"
                );
            }
        }
    }

    #[test]
    fn float_frames_report_non_finite_samples() {
        let mut v = vec![0.5f32; 12];
        v[7] = f32::NAN;
        v[9] = f32::INFINITY;
        let f = Frame::from_vec(4, 3, v).unwrap();
        let mut s = StretchScratch::default();
        let err = stretch_limits_float(&f.as_view(), &StretchConfig::default(), &mut s).unwrap_err();
        assert_eq!(err, (2, 3, 1));
    }

    #[test]
    fn float_limits_match_the_integer_rule_on_integer_valued_data() {
        let f = Frame::from_vec(100, 1, (0..100).map(|i| i as f64).collect()).unwrap();
        let mut s = StretchScratch::default();
        let lim = stretch_limits_float(&f.as_view(), &StretchConfig::default(), &mut s).unwrap();
        assert!((lim.low - 1.0).abs() < 0.01 && (lim.high - 98.0).abs() < 0.01, "{lim:?}");
    }
}
