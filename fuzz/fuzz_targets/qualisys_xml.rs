//! A Qualisys calibration (`.qca.txt` XML), as Pose2Sim ships them.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = cuetrack::rig::qualisys::parse(text, std::path::Path::new("fuzz.qca.txt"));
    }
});
