//! `fivebar hybrid` (**ours**): a network's start estimate refined by the
//! physics model. The ensemble's start of each labelled trial (as `fivebar
//! rehome` gives it) starts Gauss-Newton on the full trial model (the start,
//! torque gains, Coulomb scales, force biases, encoder offsets;
//! [`crate::floor::fit::fit_local`]) of a profile: the data's own (the exact
//! model) or another (a model that is wrong about the robot). Scored against
//! the true start and the local Cramér-Rao bound of that model: the ripple's
//! capture radius is 4-6 mm (`fivebar floor --ambiguity`), so a start within
//! it should come back to the bound, one beyond it lands on a wrong peak.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use rayon::prelude::*;
use serde::Serialize;

use crate::floor::fit::{fit_local, FitOptions};
use crate::floor::model::TrialModel;
use crate::floor::position_bound;
use crate::robot::profile::Profile;

/// A refined start farther than this from the truth is on a wrong peak, mm
/// (the bound is micrometres, the ripple's aliases 11-15 mm apart).
pub const WRONG_PEAK_MM: f64 = 1.0;

/// Arguments of `fivebar hybrid`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  fivebar hybrid --model A.safetensors B.safetensors --data data --out hybrid\n  fivebar hybrid --model A.safetensors --data robot_instance_data --physics-profile fixtures/profiles/paper.toml --out hybrid-nominal\n\n\
Writes DIR/hybrid.md, hybrid.json and sequences.csv: per labelled trial the network's start\n\
error, the refined start's error, the local bound at its position, whether the refinement\n\
landed on a wrong peak (more than 1 mm off) and its time."
)]
pub struct HybridArgs {
    /// The network(s) whose start starts the refinement (several: their ensemble).
    #[arg(long, required = true, num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// Labelled data: data-set files or folders of test draws.
    #[arg(long, required = true, num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// The profile of the physics model (default: the data's own, the exact
    /// model; give the nominal profile on a robot instance's data to see what
    /// a wrong model costs).
    #[arg(long)]
    pub physics_profile: Option<PathBuf>,
    /// Refine every n-th trial only (1: all).
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Gauss-Newton iterations at most (a converged fit takes 4-15).
    #[arg(long, default_value_t = 100)]
    pub max_iterations: usize,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub log: super::logs::LogArgs,
}

/// One refined trial.
#[derive(Clone, Debug, Serialize)]
pub struct HybridRow {
    pub draw: usize,
    pub position_index: usize,
    pub trial_index: usize,
    pub truth_mm: [f64; 2],
    /// The network's start error, mm.
    pub network_error_mm: [f64; 2],
    /// The refined start's error, mm.
    pub hybrid_error_mm: [f64; 2],
    /// The local bound at the trial's grid point (sqrt variance), mm.
    pub crb_mm: [f64; 2],
    pub wrong_peak: bool,
    pub converged: bool,
    pub iterations: usize,
    pub seconds: f64,
}

/// The summary of `fivebar hybrid`.
#[derive(Clone, Debug, Serialize)]
pub struct HybridSummary {
    pub trials: usize,
    pub network_rmse_mm: [f64; 2],
    pub hybrid_rmse_mm: [f64; 2],
    /// Trials whose refinement landed on a wrong peak, and of them those whose
    /// network start was more than 4 mm off (the smallest capture radius).
    pub wrong_peak: usize,
    pub wrong_peak_far_start: usize,
    /// Over the trials on the true peak: RMSE, pooled bound
    /// (sqrt of the mean bound variance), their ratio.
    pub on_peak_rmse_mm: [f64; 2],
    pub on_peak_crb_mm: [f64; 2],
    pub on_peak_ratio: [f64; 2],
    /// Share of all trials with |error| <= 1.25 x 1.96 bound on both axes
    /// (what a 95 % interval 25 % wider than the bound's holds).
    pub within_bound_share: f64,
    pub seconds_per_trial: f64,
}

/// `hybrid.json`.
#[derive(Serialize)]
struct HybridFile<'a> {
    models: Vec<String>,
    data: Vec<String>,
    data_profile: Option<String>,
    physics_profile: String,
    every: usize,
    summary: &'a HybridSummary,
    threads: usize,
    load_average: Option<String>,
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// The summary of `rows`.
pub fn summarise(rows: &[HybridRow]) -> HybridSummary {
    let axis = |f: &dyn Fn(&HybridRow) -> f64| rms(&rows.iter().map(f).collect::<Vec<_>>());
    let on: Vec<&HybridRow> = rows.iter().filter(|r| !r.wrong_peak).collect();
    let on_axis = |f: &dyn Fn(&HybridRow) -> f64| rms(&on.iter().map(|r| f(r)).collect::<Vec<_>>());
    let on_rmse = [
        on_axis(&|r| r.hybrid_error_mm[0]),
        on_axis(&|r| r.hybrid_error_mm[1]),
    ];
    let on_crb = [on_axis(&|r| r.crb_mm[0]), on_axis(&|r| r.crb_mm[1])];
    HybridSummary {
        trials: rows.len(),
        network_rmse_mm: [
            axis(&|r| r.network_error_mm[0]),
            axis(&|r| r.network_error_mm[1]),
        ],
        hybrid_rmse_mm: [
            axis(&|r| r.hybrid_error_mm[0]),
            axis(&|r| r.hybrid_error_mm[1]),
        ],
        wrong_peak: rows.len() - on.len(),
        wrong_peak_far_start: rows
            .iter()
            .filter(|r| r.wrong_peak && r.network_error_mm[0].hypot(r.network_error_mm[1]) > 4.0)
            .count(),
        on_peak_rmse_mm: on_rmse,
        on_peak_crb_mm: on_crb,
        on_peak_ratio: [on_rmse[0] / on_crb[0], on_rmse[1] / on_crb[1]],
        within_bound_share: rows
            .iter()
            .filter(|r| (0..2).all(|a| r.hybrid_error_mm[a].abs() <= 1.25 * 1.96 * r.crb_mm[a]))
            .count() as f64
            / rows.len().max(1) as f64,
        seconds_per_trial: rows.iter().map(|r| r.seconds).sum::<f64>() / rows.len().max(1) as f64,
    }
}

/// Runs `fivebar hybrid`.
pub fn run(args: HybridArgs) -> anyhow::Result<()> {
    if args.every == 0 {
        bail!("--every 0: 1 refines every trial");
    }
    let mut members = super::rehome::load_members(&args.model)?;
    let files = super::evaluate::draw_files(&args.data)?;
    let draws = super::evaluate::read_draws(&files, &args.log.format()?, "hybrid")?;
    let data_profile = draws.first().and_then(|d| d.profile.clone());
    let physics = match (&args.physics_profile, &data_profile) {
        (Some(p), _) => Profile::from_toml_file(p).context("reading --physics-profile")?,
        (None, Some(text)) => Profile::from_toml_str(text, "the data's profile")
            .context("reading the data's simulator profile")?,
        (None, None) => bail!(
            "the data carry no simulator profile (imported logs): give the physics model's with --physics-profile"
        ),
    };
    let model = TrialModel::new(&physics);
    let mut jobs = Vec::new();
    let mut seen = 0usize;
    for (d, ds) in draws.iter().enumerate() {
        for (i, t) in ds.trials.iter().enumerate() {
            seen += 1;
            if !(seen - 1).is_multiple_of(args.every) {
                continue;
            }
            let s = crate::rehome::trial_start(&mut members, t, i)
                .with_context(|| format!("{}: trial {i}", files[d].display()))?;
            jobs.push((d, t, s.start_mm));
        }
    }
    // The bound once per grid point.
    let mut points: Vec<(f64, f64)> = Vec::new();
    for (_, t, _) in &jobs {
        let p = (t.meta.grid_x_mm, t.meta.grid_y_mm);
        if !points.contains(&p) {
            points.push(p);
        }
    }
    let bounds: Vec<[f64; 2]> = points
        .par_iter()
        .map(|&p| position_bound(&model, p, 1e-2).map(|(v, _, _)| [v[0].sqrt(), v[1].sqrt()]))
        .collect::<Result<_, _>>()?;
    let opts = FitOptions {
        max_iterations: args.max_iterations,
        ..FitOptions::default()
    };
    let t0 = Instant::now();
    let rows: Vec<HybridRow> = jobs
        .par_iter()
        .map(|&(d, t, start)| {
            let t1 = Instant::now();
            let f = fit_local(&model, t, (start[0], start[1]), &opts)
                .with_context(|| format!("draw {d}, position {}", t.meta.position_index))?;
            let truth = [t.meta.start_x_mm, t.meta.start_y_mm];
            let e = [f.theta[0] - truth[0], f.theta[1] - truth[1]];
            let k = points
                .iter()
                .position(|p| *p == (t.meta.grid_x_mm, t.meta.grid_y_mm))
                .unwrap_or(0);
            Ok(HybridRow {
                draw: d,
                position_index: t.meta.position_index,
                trial_index: t.meta.trial_index,
                truth_mm: truth,
                network_error_mm: [start[0] - truth[0], start[1] - truth[1]],
                hybrid_error_mm: e,
                crb_mm: bounds[k],
                wrong_peak: e[0].hypot(e[1]) > WRONG_PEAK_MM,
                converged: f.converged,
                iterations: f.iterations,
                seconds: t1.elapsed().as_secs_f64(),
            })
        })
        .collect::<anyhow::Result<_>>()?;
    let wall = t0.elapsed().as_secs_f64();
    let s = summarise(&rows);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let stamp = physics.stamp();
    let file = HybridFile {
        models: args.model.iter().map(|m| m.display().to_string()).collect(),
        data: files.iter().map(|f| f.display().to_string()).collect(),
        data_profile: draws
            .first()
            .and_then(|d| d.profile_stamp.as_ref())
            .map(|p| p.to_string()),
        physics_profile: stamp.to_string(),
        every: args.every,
        summary: &s,
        threads: rayon::current_num_threads(),
        load_average: super::floor::load_average(),
    };
    let md = format!(
        "# Network start, physics refinement\n\n\
         Models: {}. Data: {} ({}). Physics model: {}. {} trials (every {}), {:.2} s per trial, {:.0} s wall on {} threads.\n\n\
         | | X (mm) | Y (mm) |\n|---|---:|---:|\n\
         | network start, RMSE | {:.4} | {:.4} |\n\
         | refined, RMSE | {:.4} | {:.4} |\n\
         | refined on the true peak ({} trials), RMSE | {:.5} | {:.5} |\n\
         | local bound there (pooled) | {:.5} | {:.5} |\n\
         | ratio | {:.2} | {:.2} |\n\n\
         On a wrong peak (more than {WRONG_PEAK_MM} mm off): {} of {} trials ({} of them started more than 4 mm off). \
         Within 1.25 x 1.96 bounds on both axes: {:.1} % of the trials.\n",
        file.models.join(", "),
        file.data.join(", "),
        file.data_profile.as_deref().unwrap_or("no profile"),
        file.physics_profile,
        s.trials,
        args.every,
        s.seconds_per_trial,
        wall,
        file.threads,
        s.network_rmse_mm[0],
        s.network_rmse_mm[1],
        s.hybrid_rmse_mm[0],
        s.hybrid_rmse_mm[1],
        s.trials - s.wrong_peak,
        s.on_peak_rmse_mm[0],
        s.on_peak_rmse_mm[1],
        s.on_peak_crb_mm[0],
        s.on_peak_crb_mm[1],
        s.on_peak_ratio[0],
        s.on_peak_ratio[1],
        s.wrong_peak,
        s.trials,
        s.wrong_peak_far_start,
        100.0 * s.within_bound_share
    );
    let mut csv = String::from("draw,position_index,trial_index,x_true_mm,y_true_mm,net_err_x_mm,net_err_y_mm,hybrid_err_x_mm,hybrid_err_y_mm,crb_x_mm,crb_y_mm,wrong_peak,converged,iterations,seconds\n");
    for r in &rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{:.6},{:.6},{:.8},{:.8},{:.8},{:.8},{},{},{},{:.3}\n",
            r.draw,
            r.position_index,
            r.trial_index,
            r.truth_mm[0],
            r.truth_mm[1],
            r.network_error_mm[0],
            r.network_error_mm[1],
            r.hybrid_error_mm[0],
            r.hybrid_error_mm[1],
            r.crb_mm[0],
            r.crb_mm[1],
            r.wrong_peak,
            r.converged,
            r.iterations,
            r.seconds
        ));
    }
    let json = serde_json::to_string_pretty(&file)? + "\n";
    for (name, text) in [
        ("hybrid.md", md.as_str()),
        ("hybrid.json", json.as_str()),
        ("sequences.csv", csv.as_str()),
    ] {
        let path = args.out.join(name);
        crate::fsio::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    print!("{md}");
    println!("wrote {}", args.out.join("hybrid.md").display());
    Ok(())
}
