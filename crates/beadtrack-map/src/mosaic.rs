//! The mosaic: frames placed by pose into one image of the plate.
//!
//! Mosaic pixel `(i, j)` is the plate point `origin_mm + mm_per_px · (i, j)`
//! (workobject x to the right, y down), so the map is in mm on the part. A
//! frame's pixel `(u, v)` lies at `pose + Calibration::image_to_workobject(u
//! − cx, v − cy, θ)` with `(cx, cy)` the image centre (`(w − 1)/2, (h − 1)/2`,
//! as the simulator and the trackers take it). Each mosaic pixel samples
//! every frame that covers it (bilinear), weighted by the square of the
//! distance to that frame's border over `feather_px` (default: half the
//! frame's shorter side), so that each point is drawn mostly from the frame
//! that saw it nearest its centre, and seams fade instead of stepping: the
//! lamp and the lens shade a frame's borders, and those would otherwise
//! print the frame grid onto the map.
//! The sizes are checked before anything is allocated.

use beadtrack_core::{AnyFrame, Frame, Pose};
use beadtrack_track::Calibration;
use serde::{Deserialize, Serialize};

/// How to build a mosaic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MosaicConfig {
    /// The mosaic's pixel size, mm; `None`: the camera's (the calibration's).
    pub mm_per_px: Option<f64>,
    /// The largest mosaic, pixels: a bigger one is refused with the size it would need.
    pub max_pixels: u64,
    /// A frame's weight ramps from 0 at its border to 1 this far inside, px
    /// (`None`: half the frame's shorter side).
    pub feather_px: Option<f64>,
    /// Take out the camera's own shading along the direction of travel (the
    /// lamp and the lens, which ride with the camera), estimated from the
    /// run's frames: the mean level of each image column (or row) across
    /// all frames, less its overall mean.
    pub flat_field: bool,
}

impl Default for MosaicConfig {
    fn default() -> Self {
        MosaicConfig { mm_per_px: None, max_pixels: 60_000_000, feather_px: None, flat_field: true }
    }
}

/// A frame and where it was taken.
#[derive(Debug, Clone, Copy)]
pub struct PlacedFrame<'a> {
    /// The frame.
    pub frame: &'a AnyFrame,
    /// The camera pose it was taken at (image centre, workobject mm, degrees).
    pub pose: Pose,
}

/// A plate image stitched from frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Mosaic {
    /// The blended samples, in the frames' own counts (8-bit frames stay in 0..=255).
    pub image: Frame<u16>,
    /// 1 where some frame covers the pixel, 0 elsewhere.
    pub covered: Frame<u8>,
    /// Pixel size, mm.
    pub mm_per_px: f64,
    /// The plate point (workobject mm) of pixel (0, 0)'s centre.
    pub origin_mm: [f64; 2],
    /// Frames placed.
    pub frames: usize,
}

/// Why no mosaic.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapError {
    /// No frame to place.
    #[error("no frame to place")]
    NoFrames,
    /// It would not fit the memory bound.
    #[error(
        "the mosaic would be {width_px} x {height_px} pixels ({mb} MB), over the bound of {max_pixels} pixels; \
         use a coarser --mm-per-px, or raise max_pixels"
    )]
    TooLarge {
        /// Width it would need.
        width_px: u64,
        /// Height it would need.
        height_px: u64,
        /// Memory it would need while blending, MB.
        mb: u64,
        /// The bound.
        max_pixels: u64,
    },
    /// A bad frame, pose or setting.
    #[error("{0}")]
    Input(String),
}

/// Where frame pixel `(u, v)` lies on the plate.
fn frame_to_plate(cal: &Calibration, pose: Pose, w: usize, h: usize, u: f64, v: f64) -> [f64; 2] {
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let d = cal.image_to_workobject(u - cx, v - cy, pose.theta_deg);
    [pose.x_mm + d[0], pose.y_mm + d[1]]
}

/// A frame's samples as f32, less the camera's shading (`offsets` along
/// image columns, or rows when `along_rows`).
fn samples(f: &AnyFrame, shading: Option<&Shading>) -> Result<Vec<f32>, MapError> {
    let mut out: Vec<f32> = match f {
        AnyFrame::U8(x) => x.as_slice().iter().map(|&v| f32::from(v)).collect(),
        AnyFrame::U16(x) => x.as_slice().iter().map(|&v| f32::from(v)).collect(),
        other => {
            return Err(MapError::Input(format!("{:?} frames are not mapped (8- or 16-bit counts)", other.kind())));
        }
    };
    let w = f.width();
    if let Some(sh) = shading
        && sh.offsets.len() == if sh.along_rows { f.height() } else { w }
    {
        for (k, v) in out.iter_mut().enumerate() {
            *v -= sh.offsets[if sh.along_rows { k / w } else { k % w }];
        }
    }
    Ok(out)
}

/// The camera's shading along its direction of travel.
struct Shading {
    /// Travel runs along image rows (v), not columns (u).
    along_rows: bool,
    /// The level of each column (or row) less the mean, counts.
    offsets: Vec<f32>,
}

/// Estimates [`Shading`] from frames of one size, when the camera moved.
fn shading(frames: &[PlacedFrame<'_>], cal: &Calibration) -> Option<Shading> {
    let (w, h) = (frames.first()?.frame.width(), frames.first()?.frame.height());
    if frames.len() < 3 || frames.iter().any(|p| p.frame.width() != w || p.frame.height() != h) {
        return None;
    }
    let (mut du, mut dv) = (0.0, 0.0);
    for pair in frames.windows(2) {
        let (a, b) = (pair[0].pose, pair[1].pose);
        let d = cal.workobject_to_image(b.x_mm - a.x_mm, b.y_mm - a.y_mm, a.theta_deg);
        du += d[0].abs();
        dv += d[1].abs();
    }
    let along_rows = dv > du;
    let n = if along_rows { h } else { w };
    let mut sum = vec![0f64; n];
    for p in frames {
        let data = samples(p.frame, None).ok()?;
        for (k, v) in data.iter().enumerate() {
            sum[if along_rows { k / w } else { k % w }] += f64::from(*v);
        }
    }
    let per = (frames.len() * if along_rows { w } else { h }) as f64;
    let mean = sum.iter().sum::<f64>() / (per * n as f64);
    Some(Shading { along_rows, offsets: sum.iter().map(|s| (s / per - mean) as f32).collect() })
}

impl Mosaic {
    /// Stitches `frames` with `cal`.
    pub fn build(frames: &[PlacedFrame<'_>], cal: &Calibration, cfg: &MosaicConfig) -> Result<Mosaic, MapError> {
        cal.validate().map_err(|e| MapError::Input(e.to_string()))?;
        let m = cfg.mm_per_px.unwrap_or(cal.mm_per_px);
        if !(m.is_finite() && m > 0.0) {
            return Err(MapError::Input(format!("mm_per_px {m}: a positive number of mm")));
        }
        if let Some(f) = cfg.feather_px
            && !(f.is_finite() && f >= 0.0)
        {
            return Err(MapError::Input(format!("feather_px {f}: 0 or more pixels")));
        }
        if frames.is_empty() {
            return Err(MapError::NoFrames);
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for (k, p) in frames.iter().enumerate() {
            let (w, h) = (p.frame.width(), p.frame.height());
            let pose = p.pose;
            if ![pose.x_mm, pose.y_mm, pose.theta_deg].iter().all(|v| v.is_finite()) {
                return Err(MapError::Input(format!("frame {k}: pose {pose:?} is not finite")));
            }
            for (u, v) in [(0.0, 0.0), (w as f64 - 1.0, 0.0), (0.0, h as f64 - 1.0), (w as f64 - 1.0, h as f64 - 1.0)] {
                let q = frame_to_plate(cal, pose, w, h, u, v);
                for a in 0..2 {
                    lo[a] = lo[a].min(q[a]);
                    hi[a] = hi[a].max(q[a]);
                }
            }
        }
        let origin_mm = [(lo[0] / m).floor() * m, (lo[1] / m).floor() * m];
        let size = |a: usize| ((hi[a] - origin_mm[a]) / m).ceil() + 1.0;
        let (wf, hf) = (size(0), size(1));
        let too_large = |w: f64, h: f64| MapError::TooLarge {
            width_px: w as u64,
            height_px: h as u64,
            // u16 out, f32 sum and weight, u8 coverage.
            mb: (w * h * 11.0 / 1e6).ceil() as u64,
            max_pixels: cfg.max_pixels,
        };
        let fits = (wf * hf).partial_cmp(&(cfg.max_pixels as f64)).is_some_and(|o| o.is_le());
        if !fits || wf > u32::MAX as f64 || hf > u32::MAX as f64 {
            return Err(too_large(wf, hf));
        }
        let (mw, mh) = (wf as usize, hf as usize);
        let mut sum = vec![0f32; mw * mh];
        let mut weight = vec![0f32; mw * mh];
        let shade = if cfg.flat_field { shading(frames, cal) } else { None };
        for p in frames {
            let data = samples(p.frame, shade.as_ref())?;
            Self::splat(p, &data, cal, m, origin_mm, (mw, mh), cfg.feather_px, &mut sum, &mut weight);
        }
        let mut image = Frame::<u16>::filled(mw, mh, 0);
        let mut covered = Frame::<u8>::filled(mw, mh, 0);
        for (k, (&s, &wt)) in sum.iter().zip(&weight).enumerate() {
            if wt > 0.0 {
                image.as_mut_slice()[k] = (s / wt).round().clamp(0.0, 65535.0) as u16;
                covered.as_mut_slice()[k] = 1;
            }
        }
        Ok(Mosaic { image, covered, mm_per_px: m, origin_mm, frames: frames.len() })
    }

    /// Adds one frame's weighted samples to the sums.
    #[allow(clippy::too_many_arguments)]
    fn splat(
        p: &PlacedFrame<'_>,
        data: &[f32],
        cal: &Calibration,
        m: f64,
        origin_mm: [f64; 2],
        (mw, mh): (usize, usize),
        feather_px: Option<f64>,
        sum: &mut [f32],
        weight: &mut [f32],
    ) {
        let (w, h) = (p.frame.width(), p.frame.height());
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        // The frame's footprint in mosaic pixels.
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for (u, v) in [(0.0, 0.0), (w as f64 - 1.0, 0.0), (0.0, h as f64 - 1.0), (w as f64 - 1.0, h as f64 - 1.0)] {
            let q = frame_to_plate(cal, p.pose, w, h, u, v);
            for a in 0..2 {
                lo[a] = lo[a].min((q[a] - origin_mm[a]) / m);
                hi[a] = hi[a].max((q[a] - origin_mm[a]) / m);
            }
        }
        let i0 = lo[0].floor().max(0.0) as usize;
        let i1 = (hi[0].ceil() as usize).min(mw - 1);
        let j0 = lo[1].floor().max(0.0) as usize;
        let j1 = (hi[1].ceil() as usize).min(mh - 1);
        // Plate → frame is affine: the frame position of mosaic (i, j) is
        // base + i·di + j·dj.
        let to_frame = |i: f64, j: f64| {
            let q = [origin_mm[0] + i * m - p.pose.x_mm, origin_mm[1] + j * m - p.pose.y_mm];
            let d = cal.workobject_to_image(q[0], q[1], p.pose.theta_deg);
            [cx + d[0], cy + d[1]]
        };
        let base = to_frame(0.0, 0.0);
        let (ei, ej) = (to_frame(1.0, 0.0), to_frame(0.0, 1.0));
        let di = [ei[0] - base[0], ei[1] - base[1]];
        let dj = [ej[0] - base[0], ej[1] - base[1]];
        let (wl, hl) = (w as f64 - 1.0, h as f64 - 1.0);
        let feather = feather_px.unwrap_or(0.5 * w.min(h) as f64).max(1e-6);
        for j in j0..=j1 {
            for i in i0..=i1 {
                let u = base[0] + i as f64 * di[0] + j as f64 * dj[0];
                let v = base[1] + i as f64 * di[1] + j as f64 * dj[1];
                if !(u >= 0.0 && v >= 0.0 && u <= wl && v <= hl) {
                    continue;
                }
                let (u0, v0) =
                    ((u.floor() as usize).min(w.saturating_sub(2)), (v.floor() as usize).min(h.saturating_sub(2)));
                let (fu, fv) = ((u - u0 as f64) as f32, (v - v0 as f64) as f32);
                let at = |x: usize, y: usize| data[(y.min(h - 1)) * w + x.min(w - 1)];
                let top = at(u0, v0) * (1.0 - fu) + at(u0 + 1, v0) * fu;
                let bottom = at(u0, v0 + 1) * (1.0 - fu) + at(u0 + 1, v0 + 1) * fu;
                let value = top * (1.0 - fv) + bottom * fv;
                let edge = u.min(wl - u).min(v).min(hl - v);
                let ramp = ((edge + 0.5) / feather).min(1.0);
                let wt = (ramp * ramp) as f32;
                let k = j * mw + i;
                sum[k] += wt * value;
                weight[k] += wt;
            }
        }
    }

    /// The plate point (workobject mm) of mosaic pixel `(i, j)`.
    pub fn to_plate(&self, px: [f64; 2]) -> [f64; 2] {
        [self.origin_mm[0] + px[0] * self.mm_per_px, self.origin_mm[1] + px[1] * self.mm_per_px]
    }

    /// The mosaic pixel of plate point `p_mm`.
    pub fn to_pixel(&self, p_mm: [f64; 2]) -> [f64; 2] {
        [(p_mm[0] - self.origin_mm[0]) / self.mm_per_px, (p_mm[1] - self.origin_mm[1]) / self.mm_per_px]
    }

    /// The mosaic at `p_mm` (bilinear), or `None` where no frame covers it.
    pub fn sample(&self, p_mm: [f64; 2]) -> Option<f64> {
        let [x, y] = self.to_pixel(p_mm);
        let (w, h) = (self.image.width(), self.image.height());
        if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64) {
            return None;
        }
        let (x0, y0) = ((x.floor() as usize).min(w.saturating_sub(2)), (y.floor() as usize).min(h.saturating_sub(2)));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let mut acc = 0.0;
        for (dx, dy, wt) in
            [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)]
        {
            let (xx, yy) = ((x0 + dx).min(w - 1), (y0 + dy).min(h - 1));
            if wt > 0.0 && self.covered.get(xx, yy) != Some(1) {
                return None;
            }
            acc += wt * f64::from(self.image.get(xx, yy).unwrap_or(0));
        }
        Some(acc)
    }

    /// The pixel noise, counts: from the median absolute difference of
    /// horizontal neighbours (robust to edges), as a Gaussian σ.
    pub fn noise_sigma(&self) -> f64 {
        let (w, h) = (self.image.width(), self.image.height());
        let mut d: Vec<u32> = Vec::new();
        for j in (0..h).step_by(2) {
            let (row, cov) = (self.image.row(j), self.covered.row(j));
            for i in (0..w.saturating_sub(1)).step_by(2) {
                if cov[i] == 1 && cov[i + 1] == 1 {
                    d.push(u32::from(row[i].abs_diff(row[i + 1])));
                }
            }
        }
        if d.is_empty() {
            return 0.0;
        }
        let mid = d.len() / 2;
        let (_, median, _) = d.select_nth_unstable(mid);
        // |a − b| of two N(0, σ²): median 0.954 σ.
        f64::from(*median) / 0.954
    }

    /// An 8-bit preview: the covered pixels stretched from their 0.5th to
    /// their 99.5th percentile; uncovered pixels black.
    pub fn preview(&self) -> Frame<u8> {
        let mut values: Vec<u16> = self
            .image
            .as_slice()
            .iter()
            .zip(self.covered.as_slice())
            .filter(|(_, c)| **c == 1)
            .map(|(v, _)| *v)
            .collect();
        let mut out = Frame::<u8>::filled(self.image.width(), self.image.height(), 0);
        if values.is_empty() {
            return out;
        }
        values.sort_unstable();
        let pick = |q: f64| f64::from(values[((values.len() - 1) as f64 * q).round() as usize]);
        let (lo, hi) = (pick(0.005), pick(0.995));
        let span = (hi - lo).max(1.0);
        for ((o, &v), &c) in out.as_mut_slice().iter_mut().zip(self.image.as_slice()).zip(self.covered.as_slice()) {
            if c == 1 {
                *o = (((f64::from(v) - lo) / span).clamp(0.0, 1.0) * 255.0).round() as u8;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]
    use super::*;

    /// A smooth plate: counts as a function of plate mm.
    fn plate(x: f64, y: f64) -> f64 {
        8000.0 + 1500.0 * (x / 7.0).sin() + 1000.0 * (y / 5.0).cos() + 40.0 * x
    }

    /// The frame a camera of `w`×`h` px at `cal`'s scale sees at `pose`.
    fn camera(cal: &Calibration, pose: Pose, w: usize, h: usize) -> AnyFrame {
        let data = (0..w * h)
            .map(|k| {
                let q = frame_to_plate(cal, pose, w, h, (k % w) as f64, (k / w) as f64);
                plate(q[0], q[1]).round() as u16
            })
            .collect();
        AnyFrame::U16(Frame::from_vec(w, h, data).unwrap())
    }

    #[test]
    fn frames_at_their_poses_rebuild_the_plate() {
        let cal = Calibration::with_scale(0.1);
        let poses = [
            Pose::new(10.0, 5.0, 0.0),
            Pose::new(18.0, 6.0, 0.0),
            Pose::new(26.0, 8.0, 15.0),
            Pose::new(33.0, 9.0, -20.0),
        ];
        let frames: Vec<AnyFrame> = poses.iter().map(|&p| camera(&cal, p, 160, 120)).collect();
        let placed: Vec<PlacedFrame> =
            frames.iter().zip(poses).map(|(frame, pose)| PlacedFrame { frame, pose }).collect();
        // No shading to take out: the frames are the plate's exact samples.
        let m = Mosaic::build(&placed, &cal, &MosaicConfig { flat_field: false, ..Default::default() }).unwrap();
        assert_eq!(m.frames, 4);
        // Every covered pixel is the plate there, to interpolation error.
        let mut worst = 0.0f64;
        let mut n = 0;
        for j in 0..m.image.height() {
            for i in 0..m.image.width() {
                if m.covered.get(i, j) == Some(1) {
                    let q = m.to_plate([i as f64, j as f64]);
                    worst = worst.max((f64::from(m.image.get(i, j).unwrap()) - plate(q[0], q[1])).abs());
                    n += 1;
                }
            }
        }
        assert!(n > 40_000, "{n} pixels covered");
        assert!(worst < 6.0, "worst error {worst} counts of a 3000-count pattern");
        // The corners of the span are where the frames reach.
        let first = frame_to_plate(&cal, poses[0], 160, 120, 0.0, 0.0);
        assert!((m.origin_mm[0] - first[0]).abs() < 0.1 + 1e-9 && m.origin_mm[0] <= first[0] + 1e-9);
        assert!(m.sample([10.0, 5.0]).is_some() && m.sample([0.0, 40.0]).is_none());
    }

    #[test]
    fn a_coarser_map_and_the_preview() {
        let cal = Calibration::with_scale(0.1);
        let f = camera(&cal, Pose::new(0.0, 0.0, 0.0), 100, 80);
        let placed = [PlacedFrame { frame: &f, pose: Pose::new(0.0, 0.0, 0.0) }];
        let m = Mosaic::build(&placed, &cal, &MosaicConfig { mm_per_px: Some(0.2), ..Default::default() }).unwrap();
        // 9.9 mm x 7.9 mm at 0.2 mm a pixel.
        assert!(
            (50..=52).contains(&m.image.width()) && (40..=42).contains(&m.image.height()),
            "{}x{}",
            m.image.width(),
            m.image.height()
        );
        let p = m.preview();
        let max = *p.as_slice().iter().max().unwrap();
        let min = *p.as_slice().iter().filter(|_| true).min().unwrap();
        assert!(max == 255 && min == 0, "{min}..{max}");
    }

    #[test]
    fn too_large_no_frames_and_bad_poses_are_errors() {
        let cal = Calibration::with_scale(0.1);
        let f = camera(&cal, Pose::default(), 32, 32);
        let far = [
            PlacedFrame { frame: &f, pose: Pose::default() },
            PlacedFrame { frame: &f, pose: Pose::new(5000.0, 3000.0, 0.0) },
        ];
        let e = Mosaic::build(&far, &cal, &MosaicConfig::default()).unwrap_err();
        assert!(matches!(e, MapError::TooLarge { width_px, .. } if width_px > 50_000), "{e}");
        assert!(e.to_string().contains("MB"), "{e}");
        assert_eq!(Mosaic::build(&[], &cal, &MosaicConfig::default()).unwrap_err(), MapError::NoFrames);
        let nan = [PlacedFrame { frame: &f, pose: Pose::new(f64::NAN, 0.0, 0.0) }];
        assert!(matches!(Mosaic::build(&nan, &cal, &MosaicConfig::default()), Err(MapError::Input(_))));
    }
}
