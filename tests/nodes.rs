//! Camera nodes: the tracker split into per-camera fronts (`Tracker::front`, as
//! `cuetrack node` runs it) and a tracker stepping on their feeds gives the tracks of one
//! tracker on the images, bit for bit; and the same through processes over Zenoh on
//! loopback: two `cuetrack node`s and `cuetrack serve --nodes` write the tracks file
//! `cuetrack run` writes.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;

use common::{free_port, run, s, synth};
use cuetrack::background::BackgroundModel;
use cuetrack::node::{CameraFeed, node_cameras, node_rig, part_of};
use cuetrack::rig::Rig;
use cuetrack::source::{FrameSource, Replay};
use cuetrack::track::{FeedSet, Tracker, TrackerConfig};

/// Steps a tracker on the images of `scene` and another on feeds from one node per group
/// of `groups` (camera names), every feed encoded and decoded on the way; checks that
/// every step leaves both with the same targets, to the bit.
fn split_matches_whole(scene: &Path, groups: &[&[&str]], config: TrackerConfig) {
    let rig = Rig::load(&scene.join("rig.toml")).unwrap();
    let background = BackgroundModel::open(&scene.join("background"), &rig).unwrap();
    let mut whole = Tracker::new(rig.clone(), background.clone(), config.clone(), 5);
    let mut split = Tracker::new(rig.clone(), background.clone(), config.clone(), 5);
    let mut nodes: Vec<(Vec<usize>, Tracker)> = groups
        .iter()
        .map(|names| {
            let names: Vec<String> = names.iter().map(|n| n.to_string()).collect();
            let sub = node_rig(&rig, &names).unwrap();
            let at = node_cameras(&rig, &sub);
            let bg = background.of_cameras(&at);
            (at, Tracker::new(sub, bg, config.clone(), 0))
        })
        .collect();
    let mut source = Replay::open(scene, &rig, false).unwrap().unpaced();
    let (mut steps, mut registered, mut bytes, mut raw) = (0, 0, 0usize, 0usize);
    while let Some(set) = source.next_set().unwrap() {
        let mut feeds: Vec<Option<Arc<CameraFeed>>> = vec![None; rig.cameras().len()];
        for (at, node) in &mut nodes {
            for (&c, feed) in at.iter().zip(node.front(&part_of(&set, at))) {
                let feed = feed.expect("every camera delivers");
                let wire = feed.encode();
                bytes += wire.len();
                raw += feed.labels.len();
                feeds[c] = Some(Arc::new(CameraFeed::decode(&wire).unwrap()));
            }
        }
        let fed = FeedSet {
            index: set.index,
            timestamp_s: set.timestamp_s,
            feeds,
            missing: set.missing.clone(),
        };
        let a = whole.step(&set);
        let b = split.step(&fed);
        registered += a.registered.len();
        assert_eq!(a.registered, b.registered, "frame set {}", set.index);
        let state = |t: &Tracker| -> Vec<(u64, [u64; 3])> {
            t.targets()
                .iter()
                .map(|t| (t.id, t.position_m.to_array().map(f64::to_bits)))
                .collect()
        };
        assert_eq!(state(&whole), state(&split), "frame set {}", set.index);
        assert_eq!(whole.cue_weights(), split.cue_weights());
        steps += 1;
    }
    assert!(steps > 0 && registered > 0, "the scene tracks someone");
    eprintln!(
        "{}: {steps} frame sets identical; feeds {:.1} kB a camera and frame ({:.0}x smaller than the labels)",
        scene.display(),
        bytes as f64 / (steps * rig.cameras().len()) as f64 / 1e3,
        raw as f64 / bytes as f64
    );
}

/// The defaults with `cues`, and what camera nodes do not do: follow light per tile (a
/// node knows no targets to keep out of it), keep the background up to date (each node
/// keeps its trained model) and send the frames a detection's lit share needs.
fn config(cues: &str) -> TrackerConfig {
    let mut config = TrackerConfig::default();
    config.cue.enabled = cuetrack::cue::parse_list(cues).unwrap();
    config.segment.follow_local_light = false;
    config.background.keep_up = false;
    config.detect.max_lit_share = 1.0;
    config
}

/// [`config`]'s differences from the defaults as a config file.
const AS_NODES: &str = "[segment]\nfollow_local_light = false\n[background]\nkeep_up = false\n\
                        [detect]\nmax_lit_share = 1.0\n";

#[test]
fn nodes_in_process_give_the_tracks_of_one_tracker() {
    // A light that changes (gains measured at the nodes) and the default cues.
    let (_dir, scene) = synth("lights-out", 7, 40);
    split_matches_whole(
        &scene,
        &[&["north-east", "north-west"], &["south-west", "south-east"]],
        config("colour,edges"),
    );
    // Motion history (state kept at the node), three nodes of unequal size.
    let (_dir, scene) = synth("crowd-8", 3, 30);
    split_matches_whole(
        &scene,
        &[
            &["north-east"],
            &["north-west", "south-west"],
            &["south-east"],
        ],
        config("colour,edges,motion"),
    );
}

/// The process tests take turns: on a small machine, a flood measured beside other
/// trackers and nodes measures the machine.
static PROCESSES: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn take_turn() -> std::sync::MutexGuard<'static, ()> {
    PROCESSES.lock().unwrap_or_else(|e| e.into_inner())
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_cuetrack")
}

fn spawn(args: &[&str]) -> Child {
    Command::new(bin())
        .args(args)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cuetrack starts")
}

/// What `child` wrote to its (piped) standard error.
fn log_of(child: &mut Child) -> String {
    use std::io::Read;
    let mut log = String::new();
    if let Some(mut e) = child.stderr.take() {
        e.read_to_string(&mut log).ok();
    }
    log
}

/// Waits for `child`, failing with its log when it fails or takes past `limit_s`.
fn finish(mut child: Child, what: &str, limit_s: u64) -> String {
    let started = std::time::Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let log = log_of(&mut child);
            assert!(status.success(), "{what} failed ({status}):\n{log}");
            return log;
        }
        if started.elapsed().as_secs() > limit_s {
            child.kill().ok();
            panic!(
                "{what} still running after {limit_s} s:\n{}",
                log_of(&mut child)
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// [`AS_NODES`] as serve's `[tracker]`.
const AS_TRACKER: &str = "\n[tracker.segment]\nfollow_local_light = false\n[tracker.background]\nkeep_up = false\n[tracker.detect]\nmax_lit_share = 1.0\n";

/// A scene set up for `serve --nodes` and `cuetrack node` processes on loopback: `run`'s
/// tracks of it with the nodes' settings, a free endpoint, the node key and a serve
/// config that listens there, with `tracker` (TOML) after it.
struct OverZenoh {
    _dir: tempfile::TempDir,
    scene: PathBuf,
    /// `run`'s tracks, and serve's.
    single: PathBuf,
    split: PathBuf,
    endpoint: String,
    key: cuetrack::node::NodeKey,
    config: PathBuf,
    /// The nodes' settings as a tracker config file.
    as_nodes: PathBuf,
}

impl OverZenoh {
    fn new(seed: u64, frames: u32, tracker: &str) -> OverZenoh {
        let (dir, scene) = synth("four-people", seed, frames);
        let single = scene.join("single.csv");
        let as_nodes = scene.join("as-nodes.toml");
        std::fs::write(&as_nodes, AS_NODES).unwrap();
        run(&scene, &single, &["--config", s(&as_nodes)]);
        let endpoint = format!("quic/127.0.0.1:{}", free_port());
        // The node key, made before the processes start (serve would make it, but the
        // nodes may read it first).
        let (key, _) = cuetrack::node::NodeKey::load_or_create(&scene.join("node.key")).unwrap();
        // A node stalled by a loaded machine must not count as down here: with a generous
        // silence the check is about the data, not the timing.
        let config = scene.join("serve.toml");
        std::fs::write(
            &config,
            format!(
                "rig = {:?}\ninput = \"\"\nbackground = {:?}\n\n[nodes]\nlisten = {endpoint:?}\nsilent_ms = 60000.0\nstartup_ms = 60000.0\nkey_file = \"node.key\"\n{tracker}",
                s(&scene.join("rig.toml")),
                s(&scene.join("background"))
            ),
        )
        .unwrap();
        OverZenoh {
            _dir: dir,
            split: scene.join("split.csv"),
            scene,
            single,
            endpoint,
            key,
            config,
            as_nodes,
        }
    }

    /// `serve --nodes` on the config, writing the split tracks, with `extra` options.
    fn serve(&self, extra: &[&str]) -> Child {
        let mut args = vec![
            "serve",
            "--config",
            s(&self.config),
            "--out",
            s(&self.split),
            "--link",
            "127.0.0.1:0",
            "--gui",
            "127.0.0.1:0",
            "--token",
            "test-token",
        ];
        args.extend_from_slice(extra);
        spawn(&args)
    }

    /// A node replaying the scene to the endpoint, with `extra` options.
    fn node(&self, extra: &[&str]) -> Child {
        let (rig, background) = (self.scene.join("rig.toml"), self.scene.join("background"));
        let mut args = vec![
            "node",
            "--rig",
            s(&rig),
            "--background",
            s(&background),
            "--input",
            s(&self.scene),
            "--connect",
            &self.endpoint,
        ];
        args.extend_from_slice(extra);
        spawn(&args)
    }

    /// `run`'s tracks and serve's.
    fn tracks(&self) -> (String, String) {
        (
            std::fs::read_to_string(&self.single).unwrap(),
            std::fs::read_to_string(&self.split).unwrap(),
        )
    }
}

#[test]
fn nodes_over_zenoh_on_loopback_write_the_tracks_of_run() {
    let _turn = take_turn();
    let frames = 40;
    let z = OverZenoh::new(11, frames, "");
    let frames_s = frames.to_string();
    let tracker = z.serve(&["--frames", &frames_s]);
    let key = s(&z.key.file);
    let node = |cameras: &str| z.node(&["--cameras", cameras, "--node-key-file", key]);
    let a = node("north-east,north-west");
    let b = node("south-west,south-east");
    let log = finish(tracker, "serve --nodes", 300);
    finish(a, "node north-east,north-west", 60);
    finish(b, "node south-west,south-east", 60);
    let (x, y) = z.tracks();
    assert!(
        x == y,
        "the split run's tracks differ from run's\nserve log:\n{log}"
    );
    assert!(x.lines().count() > frames as usize, "someone is tracked");
}

/// A feed of `camera` (`w` x `h`) that shows an empty room: every pixel background.
fn empty_room_feed(camera: &str, (w, h): (u32, u32), frame: u64, capture_s: f64) -> Vec<u8> {
    let step = cuetrack::rating::features::THUMB_STEP;
    let (tw, th) = (w.div_ceil(step), h.div_ceil(step));
    CameraFeed {
        version: cuetrack::node::FEED_VERSION,
        camera: camera.into(),
        frame,
        capture_s,
        light: [256; 3],
        width_px: w,
        height_px: h,
        labels: vec![cuetrack::segment::LABEL_BACKGROUND; (w * h) as usize],
        shadow_px: Vec::new(),
        shadow_bins: Vec::new(),
        cues: Vec::new(),
        thumb_width_px: tw,
        thumb_height_px: th,
        thumb_rgb: vec![128; (tw * th * 3) as usize],
    }
    .encode()
}

#[test]
fn forged_feeds_and_a_second_node_for_held_cameras_change_nothing() {
    let _turn = take_turn();
    let z = OverZenoh::new(12, 60, AS_TRACKER);
    // Served until stopped, so that the rogues below come while it runs.
    let tracker = z.serve(&[]);
    let node = |extra: &[&str]| {
        let mut args = vec!["--config", s(&z.as_nodes)];
        args.extend_from_slice(extra);
        z.node(&args)
    };
    let key = s(&z.key.file);
    // A raw Zenoh client on the same endpoint: once the real node's feeds flow, one frame
    // set of empty rooms a billion seconds ahead with the last frame number, then one that
    // would move the frame index back. It subscribes to the targets before the node
    // starts: a node that had sent its whole scene first (a loaded machine) would leave
    // nothing to wait for.
    let rig = Rig::load(&z.scene.join("rig.toml")).unwrap();
    let session = cuetrack::node::open_session(
        &[],
        std::slice::from_ref(&z.endpoint),
        cuetrack::node::Auth::Client(&z.key),
    )
    .unwrap();
    let publishers: Vec<_> = rig
        .cameras()
        .iter()
        .map(|c| {
            use zenoh::Wait;
            let key = cuetrack::node::camera_key(cuetrack::node::DEFAULT_SITE, c.name());
            (c, session.declare_publisher(key).wait().unwrap())
        })
        .collect();
    let targets = {
        use zenoh::Wait;
        let key = cuetrack::node::targets_key(cuetrack::node::DEFAULT_SITE);
        session.declare_subscriber(key).wait().unwrap()
    };
    let honest = node(&["--node-key-file", key]);
    // A stock node without the key: the tracker's listener refuses it.
    let keyless = node(&[]);
    targets
        .recv_timeout(std::time::Duration::from_secs(120))
        .unwrap()
        .expect("the tracker publishes its first frame set's targets");
    for (frame, capture_s) in [(u64::MAX, 1e9), (5, 2e9)] {
        for (c, publisher) in &publishers {
            use zenoh::Wait;
            let feed = empty_room_feed(c.name(), (c.width_px(), c.height_px()), frame, capture_s);
            publisher.put(feed).wait().unwrap();
        }
    }
    finish(honest, "node", 120);
    // A stock node with the same settings claiming cameras that the honest node holds.
    let mut rogue = node(&["--cameras", "north-east,south-west", "--node-key-file", key]);
    let asked = std::time::Instant::now();
    let rogue_failed = loop {
        if let Some(status) = rogue.try_wait().unwrap() {
            break !status.success();
        }
        if asked.elapsed().as_secs() > 60 {
            rogue.kill().ok();
            break false;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let rogue_log = log_of(&mut rogue);
    assert!(
        rogue_failed && rogue_log.contains("is held by node"),
        "the second node was not refused:\n{rogue_log}"
    );
    let mut keyless = keyless;
    keyless.kill().ok();
    keyless.wait().ok();
    let keyless_log = log_of(&mut keyless);
    assert!(
        !keyless_log.contains("the tracker took node"),
        "a node without the key joined:\n{keyless_log}"
    );
    let stopped = Command::new("kill")
        .args(["-TERM", &tracker.id().to_string()])
        .status()
        .unwrap();
    assert!(stopped.success());
    let log = finish(tracker, "serve --nodes", 60);
    let (x, y) = z.tracks();
    assert!(
        x == y,
        "the forgeries changed the tracks\nserve log:\n{log}"
    );
    assert!(
        log.contains("refused: no node has joined") || log.contains("refused: the camera is held"),
        "the forged feeds went unreported:\n{log}"
    );
    assert!(
        log.contains("join refused"),
        "the rogue's join went unreported:\n{log}"
    );
    assert_eq!(
        log.matches("camera node connection refused").count(),
        1,
        "the keyless node's refusal is logged once:\n{log}"
    );
}

fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// Sends SIGTERM to `child`.
fn terminate(child: &Child) {
    let sent = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
}

#[test]
fn a_node_whose_clock_is_far_ahead_loses_only_its_own_cameras() {
    let _turn = take_turn();
    let frames = 40;
    let z = OverZenoh::new(13, 60, AS_TRACKER);
    // A camera whose node joined but sends nothing is lost after 4 s, not a minute.
    let config = std::fs::read_to_string(&z.config)
        .unwrap()
        .replace("silent_ms = 60000.0", "silent_ms = 2000.0")
        .replace("startup_ms = 60000.0", "startup_ms = 4000.0");
    std::fs::write(&z.config, config).unwrap();
    let frames_s = frames.to_string();
    let tracker = z.serve(&["--frames", &frames_s]);
    let key = s(&z.key.file);
    let honest = z.node(&[
        "--cameras",
        "north-east,north-west,south-west",
        "--node-key-file",
        key,
        "--config",
        s(&z.as_nodes),
    ]);
    // Its first frame is due a million seconds from now.
    let far = format!("{:.3}", unix_now_s() + 1e6);
    let ahead = z.node(&[
        "--cameras",
        "south-east",
        "--node-key-file",
        key,
        "--config",
        s(&z.as_nodes),
        "--epoch",
        &far,
    ]);
    let log = finish(tracker, "serve --nodes", 180);
    finish(honest, "the honest node", 60);
    // The node far ahead stops when told, however far ahead its next frame is.
    terminate(&ahead);
    let ahead_log = finish(ahead, "the node far ahead", 10);
    assert!(
        ahead_log.contains("--epoch is ahead of this clock"),
        "{ahead_log}"
    );
    assert!(
        log.contains("camera south-east lost: its node has not been heard from"),
        "the far node's camera was not reported lost:\n{log}"
    );
    for camera in ["north-east", "north-west", "south-west"] {
        assert!(
            !log.contains(&format!("camera {camera} lost")),
            "{camera} was lost:\n{log}"
        );
    }
    // Tracking went on with the other cameras: the people of the scene are tracked
    // through the frame sets served.
    let (_, split) = z.tracks();
    let rows = split.lines().skip(1).count();
    let tracked_sets: std::collections::BTreeSet<&str> = tracked_frames(&split);
    assert!(
        rows >= frames as usize && tracked_sets.len() >= frames as usize / 2,
        "{rows} rows over {} frame sets:\n{log}",
        tracked_sets.len()
    );
}

/// The frame sets that a tracks file has rows for.
fn tracked_frames(tracks: &str) -> std::collections::BTreeSet<&str> {
    tracks
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next())
        .collect()
}

/// Resident memory of process `pid`, in bytes.
fn rss_bytes(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

#[test]
fn a_node_publishing_at_ten_times_its_rate_keeps_serve_bounded() {
    let _turn = take_turn();
    let z = OverZenoh::new(14, 40, AS_TRACKER);
    let tracker = z.serve(&[]);
    // The scene's feeds as a node with the tracker's settings computes them.
    let rig = Rig::load(&z.scene.join("rig.toml")).unwrap();
    let background = BackgroundModel::open(&z.scene.join("background"), &rig).unwrap();
    let mut front = Tracker::new(rig.clone(), background, config("colour,edges"), 0);
    let mut source = Replay::open(&z.scene, &rig, false).unwrap().unpaced();
    let mut feeds: Vec<Vec<CameraFeed>> = Vec::new();
    while let Some(set) = source.next_set().unwrap() {
        feeds.push(front.front(&set).into_iter().map(Option::unwrap).collect());
    }
    // Two nodes join as nodes do, with the key and the tracker's rig and settings: one of
    // three cameras at their rate, and one of north-east at ten times it.
    let session = cuetrack::node::open_session(
        &[],
        std::slice::from_ref(&z.endpoint),
        cuetrack::node::Auth::Client(&z.key),
    )
    .unwrap();
    let join = |cameras: &[&str]| {
        let hello = cuetrack::node::join::Hello {
            version: cuetrack::node::join::JOIN_VERSION,
            node: cuetrack::node::join::new_node_id(),
            cameras: cameras.iter().map(|c| c.to_string()).collect(),
            rig: cuetrack::rig::rig_to_toml(&rig),
            front: cuetrack::node::join::front_settings(&config("colour,edges")),
        };
        let joined = (0..100).any(|_| {
            use zenoh::Wait;
            let replies = session
                .get(cuetrack::node::join::join_key(cuetrack::node::DEFAULT_SITE))
                .payload(serde_json::to_vec(&hello).unwrap())
                .timeout(std::time::Duration::from_secs(1))
                .wait()
                .unwrap();
            let answer = replies.recv().ok().and_then(|r| r.result().ok().cloned());
            let accepted =
                answer.is_some_and(|s| match serde_json::from_slice(&s.payload().to_bytes()) {
                    Ok(cuetrack::node::join::Welcome::Accepted { proof }) => {
                        assert!(
                            z.key.proves(&hello.node, &proof),
                            "the welcome proves the key"
                        );
                        true
                    }
                    _ => false,
                });
            if !accepted {
                std::thread::sleep(std::time::Duration::from_millis(200));
            }
            accepted
        });
        assert!(joined, "the tracker took the node of {cameras:?}");
        hello.node
    };
    let steady = join(&["north-west", "south-west", "south-east"]);
    let flood = join(&["north-east"]);
    let publishers: Vec<_> = rig
        .cameras()
        .iter()
        .map(|c| {
            use zenoh::Wait;
            let key = cuetrack::node::camera_key(cuetrack::node::DEFAULT_SITE, c.name());
            let node = if c.name() == "north-east" {
                &flood
            } else {
                &steady
            };
            (session.declare_publisher(key).wait().unwrap(), node.clone())
        })
        .collect();
    // 25 frames a second is the rate; north-east sends 250, each with its own capture time
    // and frame number, for 60 s, the frames of the scene over and over.
    let start = unix_now_s();
    let (mut sent, mut peak) = (0u64, 0u64);
    let clock = std::time::Instant::now();
    let mut next_look = 0.0;
    while clock.elapsed().as_secs_f64() < 60.0 {
        let frame = sent;
        let set = &feeds[(frame as usize / 10) % feeds.len()];
        for (feed, (publisher, node)) in set.iter().zip(&publishers) {
            use zenoh::Wait;
            if node == &steady && frame % 10 != 0 {
                continue;
            }
            let mut feed = feed.clone();
            feed.frame = frame;
            feed.capture_s = start + frame as f64 / 250.0;
            let mut attachment = unix_now_s().to_le_bytes().to_vec();
            attachment.extend_from_slice(node.as_bytes());
            publisher
                .put(feed.encode())
                .attachment(attachment)
                .wait()
                .unwrap();
        }
        sent += 1;
        let due = sent as f64 / 250.0;
        let ahead = due - clock.elapsed().as_secs_f64();
        if ahead > 0.0 {
            std::thread::sleep(std::time::Duration::from_secs_f64(ahead));
        }
        if clock.elapsed().as_secs_f64() >= next_look {
            peak = peak.max(rss_bytes(tracker.id()));
            next_look += 1.0;
        }
    }
    let rate = sent as f64 / clock.elapsed().as_secs_f64();
    drop(publishers);
    drop(session);
    terminate(&tracker);
    let log = finish(tracker, "serve --nodes", 60);
    let (_, split) = z.tracks();
    let sets: std::collections::BTreeSet<&str> = tracked_frames(&split);
    eprintln!(
        "north-east at {rate:.0} feeds/s for 60 s; serve's peak resident memory {:.0} MB; {} frame sets tracked",
        peak as f64 / 1e6,
        sets.len()
    );
    assert!(rate > 200.0, "the flood reached {rate:.0} feeds/s");
    assert!(peak < 1 << 30, "serve reached {peak} bytes:\n{log}");
    assert!(
        sets.len() >= 60,
        "tracking went on ({} sets):\n{log}",
        sets.len()
    );
}

/// A UDP relay on a loopback port to `to` for one client, keeping every datagram both
/// ways.
fn recording_relay(to: u16) -> (u16, Arc<std::sync::Mutex<Vec<Vec<u8>>>>) {
    let front = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = front.local_addr().unwrap().port();
    let back = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    back.connect(("127.0.0.1", to)).unwrap();
    let seen = Arc::new(std::sync::Mutex::new(Vec::new()));
    let client = Arc::new(std::sync::Mutex::new(None));
    let (kept, to_client) = (seen.clone(), client.clone());
    let (front_in, back_out) = (front.try_clone().unwrap(), back.try_clone().unwrap());
    std::thread::spawn(move || {
        let mut buffer = [0u8; 65536];
        while let Ok((n, from)) = front_in.recv_from(&mut buffer) {
            *to_client.lock().unwrap() = Some(from);
            kept.lock().unwrap().push(buffer[..n].to_vec());
            back_out.send(&buffer[..n]).ok();
        }
    });
    let kept = seen.clone();
    std::thread::spawn(move || {
        let mut buffer = [0u8; 65536];
        while let Ok(n) = back.recv(&mut buffer) {
            kept.lock().unwrap().push(buffer[..n].to_vec());
            if let Some(to) = *client.lock().unwrap() {
                front.send_to(&buffer[..n], to).ok();
            }
        }
    });
    (port, seen)
}

/// A stock Zenoh peer without multicast scouting, with `settings` (key, JSON5 value).
fn stock_peer(settings: &[(&str, String)]) -> zenoh::Session {
    use zenoh::Wait;
    let mut config = zenoh::Config::default();
    let base = [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
    ];
    for (k, v) in base.iter().chain(settings) {
        config.insert_json5(k, v).unwrap();
    }
    zenoh::open(config).wait().unwrap()
}

/// Whether a sample put by `client` on `key` reaches `subscriber` within `within`.
fn reaches(
    client: &zenoh::Session,
    key: &str,
    payload: &[u8],
    subscriber: &zenoh::pubsub::Subscriber<
        zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
    >,
    within: std::time::Duration,
) -> bool {
    use zenoh::Wait;
    let start = std::time::Instant::now();
    while start.elapsed() < within {
        client.put(key, payload.to_vec()).wait().ok();
        if let Ok(Some(sample)) = subscriber.recv_timeout(std::time::Duration::from_millis(200)) {
            return sample.payload().to_bytes().as_ref() == payload;
        }
    }
    false
}

#[test]
fn node_traffic_is_encrypted_and_reaches_the_tracker_only_with_the_node_key() {
    use cuetrack::node::{Auth, NodeKey, open_session};
    use zenoh::Wait;
    let dir = tempfile::tempdir().unwrap();
    let (key, _) = NodeKey::load_or_create(&dir.path().join("node.key")).unwrap();
    let (other, _) = NodeKey::load_or_create(&dir.path().join("other.key")).unwrap();
    let port = free_port();
    let endpoint = format!("quic/127.0.0.1:{port}");
    let tracker = open_session(std::slice::from_ref(&endpoint), &[], Auth::Listener(&key)).unwrap();
    let subscriber = tracker
        .declare_subscriber("cuetrack/test/cameras/*")
        .wait()
        .unwrap();
    let topic = "cuetrack/test/cameras/north-east";
    let marker = b"a plain marker that must not cross the wire as it is".to_vec();
    let long = std::time::Duration::from_secs(30);
    let short = std::time::Duration::from_secs(4);

    // With the key, through a relay that keeps the bytes: the sample arrives, and its
    // bytes are nowhere on the wire.
    let (relay, wire) = recording_relay(port);
    let relayed = format!("quic/127.0.0.1:{relay}");
    let holder = open_session(&[], std::slice::from_ref(&relayed), Auth::Client(&key)).unwrap();
    assert!(
        reaches(&holder, topic, &marker, &subscriber, long),
        "the key holder's sample did not arrive"
    );
    let wire = wire.lock().unwrap().clone();
    let bytes: usize = wire.iter().map(Vec::len).sum();
    assert!(bytes > marker.len(), "the relay saw {bytes} bytes");
    assert!(
        !wire
            .iter()
            .any(|d| d.windows(marker.len()).any(|w| w == marker.as_slice())),
        "the sample crossed the wire in the clear"
    );
    // QUIC version 1: the client's first datagram is a long-header Initial packet
    // (RFC 9000, 17.2.2), whose TLS 1.3 handshake is encrypted ...
    assert_eq!(
        (wire[0][0] & 0xf0, &wire[0][1..5]),
        (0xc0, &[0u8, 0, 0, 1][..]),
        "the connection does not start with a QUIC Initial packet"
    );
    // ... and everything after the handshake is short-header, 1-RTT protected.
    assert!(
        wire.iter().any(|d| d[0] & 0xc0 == 0x40),
        "no 1-RTT packet crossed the wire"
    );
    holder.close().wait().ok();

    // Another key, no key, and a stock Zenoh peer reach nothing.
    let wrong = open_session(&[], std::slice::from_ref(&endpoint), Auth::Client(&other)).unwrap();
    assert!(
        !reaches(&wrong, topic, &marker, &subscriber, short),
        "another key's sample arrived"
    );
    wrong.close().wait().ok();
    let keyless = open_session(&[], std::slice::from_ref(&endpoint), Auth::None).unwrap();
    assert!(
        !reaches(&keyless, topic, &marker, &subscriber, short),
        "a keyless sample arrived"
    );
    keyless.close().wait().ok();
    let plain = stock_peer(&[("connect/endpoints", format!("[\"{endpoint}\"]"))]);
    assert!(
        !reaches(&plain, topic, &marker, &subscriber, short),
        "a stock Zenoh peer's sample arrived"
    );
    plain.close().wait().ok();

    // Endpoints of other protocols are refused.
    let e = match open_session(&[], &["udp/127.0.0.1:7447".to_string()], Auth::Client(&key)) {
        Ok(_) => panic!("a udp endpoint was taken"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("udp/127.0.0.1:7447") && e.contains("quic/"),
        "{e}"
    );
    // tcp/ is taken as quic/: the same port, over QUIC, with the key.
    let as_tcp = format!("tcp/127.0.0.1:{port}");
    let holder = open_session(&[], &[as_tcp], Auth::Client(&key)).unwrap();
    assert!(
        reaches(&holder, topic, &marker, &subscriber, long),
        "the sample over a tcp/ endpoint did not arrive"
    );
    holder.close().wait().ok();
}

/// A listener whose certificate a node's TLS accepts, as Zenoh's QUIC client accepts any
/// publicly issued one, but whose name is not the node key's: the node sends it nothing
/// and takes nothing from it.
#[test]
fn a_listener_that_passes_the_tls_check_without_the_keys_name_gets_nothing() {
    use base64::Engine;
    use cuetrack::node::{Auth, NodeKey, open_session};
    use zenoh::Wait;
    let dir = tempfile::tempdir().unwrap();
    let (key, _) = NodeKey::load_or_create(&dir.path().join("node.key")).unwrap();
    let tls = key.tls().unwrap();
    // A certificate of another name, issued under the key's own: the node's TLS trusts
    // it as it would trust a public authority's.
    let issuer = {
        let mut params = rcgen::CertificateParams::default();
        let mut name = rcgen::DistinguishedName::new();
        name.push(rcgen::DnType::CommonName, tls.common_name.as_str());
        params.distinguished_name = name;
        rcgen::Issuer::new(params, rcgen::KeyPair::from_pem(&tls.private_key).unwrap())
    };
    let leaf_key = rcgen::KeyPair::generate_for(&rcgen::PKCS_ED25519).unwrap();
    let mut params = rcgen::CertificateParams::new(vec!["tracker.example.com".into()]).unwrap();
    params
        .distinguished_name
        .push(rcgen::DnType::CommonName, "tracker.example.com");
    params.extended_key_usages = vec![
        rcgen::ExtendedKeyUsagePurpose::ServerAuth,
        rcgen::ExtendedKeyUsagePurpose::ClientAuth,
    ];
    let leaf = params.signed_by(&leaf_key, &issuer).unwrap();
    let b64 = |s: &str| {
        format!(
            "\"{}\"",
            base64::engine::general_purpose::STANDARD.encode(s)
        )
    };
    let port = free_port();
    let impostor = stock_peer(&[
        ("listen/endpoints", format!("[\"quic/127.0.0.1:{port}\"]")),
        (
            "transport/link/tls/listen_private_key_base64",
            b64(&leaf_key.serialize_pem()),
        ),
        (
            "transport/link/tls/listen_certificate_base64",
            b64(&leaf.pem()),
        ),
    ]);
    let feeds = impostor.declare_subscriber("cuetrack/**").wait().unwrap();
    let joins = impostor
        .declare_queryable(cuetrack::node::join::join_key("test"))
        .wait()
        .unwrap();
    let node = open_session(&[], &[format!("quic/127.0.0.1:{port}")], Auth::Client(&key)).unwrap();
    // The QUIC link stands (so the refusal below is the name's, not the handshake's) ...
    let start = std::time::Instant::now();
    while node.info().peers_zid().wait().next().is_none() {
        assert!(
            start.elapsed().as_secs() < 30,
            "the node's QUIC link to the listener never stood"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // ... and neither a feed nor a join goes over it.
    let marker = b"a feed for the tracker only".to_vec();
    let short = std::time::Duration::from_secs(4);
    assert!(
        !reaches(
            &node,
            "cuetrack/test/cameras/north-east",
            &marker,
            &feeds,
            short
        ),
        "a feed reached the impostor"
    );
    let replies = node
        .get(cuetrack::node::join::join_key("test"))
        .payload(b"hello".to_vec())
        .timeout(std::time::Duration::from_secs(1))
        .wait()
        .unwrap();
    while replies.recv().is_ok() {}
    assert!(
        joins.try_recv().ok().flatten().is_none(),
        "a join reached the impostor"
    );
}
