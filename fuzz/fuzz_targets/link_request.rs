//! One robot link request line, and the reply written for it.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let reply = match cuetrack::link::protocol::parse_request(text) {
            Ok(request) => cuetrack::link::protocol::Reply::Error {
                seq: request.seq(),
                message: format!("{request:?}"),
            },
            Err(message) => cuetrack::link::protocol::Reply::Error { seq: None, message },
        };
        let line = reply.to_line();
        assert!(
            line.ends_with('\n') && line.matches('\n').count() == 1,
            "{line:?}"
        );
    }
});
