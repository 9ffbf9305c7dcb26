//! `fivebar perturb`: a data set's trials as a real logger records them (time-stamp
//! jitter, dropped samples, a force bias, more force noise), to test a model on
//! them with `fivebar evaluate`.

use crate::data::logger::LoggerEffects;
use crate::data::store::Dataset;
use anyhow::{bail, Context};
use std::path::PathBuf;

/// Arguments of `fivebar perturb`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  fivebar perturb --data data/test.safetensors --out jitter.safetensors --jitter 0.25\n  fivebar perturb --data data/test.safetensors --out bias.safetensors --bias-fx 0.2\n  fivebar evaluate --model M.safetensors --data jitter.safetensors --out eval/jitter\n\n\
Another sample rate is a simulator profile with another `trial.record_rate_hz`\n\
(`fivebar simulate --profile`). Trial k's effects are drawn from the stream\n\
derive(seed, [k]) (src/seed.rs): the same seed gives the same file."
)]
pub struct PerturbArgs {
    /// The data set (.safetensors).
    #[arg(long)]
    pub data: PathBuf,
    /// The perturbed data set to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Time-stamp jitter: each stamp moves by a uniform draw in +-F sample
    /// periods (the values stay those of the sampling instants); F < 0.5.
    #[arg(long, default_value_t = 0.0, value_name = "F")]
    pub jitter: f64,
    /// Each sample is dropped with probability P (at most 0.5).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub drop: f64,
    /// Added to Fx, N.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "N",
        allow_hyphen_values = true
    )]
    pub bias_fx: f64,
    /// Added to Fy, N.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "N",
        allow_hyphen_values = true
    )]
    pub bias_fy: f64,
    /// White noise added to Fx and Fy, N RMS per sample (the paper profile's
    /// sensor has 0.02: 0.0346 more makes 4x its variance).
    #[arg(long, default_value_t = 0.0, value_name = "N")]
    pub noise_rms: f64,
    /// Seed of the effects' draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub(crate) fn run(args: PerturbArgs) -> anyhow::Result<()> {
    let effects = LoggerEffects {
        jitter: args.jitter,
        drop: args.drop,
        bias_n: [args.bias_fx, args.bias_fy],
        noise_rms_n: args.noise_rms,
    };
    if let Err(e) = effects.validate() {
        bail!("{e}");
    }
    let mut ds =
        Dataset::read(&args.data).with_context(|| format!("reading {}", args.data.display()))?;
    for (k, t) in ds.trials.iter_mut().enumerate() {
        *t = effects.apply(t, crate::seed::derive(args.seed, &[k as u64]));
    }
    ds.write(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "{} trials of {} with {effects:?} written to {}",
        ds.trials.len(),
        args.data.display(),
        args.out.display()
    );
    Ok(())
}
