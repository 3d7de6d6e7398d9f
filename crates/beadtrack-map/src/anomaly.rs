//! The geometry screen (issue #12): stretches of the bead where its width
//! leaves a tolerance band, where it is missing (a gap), or where its
//! contrast drops, each a position in mm with a reason. It reads the
//! geometry only; it is not a defect classifier: a flag says where an
//! inspector should look, not what is there. Beyond the thesis, which
//! stops at the recorded frames (chapter 1).

use serde::{Deserialize, Serialize};

use crate::{BeadGeometry, Station};

/// What to flag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScreenConfig {
    /// The bead's nominal width, mm; `None`: the median measured.
    pub width_mm: Option<f64>,
    /// The width band is nominal ± this, mm; `None`: 25 % of nominal.
    pub width_tolerance_mm: Option<f64>,
    /// The shortest stretch without bead flagged as a gap, mm.
    pub min_gap_mm: f64,
    /// The shortest stretch of width or contrast outside its band that is flagged, mm.
    pub min_length_mm: f64,
    /// Contrast below this fraction of the bead's median is a drop.
    pub contrast_fraction: f64,
}

impl Default for ScreenConfig {
    fn default() -> Self {
        ScreenConfig {
            width_mm: None,
            width_tolerance_mm: None,
            min_gap_mm: 2.0,
            min_length_mm: 2.0,
            contrast_fraction: 0.5,
        }
    }
}

/// What a flag is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlagKind {
    /// No bead where the map shows the plate.
    Gap,
    /// The width outside its band.
    Width,
    /// The bead's contrast against the plate drops.
    Contrast,
    /// No frame shows this stretch: nothing can be said of it.
    Uncovered,
}

/// One flagged stretch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Flag {
    /// What.
    pub kind: FlagKind,
    /// Where it starts and ends, mm along the profile's guide.
    pub from_s_mm: f64,
    /// See `from_s_mm`.
    pub to_s_mm: f64,
    /// Its length, mm (one station step more than `to − from`: each station stands for a step).
    pub length_mm: f64,
    /// Where it starts and ends on the plate, mm.
    pub from_mm: [f64; 2],
    /// See `from_mm`.
    pub to_mm: [f64; 2],
    /// Why, in words, with the values.
    pub reason: String,
    /// The frames that show it (indices into the frames mapped).
    pub frames: Vec<usize>,
}

/// The band the screen used.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bands {
    /// Nominal width, mm.
    pub width_mm: f64,
    /// Its tolerance, mm.
    pub width_tolerance_mm: f64,
    /// The bead's median contrast, counts.
    pub contrast_median: f64,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Screens `geometry`; `None` bands when no bead was found at all.
pub fn screen(geometry: &BeadGeometry, cfg: &ScreenConfig) -> (Vec<Flag>, Option<Bands>) {
    let st = &geometry.stations;
    let step = if st.len() >= 2 { (st[1].s_mm - st[0].s_mm).abs() } else { 1.0 };
    let (Some(first), Some(last)) =
        (st.iter().position(|s| s.centre_mm.is_some()), st.iter().rposition(|s| s.centre_mm.is_some()))
    else {
        return (Vec::new(), None);
    };
    let Some(nominal) = cfg.width_mm.or_else(|| median(st.iter().filter_map(|s| s.width_mm).collect())) else {
        return (Vec::new(), None);
    };
    let tol = cfg.width_tolerance_mm.unwrap_or(0.25 * nominal);
    let contrast_median = median(st.iter().filter_map(|s| s.contrast).collect()).unwrap_or(0.0);
    let bands = Bands { width_mm: nominal, width_tolerance_mm: tol, contrast_median };
    let mut flags = Vec::new();
    // The bead runs from its first station found to its last: beyond, it has ended.
    let inner = &st[first..=last];
    let mut runs = |kind: FlagKind, hit: &dyn Fn(&Station) -> bool, min_mm: f64, why: &dyn Fn(&[Station]) -> String| {
        let mut k = 0;
        while k < inner.len() {
            if !hit(&inner[k]) {
                k += 1;
                continue;
            }
            let start = k;
            while k < inner.len() && hit(&inner[k]) {
                k += 1;
            }
            let run = &inner[start..k];
            let length = run[run.len() - 1].s_mm - run[0].s_mm + step;
            if length >= min_mm - 1e-9 {
                flags.push(Flag {
                    kind,
                    from_s_mm: run[0].s_mm,
                    to_s_mm: run[run.len() - 1].s_mm,
                    length_mm: length,
                    from_mm: run[0].centre_mm.unwrap_or(run[0].guide_mm),
                    to_mm: run[run.len() - 1].centre_mm.unwrap_or(run[run.len() - 1].guide_mm),
                    reason: why(run),
                    frames: Vec::new(),
                });
            }
        }
    };
    runs(FlagKind::Uncovered, &|s| !s.covered, step, &|r| {
        format!("no frame shows {:.1} mm of the bead's course", r.len() as f64 * step)
    });
    runs(FlagKind::Gap, &|s| s.covered && s.centre_mm.is_none(), cfg.min_gap_mm, &|r| {
        format!("no bead for {:.1} mm where the map shows the plate", r.len() as f64 * step)
    });
    let out_of_band = |s: &Station| s.width_mm.is_some_and(|w| (w - nominal).abs() > tol);
    runs(FlagKind::Width, &out_of_band, cfg.min_length_mm, &|r| {
        let ws: Vec<f64> = r.iter().filter_map(|s| s.width_mm).collect();
        let (lo, hi) = ws.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &w| (a.min(w), b.max(w)));
        let (word, v) = if hi > nominal + tol { ("wide", hi) } else { ("narrow", lo) };
        format!("{word}: width {v:.2} mm, outside {nominal:.2} ± {tol:.2} mm")
    });
    let frac = cfg.contrast_fraction;
    let low = |s: &Station| s.contrast.is_some_and(|c| c < frac * contrast_median);
    runs(FlagKind::Contrast, &low, cfg.min_length_mm, &|r| {
        let least = r.iter().filter_map(|s| s.contrast).fold(f64::INFINITY, f64::min);
        format!(
            "contrast down to {:.0} % of the bead's median ({least:.0} of {contrast_median:.0} counts)",
            100.0 * least / contrast_median.max(1e-9)
        )
    });
    flags.sort_by(|a, b| a.from_s_mm.total_cmp(&b.from_s_mm));
    (flags, Some(bands))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic, clippy::needless_range_loop)]
    use super::*;

    fn station(s: f64, width: Option<f64>, contrast: f64, covered: bool) -> Station {
        Station {
            s_mm: s,
            guide_mm: [s, 0.0],
            centre_mm: width.map(|_| [s, 0.1]),
            width_mm: width,
            contrast: width.map(|_| contrast),
            deviation_mm: width.map(|_| 0.0),
            covered,
        }
    }

    #[test]
    fn gaps_widths_contrast_and_holes_are_flagged_where_they_are() {
        let mut st: Vec<Station> =
            (0..100).map(|k| station(k as f64, Some(3.0 + 0.05 * ((k % 3) as f64)), 500.0, true)).collect();
        for k in 20..24 {
            st[k] = station(k as f64, None, 0.0, true); // a 4 mm gap
        }
        st[30] = station(30.0, None, 0.0, true); // one station: below the 2 mm gap
        for k in 40..45 {
            st[k].width_mm = Some(4.5); // 5 mm too wide
        }
        st[50].width_mm = Some(5.0); // one station: spatter, not flagged
        for k in 60..64 {
            st[k].contrast = Some(150.0);
        }
        for k in 70..73 {
            st[k] = station(k as f64, None, 0.0, false); // no frame
        }
        for k in 95..100 {
            st[k] = station(k as f64, None, 0.0, true); // past the end: not a gap
        }
        let g = BeadGeometry { stations: st, reference: None, start_mm: None, end_mm: None };
        let (flags, bands) = screen(&g, &ScreenConfig::default());
        let bands = bands.unwrap();
        assert!((bands.width_mm - 3.05).abs() < 0.06, "{bands:?}");
        let got: Vec<(FlagKind, f64, f64)> = flags.iter().map(|f| (f.kind, f.from_s_mm, f.length_mm)).collect();
        assert_eq!(
            got,
            vec![
                (FlagKind::Gap, 20.0, 4.0),
                (FlagKind::Width, 40.0, 5.0),
                (FlagKind::Contrast, 60.0, 4.0),
                (FlagKind::Uncovered, 70.0, 3.0),
            ],
            "{flags:#?}"
        );
        assert!(flags[1].reason.contains("wide: width 4.50"), "{}", flags[1].reason);
        assert!(flags[2].reason.contains("30 %"), "{}", flags[2].reason);
        // A band given: 3.0 ± 0.04 flags the 3.05 and 3.10 stations... in runs of one: none of 2 mm.
        let strict = ScreenConfig { width_mm: Some(3.0), width_tolerance_mm: Some(0.08), ..Default::default() };
        let (f2, _) = screen(&g, &strict);
        assert!(f2.iter().filter(|f| f.kind == FlagKind::Width).all(|f| f.from_s_mm == 40.0), "{f2:#?}");
        // Nothing found, nothing flagged.
        let empty = BeadGeometry {
            stations: vec![station(0.0, None, 0.0, true)],
            reference: None,
            start_mm: None,
            end_mm: None,
        };
        assert_eq!(screen(&empty, &ScreenConfig::default()), (Vec::new(), None));
    }
}
