//! What a tracker decides for one frame ([`Decision`]), shared by the
//! thesis tracker (sections 4.2.3 and 4.2.4) and beadtrack's own.
//!
//! A decision is refilled in place every frame ([`Decision::reset`] keeps
//! its memory), so that a frame loop allocates nothing once warm (issue #9):
//! the action is an enum, and the rejection texts share one buffer
//! ([`Notes`]). In the run log both read as before: `"action": "move"`,
//! `"rejected": ["…", …]`.

use std::fmt;

use beadtrack_core::{Move, Point2};
use serde::{Deserialize, Serialize};

use crate::thesis::StopReason;

/// What to do with the robot this frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// Send the command.
    #[default]
    Move,
    /// Send nothing this frame: the thesis tracker saw no bead and retries,
    /// the beadtrack tracker waits for a lagging robot.
    Hold,
    /// A lost-bead search move (beadtrack tracker), sent like a move.
    Search,
    /// Tracking ends; see [`Decision::stop`].
    Stop,
}

impl Action {
    /// The name in the run log.
    pub fn as_str(self) -> &'static str {
        match self {
            Action::Move => "move",
            Action::Hold => "hold",
            Action::Search => "search",
            Action::Stop => "stop",
        }
    }

    /// Whether the command goes to the robot.
    pub fn sends(self) -> bool {
        matches!(self, Action::Move | Action::Search)
    }
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A list of short texts in one buffer: [`Notes::clear`] keeps the memory,
/// so a list refilled every frame stops allocating once it has held the
/// longest frame's texts. Serialised as a list of strings.
#[derive(Clone, Default, PartialEq, Eq)]
pub struct Notes {
    text: String,
    /// The end of each note in `text`.
    ends: Vec<usize>,
}

impl Notes {
    /// Adds a note.
    pub fn push(&mut self, note: &str) {
        self.text.push_str(note);
        self.ends.push(self.text.len());
    }

    /// Adds a formatted note: `notes.push_fmt(format_args!("{n} samples"))`.
    pub fn push_fmt(&mut self, args: fmt::Arguments<'_>) {
        // Writing to a String cannot fail.
        let _ = fmt::Write::write_fmt(&mut self.text, args);
        self.ends.push(self.text.len());
    }

    /// Removes every note, keeping the memory.
    pub fn clear(&mut self) {
        self.text.clear();
        self.ends.clear();
    }

    /// Number of notes.
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    /// True with no notes.
    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    /// The notes, in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = &str> + '_ {
        self.ends.iter().enumerate().map(|(i, &end)| {
            let start = if i == 0 { 0 } else { self.ends[i - 1] };
            &self.text[start..end]
        })
    }

    /// The notes joined by `sep`.
    pub fn join(&self, sep: &str) -> String {
        self.iter().collect::<Vec<_>>().join(sep)
    }
}

impl<'a> IntoIterator for &'a Notes {
    type Item = &'a str;
    type IntoIter = Box<dyn Iterator<Item = &'a str> + 'a>;
    fn into_iter(self) -> Self::IntoIter {
        Box::new(self.iter())
    }
}

impl<S: AsRef<str>> FromIterator<S> for Notes {
    fn from_iter<I: IntoIterator<Item = S>>(iter: I) -> Notes {
        let mut notes = Notes::default();
        for s in iter {
            notes.push(s.as_ref());
        }
        notes
    }
}

impl fmt::Debug for Notes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl Serialize for Notes {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

impl<'de> Deserialize<'de> for Notes {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Notes, D::Error> {
        Ok(Vec::<String>::deserialize(d)?.into_iter().collect())
    }
}

/// What the tracker decided for one frame, with everything that led to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// What to do with the robot.
    pub action: Action,
    /// The move to send (zero for hold and stop).
    pub command: Move,
    /// Why tracking stops, for [`Action::Stop`].
    pub stop: Option<StopReason>,
    /// The rectangle after ordering and any swap, in full-frame pixels.
    pub rect_px: Option<[Point2; 4]>,
    /// The target (middle of side 1-2), full-frame pixels.
    pub target_px: Option<Point2>,
    /// Target minus image centre (px).
    pub offset_px: Option<Point2>,
    /// The move's length (mm).
    pub increment_mm: f64,
    /// The first-image rule chose side 1-2.
    pub first_image: bool,
    /// The red zone in this frame (full-frame pixels), empty on the first frame.
    pub red_zone_px: Vec<Point2>,
    /// The target pointed into the red zone and the sides were swapped.
    pub swapped: bool,
    /// Length travelled after this move (mm).
    pub travelled_mm: f64,
    /// Centreline samples used (full-frame pixels); `beadtrack` tracker only.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub centerline_px: Vec<Point2>,
    /// Samples or detections rejected, each with its reason.
    #[serde(default, skip_serializing_if = "Notes::is_empty")]
    pub rejected: Notes,
    /// Confidence in this frame's estimate, 0..1; `beadtrack` tracker only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    /// Where the bead ends (workobject mm), once seen.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_estimate_mm: Option<[f64; 2]>,
    /// The filtered bead state after this frame; `beadtrack` tracker only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state: Option<crate::bead::TrackState>,
}

impl Default for Decision {
    fn default() -> Decision {
        Decision::with_action(Action::Move)
    }
}

impl Decision {
    /// An empty decision with an action.
    pub fn with_action(action: Action) -> Decision {
        Decision {
            action,
            command: Move::default(),
            stop: None,
            rect_px: None,
            target_px: None,
            offset_px: None,
            increment_mm: 0.0,
            first_image: false,
            red_zone_px: Vec::new(),
            swapped: false,
            travelled_mm: 0.0,
            centerline_px: Vec::new(),
            rejected: Notes::default(),
            confidence: None,
            end_estimate_mm: None,
            state: None,
        }
    }

    /// Makes this [`Decision::with_action`] again, keeping the memory of
    /// its lists.
    pub fn reset(&mut self, action: Action) {
        let mut red_zone_px = std::mem::take(&mut self.red_zone_px);
        let mut centerline_px = std::mem::take(&mut self.centerline_px);
        let mut rejected = std::mem::take(&mut self.rejected);
        red_zone_px.clear();
        centerline_px.clear();
        rejected.clear();
        *self = Decision { red_zone_px, centerline_px, rejected, ..Decision::with_action(action) };
    }

    /// True when tracking ends here.
    pub fn is_stop(&self) -> bool {
        self.stop.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notes_keep_their_texts_and_read_as_a_list_of_strings() {
        let mut n = Notes::default();
        assert!(n.is_empty());
        n.push("bead recovered");
        n.push_fmt(format_args!("{} single steps", 3));
        n.push("");
        assert_eq!(n.iter().collect::<Vec<_>>(), ["bead recovered", "3 single steps", ""]);
        assert_eq!(n.len(), 3);
        assert_eq!(n.join("; "), "bead recovered; 3 single steps; ");
        let json = serde_json::to_string(&n).unwrap();
        assert_eq!(json, r#"["bead recovered","3 single steps",""]"#);
        let back: Notes = serde_json::from_str(&json).unwrap();
        assert_eq!(back, n);
        assert_eq!(format!("{n:?}"), r#"["bead recovered", "3 single steps", ""]"#);
        // Two lists are equal only with the same texts in the same places.
        let split: Notes = ["bead", " recovered3 single steps", ""].into_iter().collect();
        assert_ne!(split, n);
        n.clear();
        assert!(n.is_empty() && n.iter().next().is_none());
    }

    #[test]
    fn a_decision_reads_as_before_and_a_reset_keeps_its_memory() {
        let mut d = Decision::with_action(Action::Search);
        d.rejected.push("no bead");
        d.centerline_px.extend([Point2::new(1.0, 2.0); 8]);
        let json = serde_json::to_value(&d).unwrap();
        assert_eq!(json["action"], "search");
        assert_eq!(json["rejected"], serde_json::json!(["no bead"]));
        let back: Decision = serde_json::from_value(json).unwrap();
        assert_eq!(back, d);
        let cap = d.centerline_px.capacity();
        d.reset(Action::Hold);
        assert_eq!(d, Decision::with_action(Action::Hold));
        assert_eq!(d.centerline_px.capacity(), cap);
        // A log line without the optional lists still reads.
        let old = r#"{"action":"stop","command":{"dx_mm":0.0,"dy_mm":0.0,"dtheta_deg":0.0},"stop":{"kind":"no_bead"},
            "rect_px":null,"target_px":null,"offset_px":null,"increment_mm":0.0,"first_image":false,
            "red_zone_px":[],"swapped":false,"travelled_mm":0.0}"#;
        match serde_json::from_str::<Decision>(old) {
            Ok(d) => assert_eq!(d.action, Action::Stop),
            Err(e) => panic!("{e}"),
        }
        assert!(serde_json::from_str::<Action>(r#""jump""#).is_err());
    }
}
