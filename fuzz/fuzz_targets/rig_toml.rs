//! A rig file (`calibration/*.toml`): parsed and validated, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = cuetrack::rig::parse_rig(text, std::path::Path::new("fuzz.toml"));
    }
});
