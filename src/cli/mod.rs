//! The subcommands, one module each; `main.rs` holds the command tree and dispatches.

/// `println!` for a command's output, as a `Result`: where stdout has been closed
/// (`cuetrack eval ... | head`) it is [`StdoutClosed`], which `main` ends on quietly.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::write_out(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` as [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::cli::write_out(format_args!($($arg)*))
    };
}

pub(crate) mod bench;
pub(crate) mod common;
pub(crate) mod cues;
pub(crate) mod eval;
pub(crate) mod node;
pub(crate) mod refine;
pub(crate) mod rig;
pub(crate) mod run;
pub(crate) mod serve;
pub(crate) mod synth;

/// Stdout was closed before the output was written: the reader has what it wanted.
#[derive(Debug, thiserror::Error)]
#[error("stdout closed")]
pub(crate) struct StdoutClosed;

pub(crate) fn write_out(text: std::fmt::Arguments<'_>) -> anyhow::Result<()> {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    match stdout.write_fmt(text).and_then(|()| stdout.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(StdoutClosed.into()),
        Err(e) => Err(anyhow::Error::new(e).context("writing to stdout")),
    }
}
