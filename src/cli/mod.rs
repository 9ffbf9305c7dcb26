//! The `fivebar` command line. Thin: parsing and printing; the work is in the
//! library.

pub mod ablate;
pub mod evaluate;
pub mod flags;
pub mod floor;
pub mod gradcheck;
pub mod hybrid;
pub mod identify;
pub mod kinematics;
pub mod logs;
pub mod parity;
pub mod perturb;
pub mod predict;
pub mod rehome;
pub mod reproduce;
pub mod simulate;
pub mod sweep;
pub mod train;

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
    /// Train the CNN-BiLSTM on a data set (paper protocol by default).
    Train(train::TrainArgs),
    /// Table 1, pooled RMSE, error map and Figures 6-8 of a model on a test set.
    Evaluate(evaluate::EvaluateArgs),
    /// Table 2: train and evaluate with 2, 4 and 12 inputs.
    Ablate(ablate::AblateArgs),
    /// Predict X(t), Y(t) for every sequence of a data set or CSV log.
    Predict(predict::PredictArgs),
    /// Restore the absolute encoder reference from the logs of one or more trials at one start
    /// (start, theta1, theta4, encoder offsets, calibrated region, verdict; exit 3: unreliable).
    Rehome(rehome::RehomeArgs),
    /// Calibrate the 95 % region of `rehome` for a set of models on validation data.
    Calibrate(rehome::CalibrateArgs),
    /// How often `rehome`'s region holds the true start, and its verdicts, on labelled data.
    Coverage(rehome::CoverageArgs),
    /// Simulate, train, evaluate, ablate and write the report (the paper end to end).
    Reproduce(reproduce::ReproduceArgs),
    /// Simulate the paper's experiment: train and test data sets (safetensors).
    Simulate(simulate::SimulateArgs),
    /// Export a data set's trials as CSV.
    ExportCsv(simulate::ExportCsvArgs),
    /// Import CSV trials (e.g. real robot logs) into a data set.
    Import(simulate::ImportArgs),
    /// A data set's trials as a real logger records them: time-stamp jitter, dropped samples, force bias and noise.
    Perturb(perturb::PerturbArgs),
    /// Draw a few trials of a data set (signals over time, paths on the workspace).
    PlotTrials(simulate::PlotTrialsArgs),
    /// Exact five-bar kinematics at one pose: ik, fk, jacobian.
    Kinematics(kinematics::KinematicsArgs),
    /// The paper's Figure 4: force-manipulability ellipses and maps of w.
    Manipulability(kinematics::ManipulabilityArgs),
    /// One forward and backward pass of a weight file (any model kind) on a batch, written
    /// for comparison with PyTorch.
    Parity(parity::ParityArgs),
    /// Finite-difference checks of every layer's backward and of the whole model.
    Gradcheck(gradcheck::GradcheckArgs),
    /// Payload x torque robustness study: each condition simulated, the default-trained,
    /// the condition's own and a mixed model scored, and the floor; shardable, resumable.
    Sweep(sweep::SweepArgs),
    /// The Cramér-Rao floor on the start position and its Gauss-Newton cross-check.
    Floor(floor::FloorArgs),
    /// A network's start estimate refined by the physics model, against the true start and the bound.
    Hybrid(hybrid::HybridArgs),
    /// Fit a robot's masses, inertias, link lengths and ripple to its labelled trials.
    Identify(identify::IdentifyArgs),
}

/// Parses the command line, runs the command, prints any error with its causes,
/// and returns a non-zero exit code on failure.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        // The answer and its reasons are printed already.
        Err(e) if e.is::<rehome::Unreliable>() => ExitCode::from(rehome::EXIT_UNRELIABLE),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Train(a) => train::run(a),
        Command::Evaluate(a) => evaluate::run(a),
        Command::Ablate(a) => ablate::run(a),
        Command::Predict(a) => predict::run(a),
        Command::Rehome(a) => rehome::run(a),
        Command::Calibrate(a) => rehome::run_calibrate(a),
        Command::Coverage(a) => rehome::run_coverage(a),
        Command::Reproduce(a) => reproduce::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::ExportCsv(a) => simulate::run_export_csv(a),
        Command::Import(a) => simulate::run_import(a),
        Command::Perturb(a) => perturb::run(a),
        Command::PlotTrials(a) => simulate::run_plot_trials(a),
        Command::Kinematics(a) => kinematics::run(a),
        Command::Manipulability(a) => kinematics::run_manipulability(a),
        Command::Parity(a) => parity::run(a),
        Command::Gradcheck(a) => gradcheck::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::Floor(a) => floor::run(a),
        Command::Hybrid(a) => hybrid::run(a),
        Command::Identify(a) => identify::run(a),
    }
}
