//! The built-in scenarios (`scenarios/*.toml` in the repository), mirroring
//! the thesis's plates (Appendix A, chapter 5) and a few harder ones.

use crate::scenario::{Scenario, ScenarioError};

/// Name and TOML text of every built-in scenario, in listing order.
pub const BUILT_IN: &[(&str, &str)] = &[
    ("seq1a", include_str!("../../../scenarios/seq1a.toml")),
    ("seq1b", include_str!("../../../scenarios/seq1b.toml")),
    ("seq1c", include_str!("../../../scenarios/seq1c.toml")),
    ("seq2a", include_str!("../../../scenarios/seq2a.toml")),
    ("seq2b", include_str!("../../../scenarios/seq2b.toml")),
    ("seq2c", include_str!("../../../scenarios/seq2c.toml")),
    ("seq3", include_str!("../../../scenarios/seq3.toml")),
    ("seq4", include_str!("../../../scenarios/seq4.toml")),
    ("edge-end", include_str!("../../../scenarios/edge-end.toml")),
    ("shadow", include_str!("../../../scenarios/shadow.toml")),
    ("tight-arc", include_str!("../../../scenarios/tight-arc.toml")),
    ("low-contrast", include_str!("../../../scenarios/low-contrast.toml")),
    ("vga-640", include_str!("../../../scenarios/vga-640.toml")),
    ("tapered", include_str!("../../../scenarios/tapered.toml")),
];

/// A built-in scenario by name.
pub fn get(name: &str) -> Result<Scenario, ScenarioError> {
    match BUILT_IN.iter().find(|(n, _)| *n == name) {
        Some((n, text)) => Scenario::from_toml(text, &format!("built-in scenario {n}")),
        None => Err(ScenarioError {
            origin: "scenario".into(),
            field: "name".into(),
            line: None,
            message: format!(
                "no built-in scenario {name:?}; there are {}",
                BUILT_IN.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
            ),
        }),
    }
}

/// Every built-in scenario, parsed.
pub fn all() -> Result<Vec<Scenario>, ScenarioError> {
    BUILT_IN.iter().map(|(n, _)| get(n)).collect()
}
