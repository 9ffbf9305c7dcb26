//! `fivebar identify` (**ours**): a robot's physical parameters fitted to its
//! labelled trials, as a profile the physics estimator can use
//! ([`crate::floor::identify`]).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};

use crate::floor::identify::identify;
use crate::robot::profile::Profile;

/// Arguments of `fivebar identify`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar identify --data robot/train.safetensors --every 8 --out ident\n  fivebar hybrid --model M.safetensors --data robot --physics-profile ident/identified.toml --out hybrid\n\n\
Fits masses and inertias, link lengths and the torque ripple's amplitude (each with its\n\
tolerance as a prior around the base profile's value) and every trial's nuisances to\n\
labelled trials. Writes DIR/identified.toml, identify.json and identify.md."
)]
pub struct IdentifyArgs {
    /// Labelled trials (a data set; its x, y at t = 0 is each trial's start).
    #[arg(long)]
    pub data: PathBuf,
    /// The nominal profile (default: the built-in paper profile).
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// The true profile, to print beside the identified values (a simulated
    /// robot; default: the data set's own if it differs from the base).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Use every n-th trial.
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Gauss-Newton iterations at most.
    #[arg(long, default_value_t = 20)]
    pub max_iterations: usize,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `fivebar identify`.
pub fn run(args: IdentifyArgs) -> anyhow::Result<()> {
    if args.every == 0 {
        bail!("--every 0: 1 uses every trial");
    }
    let base = match &args.profile {
        Some(p) => Profile::from_toml_file(p).context("reading --profile")?,
        None => Profile::paper(),
    };
    let ds = crate::data::store::Dataset::read(&args.data).context("reading the data set")?;
    super::logs::require_labels(ds.is_labelled(), &args.data, "identify")?;
    let truth = match (&args.truth, &ds.profile) {
        (Some(p), _) => Some(Profile::from_toml_file(p).context("reading --truth")?),
        (None, Some(text)) => Some(
            Profile::from_toml_str(text, "the data's profile")
                .context("reading the data's simulator profile")?,
        ),
        (None, None) => None,
    };
    let trials: Vec<_> = ds.trials.iter().step_by(args.every).cloned().collect();
    let t0 = Instant::now();
    let id = identify(&base, &trials, truth.as_ref(), args.max_iterations)
        .map_err(anyhow::Error::msg)
        .context("identifying")?;
    let seconds = t0.elapsed().as_secs_f64();
    let mut profile = id.profile.clone();
    profile.name = format!("{}-identified", base.name);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut md = format!(
        "# Identified from {} ({} trials, every {})\n\nBase profile {}; {} Gauss-Newton iterations, cost {:.4e} -> {:.4e}, {:.0} s on {} threads.\n\n\
         | parameter | nominal | identified | sigma | true |\n|---|---:|---:|---:|---:|\n",
        args.data.display(),
        id.trials,
        args.every,
        base.stamp(),
        id.iterations,
        id.cost_start,
        id.cost,
        seconds,
        rayon::current_num_threads()
    );
    for p in &id.params {
        md.push_str(&format!(
            "| {} | {:.6e} | {:.6e} | {:.1e} | {} |\n",
            p.name,
            p.nominal,
            p.identified,
            p.sigma,
            p.truth
                .map(|t| format!("{t:.6e}"))
                .unwrap_or_else(|| "-".into())
        ));
    }
    let json = serde_json::to_string_pretty(&id)? + "\n";
    for (name, text) in [
        ("identified.toml", profile.to_toml()),
        ("identify.json", json),
        ("identify.md", md.clone()),
    ] {
        let path = args.out.join(name);
        crate::fsio::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    print!("{md}");
    println!("wrote {}", args.out.join("identified.toml").display());
    Ok(())
}
