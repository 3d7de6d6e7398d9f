//! Otsu's threshold and its separability (thesis section 4.1.3).
//!
//! The level maximises the between-class variance σ²_B over an 8-bit
//! histogram. Separability η = σ²_B / σ²_total (MATLAB `graythresh`'s second
//! output): 1 for a perfectly two-level image, 0 when nothing separates.
//!
//! The arithmetic follows OpenCV's `THRESH_OTSU` step by step, so the level
//! is identical to `cv2.threshold` (ties go to the first maximum). MATLAB
//! averages tied maxima instead; [`Otsu::matlab_level`] gives that value.

use beadtrack_core::Frame;

/// Result of Otsu's method.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Otsu {
    /// Threshold: pixels `> level` are foreground (OpenCV convention).
    pub level: u8,
    /// Separability η = σ²_B(level) / σ²_total, 0..1; 0 for a constant image.
    pub separability: f64,
    /// MATLAB `graythresh` level, normalised to 0..1 (mean of tied maxima).
    pub matlab_level: f64,
}

/// 256-bin histogram of an 8-bit frame.
pub fn histogram_u8(src: &Frame<u8>, hist: &mut [u32; 256]) {
    hist.fill(0);
    // Four sub-histograms hide the store-to-load latency of repeated values.
    let mut sub = [[0u32; 256]; 4];
    let chunks = src.as_slice().chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        sub[0][c[0] as usize] += 1;
        sub[1][c[1] as usize] += 1;
        sub[2][c[2] as usize] += 1;
        sub[3][c[3] as usize] += 1;
    }
    for &v in rest {
        sub[0][v as usize] += 1;
    }
    for (i, h) in hist.iter_mut().enumerate() {
        *h = sub[0][i] + sub[1][i] + sub[2][i] + sub[3][i];
    }
}

/// Otsu's threshold from a 256-bin histogram.
///
/// ```
/// use beadtrack_vision::otsu::otsu_from_histogram;
/// let mut h = [0u32; 256];
/// h[20] = 50;
/// h[200] = 50;
/// let o = otsu_from_histogram(&h);
/// assert_eq!(o.level, 20);
/// assert!((o.separability - 1.0).abs() < 1e-12);
/// ```
pub fn otsu_from_histogram(hist: &[u32; 256]) -> Otsu {
    let total: u64 = hist.iter().map(|&c| u64::from(c)).sum();
    if total == 0 {
        return Otsu { level: 0, separability: 0.0, matlab_level: 0.0 };
    }
    let scale = 1.0 / total as f64;
    let mut mu = 0.0f64;
    for (i, &c) in hist.iter().enumerate() {
        mu += i as f64 * f64::from(c);
    }
    mu *= scale;
    let mut var_total = 0.0f64;
    for (i, &c) in hist.iter().enumerate() {
        let d = i as f64 - mu;
        var_total += d * d * f64::from(c);
    }
    var_total *= scale;

    // OpenCV's loop (thresh.cpp, getThreshVal_Otsu_8u), including its epsilon guard.
    let eps = f64::from(f32::EPSILON);
    let (mut mu1, mut q1) = (0.0f64, 0.0f64);
    let mut max_sigma = 0.0f64;
    let mut max_val = 0usize;
    for (i, &c) in hist.iter().enumerate() {
        let p_i = f64::from(c) * scale;
        mu1 *= q1;
        q1 += p_i;
        let q2 = 1.0 - q1;
        if q1.min(q2) < eps || q1.max(q2) > 1.0 - eps {
            continue;
        }
        mu1 = (mu1 + i as f64 * p_i) / q1;
        let mu2 = (mu - q1 * mu1) / q2;
        let sigma = q1 * q2 * (mu1 - mu2) * (mu1 - mu2);
        if sigma > max_sigma {
            max_sigma = sigma;
            max_val = i;
        }
    }
    let separability = if var_total > 0.0 { (max_sigma / var_total).clamp(0.0, 1.0) } else { 0.0 };
    let matlab_level = matlab_graythresh_level(hist, total);
    Otsu { level: max_val as u8, separability, matlab_level }
}

/// MATLAB `graythresh`'s level: the maximiser of
/// σ²_B = (μ_T ω − μ)² / (ω (1 − ω)), and the mean of all maximisers on a tie.
///
/// Written in counts, σ²_B ∝ D² / (W (N − W)) with D = M_T W − M N exact in
/// integers, so the symmetric histograms whose ties MATLAB and Octave find are
/// found here too (an f64 cumulative sum breaks some of them).
fn matlab_graythresh_level(hist: &[u32; 256], total: u64) -> f64 {
    let n = i128::from(total);
    let m_t: i128 = hist.iter().enumerate().map(|(i, &c)| i as i128 * i128::from(c)).sum();
    let (mut w, mut m) = (0i128, 0i128);
    let mut best = -1.0f64;
    let (mut count, mut sum) = (0usize, 0usize);
    for (i, &c) in hist.iter().enumerate() {
        w += i128::from(c);
        m += i as i128 * i128::from(c);
        let q = w * (n - w);
        if q <= 0 {
            continue;
        }
        let d = (m_t * w - m * n) as f64;
        let s = d * d / q as f64;
        // Mathematically equal values agree to a few ulp here.
        let tol = 1e-12 * best.max(0.0);
        if s > best + tol {
            best = s;
            count = 1;
            sum = i;
        } else if (s - best).abs() <= tol {
            count += 1;
            sum += i;
        }
    }
    if count == 0 { 0.0 } else { sum as f64 / count as f64 / 255.0 }
}

/// `src` minus its local mean over a `(2r+1)²` box (clipped at the border),
/// plus 128, saturated: a background-flattened image for thresholding.
/// Uses an integral image, so the cost does not depend on `r`.
pub fn flatten(src: &Frame<u8>, r: usize, integral: &mut Vec<u32>, dst: &mut Frame<u8>) {
    let (w, h) = (src.width(), src.height());
    dst.reshape(w, h);
    integral.clear();
    integral.resize((w + 1) * (h + 1), 0);
    for y in 0..h {
        let mut row = 0u32;
        for x in 0..w {
            row += u32::from(src.as_slice()[y * w + x]);
            integral[(y + 1) * (w + 1) + x + 1] = integral[y * (w + 1) + x + 1] + row;
        }
    }
    for y in 0..h {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
        for x in 0..w {
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
            let sum = integral[y1 * (w + 1) + x1] + integral[y0 * (w + 1) + x0]
                - integral[y0 * (w + 1) + x1]
                - integral[y1 * (w + 1) + x0];
            let n = ((y1 - y0) * (x1 - x0)) as u32;
            let mean = (sum + n / 2) / n;
            let v = i32::from(src.as_slice()[y * w + x]) - mean as i32 + 128;
            dst.as_mut_slice()[y * w + x] = v.clamp(0, 255) as u8;
        }
    }
}

/// Binarises: 255 where `src > level`, else 0.
pub fn binarize(src: &Frame<u8>, level: u8, dst: &mut Frame<u8>) {
    dst.reshape(src.width(), src.height());
    for (o, &v) in dst.as_mut_slice().iter_mut().zip(src.as_slice()) {
        *o = if v > level { 255 } else { 0 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flattening_keeps_a_bead_in_a_dark_zone() {
        // Background 200 on the left, 80 on the right (a shadow); a 6 px bead 40 levels brighter on both.
        let (w, h) = (200, 40);
        let img = Frame::from_vec(
            w,
            h,
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let base = if x < 100 { 200 } else { 80 };
                    if (17..23).contains(&y) { base + 40 } else { base }
                })
                .collect(),
        )
        .unwrap();
        let (mut flat, mut integral, mut bin) = (Frame::default(), Vec::new(), Frame::default());
        flatten(&img, 15, &mut integral, &mut flat);
        let mut hist = [0u32; 256];
        histogram_u8(&flat, &mut hist);
        binarize(&flat, otsu_from_histogram(&hist).level, &mut bin);
        for x in [20, 180] {
            assert_eq!(bin.get(x, 20), Some(255), "bead at x = {x}");
            assert_eq!(bin.get(x, 5), Some(0), "background at x = {x}");
        }
        // The global threshold loses the bead in the dark zone.
        histogram_u8(&img, &mut hist);
        binarize(&img, otsu_from_histogram(&hist).level, &mut bin);
        assert_eq!(bin.get(180, 20), Some(0));
    }

    #[test]
    fn constant_histogram_has_no_separability() {
        let mut h = [0u32; 256];
        h[77] = 1000;
        let o = otsu_from_histogram(&h);
        assert_eq!(o.separability, 0.0);
    }

    #[test]
    fn level_separates_two_gaussians() {
        let mut h = [0u32; 256];
        for (i, c) in h.iter_mut().enumerate() {
            let a = (-((i as f64 - 60.0) / 10.0).powi(2) / 2.0).exp();
            let b = (-((i as f64 - 180.0) / 10.0).powi(2) / 2.0).exp();
            *c = (1000.0 * (a + b)) as u32;
        }
        let o = otsu_from_histogram(&h);
        // The empty gap between the modes is a plateau of equal σ²_B: OpenCV takes
        // its first level, MATLAB the mean of the plateau.
        assert!((90..=100).contains(&o.level), "{o:?}");
        assert!((110.0..=130.0).contains(&(o.matlab_level * 255.0)), "{o:?}");
        assert!(o.separability > 0.9, "{o:?}");
    }

    #[test]
    fn histogram_counts_every_pixel() {
        let f = Frame::from_vec(7, 3, (0..21).map(|i| (i * 13 % 256) as u8).collect()).unwrap();
        let mut h = [0u32; 256];
        histogram_u8(&f, &mut h);
        assert_eq!(h.iter().sum::<u32>(), 21);
        assert_eq!(h[13], 1);
    }
}
