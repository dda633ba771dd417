//! A raw HTTP request to the GUI: parsed as hyper parses it (httparse), then the `Host`
//! check, the token check and the routes. Controls act on a GUI with no tracker behind it.
#![no_main]
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

const TOKEN: &str = "fuzz-token";

fn routes() -> &'static cuetrack::gui::Routes {
    static ROUTES: OnceLock<cuetrack::gui::Routes> = OnceLock::new();
    ROUTES.get_or_init(|| cuetrack::gui::Routes::new(TOKEN, 4).expect("a loopback port"))
}

fuzz_target!(|data: &[u8]| {
    let mut headers = [httparse::EMPTY_HEADER; 32];
    let mut parsed = httparse::Request::new(&mut headers);
    let Ok(httparse::Status::Complete(head)) = parsed.parse(data) else {
        return;
    };
    let header = |name: &str| {
        parsed
            .headers
            .iter()
            .find(|h| h.name.eq_ignore_ascii_case(name))
            .and_then(|h| std::str::from_utf8(h.value).ok())
    };
    let target = parsed.path.unwrap_or("/");
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let request = cuetrack::gui::Request {
        method: parsed.method.unwrap_or("GET").to_string(),
        path: path.to_string(),
        query: query.to_string(),
        token: header("X-Cuetrack-Token").map(str::to_owned),
        body: String::from_utf8_lossy(&data[head..]).into_owned(),
    };
    let reply = routes().answer(header("Host"), &request);
    assert!((200..600).contains(&reply.status), "{}", reply.status);
});
