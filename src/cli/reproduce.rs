//! `fivebar reproduce`: the paper's whole experiment on the simulated robot.

use std::path::PathBuf;

use anyhow::Context;

use super::flags::{SimulatorFlags, TrainingFlags};
use crate::eval::pipeline::{self, Protocol, ProtocolMode};

/// Arguments of `fivebar reproduce`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  fivebar reproduce --quick              # < 5 min: every grid position and row, fewer trials, epochs and seeds\n  fivebar reproduce --out reproduction   # the paper's full protocol (hours; says how long up front)\n  fivebar reproduce --quick --test-draws 2 --seeds 2 --out small\n  fivebar reproduce --rows direct-12,cnn-bigru-12 --seeds 1 --out two-rows   # a subset of the full protocol\n\nExisting data sets and finished or checkpointed models in --out are reused, so an\ninterrupted run continues where it stopped. data/ holds exactly what\n`fivebar simulate --seed S --test-draws K` writes for the same data seed S and draws K."
)]
pub struct ReproduceArgs {
    /// Output folder: data/, runs/, figures/, report.md, report.json.
    #[arg(long, default_value = "reproduction")]
    pub out: PathBuf,
    /// Reduced protocol that finishes in under 5 minutes on 2 cores (labelled "quick" in the report;
    /// its epochs take precedence over --config's).
    #[arg(long)]
    pub quick: bool,
    /// Override the trials per training position.
    #[arg(long)]
    pub trials: Option<usize>,
    #[command(flatten)]
    pub training: TrainingFlags,
    #[command(flatten)]
    pub simulator: SimulatorFlags,
    /// Independent test draws of the test grid every model is scored on (default: 5).
    #[arg(long)]
    pub test_draws: Option<usize>,
    /// Training seeds of the 12-input rows (default: 3, quick: 1).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Only these rows of the protocol (keys as in report.json, e.g.
    /// direct-12,kinematic-12,cnn-bigru-12); the others are left out of the report.
    #[arg(long, value_delimiter = ',')]
    pub rows: Vec<String>,
    /// Skip the up-front time estimate.
    #[arg(long)]
    pub no_estimate: bool,
}

fn human(seconds: f64) -> String {
    if seconds < 120.0 {
        format!("{seconds:.0} s")
    } else if seconds < 7200.0 {
        format!("{:.0} min", seconds / 60.0)
    } else {
        format!("{:.1} h", seconds / 3600.0)
    }
}

/// Runs `fivebar reproduce`.
pub fn run(args: ReproduceArgs) -> anyhow::Result<()> {
    let mut p = if args.quick {
        Protocol::quick()
    } else {
        Protocol::full()
    };
    if args.training.apply(&mut p.train, args.quick)? {
        p.mode = ProtocolMode::Custom;
    }
    if let Some(path) = &args.simulator.profile {
        p.profile = crate::robot::profile::Profile::from_toml_file(path)
            .context("reading the simulator profile")?;
        p.profile_name = path.display().to_string();
        p.mode = ProtocolMode::Custom;
    }
    if let Some(t) = args.trials {
        p.trials_per_position = t;
        p.mode = ProtocolMode::Custom;
    }
    if let Some(s) = args.simulator.data_seed {
        p.data_seed = s;
        p.mode = ProtocolMode::Custom;
    }
    if let Some(k) = args.test_draws {
        if k == 0 {
            anyhow::bail!("--test-draws 0: at least 1 is needed (draw 0 is the test set)");
        }
        p.test_draws = k;
        p.mode = ProtocolMode::Custom;
    }
    if let Some(n) = args.seeds {
        if n == 0 {
            anyhow::bail!("--seeds 0: at least 1 training seed is needed");
        }
        p.set_seeds_12(n);
        p.mode = ProtocolMode::Custom;
    }
    if !args.rows.is_empty() {
        for k in &args.rows {
            if !p.rows.iter().any(|r| &r.key == k) {
                anyhow::bail!(
                    "--rows: no row {k:?} in the {} protocol (rows: {})",
                    p.mode,
                    p.rows
                        .iter()
                        .map(|r| r.key.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
        p.rows.retain(|r| args.rows.contains(&r.key));
        p.mode = ProtocolMode::Custom;
    }
    if args.trials == Some(0) {
        anyhow::bail!("--trials 0: at least 1 trial per training position is needed (0 would train on nothing)");
    }
    p.train
        .validate("command line")
        .context("checking the training config")?;
    p.validate().context("checking the protocol")?;
    eprintln!(
        "fivebar reproduce ({}): {} training positions x {} trials, {} test draws x {} positions, {} epochs, rows {} -> {}",
        p.mode,
        p.train_positions.len(),
        p.trials_per_position,
        p.test_draws,
        p.test_positions.len(),
        p.train.epochs,
        p.rows
            .iter()
            .map(|r| format!("{} x{}", r.key, r.seeds))
            .collect::<Vec<_>>()
            .join(", "),
        args.out.display()
    );
    if !args.no_estimate {
        let est = pipeline::estimate_seconds(&p)
            .context("timing a few simulated trials and training steps")?;
        eprintln!("estimated wall time: about {} (from timing a few trials and training steps; reused data and models are faster)", human(est));
    }
    let report = pipeline::reproduce(&p, &args.out).context("reproducing the paper")?;
    let (x, y) = crate::eval::paper::POOLED_RMSE_MM;
    for key in [&report.headline_row, &report.best_row] {
        if let Some(r) = report.row(key) {
            eprintln!(
                "{}{}: pooled RMSE X {:.2} mm [{:.2}, {:.2}], Y {:.2} mm [{:.2}, {:.2}] over {} test sequences{}",
                if *key == report.headline_row { "paper's model, " } else { "our best, " },
                r.label(),
                r.rmse_mm[0],
                r.rmse_ci95_mm[0][0],
                r.rmse_ci95_mm[0][1],
                r.rmse_mm[1],
                r.rmse_ci95_mm[1][0],
                r.rmse_ci95_mm[1][1],
                r.test_sequences,
                if r.seeds.len() > 1 {
                    format!(", mean of {} training seeds", r.seeds.len())
                } else {
                    String::new()
                }
            );
        }
        if report.best_row == report.headline_row {
            break;
        }
    }
    eprintln!(
        "paper, real robot: X {x:.2} mm, Y {y:.2} mm; report: {}",
        args.out.join("report.md").display()
    );
    eprintln!(
        "total wall time {}",
        human(report.run.wall_time_s.get("total").copied().unwrap_or(0.0))
    );
    Ok(())
}
