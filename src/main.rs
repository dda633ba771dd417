//! The `cuetrack` command line.

mod cli;

use anyhow::Result;
use clap::{Parser, Subcommand};

use cli::{bench, cues, eval, node, rig, run, serve, synth};

#[derive(Parser)]
#[command(
    name = "cuetrack",
    version,
    about = "Tracks people in 3D from several calibrated cameras, live (GUI, robot link) or in batch"
)]
#[command(
    long_about = "cuetrack finds and tracks people in 3D from several calibrated, overlapping cameras.\n\
It segments each camera's frames against a trained background, detects people by scanning\n\
the floor with a 3D person box, and follows each with a particle filter that fuses colour,\n\
edges, motion and optical flow, weighted online by how well each cue suits the scene.\n\n\
Quick start:\n  \
cuetrack demo                         the whole system on a synthetic scene: open the GUI\n  \
cuetrack demo --headless              the same, once through, printing MOTA, IDF1, HOTA\n\n\
The batch path:\n  \
cuetrack synth --scenario four-people --seed 3 --frames 120 --out s\n  \
cuetrack run --input s --out s/tracks.csv\n  \
cuetrack eval --gt s/gt.csv --tracks s/tracks.csv\n\n\
Live: cuetrack serve --config serve.toml (fixtures/serve.toml lists every field).\n\
Set RUST_LOG=debug for more detail."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Import, inspect and check camera rigs.
    #[command(subcommand)]
    Rig(rig::RigCommand),
    /// Render a synthetic multi-camera scene with ground truth.
    #[command(
        long_about = "Render a synthetic multi-camera scene with ground truth.\n\n\
Writes into --out: rig.toml, background/<camera>/NNNNNN.png (empty-scene frames),\n\
frames/<camera>/NNNNNN.png, gt.csv (frame,id,x,y,z of people inside the tracking\n\
area), lighting.csv (per-frame lighting), cameras.csv (per-frame knocks and lens\n\
troubles of each camera), objects.csv (the furniture in each state of the room) and\n\
scenario.toml (regenerates the output).\n\
Same scenario and seed give byte-identical output."
    )]
    Synth(synth::SynthArgs),
    /// Score tracks against ground truth: CLEAR-MOT, IDF1 and HOTA.
    Eval(eval::EvalArgs),
    /// Train a background model from empty-scene frames (or by a temporal median).
    Background(synth::BackgroundArgs),
    /// Track people through a multi-camera sequence; writes tracks.csv.
    Run(run::RunArgs),
    /// Time the full per-frame step on a synthetic scene.
    Bench(bench::BenchArgs),
    /// The visual cues beyond colour: calibration on scenes with ground truth.
    #[command(subcommand)]
    Cues(cues::CuesCommand),
    /// Run the tracker live (cameras or a replayed input), serving the GUI and the robot
    /// link until stopped.
    Serve(serve::ServeArgs),
    /// A camera node: runs segmentation and the cues' feature images for its cameras and
    /// publishes them over Zenoh to a tracker (`serve --nodes`).
    Node(node::NodeArgs),
    /// The whole system on a synthetic scene (rendered once, then cached): GUI, robot link,
    /// real-time replay. --headless runs it once without waiting and prints the metrics.
    Demo(serve::DemoArgs),
}

fn main() {
    {
        use tracing_subscriber::prelude::*;
        // Zenoh's QUIC link warns of every refused handshake (counted and logged sparingly
        // below) and of every connection that skips the name check (nodes check the key).
        let env = tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| "info,zenoh_link_commons::quic=error".into());
        let log = tracing_subscriber::fmt::layer()
            .with_writer(std::io::stderr)
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .with_filter(env);
        // Zenoh's warnings of the handshakes it refused, counted.
        let refusals = cuetrack::node::refused::RefusedNodes.with_filter(
            tracing_subscriber::filter::Targets::new()
                .with_target(cuetrack::node::refused::ACCEPT_TARGET, tracing::Level::WARN),
        );
        tracing_subscriber::registry()
            .with(log)
            .with(refusals)
            .init();
    }
    if let Err(e) = dispatch(Cli::parse()) {
        if e.downcast_ref::<cli::StdoutClosed>().is_some() {
            return;
        }
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Rig(command) => rig::rig_command(command),
        Command::Synth(args) => synth::synth_command(args),
        Command::Background(args) => synth::background_command(args),
        Command::Run(args) => run::run_command(args),
        Command::Bench(args) => bench::bench_command(args),
        Command::Cues(command) => cues::cues_command(command),
        Command::Serve(args) => serve::serve_command(args),
        Command::Node(args) => node::node_command(args),
        Command::Demo(args) => serve::demo_command(args),
        Command::Eval(args) => eval::eval_command(args),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Every option of every subcommand, with the path of subcommands that leads to it.
    fn options() -> Vec<(String, clap::Arg)> {
        fn walk(prefix: &str, cmd: &clap::Command, out: &mut Vec<(String, clap::Arg)>) {
            let name = format!("{prefix} {}", cmd.get_name()).trim().to_owned();
            for arg in cmd.get_arguments() {
                if !matches!(arg.get_id().as_str(), "help" | "version") {
                    out.push((name.clone(), arg.clone()));
                }
            }
            for sub in cmd.get_subcommands() {
                walk(&name, sub, out);
            }
        }
        let mut out = Vec::new();
        walk("", &Cli::command(), &mut out);
        out
    }

    #[test]
    fn every_option_is_described_and_names_its_default() {
        let mut missing = Vec::new();
        for (cmd, arg) in options() {
            let help = arg
                .get_long_help()
                .or(arg.get_help())
                .map(|h| h.to_string())
                .unwrap_or_default();
            let id = arg.get_id().to_string();
            if help.trim().is_empty() {
                missing.push(format!("{cmd} --{id}: no description"));
                continue;
            }
            let takes_value = arg.get_action().takes_values();
            let optional = !arg.is_required_set();
            let has_default = !arg.get_default_values().is_empty();
            if takes_value
                && optional
                && !has_default
                && !arg.is_positional()
                && !help.to_lowercase().contains("default")
                && !help.contains("unless")
                && !help.contains("without it")
            {
                missing.push(format!(
                    "{cmd} --{id}: optional, but its help names no default"
                ));
            }
        }
        assert!(missing.is_empty(), "{}", missing.join("\n"));
    }
}
