//! `fivebar sweep`: the payload x torque robustness study (see
//! `eval::sweep`).

use std::path::PathBuf;

use anyhow::{bail, Context};

use super::flags::SimulatorFlags;
use crate::eval::sweep::{self, SweepSpec};

/// Arguments of `fivebar sweep`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  fivebar sweep --payload-kg 0.8,1.6,3.2 --torque-nm 1.5,2.0,2.5 --quick --out sweep\n  fivebar sweep ... --out sweep --shard 0/4      # one slice of the jobs (10 jobs for 3 x 3: 9 conditions, the mixed model)\n  fivebar sweep ... --out sweep --merge          # table, heat maps and JSON from every slice's results\n\nA finished job (conditions/<name>/result.json, mixed/result.json) is kept and a\nmodel's checkpoint resumed, so an interrupted sweep continues where it stopped.\nWithout --shard every job runs and the results are merged."
)]
pub struct SweepArgs {
    /// Payload masses, kg, comma separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub payload_kg: Vec<f64>,
    /// Command torques T, N m, comma separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub torque_nm: Vec<f64>,
    /// Output folder: conditions/, default/, mixed/, figures/, sweep.md, sweep.json.
    #[arg(long)]
    pub out: PathBuf,
    /// `reproduce --quick`'s training (6 trials per position, 25 epochs) and one test draw per condition.
    #[arg(long)]
    pub quick: bool,
    #[command(flatten)]
    pub simulator: SimulatorFlags,
    /// Run only slice I of N of the jobs (I from 0), e.g. a Slurm array task: --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT".
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Only merge the jobs' results (refused while one is missing).
    #[arg(long, conflicts_with = "shard")]
    pub merge: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

fn parse_shard(s: &str) -> anyhow::Result<(usize, usize)> {
    let bad = || format!("--shard {s:?}: expected I/N with 0 <= I < N, e.g. 0/4");
    let (i, n) = s.split_once('/').with_context(bad)?;
    let i: usize = i.trim().parse().ok().with_context(bad)?;
    let n: usize = n.trim().parse().ok().with_context(bad)?;
    if n == 0 || i >= n {
        bail!(bad());
    }
    Ok((i, n))
}

/// Runs `fivebar sweep`.
pub fn run(args: SweepArgs) -> anyhow::Result<()> {
    let mut spec = if args.quick {
        SweepSpec::quick(args.payload_kg.clone(), args.torque_nm.clone())
    } else {
        SweepSpec::full(args.payload_kg.clone(), args.torque_nm.clone())
    };
    if let Some(p) = &args.simulator.profile {
        spec.base = crate::robot::profile::Profile::from_toml_file(p)
            .with_context(|| format!("reading the profile {}", p.display()))?;
    }
    if let Some(s) = args.simulator.data_seed {
        spec.data_seed = s;
    }
    spec.progress = !args.quiet;
    spec.validate()?;
    let all = sweep::jobs(&spec);
    if !args.merge {
        let jobs = match &args.shard {
            Some(s) => {
                let (i, n) = parse_shard(s)?;
                sweep::shard(&all, i, n)
            }
            None => all.clone(),
        };
        let t0 = std::time::Instant::now();
        eprintln!(
            "sweep: {} condition(s) + the mixed model; running {} of {} job(s) into {}",
            spec.conditions().len(),
            jobs.len(),
            all.len(),
            args.out.display()
        );
        sweep::run(&spec, &args.out, &jobs)?;
        eprintln!(
            "sweep: jobs done in {:.1} min",
            t0.elapsed().as_secs_f64() / 60.0
        );
        if args.shard.is_some() {
            eprintln!("sweep: merge the slices with the same arguments and --merge");
            return Ok(());
        }
    }
    let report = sweep::merge(&spec, &args.out)?;
    print!("{}", sweep::markdown(&report));
    eprintln!("wrote {}", args.out.join("sweep.md").display());
    Ok(())
}
