//! A scenario file (`fixtures/scenario-example.toml`): parsed and validated, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = cuetrack::synth::Scenario::parse(text, std::path::Path::new("fuzz.toml"));
    }
});
