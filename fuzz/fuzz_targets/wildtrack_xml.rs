//! A WILDTRACK calibration file (OpenCV storage XML): every node the importer reads.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let path = std::path::Path::new("fuzz.xml");
        for (node, count) in [
            ("camera_matrix", 9),
            ("distortion_coefficients", 5),
            ("rvec", 3),
            ("tvec", 3),
        ] {
            let _ = cuetrack::rig::wildtrack::parse_numbers(text, path, node, count);
        }
    }
});
