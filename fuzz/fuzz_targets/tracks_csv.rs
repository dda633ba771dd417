//! A tracks or ground-truth CSV (`frame,id,x,y,z`): one parser reads both.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = cuetrack::eval::TrackTable::from_reader(data, std::path::Path::new("fuzz.csv"));
});
