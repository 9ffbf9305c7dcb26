//! The `fivebar` command line. Thin: parsing and printing; the work is in the
//! library.

pub mod kinematics;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(name = "fivebar", version, about = "Absolute position of a five-bar robot from force and relative-encoder time series (CNN-BiLSTM), exact kinematics, and a physics simulator of the experiment")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Exact five-bar kinematics at one pose: ik, fk, jacobian.
    Kinematics(kinematics::KinematicsArgs),
    /// The paper's Figure 4: force-manipulability ellipses and maps of w.
    Manipulability(kinematics::ManipulabilityArgs),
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
        Command::Kinematics(a) => kinematics::run(a),
        Command::Manipulability(a) => kinematics::run_manipulability(a),
    }
}
