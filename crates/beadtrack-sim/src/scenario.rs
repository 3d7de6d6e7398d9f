//! Scenario files: a plate, its beads, surface, lighting, camera, start pose
//! and simulated robot, in TOML (`docs/scenarios.md`). Lengths are mm,
//! angles degrees, intensities relative to the plate's level unless named
//! `_counts`.

use serde::{Deserialize, Serialize};

use crate::path::{Mm, PathSpec};

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (`seq1a`).
    pub name: String,
    /// One line on what the scenario tests.
    pub description: String,
    /// The plate and its surface.
    pub plate: Plate,
    /// The beads, at least one.
    pub beads: Vec<Bead>,
    /// Lamp and shadow.
    #[serde(default)]
    pub lighting: Lighting,
    /// The IR camera.
    #[serde(default)]
    pub camera: Camera,
    /// Where the camera starts.
    pub start: Start,
    /// The simulated robot.
    #[serde(default)]
    pub robot: RobotSim,
}

/// The plate: a rectangle from (0, 0) to (`width_mm`, `height_mm`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plate {
    /// Extent along x (mm).
    pub width_mm: f64,
    /// Extent along y (mm).
    pub height_mm: f64,
    /// Camera counts of the bare, evenly lit plate.
    #[serde(default = "default_level")]
    pub level_counts: f64,
    /// Counts where the camera looks past the plate (the table below).
    #[serde(default = "default_off_plate")]
    pub off_plate_counts: f64,
    /// Low-frequency emissivity/illumination variation, relative (0.05 = ±5 %).
    #[serde(default = "default_variation")]
    pub variation: f64,
    /// Size of that variation's cells (mm).
    #[serde(default = "default_variation_mm")]
    pub variation_scale_mm: f64,
    /// Random seed of the plate's surface (variation, scratches, reflections).
    #[serde(default = "default_surface_seed")]
    pub surface_seed: u64,
    /// Scratches.
    #[serde(default)]
    pub scratches: Scratches,
    /// Parallel machining marks.
    #[serde(default)]
    pub machining: Machining,
    /// Specular reflections.
    #[serde(default)]
    pub specular: Specular,
    /// Clamps or fixtures lying on the plate, hiding what is under them.
    #[serde(default)]
    pub clamps: Vec<Clamp>,
}

/// A clamp or fixture on the plate: a rectangle of its own level that hides
/// the plate and any bead below it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Clamp {
    /// Centre (plate mm).
    pub center: Mm,
    /// Extent along its own axes, length × width (mm).
    pub size_mm: [f64; 2],
    /// Direction of its length, degrees from +x.
    #[serde(default)]
    pub angle_deg: f64,
    /// Camera counts of its top, evenly lit (above or below the plate's level).
    pub level_counts: f64,
}

fn default_level() -> f64 {
    6000.0
}
fn default_off_plate() -> f64 {
    3500.0
}
fn default_variation() -> f64 {
    0.03
}
fn default_variation_mm() -> f64 {
    25.0
}
fn default_surface_seed() -> u64 {
    1
}

/// Random straight scratches on the plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Scratches {
    /// Number of scratches on the whole plate.
    pub count: usize,
    /// Shortest and longest scratch (mm).
    pub length_mm: [f64; 2],
    /// Line width (mm).
    pub width_mm: f64,
    /// Relative brightness (0.1 = +10 %); each scratch is randomly brighter or darker.
    pub contrast: f64,
}

/// Parallel machining (grinding) marks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Machining {
    /// Spacing of the marks (mm); 0 turns them off.
    pub period_mm: f64,
    /// Direction of the marks, degrees from +x.
    pub angle_deg: f64,
    /// Relative amplitude.
    pub contrast: f64,
}

/// Bright specular spots (reflections of the lamp on a polished plate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Specular {
    /// Number of spots on the whole plate.
    pub count: usize,
    /// Spot radius, 1 σ (mm).
    pub radius_mm: f64,
    /// Relative brightness at the spot centre.
    pub gain: f64,
}

/// One weld bead.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bead {
    /// Centreline, from the bead's start to its end.
    pub path: PathSpec,
    /// Width at the start (mm).
    pub width_mm: f64,
    /// Width at the end (mm); the same as `width_mm` when absent.
    #[serde(default)]
    pub end_width_mm: Option<f64>,
    /// Relative brightness of the crown over the plate (0.2 = +20 %).
    #[serde(default = "default_bead_contrast")]
    pub contrast: f64,
    /// Width of the soft edge (mm).
    #[serde(default = "default_softness")]
    pub edge_softness_mm: f64,
    /// Spacing of the solidification ripples (mm); 0 turns them off.
    #[serde(default = "default_ripple_period")]
    pub ripple_period_mm: f64,
    /// Relative amplitude of the ripples.
    #[serde(default = "default_ripple_contrast")]
    pub ripple_contrast: f64,
    /// Irregular edges: each edge wanders in and out by up to this much (mm),
    /// independently on the two sides; 0 gives straight edges.
    #[serde(default)]
    pub edge_wobble_mm: f64,
    /// Typical length of one edge wander (mm).
    #[serde(default = "default_wobble_period")]
    pub edge_wobble_period_mm: f64,
    /// Spatter beads beside the weld, per 100 mm of bead.
    #[serde(default)]
    pub spatter_per_100mm: f64,
    /// Relative brightness of a spatter bead.
    #[serde(default = "default_spatter_gain")]
    pub spatter_gain: f64,
    /// Stretches along the bead where it is missing (lack of fusion, a stop
    /// and restart): the plate shows through.
    #[serde(default)]
    pub gaps: Vec<Gap>,
    /// The crown's brightness wanders along the bead by up to ± this
    /// fraction of `contrast` (0.3 = ±30 %); 0 keeps it even.
    #[serde(default)]
    pub brightness_variation: f64,
    /// Typical length of one such change (mm).
    #[serde(default = "default_brightness_period")]
    pub brightness_period_mm: f64,
    /// The crown's peak lies this fraction of the half width off the axis,
    /// to the right of travel when positive (−0.6..0.6); the edges stay.
    #[serde(default)]
    pub crown_offset: f64,
    /// One toe brighter than the other: the base of the cross-section rises
    /// by this fraction from the left toe to the right (−0.6..0.6).
    #[serde(default)]
    pub toe_asymmetry: f64,
}

fn default_brightness_period() -> f64 {
    40.0
}

/// A stretch of bead that is missing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gap {
    /// Where it starts, mm along the bead from its start.
    pub at_mm: f64,
    /// Its length along the bead, mm.
    pub length_mm: f64,
}

fn default_wobble_period() -> f64 {
    4.0
}
fn default_spatter_gain() -> f64 {
    0.25
}

fn default_bead_contrast() -> f64 {
    0.2
}
fn default_softness() -> f64 {
    0.3
}
fn default_ripple_period() -> f64 {
    1.0
}
fn default_ripple_contrast() -> f64 {
    0.04
}

/// Which side of the image the lamp darkens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LampSide {
    /// No lamp in view.
    None,
    /// The left columns (the thesis's set-up, section 4.1.1).
    #[default]
    Left,
    /// The right columns.
    Right,
    /// The top rows.
    Top,
    /// The bottom rows.
    Bottom,
}

/// Lighting: the lamp fixed in the camera frame, and a shadow on the plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lighting {
    /// Side of the image the lamp darkens.
    pub lamp_side: LampSide,
    /// Fraction of the image the lamp covers (0.14 = 14 % of the width).
    pub lamp_fraction: f64,
    /// How much darker the lamp region is (0.5 = half the counts).
    pub lamp_darkness: f64,
    /// A shadow zone on the plate.
    pub shadow: Option<Shadow>,
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting { lamp_side: LampSide::Left, lamp_fraction: 0.14, lamp_darkness: 0.45, shadow: None }
    }
}

/// Light falls off past a line on the plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shadow {
    /// A point on the line where the shadow begins (mm).
    pub from: Mm,
    /// Direction into the shadow, degrees from +x.
    pub direction_deg: f64,
    /// Distance over which the light falls to its lowest (mm).
    pub ramp_mm: f64,
    /// Relative loss of light in the full shadow (0.7 = 70 % darker).
    pub depth: f64,
}

/// The IR camera (defaults: FLIR SC5000, 320 × 256, 14-bit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    /// Columns.
    pub width_px: usize,
    /// Rows.
    pub height_px: usize,
    /// Size of one pixel on the plate (mm).
    pub mm_per_px: f64,
    /// Defocus blur, Gaussian σ (pixels); 0 is sharp.
    pub blur_px: f64,
    /// Temporal noise, σ (counts), new in every frame.
    pub noise_counts: f64,
    /// Fixed-pattern noise, σ (counts), the same in every frame.
    pub fixed_pattern_counts: f64,
    /// Largest count (16383 for 14 bits).
    pub max_count: u16,
    /// Fraction of pixels that read 0 whatever they see (dead pixels).
    pub dead_pixel_fraction: f64,
    /// Fraction of pixels that read `max_count` (hot pixels).
    pub hot_pixel_fraction: f64,
    /// Column banding: an offset per column, σ (counts), the same in every frame.
    pub column_banding_counts: f64,
    /// Vignetting: the light falls by this fraction at the image corners,
    /// quadratically from the centre (0..0.9).
    pub vignetting: f64,
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            width_px: 320,
            height_px: 256,
            mm_per_px: 0.1,
            blur_px: 0.6,
            noise_counts: 40.0,
            fixed_pattern_counts: 15.0,
            max_count: 16383,
            dead_pixel_fraction: 0.0,
            hot_pixel_fraction: 0.0,
            column_banding_counts: 0.0,
            vignetting: 0.0,
        }
    }
}

/// The start pose, with optional jitter drawn from the seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Start {
    /// Image centre x (mm).
    pub x_mm: f64,
    /// Image centre y (mm).
    pub y_mm: f64,
    /// Image rotation (degrees).
    #[serde(default)]
    pub theta_deg: f64,
    /// σ of the start position jitter (mm).
    #[serde(default)]
    pub jitter_mm: f64,
    /// σ of the start angle jitter (degrees).
    #[serde(default)]
    pub jitter_deg: f64,
}

/// The simulated robot's imperfections and limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSim {
    /// σ of the execution error of each move (mm, per axis).
    pub error_mm: f64,
    /// σ of the execution error of each rotation (degrees).
    pub error_deg: f64,
    /// Frames between a move being sent and being carried out.
    pub lag_frames: usize,
    /// The working area is the plate grown by this margin (mm).
    pub margin_mm: f64,
    /// σ of the error of each reported pose (mm, per axis), independent per
    /// frame: the robot's absolute accuracy, and frames matched to poses by
    /// arrival time. The camera is where the robot is; it says it is here
    /// plus this error.
    pub report_error_mm: f64,
}

impl Default for RobotSim {
    fn default() -> Self {
        RobotSim { error_mm: 0.0, error_deg: 0.0, lag_frames: 0, margin_mm: 20.0, report_error_mm: 0.0 }
    }
}

/// A scenario file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}{}: {field}: {message}", line.map(|l| format!(", line {l}")).unwrap_or_default())]
pub struct ScenarioError {
    /// File name or built-in name.
    pub origin: String,
    /// The field, as a TOML path (`beads[1].width_mm`).
    pub field: String,
    /// 1-based line of the field, when known.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl Scenario {
    /// Parses and validates a scenario. `origin` names the file in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let sc: Scenario = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
            ScenarioError { origin: origin.into(), field: "toml".into(), line, message: e.message().trim().into() }
        })?;
        sc.validate().map_err(|(field, message)| ScenarioError {
            origin: origin.into(),
            line: line_of(text, &field),
            field,
            message,
        })?;
        Ok(sc)
    }

    /// Checks every value; the error is (field path, message).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let err = |f: &str, m: String| Err((f.to_string(), m));
        let pos =
            |f: &str, v: f64| if v.is_finite() && v > 0.0 { Ok(()) } else { err(f, format!("must be > 0, got {v}")) };
        let nonneg = |f: &str, v: f64| {
            if v.is_finite() && v >= 0.0 { Ok(()) } else { err(f, format!("must be ≥ 0, got {v}")) }
        };
        // The name becomes a folder name (`target/runs/NAME-seedN`): it must
        // not be a path (issue #10: no scenario may make beadtrack write
        // outside the run directory).
        let n = &self.name;
        if n.is_empty()
            || n.len() > 100
            || n.starts_with('.')
            || n.chars().any(|c| c == '/' || c == '\\' || c.is_control())
        {
            return err(
                "name",
                format!("must be a plain name (no `/`, `\\` or control characters, not starting with `.`), got {n:?}"),
            );
        }
        // Upper bounds keep a hostile file from asking the simulator for
        // memory or time without bound (issue #10).
        let at_most = |f: &str, v: f64, max: f64| {
            if v <= max { Ok(()) } else { err(f, format!("must be at most {max}, got {v}")) }
        };
        let p = &self.plate;
        pos("plate.width_mm", p.width_mm)?;
        pos("plate.height_mm", p.height_mm)?;
        at_most("plate.width_mm", p.width_mm, 10_000.0)?;
        at_most("plate.height_mm", p.height_mm, 10_000.0)?;
        nonneg("plate.level_counts", p.level_counts)?;
        nonneg("plate.off_plate_counts", p.off_plate_counts)?;
        nonneg("plate.variation", p.variation)?;
        pos("plate.variation_scale_mm", p.variation_scale_mm)?;
        let cells = (p.width_mm / p.variation_scale_mm).ceil() * (p.height_mm / p.variation_scale_mm).ceil();
        if cells > 16e6 {
            return err(
                "plate.variation_scale_mm",
                format!(
                    "{} mm makes {cells:.0} surface cells (at most 16 million): use a coarser scale",
                    p.variation_scale_mm
                ),
            );
        }
        at_most("plate.scratches.count", p.scratches.count as f64, 100_000.0)?;
        at_most("plate.specular.count", p.specular.count as f64, 100_000.0)?;
        if p.scratches.count > 0 {
            pos("plate.scratches.width_mm", p.scratches.width_mm)?;
            at_most("plate.scratches.width_mm", p.scratches.width_mm, 100.0)?;
            let [a, b] = p.scratches.length_mm;
            if !(a.is_finite() && b.is_finite() && 0.0 < a && a <= b) {
                return err(
                    "plate.scratches.length_mm",
                    format!("must be [shortest, longest] with 0 < shortest <= longest, got [{a}, {b}]"),
                );
            }
        }
        nonneg("plate.machining.period_mm", p.machining.period_mm)?;
        at_most("plate.clamps (their number)", p.clamps.len() as f64, 64.0)?;
        for (i, c) in p.clamps.iter().enumerate() {
            let f = |k: &str| format!("plate.clamps[{i}].{k}");
            if !(c.center[0].is_finite() && c.center[1].is_finite() && c.angle_deg.is_finite()) {
                return err(&f("center"), "centre and angle must be finite".into());
            }
            pos(&f("size_mm"), c.size_mm[0].min(c.size_mm[1]))?;
            at_most(&f("size_mm"), c.size_mm[0].max(c.size_mm[1]), 10_000.0)?;
            nonneg(&f("level_counts"), c.level_counts)?;
        }
        if p.specular.count > 0 {
            pos("plate.specular.radius_mm", p.specular.radius_mm)?;
        }
        if self.beads.is_empty() {
            return err("beads", "a scenario needs at least one [[beads]]".into());
        }
        at_most("beads (their number)", self.beads.len() as f64, 64.0)?;
        for (i, b) in self.beads.iter().enumerate() {
            let f = |k: &str| format!("beads[{i}].{k}");
            b.path.validate().map_err(|m| (f("path"), m))?;
            pos(&f("width_mm"), b.width_mm)?;
            if let Some(w) = b.end_width_mm {
                pos(&f("end_width_mm"), w)?;
            }
            nonneg(&f("edge_softness_mm"), b.edge_softness_mm)?;
            nonneg(&f("ripple_period_mm"), b.ripple_period_mm)?;
            nonneg(&f("edge_wobble_mm"), b.edge_wobble_mm)?;
            if b.edge_wobble_mm >= 0.5 * b.width_mm.min(b.end_width_mm.unwrap_or(b.width_mm)) {
                return err(
                    &f("edge_wobble_mm"),
                    format!("must be less than half the width, got {}", b.edge_wobble_mm),
                );
            }
            pos(&f("edge_wobble_period_mm"), b.edge_wobble_period_mm)?;
            nonneg(&f("spatter_per_100mm"), b.spatter_per_100mm)?;
            at_most(&f("spatter_per_100mm"), b.spatter_per_100mm, 1000.0)?;
            nonneg(&f("spatter_gain"), b.spatter_gain)?;
            if !(b.brightness_variation.is_finite() && (0.0..=0.9).contains(&b.brightness_variation)) {
                return err(&f("brightness_variation"), format!("must be in 0..0.9, got {}", b.brightness_variation));
            }
            pos(&f("brightness_period_mm"), b.brightness_period_mm)?;
            for (k, v) in [("crown_offset", b.crown_offset), ("toe_asymmetry", b.toe_asymmetry)] {
                if !(v.is_finite() && (-0.6..=0.6).contains(&v)) {
                    return err(&f(k), format!("must be in -0.6..0.6, got {v}"));
                }
            }
            let path = b.path.build();
            at_most(&format!("{} (its length, mm)", f("path")), path.length_mm(), 100_000.0)?;
            at_most(&format!("{} (their number)", f("gaps")), b.gaps.len() as f64, 1000.0)?;
            for (k, g) in b.gaps.iter().enumerate() {
                nonneg(&format!("{}[{k}].at_mm", f("gaps")), g.at_mm)?;
                pos(&format!("{}[{k}].length_mm", f("gaps")), g.length_mm)?;
            }
            let spots = b.spatter_per_100mm * path.length_mm() / 100.0;
            if spots > 100_000.0 {
                return err(
                    &f("spatter_per_100mm"),
                    format!("makes {spots:.0} spatter spots on this bead (at most 100 000)"),
                );
            }
            let n = 64;
            for k in 0..=n {
                let q = path.point_at(path.length_mm() * k as f64 / n as f64);
                let inside = (0.0..=p.width_mm).contains(&q[0]) && (0.0..=p.height_mm).contains(&q[1]);
                if !inside {
                    return err(
                        &f("path"),
                        format!(
                            "bead leaves the {} x {} mm plate at ({:.1}, {:.1}) mm",
                            p.width_mm, p.height_mm, q[0], q[1]
                        ),
                    );
                }
            }
        }
        let l = &self.lighting;
        if !(0.0..=1.0).contains(&l.lamp_fraction) {
            return err("lighting.lamp_fraction", format!("must be in 0..1, got {}", l.lamp_fraction));
        }
        if !(0.0..=1.0).contains(&l.lamp_darkness) {
            return err("lighting.lamp_darkness", format!("must be in 0..1, got {}", l.lamp_darkness));
        }
        if let Some(s) = &l.shadow {
            pos("lighting.shadow.ramp_mm", s.ramp_mm)?;
            if !(0.0..=1.0).contains(&s.depth) {
                return err("lighting.shadow.depth", format!("must be in 0..1, got {}", s.depth));
            }
        }
        let c = &self.camera;
        if c.width_px == 0 || c.width_px > 8192 {
            return err("camera.width_px", format!("must be 1..8192, got {}", c.width_px));
        }
        if c.height_px == 0 || c.height_px > 8192 {
            return err("camera.height_px", format!("must be 1..8192, got {}", c.height_px));
        }
        pos("camera.mm_per_px", c.mm_per_px)?;
        nonneg("camera.blur_px", c.blur_px)?;
        at_most("camera.blur_px", c.blur_px, 50.0)?;
        nonneg("camera.noise_counts", c.noise_counts)?;
        nonneg("camera.fixed_pattern_counts", c.fixed_pattern_counts)?;
        nonneg("camera.column_banding_counts", c.column_banding_counts)?;
        for (k, v, max) in [
            ("camera.dead_pixel_fraction", c.dead_pixel_fraction, 0.1),
            ("camera.hot_pixel_fraction", c.hot_pixel_fraction, 0.1),
            ("camera.vignetting", c.vignetting, 0.9),
        ] {
            nonneg(k, v)?;
            at_most(k, v, max)?;
        }
        let s = &self.start;
        for (k, v) in [("start.x_mm", s.x_mm), ("start.y_mm", s.y_mm), ("start.theta_deg", s.theta_deg)] {
            if !v.is_finite() {
                return err(k, format!("must be finite, got {v}"));
            }
        }
        nonneg("start.jitter_mm", s.jitter_mm)?;
        nonneg("start.jitter_deg", s.jitter_deg)?;
        let r = &self.robot;
        nonneg("robot.error_mm", r.error_mm)?;
        nonneg("robot.error_deg", r.error_deg)?;
        nonneg("robot.margin_mm", r.margin_mm)?;
        nonneg("robot.report_error_mm", r.report_error_mm)?;
        at_most("robot.report_error_mm", r.report_error_mm, 100.0)?;
        Ok(())
    }
}

/// The line of `field` (`beads[1].width_mm`, `camera.mm_per_px`) in a TOML
/// text written in the usual table style, for error messages.
fn line_of(text: &str, field: &str) -> Option<usize> {
    let parts: Vec<&str> = field.split('.').collect();
    let (key, tables) = parts.split_last()?;
    // The table header to find, with the index of an array-of-tables entry.
    let mut header = String::new();
    let mut index = 0usize;
    for t in tables {
        if let Some((name, rest)) = t.split_once('[') {
            header.push_str(if header.is_empty() { "" } else { "." });
            header.push_str(name);
            index = rest.trim_end_matches(']').parse().ok()?;
        } else {
            header.push_str(if header.is_empty() { "" } else { "." });
            header.push_str(t);
        }
    }
    let key = key.split('[').next()?;
    let mut in_table = header.is_empty();
    let mut seen = 0usize;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.starts_with('[') {
            let name = line.trim_matches(|c| c == '[' || c == ']').trim();
            in_table = if name == header {
                let hit = !line.starts_with("[[") || seen == index;
                if line.starts_with("[[") {
                    seen += 1;
                }
                hit
            } else {
                false
            };
            continue;
        }
        if in_table && line.split_once('=').is_some_and(|(k, _)| k.trim() == key) {
            return Some(i + 1);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
description = "test"
[plate]
width_mm = 100.0
height_mm = 50.0
[[beads]]
path = { kind = "line", from = [10.0, 25.0], to = [90.0, 25.0] }
width_mm = 4.0
[[beads]]
path = { kind = "line", from = [10.0, 40.0], to = [90.0, 40.0] }
width_mm = 4.0
[start]
x_mm = 10.0
y_mm = 25.0
"#;

    #[test]
    fn a_minimal_file_takes_defaults() {
        let s = Scenario::from_toml(MINIMAL, "t.toml").unwrap();
        assert_eq!(s.camera, Camera::default());
        assert_eq!(s.beads.len(), 2);
    }

    #[test]
    fn errors_name_the_field_and_the_line() {
        let bad = MINIMAL.replacen("width_mm = 4.0\n[start]", "width_mm = -4.0\n[start]", 1);
        let e = Scenario::from_toml(&bad, "t.toml").unwrap_err();
        assert_eq!(e.field, "beads[1].width_mm");
        assert_eq!(e.line, Some(12), "{e}");
        assert!(e.to_string().contains("t.toml, line 12: beads[1].width_mm: must be > 0"), "{e}");

        let bad = MINIMAL.replace("[start]", "[camera]\nmm_per_px = 0.0\n[start]");
        let e = Scenario::from_toml(&bad, "t.toml").unwrap_err();
        assert_eq!((e.field.as_str(), e.line), ("camera.mm_per_px", Some(14)), "{e}");

        let bad = MINIMAL.replace("[start]", "[camera]\nwidth_px = 0\n[start]");
        assert_eq!(Scenario::from_toml(&bad, "t").unwrap_err().field, "camera.width_px");

        let bad = MINIMAL.replace("to = [90.0, 40.0]", "to = [190.0, 40.0]");
        let e = Scenario::from_toml(&bad, "t").unwrap_err();
        assert!(e.field == "beads[1].path" && e.message.contains("leaves"), "{e}");

        let bad = MINIMAL.replace("width_mm = 100.0", "widht_mm = 100.0");
        let e = Scenario::from_toml(&bad, "t.toml").unwrap_err();
        assert!(e.message.contains("widht_mm") && e.line == Some(5), "{e}");

        let bad = MINIMAL.replace("[start]\nx_mm = 10.0\ny_mm = 25.0\n", "");
        let e = Scenario::from_toml(&bad, "t.toml").unwrap_err();
        assert!(e.message.contains("start"), "{e}");

        let e = Scenario::from_toml("name = \n", "t.toml").unwrap_err();
        assert_eq!(e.line, Some(1), "{e}");
    }

    #[test]
    fn realism_out_of_range_names_the_field() {
        for (from, to, field) in [
            (
                "width_mm = 4.0\n[start]",
                "width_mm = 4.0\nbrightness_variation = 1.5\n[start]",
                "beads[1].brightness_variation",
            ),
            ("width_mm = 4.0\n[start]", "width_mm = 4.0\ncrown_offset = -0.9\n[start]", "beads[1].crown_offset"),
            ("width_mm = 4.0\n[start]", "width_mm = 4.0\ntoe_asymmetry = nan\n[start]", "beads[1].toe_asymmetry"),
            ("y_mm = 25.0", "y_mm = 25.0\n[camera]\ndead_pixel_fraction = 0.5", "camera.dead_pixel_fraction"),
            ("y_mm = 25.0", "y_mm = 25.0\n[camera]\nvignetting = 1.0", "camera.vignetting"),
            ("y_mm = 25.0", "y_mm = 25.0\n[camera]\ncolumn_banding_counts = -1.0", "camera.column_banding_counts"),
            (
                "height_mm = 50.0",
                "height_mm = 50.0\nclamps = [{ center = [5.0, 5.0], size_mm = [0.0, 3.0], level_counts = 100.0 }]",
                "plate.clamps[0].size_mm",
            ),
        ] {
            assert!(MINIMAL.contains(from), "{from}");
            let toml = MINIMAL.replacen(from, to, 1);
            let e = Scenario::from_toml(&toml, "t.toml").unwrap_err();
            assert_eq!(e.field, field, "{to}: {e}");
        }
    }

    #[test]
    fn a_name_that_is_a_path_is_refused() {
        let name_line = MINIMAL.lines().find(|l| l.starts_with("name")).unwrap();
        for bad in ["../../outside", "/etc/cron.d/x", "a\\b", ".hidden", "", "tab\there"] {
            let toml = MINIMAL.replace(name_line, &format!("name = {bad:?}"));
            let e = Scenario::from_toml(&toml, "t.toml").unwrap_err();
            assert_eq!(e.field, "name", "{bad:?}: {e}");
        }
        for good in ["seq1a", "edge-end", "my plate 3", "Naht_7.2"] {
            let toml = MINIMAL.replace(name_line, &format!("name = {good:?}"));
            assert_eq!(Scenario::from_toml(&toml, "t.toml").unwrap().name, good);
        }
    }

    #[test]
    fn sizes_that_would_exhaust_memory_or_time_are_refused() {
        for (from, to, field) in [
            ("width_mm = 100.0", "width_mm = 1e9", "plate.width_mm"),
            ("height_mm = 50.0", "height_mm = 50.0\nvariation_scale_mm = 0.001", "plate.variation_scale_mm"),
            ("height_mm = 50.0", "height_mm = 50.0\nscratches = { count = 1000000000 }", "plate.scratches.count"),
            ("height_mm = 50.0", "height_mm = 50.0\nspecular = { count = 1000000000 }", "plate.specular.count"),
            ("y_mm = 25.0", "y_mm = 25.0\n[camera]\nblur_px = 1e9", "camera.blur_px"),
            (
                "width_mm = 4.0\n[start]",
                "width_mm = 4.0\nspatter_per_100mm = 1e12\n[start]",
                "beads[1].spatter_per_100mm",
            ),
            (
                r#"path = { kind = "line", from = [10.0, 25.0], to = [90.0, 25.0] }"#,
                r#"path = { kind = "arc", center = [50.0, 25.0], radius_mm = 10.0, start_deg = 0.0, end_deg = 1e9 }"#,
                "beads[0].path (its length, mm)",
            ),
        ] {
            assert!(MINIMAL.contains(from), "{from}");
            let toml = MINIMAL.replacen(from, to, 1);
            let e = Scenario::from_toml(&toml, "t.toml").unwrap_err();
            assert_eq!(e.field, field, "{to}: {e}");
        }
    }
}
