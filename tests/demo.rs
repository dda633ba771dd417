//! `cuetrack demo`: headless, it renders its scene once into the cache, runs the whole
//! system through it and prints the metrics; a second run reuses the cached scene;
//! interactive, it prints the GUI's and the link's addresses, serves both, and stops
//! cleanly on SIGTERM.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::Duration;

fn demo(cache: &std::path::Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cuetrack"))
        .arg("demo")
        .arg("--cache")
        .arg(cache)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn headless_demo_prints_metrics_and_reuses_its_scene() {
    let cache = tempfile::tempdir().unwrap();
    let args = [
        "--headless",
        "--json",
        "--scenario",
        "pair-crossing",
        "--seed",
        "7",
        "--frames",
        "40",
    ];
    let first = demo(cache.path(), &args);
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{stderr}");
    assert!(stderr.contains("rendered now"), "{stderr}");
    let metrics: serde_json::Value =
        serde_json::from_slice(&first.stdout).expect("one JSON object");
    assert_eq!(metrics["frame_sets"], 40);
    let mota = metrics["mota"].as_f64().unwrap();
    let idf1 = metrics["idf1"].as_f64().unwrap();
    assert!(mota > 0.8 && idf1 > 0.8, "{metrics}");
    let scenes: Vec<_> = std::fs::read_dir(cache.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(scenes.len(), 1, "{scenes:?}");
    let name = scenes[0].file_name().unwrap().to_string_lossy().to_string();
    assert!(name.starts_with("pair-crossing-seed7-40f-"), "{name}");
    assert!(scenes[0].join("complete").exists());

    let second = demo(cache.path(), &args);
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(second.status.success(), "{stderr}");
    assert!(stderr.contains("cached"), "{stderr}");
    let again: serde_json::Value = serde_json::from_slice(&second.stdout).unwrap();
    assert_eq!(
        again["mota"], metrics["mota"],
        "same scene, same seed: same metrics"
    );
    assert_eq!(again["idf1"], metrics["idf1"]);
    // No leftovers beside the scene.
    let entries: Vec<_> = std::fs::read_dir(cache.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(entries.len(), 1, "{entries:?}");
}

#[test]
fn interactive_demo_serves_the_gui_and_the_link() {
    let cache = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_cuetrack"))
        .arg("demo")
        .arg("--cache")
        .arg(cache.path())
        .args(["--scenario", "single", "--frames", "10"])
        .args(["--gui", "127.0.0.1:0", "--link", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = |prefix: &str| {
        let mut l = String::new();
        stdout.read_line(&mut l).unwrap();
        l.trim()
            .strip_prefix(prefix)
            .unwrap_or_else(|| panic!("expected {prefix:?}, got {l:?}"))
            .to_string()
    };
    let gui = line("GUI: http://");
    let link = line("robot link: ");
    let _token = line("control token: ");
    let host = gui.split('/').next().unwrap().to_string();
    let mut http = TcpStream::connect(&host).unwrap();
    http.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    http.write_all(
        format!("GET / HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .unwrap();
    let mut page = String::new();
    http.read_to_string(&mut page).unwrap();
    assert!(page.starts_with("HTTP/1.1 200"), "{page}");
    assert!(page.contains("cuetrack"));
    let stream = TcpStream::connect(&link).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut first = String::new();
    BufReader::new(stream).read_line(&mut first).unwrap();
    assert!(first.contains("safety_event"), "{first}");
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    assert!(child.wait().unwrap().success(), "clean exit on SIGTERM");
}
