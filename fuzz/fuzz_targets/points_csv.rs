//! The world points CSV of `cuetrack rig project`.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = cuetrack::rig::points::parse_points(text, std::path::Path::new("fuzz.csv"));
    }
});
