//! `cuetrack node`: a camera node publishing to a tracker over Zenoh.

use std::path::PathBuf;

use anyhow::Result;

use cuetrack::track::{self, TrackerConfig};

use super::common::*;
use super::serve::stop_on_signal;

#[derive(clap::Args)]
pub(crate) struct NodeArgs {
    /// The tracker's rig file (the node runs the cameras of --cameras).
    #[arg(long)]
    rig: PathBuf,
    /// Background: a model from `cuetrack background` or a folder of per-camera
    /// empty-scene frames, of the whole rig (the node takes its cameras').
    #[arg(long)]
    background: PathBuf,
    /// A replayed input of the whole rig (synth output, image folders, videos); required
    /// unless --camera is given.
    #[arg(long, required_unless_present = "devices")]
    input: Option<PathBuf>,
    /// A live V4L2 camera, NAME=DEVICE (repeat), instead of --input; needs the `v4l`
    /// feature (default: none, --input is replayed).
    #[arg(long = "camera", value_name = "NAME=DEVICE", conflicts_with = "input")]
    devices: Vec<String>,
    /// With --input: the rig cameras this node runs, comma-separated (default: all).
    #[arg(long, value_delimiter = ',')]
    cameras: Vec<String>,
    /// The tracker's Zenoh endpoint (`serve --nodes`), e.g. quic/192.168.1.10:7447, always
    /// over QUIC with the node key (repeat for several).
    #[arg(long, required = true)]
    connect: Vec<String>,
    /// The site in the key expressions; the tracker's (default "default").
    #[arg(long, default_value = cuetrack::node::DEFAULT_SITE)]
    site: String,
    /// The tracker's node key file (serve makes it and prints where). Default: none, and
    /// a tracker refuses a node without its key.
    #[arg(long, env = "CUETRACK_NODE_KEY_FILE")]
    node_key_file: Option<PathBuf>,
    /// Tracker config (TOML): the same as the tracker's `[tracker]`, so that segmentation
    /// and the cues are the tracker's (default: the defaults).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The cues, comma-separated: colour, edges, motion (default: the config's).
    #[arg(long, value_parser = parse_cues)]
    cues: Option<CueList>,
    /// Pace a replay as live cameras on a clock shared with the other nodes: frame t goes
    /// out at EPOCH (Unix seconds, or "now") plus its timestamp, and a node started late
    /// skips the frames whose time has passed. Default: as fast as the tracker takes them.
    #[arg(long)]
    epoch: Option<String>,
    /// Stop after this many frames (default: the input's end).
    #[arg(long)]
    frames: Option<u64>,
}

pub(crate) fn node_command(args: NodeArgs) -> Result<()> {
    let mut tracker = match &args.config {
        Some(path) => track::load_config(path)?,
        None => TrackerConfig::default(),
    };
    if let Some(cues) = args.cues {
        tracker.cue.enabled = cues.0;
    }
    tracker
        .validate()
        .map_err(|e| anyhow::anyhow!("node: {e}"))?;
    let epoch_unix_s = match args.epoch.as_deref() {
        None => None,
        Some("now") => Some(
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)?
                .as_secs_f64(),
        ),
        Some(s) => Some(
            s.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| anyhow::anyhow!("node: --epoch {s}: Unix seconds or \"now\""))?,
        ),
    };
    let mut cameras = args.cameras;
    let mut devices = Vec::new();
    for d in &args.devices {
        let (name, device) = d
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("node: --camera {d}: NAME=DEVICE"))?;
        cameras.push(name.to_string());
        devices.push(device.to_string());
    }
    let key = match &args.node_key_file {
        Some(path) => Some(cuetrack::node::NodeKey::load(path)?),
        None => None,
    };
    let options = cuetrack::node::NodeOptions {
        key,
        rig: args.rig,
        cameras,
        devices,
        background: args.background,
        tracker,
        input: args.input.unwrap_or_default(),
        connect: args.connect,
        site: args.site,
        epoch_unix_s,
        frames: args.frames,
    };
    let stop = stop_on_signal()?;
    let summary = cuetrack::node::run_node(&options, stop)?;
    tracing::info!(
        "node: published {} frames ({} skipped), {:.1} MB",
        summary.frames,
        summary.skipped,
        summary.bytes as f64 / 1e6
    );
    Ok(())
}
