//! What every configuration of the library reports when a value cannot be used.

/// A parameter that cannot be used: its field, dotted as in the TOML file
/// (`cue.flow.tolerance_px`), and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} {why}")]
pub struct InvalidParameter {
    pub field: String,
    pub why: String,
}

impl InvalidParameter {
    pub fn new(field: impl Into<String>, why: impl Into<String>) -> InvalidParameter {
        InvalidParameter {
            field: field.into(),
            why: why.into(),
        }
    }
}
