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

use crate::register::Correlator;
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
    /// Take out the camera's own shading (the lamp and the lens, which ride
    /// with the camera), estimated from the run's frames: a gain per camera
    /// pixel, its mean over the frames where it saw the plate, over that of
    /// the well-lit part of the view. Needs three frames of one size.
    pub flat_field: bool,
    /// Refine each frame's logged pose by registering it on the frames before it (phase correlation).
    pub register: bool,
    /// Registration moves a frame at most this far from its logged pose, mm.
    pub max_shift_mm: f64,
    /// The smallest correlation peak-to-sidelobe ratio that counts as a match.
    pub min_psr: f64,
}

impl Default for MosaicConfig {
    fn default() -> Self {
        MosaicConfig {
            mm_per_px: None,
            max_pixels: 60_000_000,
            feather_px: None,
            flat_field: true,
            register: true,
            max_shift_mm: 1.0,
            min_psr: 10.0,
        }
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
    /// How each frame was placed, in the order given.
    pub placement: Vec<Placement>,
    /// Each frame's corners on the plate as placed (after registration),
    /// mm, in order around it.
    pub footprints_mm: Vec<[[f64; 2]; 4]>,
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

/// A frame's samples as f32, divided by the camera's shading (a gain per camera pixel).
fn samples(f: &AnyFrame, shading: Option<&[f32]>) -> Result<Vec<f32>, MapError> {
    let mut out: Vec<f32> = match f {
        AnyFrame::U8(x) => x.as_slice().iter().map(|&v| f32::from(v)).collect(),
        AnyFrame::U16(x) => x.as_slice().iter().map(|&v| f32::from(v)).collect(),
        other => {
            return Err(MapError::Input(format!("{:?} frames are not mapped (8- or 16-bit counts)", other.kind())));
        }
    };
    if let Some(sh) = shading
        && sh.len() == out.len()
    {
        for (v, g) in out.iter_mut().zip(sh) {
            *v /= g;
        }
    }
    Ok(out)
}

/// The weighted sums of a mosaic being blended.
struct Accum {
    w: usize,
    sum: Vec<f32>,
    weight: Vec<f32>,
}

impl Accum {
    fn new(w: usize, h: usize) -> Accum {
        Accum { w, sum: vec![0.0; w * h], weight: vec![0.0; w * h] }
    }

    fn clear(&mut self) {
        self.sum.fill(0.0);
        self.weight.fill(0.0);
    }
}

/// How one frame was placed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// The shift added to the logged pose by registration, plate mm.
    pub correction_mm: [f64; 2],
    /// Whether registration found the frame on the mosaic (else it stays
    /// at its logged pose).
    pub registered: bool,
    /// Peak-to-sidelobe ratio of its correlation peak (0 when not registered).
    pub psr: f64,
}

/// A frame's geometry on the mosaic grid: where each mosaic pixel falls in it.
struct Footprint {
    w: usize,
    h: usize,
    i0: usize,
    i1: usize,
    j0: usize,
    j1: usize,
    base: [f64; 2],
    di: [f64; 2],
    dj: [f64; 2],
}

impl Footprint {
    fn new(
        cal: &Calibration,
        pose: Pose,
        w: usize,
        h: usize,
        m: f64,
        origin_mm: [f64; 2],
        (mw, mh): (usize, usize),
    ) -> Footprint {
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for (u, v) in [(0.0, 0.0), (w as f64 - 1.0, 0.0), (0.0, h as f64 - 1.0), (w as f64 - 1.0, h as f64 - 1.0)] {
            let q = frame_to_plate(cal, pose, w, h, u, v);
            for a in 0..2 {
                lo[a] = lo[a].min((q[a] - origin_mm[a]) / m);
                hi[a] = hi[a].max((q[a] - origin_mm[a]) / m);
            }
        }
        // Plate → frame is affine: the frame position of mosaic (i, j) is
        // base + i·di + j·dj.
        let to_frame = |i: f64, j: f64| {
            let q = [origin_mm[0] + i * m - pose.x_mm, origin_mm[1] + j * m - pose.y_mm];
            let d = cal.workobject_to_image(q[0], q[1], pose.theta_deg);
            [cx + d[0], cy + d[1]]
        };
        let base = to_frame(0.0, 0.0);
        let (ei, ej) = (to_frame(1.0, 0.0), to_frame(0.0, 1.0));
        let clampi = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 1);
        Footprint {
            w,
            h,
            i0: clampi(lo[0].floor(), mw),
            i1: clampi(hi[0].ceil(), mw),
            j0: clampi(lo[1].floor(), mh),
            j1: clampi(hi[1].ceil(), mh),
            base,
            di: [ei[0] - base[0], ei[1] - base[1]],
            dj: [ej[0] - base[0], ej[1] - base[1]],
        }
    }

    /// The frame position of mosaic pixel `(i, j)`.
    fn at(&self, i: usize, j: usize) -> [f64; 2] {
        let (i, j) = (i as f64, j as f64);
        [self.base[0] + i * self.di[0] + j * self.dj[0], self.base[1] + i * self.di[1] + j * self.dj[1]]
    }

    /// The frame's value (bilinear) and blending weight at frame position `(u, v)`, if inside.
    fn sample(&self, data: &[f32], [u, v]: [f64; 2], feather: f64) -> Option<(f32, f32)> {
        let (w, h) = (self.w, self.h);
        let (wl, hl) = (w as f64 - 1.0, h as f64 - 1.0);
        if !(u >= 0.0 && v >= 0.0 && u <= wl && v <= hl) {
            return None;
        }
        let (u0, v0) = ((u as usize).min(w.saturating_sub(2)), (v as usize).min(h.saturating_sub(2)));
        let (fu, fv) = ((u - u0 as f64) as f32, (v - v0 as f64) as f32);
        let at = |x: usize, y: usize| data[(y.min(h - 1)) * w + x.min(w - 1)];
        let top = at(u0, v0) * (1.0 - fu) + at(u0 + 1, v0) * fu;
        let bottom = at(u0, v0 + 1) * (1.0 - fu) + at(u0 + 1, v0 + 1) * fu;
        let edge = u.min(wl - u).min(v).min(hl - v);
        let ramp = ((edge + 0.5) / feather).min(1.0);
        Some((top * (1.0 - fv) + bottom * fv, (ramp * ramp) as f32))
    }
}

/// The frames and the grid they go onto.
struct Layout<'a, 'f> {
    frames: &'a [PlacedFrame<'f>],
    cal: &'a Calibration,
    m: f64,
    origin_mm: [f64; 2],
    size: (usize, usize),
    feather_px: Option<f64>,
}

impl Layout<'_, '_> {
    fn pose(&self, k: usize, c: [f64; 2]) -> Pose {
        let p = self.frames[k].pose;
        Pose::new(p.x_mm + c[0], p.y_mm + c[1], p.theta_deg)
    }

    fn footprint(&self, k: usize, c: [f64; 2]) -> Footprint {
        let f = self.frames[k].frame;
        Footprint::new(self.cal, self.pose(k, c), f.width(), f.height(), self.m, self.origin_mm, self.size)
    }

    fn feather(&self, k: usize) -> f64 {
        let f = self.frames[k].frame;
        self.feather_px.unwrap_or(0.5 * f.width().min(f.height()) as f64).max(1e-6)
    }

    /// Adds frame `k`, shifted by `c` mm, to `acc`; where the camera's
    /// gain is low (the lamp's shadow) its samples are noisier and count
    /// less (by the gain squared).
    fn splat(&self, acc: &mut Accum, k: usize, data: &[f32], c: [f64; 2], gain: Option<&[f32]>) {
        let fp = self.footprint(k, c);
        let feather = self.feather(k);
        let gain = gain.filter(|g| g.len() == fp.w * fp.h);
        for j in fp.j0..=fp.j1 {
            for i in fp.i0..=fp.i1 {
                let uv = fp.at(i, j);
                if let Some((value, wt)) = fp.sample(data, uv, feather) {
                    let wt = match gain {
                        Some(g) => {
                            let (u, v) =
                                ((uv[0].round() as usize).min(fp.w - 1), (uv[1].round() as usize).min(fp.h - 1));
                            let gv = g[v * fp.w + u];
                            wt * gv * gv
                        }
                        None => wt,
                    };
                    let q = j * acc.w + i;
                    acc.sum[q] += wt * value;
                    acc.weight[q] += wt;
                }
            }
        }
    }

    /// Blends every frame into `acc`.
    fn blend(&self, acc: &mut Accum, corr: &[[f64; 2]], shade: Option<&[f32]>) -> Result<(), MapError> {
        acc.clear();
        for (k, &c) in corr.iter().enumerate() {
            self.splat(acc, k, &samples(self.frames[k].frame, shade)?, c, shade);
        }
        Ok(())
    }

    /// Frame `k` against the blend so far: the correction that lines it up, mm.
    fn register(
        &self,
        acc: &Accum,
        k: usize,
        data: &[f32],
        c: [f64; 2],
        corr: &mut Correlator,
        cfg: &MosaicConfig,
    ) -> Option<([f64; 2], f64)> {
        let fp = self.footprint(k, c);
        let (bw, bh) = (fp.i1 - fp.i0 + 1, fp.j1 - fp.j0 + 1);
        let mut a = vec![0f32; bw * bh];
        let mut b = vec![0f32; bw * bh];
        let mut valid = vec![false; bw * bh];
        for j in fp.j0..=fp.j1 {
            for i in fp.i0..=fp.i1 {
                let q = (j - fp.j0) * bw + (i - fp.i0);
                let uv = fp.at(i, j);
                // A margin inside the frame: its border pixels are its least reliable.
                if uv[0] < 2.0 || uv[1] < 2.0 || uv[0] > fp.w as f64 - 3.0 || uv[1] > fp.h as f64 - 3.0 {
                    continue;
                }
                let k2 = j * acc.w + i;
                if acc.weight[k2] <= 0.0 {
                    continue;
                }
                if let Some((v, _)) = fp.sample(data, uv, 1.0) {
                    a[q] = v;
                    b[q] = acc.sum[k2] / acc.weight[k2];
                    valid[q] = true;
                }
            }
        }
        let s = corr.shift(&a, &b, &valid, (bw, bh), cfg.max_shift_mm / self.m, cfg.min_psr)?;
        // The frame's content sits d px off the mosaic's: move it back.
        Some(([-s.d_px[0] * self.m, -s.d_px[1] * self.m], s.psr))
    }

    /// The camera's fixed shading, a gain per camera pixel: the mean of each
    /// camera pixel over all frames, over the mean of all, where it saw the
    /// plate and not the bead (within `bead.1` mm of the polyline `bead.0`:
    /// the camera follows the bead, so the bead would otherwise print
    /// itself into the gain and be flattened out of the map). Camera pixels
    /// that only ever saw the bead take the nearest estimates along their
    /// column and their row: lamp and lens shading is smooth across a bead.
    fn shading(&self, bead: Option<(&[[f64; 2]], f64)>) -> Result<Vec<f32>, MapError> {
        let (w, h) = (self.frames[0].frame.width(), self.frames[0].frame.height());
        let mut sum = vec![0f64; w * h];
        let mut count = vec![0u32; w * h];
        for p in self.frames {
            let data = samples(p.frame, None)?;
            // The bead's pieces near this frame, in frame pixels.
            let pieces: Vec<([f64; 2], [f64; 2])> = match bead {
                Some((line, half)) => {
                    let reach = 0.5 * (w as f64).hypot(h as f64) * self.cal.mm_per_px + half;
                    let to_px = |q: [f64; 2]| {
                        let d = self.cal.workobject_to_image(q[0] - p.pose.x_mm, q[1] - p.pose.y_mm, p.pose.theta_deg);
                        [(w as f64 - 1.0) / 2.0 + d[0], (h as f64 - 1.0) / 2.0 + d[1]]
                    };
                    line.windows(2)
                        .filter(|s| {
                            let near = |q: [f64; 2]| (q[0] - p.pose.x_mm).hypot(q[1] - p.pose.y_mm) < reach;
                            near(s[0]) || near(s[1]) || {
                                let len = (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1]);
                                len > reach && near([0.5 * (s[0][0] + s[1][0]), 0.5 * (s[0][1] + s[1][1])])
                            }
                        })
                        .map(|s| (to_px(s[0]), to_px(s[1])))
                        .collect()
                }
                None => Vec::new(),
            };
            let half_px = bead.map_or(0.0, |b| b.1 / self.cal.mm_per_px);
            for v in 0..h {
                for u in 0..w {
                    let q = [u as f64, v as f64];
                    let on_bead = pieces.iter().any(|&(a, b)| {
                        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                        let len2 = dx * dx + dy * dy;
                        let t = if len2 > 0.0 {
                            (((q[0] - a[0]) * dx + (q[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
                        } else {
                            0.0
                        };
                        (q[0] - a[0] - t * dx).hypot(q[1] - a[1] - t * dy) < half_px
                    });
                    if !on_bead {
                        sum[v * w + u] += f64::from(data[v * w + u]);
                        count[v * w + u] += 1;
                    }
                }
            }
        }
        // A camera pixel that saw the plate in only a few frames (the bead's
        // band at the run's ends) is too unsure: it is filled like the band.
        let enough = (count.iter().copied().max().unwrap_or(0) / 4).max(3);
        let level: Vec<Option<f32>> =
            sum.iter().zip(&count).map(|(&s, &c)| (c >= enough).then(|| (s / f64::from(c)) as f32)).collect();
        // The nearest estimates either way along the column and the row,
        // weighted by inverse distance: across the bead, whichever way it runs.
        let near = |k: usize| -> Option<f32> {
            let (u, v) = (k % w, k / w);
            let (mut sum, mut wsum) = (0f32, 0f32);
            let mut take = |found: Option<(usize, f32)>| {
                if let Some((d, g)) = found {
                    sum += g / d as f32;
                    wsum += 1.0 / d as f32;
                }
            };
            take((1..=v).find_map(|d| level[(v - d) * w + u].map(|g| (d, g))));
            take((1..h - v).find_map(|d| level[(v + d) * w + u].map(|g| (d, g))));
            take((1..=u).find_map(|d| level[v * w + u - d].map(|g| (d, g))));
            take((1..w - u).find_map(|d| level[v * w + u + d].map(|g| (d, g))));
            (wsum > 0.0).then(|| sum / wsum)
        };
        let filled: Vec<f32> = (0..w * h).map(|k| level[k].or_else(|| near(k)).unwrap_or(0.0)).collect();
        // The well-lit part of the view (the 90th percentile) keeps its
        // counts; the lamp's shadow is brought up to it.
        let mut sorted = filled.clone();
        sorted.sort_by(f32::total_cmp);
        let lit = sorted.get(sorted.len() * 9 / 10).copied().unwrap_or(0.0);
        if lit.is_nan() || lit <= 0.0 {
            return Ok(vec![1.0; w * h]);
        }
        Ok(filled.iter().map(|&g| (g / lit).max(0.05)).collect())
    }
}

impl Mosaic {
    /// Stitches `frames` with `cal`.
    pub fn build(frames: &[PlacedFrame<'_>], cal: &Calibration, cfg: &MosaicConfig) -> Result<Mosaic, MapError> {
        Self::build_along(frames, cal, cfg, None)
    }

    /// Stitches `frames` with `cal`, with the bead known to run along the
    /// polyline `bead.0` (plate mm) with half width `bead.1` (mm): the
    /// camera's shading is estimated from the plate beside it.
    pub fn build_along(
        frames: &[PlacedFrame<'_>],
        cal: &Calibration,
        cfg: &MosaicConfig,
        bead: Option<(&[[f64; 2]], f64)>,
    ) -> Result<Mosaic, MapError> {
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
        if !(cfg.max_shift_mm.is_finite() && cfg.max_shift_mm >= 0.0) {
            return Err(MapError::Input(format!("max_shift_mm {}: 0 or more mm", cfg.max_shift_mm)));
        }
        if frames.is_empty() {
            return Err(MapError::NoFrames);
        }
        let margin = if cfg.register && frames.len() >= 2 { cfg.max_shift_mm } else { 0.0 };
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for (k, p) in frames.iter().enumerate() {
            let (w, h) = (p.frame.width(), p.frame.height());
            let pose = p.pose;
            if ![pose.x_mm, pose.y_mm, pose.theta_deg].iter().all(|v| v.is_finite()) {
                return Err(MapError::Input(format!("frame {k}: pose {pose:?} is not finite")));
            }
            if w < 2 || h < 2 {
                return Err(MapError::Input(format!("frame {k}: {w} x {h} pixels is too small to map")));
            }
            for (u, v) in [(0.0, 0.0), (w as f64 - 1.0, 0.0), (0.0, h as f64 - 1.0), (w as f64 - 1.0, h as f64 - 1.0)] {
                let q = frame_to_plate(cal, pose, w, h, u, v);
                for a in 0..2 {
                    lo[a] = lo[a].min(q[a] - margin);
                    hi[a] = hi[a].max(q[a] + margin);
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
        let layout = Layout { frames, cal, m, origin_mm, size: (mw, mh), feather_px: cfg.feather_px };
        let n = frames.len();
        let mut acc = Accum::new(mw, mh);
        let mut corr = vec![[0.0; 2]; n];
        let mut placement = vec![Placement { correction_mm: [0.0; 2], registered: false, psr: 0.0 }; n];
        let (w0, h0) = (frames[0].frame.width(), frames[0].frame.height());
        let one_size = frames.iter().all(|p| p.frame.width() == w0 && p.frame.height() == h0);
        let shade = if cfg.flat_field && n >= 3 && one_size { Some(layout.shading(bead)?) } else { None };

        if cfg.register && n >= 2 {
            // Each frame against the blend of those before it. The blend
            // hangs on frame 0's pose, error and all; the mean correction of
            // the frames registered so far estimates that error, so each
            // frame's search starts there and is bounded around it: the
            // bound is on the frame's own pose error.
            acc.clear();
            let mut correlator = Correlator::default();
            let (mut sum, mut count) = ([0.0; 2], 1.0);
            for k in 0..n {
                let data = samples(frames[k].frame, shade.as_deref())?;
                let prior = [sum[0] / count, sum[1] / count];
                corr[k] = prior;
                if k > 0
                    && let Some((d, psr)) = layout.register(&acc, k, &data, prior, &mut correlator, cfg)
                    && d[0].hypot(d[1]) <= cfg.max_shift_mm
                {
                    corr[k] = [prior[0] + d[0], prior[1] + d[1]];
                    placement[k] = Placement { correction_mm: corr[k], registered: true, psr };
                    sum = [sum[0] + corr[k][0], sum[1] + corr[k][1]];
                    count += 1.0;
                }
                layout.splat(&mut acc, k, &data, corr[k], shade.as_deref());
            }
            // Hung on the mean of the registered poses instead of frame 0's.
            let mc = [sum[0] / count, sum[1] / count];
            for c in &mut corr {
                *c = [c[0] - mc[0], c[1] - mc[1]];
            }
            for (k, p) in placement.iter_mut().enumerate() {
                p.correction_mm = corr[k];
            }
        }

        layout.blend(&mut acc, &corr, shade.as_deref())?;
        let mut image = Frame::<u16>::filled(mw, mh, 0);
        let mut covered = Frame::<u8>::filled(mw, mh, 0);
        for (k, (&s, &wt)) in acc.sum.iter().zip(&acc.weight).enumerate() {
            if wt > 0.0 {
                image.as_mut_slice()[k] = (s / wt).round().clamp(0.0, 65535.0) as u16;
                covered.as_mut_slice()[k] = 1;
            }
        }
        let footprints_mm = (0..n)
            .map(|k| {
                let (w, h, pose) =
                    (frames[k].frame.width() as f64, frames[k].frame.height() as f64, layout.pose(k, corr[k]));
                let (fw, fh) = (frames[k].frame.width(), frames[k].frame.height());
                [(-0.5, -0.5), (w - 0.5, -0.5), (w - 0.5, h - 0.5), (-0.5, h - 0.5)]
                    .map(|(u, v)| frame_to_plate(cal, pose, fw, fh, u, v))
            })
            .collect();
        Ok(Mosaic { image, covered, mm_per_px: m, origin_mm, frames: n, placement, footprints_mm })
    }

    /// The plate point (workobject mm) of mosaic pixel `(i, j)`.
    pub fn to_plate(&self, px: [f64; 2]) -> [f64; 2] {
        [self.origin_mm[0] + px[0] * self.mm_per_px, self.origin_mm[1] + px[1] * self.mm_per_px]
    }

    /// The frames (indices in the order given) whose footprint holds `p_mm`.
    pub fn frames_showing(&self, p_mm: [f64; 2]) -> Vec<usize> {
        let inside = |q: &[[f64; 2]; 4]| {
            let cross = |a: [f64; 2], b: [f64; 2]| (b[0] - a[0]) * (p_mm[1] - a[1]) - (b[1] - a[1]) * (p_mm[0] - a[0]);
            let c: Vec<f64> = (0..4).map(|k| cross(q[k], q[(k + 1) % 4])).collect();
            c.iter().all(|&v| v >= 0.0) || c.iter().all(|&v| v <= 0.0)
        };
        self.footprints_mm.iter().enumerate().filter(|(_, q)| inside(q)).map(|(k, _)| k).collect()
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

    /// An 8-bit preview by plateau histogram equalisation, the display
    /// mapping of IR cameras: the covered pixels' histogram between their
    /// 0.5th and 99.5th percentiles in 256 bins, each bin capped at
    /// [`PREVIEW_PLATEAU`] times the mean bin, and its cumulative sum the
    /// grey level. A linear stretch gives the hot bead the whole range and
    /// leaves the plate beside it black; full equalisation gives the plate
    /// most of it and drowns the bead. Uncovered pixels are black.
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
        const BINS: usize = 256;
        let bin = |v: u16| (((f64::from(v) - lo) / span * BINS as f64).floor().max(0.0) as usize).min(BINS - 1);
        let mut hist = [0f64; BINS];
        for &v in &values {
            hist[bin(v)] += 1.0;
        }
        let cap = PREVIEW_PLATEAU * values.len() as f64 / BINS as f64;
        // cdf[i]: the share of the capped histogram below bin i's end.
        let mut cdf = [0f64; BINS + 1];
        for i in 0..BINS {
            cdf[i + 1] = cdf[i] + hist[i].min(cap);
        }
        let total = cdf[BINS].max(1.0);
        for ((o, &v), &c) in out.as_mut_slice().iter_mut().zip(self.image.as_slice()).zip(self.covered.as_slice()) {
            if c == 1 {
                // Within a bin, linear between its ends.
                let x = ((f64::from(v) - lo) / span * BINS as f64).clamp(0.0, BINS as f64);
                let i = (x.floor() as usize).min(BINS - 1);
                let level = cdf[i] + (cdf[i + 1] - cdf[i]) * (x - i as f64);
                *o = (level / total * 255.0).round() as u8;
            }
        }
        out
    }
}

/// The preview's plateau: a bin of the histogram counts at most this many
/// times the mean bin. Near 0, every occupied level range gets the same
/// share of grey; without a cap, it is full equalisation. 1 keeps the
/// bead's ripples and shows the plate beside it (3 brought out the lamp's
/// glow and the shading left in the bead band more than the plate).
pub const PREVIEW_PLATEAU: f64 = 1.0;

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
        // A margin of the registration's bound around them.
        let reach = m.origin_mm[0] - (first[0] - MosaicConfig::default().max_shift_mm);
        assert!(reach.abs() < 0.1 + 1e-9 && reach <= 1e-9, "{reach}");
        // The frames were where their poses say: registration leaves them there.
        for p in &m.placement[1..] {
            assert!(p.registered && p.correction_mm[0].hypot(p.correction_mm[1]) < 0.02, "{p:?}");
        }
        assert!(m.sample([10.0, 5.0]).is_some() && m.sample([0.0, 40.0]).is_none());
    }

    #[test]
    fn the_cameras_shading_comes_out_and_the_bead_stays() {
        let cal = Calibration::with_scale(0.1);
        // A plate that varies along the travel and in fine texture (a stripe
        // constant along the travel would look like the camera's own
        // shading: no moving camera tells them apart), and a bead along
        // y = 20 mm, 3 mm wide, 2000 counts over the plate.
        let scene = |x: f64, y: f64| {
            8000.0
                + 600.0 * (x / 7.0).sin()
                + 200.0 * (x / 1.7 + y / 1.3).sin()
                + if (y - 20.0).abs() < 1.5 { 2000.0 } else { 0.0 }
        };
        let (w, h) = (160usize, 120usize);
        // The lamp's shadow on the left quarter of every frame: half the light.
        let gain = |u: usize| if u < 40 { 0.5 } else { 1.0 };
        let poses: Vec<Pose> = (0..40).map(|k| Pose::new(10.0 + 2.5 * k as f64, 20.0, 0.0)).collect();
        let frames: Vec<AnyFrame> = poses
            .iter()
            .map(|&pose| {
                let data = (0..w * h)
                    .map(|k| {
                        let q = frame_to_plate(&cal, pose, w, h, (k % w) as f64, (k / w) as f64);
                        (gain(k % w) * scene(q[0], q[1])).round() as u16
                    })
                    .collect();
                AnyFrame::U16(Frame::from_vec(w, h, data).unwrap())
            })
            .collect();
        let placed: Vec<PlacedFrame> =
            frames.iter().zip(&poses).map(|(frame, &pose)| PlacedFrame { frame, pose }).collect();
        let axis: Vec<[f64; 2]> = poses.iter().map(|p| [p.x_mm, 20.0]).collect();
        let cfg = MosaicConfig { register: false, ..Default::default() };
        let worst = |m: &Mosaic| {
            // Relative error of the map against the scene, inside the covered stretch.
            let (mut e, mut bead, mut n) = (0.0f64, 0.0, 0.0);
            for x in (200..1000).step_by(4) {
                for y in (150..250).step_by(4) {
                    let (xm, ym) = (x as f64 * 0.1, y as f64 * 0.1);
                    if ((ym - 20.0).abs() - 1.5).abs() < 0.25 {
                        continue; // the bead's hard edge: interpolation, not shading
                    }
                    let v = m.sample([xm, ym]).unwrap();
                    e = e.max((v / scene(xm, ym) - 1.0).abs());
                }
                let xm = x as f64 * 0.1;
                bead += (m.sample([xm, 20.0]).unwrap() - m.sample([xm, 24.0]).unwrap())
                    / (scene(xm, 20.0) - scene(xm, 24.0));
                n += 1.0;
            }
            (e, bead / n)
        };
        let raw = Mosaic::build(&placed, &cal, &MosaicConfig { flat_field: false, ..cfg.clone() }).unwrap();
        let flat = Mosaic::build_along(&placed, &cal, &cfg, Some((&axis, 3.0))).unwrap();
        let (e_raw, _) = worst(&raw);
        let (e_flat, bead) = worst(&flat);
        assert!(e_raw > 0.15, "the shadow shows in the raw map: {e_raw}");
        assert!(e_flat < 0.03, "flat-fielded map off by {e_flat}");
        assert!((bead - 1.0).abs() < 0.05, "bead contrast {bead} of the true");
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
    fn the_preview_shows_the_plate_beside_a_hot_bead() {
        // 90 % plate at 980..1020 counts, a bead at 4800..5200: a linear
        // stretch would squeeze the plate into 40 / 4220 x 255, 2 or 3 grey levels.
        let (w, h) = (200, 100);
        let image = Frame::from_vec(
            w,
            h,
            (0..w * h)
                .map(|k| {
                    let (x, y) = (k % w, k / w);
                    let wobble = ((x * 7 + y * 13) % 41) as u16;
                    if (45..55).contains(&y) { 4800 + 10 * wobble } else { 980 + wobble }
                })
                .collect(),
        )
        .unwrap();
        let m = Mosaic {
            image,
            covered: Frame::filled(w, h, 1),
            mm_per_px: 0.1,
            origin_mm: [0.0, 0.0],
            frames: 1,
            placement: Vec::new(),
            footprints_mm: Vec::new(),
        };
        let p = m.preview();
        let plate: Vec<u8> = (0..w).map(|x| p.get(x, 10).unwrap()).collect();
        let bead: Vec<u8> = (0..w).map(|x| p.get(x, 50).unwrap()).collect();
        let spread = |v: &[u8]| v.iter().max().unwrap() - v.iter().min().unwrap();
        assert!(spread(&plate) >= 15, "plate greys {plate:?}");
        assert!(spread(&bead) >= 20, "bead greys {bead:?}");
        assert!(bead.iter().min() > plate.iter().max(), "the bead stays brighter than the plate");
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
