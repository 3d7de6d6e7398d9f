//! The thesis's offset measurement (section 3.2): on each recorded frame a
//! person marks the bead's axis with two points, and the offset is the
//! perpendicular distance from the image centre to the line through them,
//! converted to mm with the calibration. Annotations are read from CSV
//! (`frame,x1_px,y1_px,x2_px,y2_px`), pixel centres from 0 unless the caller
//! says they come from MATLAB's figure (from 1).

use beadtrack_core::Point2;

use crate::calibration::Calibration;

/// Two points on the bead's axis in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Annotation {
    /// The frame number.
    pub frame: u64,
    /// First point (px).
    pub p1: Point2,
    /// Second point (px).
    pub p2: Point2,
}

/// An annotation file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct AnnotationError {
    /// Line number, from 1.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// The header every annotation file starts with.
pub const ANNOTATION_HEADER: &str = "frame,x1_px,y1_px,x2_px,y2_px";

/// Parses an annotation CSV. `one_based` subtracts 1 from every coordinate
/// (points read off a MATLAB figure).
pub fn parse_annotations(text: &str, one_based: bool) -> Result<Vec<Annotation>, AnnotationError> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let header: String = lines
        .next()
        .map(|(_, l)| l.chars().filter(|c| !c.is_whitespace()).collect())
        .ok_or_else(|| AnnotationError { line: 1, message: "the file is empty".into() })?;
    if header.trim_start_matches('\u{feff}') != ANNOTATION_HEADER {
        return Err(AnnotationError {
            line: 1,
            message: format!("the header must be `{ANNOTATION_HEADER}`, got `{header}`"),
        });
    }
    let shift = if one_based { 1.0 } else { 0.0 };
    let mut out = Vec::new();
    for (i, l) in lines {
        let line = i + 1;
        let err = |message: String| AnnotationError { line, message };
        let cells: Vec<&str> = l.split(',').map(str::trim).collect();
        if cells.len() != 5 {
            return Err(err(format!("{} fields; expected 5", cells.len())));
        }
        let frame: u64 = cells[0].parse().map_err(|_| err(format!("frame `{}` is not a number ≥ 0", cells[0])))?;
        let mut v = [0.0f64; 4];
        for (k, c) in cells[1..].iter().enumerate() {
            v[k] = c.parse().map_err(|_| err(format!("`{c}` is not a number")))?;
            if !v[k].is_finite() {
                return Err(err(format!("`{c}` is not a finite number")));
            }
        }
        let (p1, p2) = (Point2::new(v[0] - shift, v[1] - shift), Point2::new(v[2] - shift, v[3] - shift));
        if p1.distance(p2) < 1e-9 {
            return Err(err("the two points are the same: they mark no axis".into()));
        }
        out.push(Annotation { frame, p1, p2 });
    }
    if out.is_empty() {
        return Err(AnnotationError { line: 2, message: "no annotations after the header".into() });
    }
    Ok(out)
}

/// Perpendicular distance (px) from `centre` to the line through `p1`, `p2`.
pub fn offset_px(centre: Point2, p1: Point2, p2: Point2) -> f64 {
    let d = p2.sub(p1);
    d.cross(centre.sub(p1)).abs() / d.norm()
}

/// Offset (mm) of each annotated frame of `width × height` pixels: the
/// distance from the image centre to the marked axis.
pub fn offsets_mm(annotations: &[Annotation], width: usize, height: usize, calib: &Calibration) -> Vec<(u64, f64)> {
    let centre = Point2::new((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    annotations.iter().map(|a| (a.frame, offset_px(centre, a.p1, a.p2) * calib.mm_per_px)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_offset_is_the_perpendicular_distance_in_mm() {
        // Image 320 x 256: centre (159.5, 127.5). The axis y = x is |159.5 - 127.5| / sqrt(2) px away.
        let a = parse_annotations("frame,x1_px,y1_px,x2_px,y2_px\n0,0,0,10,10\n1,159.5,0,159.5,255\n", false).unwrap();
        let o = offsets_mm(&a, 320, 256, &Calibration::with_scale(0.1));
        assert!((o[0].1 - 32.0 / 2f64.sqrt() * 0.1).abs() < 1e-12, "{o:?}");
        assert_eq!(o[1], (1, 0.0));
        // The same points read off a MATLAB figure (from 1) are 1 px further right and down.
        let m = parse_annotations("frame,x1_px,y1_px,x2_px,y2_px\n7,161.5,1,161.5,256\n", true).unwrap();
        assert!((offsets_mm(&m, 320, 256, &Calibration::with_scale(0.1))[0].1 - 0.1).abs() < 1e-12);
    }

    #[test]
    fn bad_annotation_files_name_the_line() {
        let bad = [
            ("", "empty"),
            ("frame,x,y\n", "header"),
            ("frame,x1_px,y1_px,x2_px,y2_px\n", "no annotations"),
            ("frame,x1_px,y1_px,x2_px,y2_px\n0,1,2,3\n", "line 2: 4 fields"),
            ("frame,x1_px,y1_px,x2_px,y2_px\n0,1,2,3,4\n-1,1,2,3,4\n", "line 3: frame"),
            ("frame,x1_px,y1_px,x2_px,y2_px\n0,1,NaN,3,4\n", "finite"),
            ("frame,x1_px,y1_px,x2_px,y2_px\n0,5,5,5,5\n", "the same"),
        ];
        for (text, want) in bad {
            let e = parse_annotations(text, false).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
    }
}
