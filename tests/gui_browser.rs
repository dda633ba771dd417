//! The GUI in a real browser: `serve` runs a replayed synthetic scene and
//! tests/browser/gui_check.py drives the page in headless Chromium (Selenium with Debian's
//! chromedriver): camera views render, the targets shown equal the tracker's, switching one
//! off reaches the robot link and shows as the "only the ticked targets" mode, a wrong token
//! is refused, the ground truth and live metrics show (serve runs with the scene's truth),
//! the layer toggles work, a camera view opens large, Train retrains the background with
//! its progress shown and every target kept, Revert restores the previous model, and a
//! screenshot is saved
//! (target/gui-browser.png). Needs `chromium`, `chromium-driver` and Python's `selenium`
//! (bash .ci/run installs them): skipped with a reason without them, failed under CI=true.

mod common;

use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use common::{Served, serve_config, skip_or_fail, synth};

const TOKEN: &str = "browser-t0ken";

fn found(path: &str) -> bool {
    Path::new(path).exists()
}

#[test]
fn the_page_works_in_headless_chromium() {
    let chromium = std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    let driver = std::env::var("CHROMEDRIVER").unwrap_or_else(|_| "/usr/bin/chromedriver".into());
    if !found(&chromium) || !found(&driver) {
        skip_or_fail(&format!(
            "no browser: {chromium} or {driver} missing (apt-get install chromium chromium-driver)"
        ));
        return;
    }
    let selenium = Command::new("python3")
        .args(["-c", "import selenium"])
        .status()
        .is_ok_and(|s| s.success());
    if !selenium {
        skip_or_fail("Python's selenium is missing (pip install selenium)");
        return;
    }

    let frames_per_loop = 120;
    let (_dir, scene) = synth("pair-crossing", 7, frames_per_loop);
    // The demo's config: the truth in the GUI, a tracker restarted at each loop, and the
    // robot beside the area where the scene's people leave it clear of its radius.
    let mut config = cuetrack::demo::serve_config(&scene).unwrap();
    let addresses = serve_config(&scene, TOKEN);
    (config.link, config.gui, config.token) = (addresses.link, addresses.gui, addresses.token);
    config.r#loop = true;
    let served = Served::start(config, None, Arc::new(AtomicBool::new(false)));
    let (gui, link) = (served.gui, served.link);
    let screenshot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("gui-browser.png");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/browser/gui_check.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg("--gui")
        .arg(format!("http://{gui}/"))
        .arg("--link")
        .arg(link.to_string())
        .args([
            "--token",
            TOKEN,
            "--chromium",
            &chromium,
            "--driver",
            &driver,
        ])
        .arg("--screenshot")
        .arg(&screenshot)
        .args(["--frames-per-loop", &frames_per_loop.to_string()])
        .output()
        .unwrap();
    let summary = served.finish();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "browser check failed:\n{stdout}\n{stderr}"
    );
    eprintln!("browser check: {stdout}");
    let seen: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(seen["camera_views"], 4);
    assert!(!seen["targets_shown"].as_array().unwrap().is_empty());
    assert_eq!(seen["targets_shown"], seen["targets_tracked"]);
    assert_eq!(seen["training"], "trained from 5 frame sets");
    assert!(seen["truth"]["people"].as_u64() > Some(0), "{seen}");
    for layer in ["mask", "trails", "truth", "occupancy"] {
        assert!(!seen["layers"][layer].is_null(), "layer {layer}: {seen}");
    }
    assert_eq!(seen["selection_modes"].as_array().map(Vec::len), Some(2));
    assert!(!seen["kept_ids"]["before"].as_array().unwrap().is_empty());
    assert!(seen["reverted"].as_str().unwrap().contains("restored"));
    for control in ["reset", "stop", "start", "train", "revert"] {
        assert!(
            seen["confirmed"][control].is_string(),
            "{control} not confirmed: {seen}"
        );
    }
    assert_eq!(seen["fps_when_stopped"], "-");
    let png = image::open(&screenshot).unwrap();
    assert!(
        png.width() >= 1000,
        "screenshot {}x{}",
        png.width(),
        png.height()
    );
    assert!(summary.frame_sets > 10);
}
