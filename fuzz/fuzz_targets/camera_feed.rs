//! One camera node's feed as the tracker receives it: decoded and checked, or refused.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(feed) = cuetrack::node::CameraFeed::decode(data) {
        // A feed that decodes checks against a camera without panicking, and comes back
        // as it went.
        let _ = feed.check_camera(feed.width_px, feed.height_px);
        assert_eq!(cuetrack::node::CameraFeed::decode(&feed.encode()).ok(), Some(feed));
    }
});
