//! The `fivebar` command line. Thin: parsing and printing; the work is in the
//! library.

pub mod gradcheck;
pub mod parity;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "fivebar",
    version,
    about = "Absolute position of a five-bar robot from force and relative-encoder time series (CNN-BiLSTM), exact kinematics, and a physics simulator of the experiment"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// One forward and backward pass of a PaperNet weight file on a batch, written
    /// for comparison with PyTorch.
    Parity(parity::ParityArgs),
    /// Finite-difference checks of every layer's backward and of the whole model.
    Gradcheck(gradcheck::GradcheckArgs),
}

/// Parses the command line, runs the command, prints any error with its causes,
/// and returns a non-zero exit code on failure.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Parity(a) => parity::run(a),
        Command::Gradcheck(a) => gradcheck::run(a),
    }
}
