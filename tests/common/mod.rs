//! Helpers shared by the integration tests: finding `../shared/data`, and skipping
//! visibly (or failing, under `CI=true`) when something a test needs is missing.

#![allow(dead_code)] // each test binary uses its own subset

use std::io::Write;
use std::path::{Path, PathBuf};

pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// Under `CI=true` a missing prerequisite is a failure; elsewhere the test skips and says
/// why. The message goes straight to stderr, past the test harness's output capture, so it
/// shows in a plain `cargo test` run.
pub fn skip_or_fail(reason: &str) {
    if in_ci() {
        panic!("{reason}, and CI=true requires it");
    }
    let _ = writeln!(std::io::stderr(), "SKIPPED: {reason}");
}

/// `../shared/data/<sub>` beside the repository, if it is there.
pub fn shared_data(sub: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(sub);
    if path.exists() {
        return Some(path);
    }
    skip_or_fail(&format!(
        "{} not found (a fresh clone without ../shared/data)",
        path.display()
    ));
    None
}
