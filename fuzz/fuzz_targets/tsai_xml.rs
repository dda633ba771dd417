//! A Tsai calibration file (PETS 2009, EPFL), with and without a frame size to scale to.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let path = std::path::Path::new("fuzz.xml");
        let _ = cuetrack::rig::tsai::parse(text, path, None);
        let _ = cuetrack::rig::tsai::parse(text, path, Some((640, 480)));
    }
});
