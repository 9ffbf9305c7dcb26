//! `fivebar floor`: the Cramér-Rao floor on the start position over the test
//! grid, its per-position map, and the cross-check with the Gauss-Newton
//! physics baseline (see `crate::floor`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use crate::floor::fit::FitOptions;
use crate::floor::CROSS_CHECK_POSITIONS_MM;
use crate::floor::{
    cross_check, pooled_floor, CrossCheckRow, Estimator, FloorOptions, FloorReport,
};
use crate::robot::profile::Profile;

/// Noise draws per cross-check position (full / quick).
pub(crate) const CROSS_CHECK_DRAWS: usize = 50;
pub(crate) const CROSS_CHECK_DRAWS_QUICK: usize = 10;

/// Arguments of `fivebar floor`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  fivebar floor --out floor                 # paper profile, test grid, cross-check 5 x 50 draws\n  fivebar floor --quick --json              # cross-check 5 x 10 draws, JSON on stdout\n  fivebar floor --profile my.toml --out f\n\n\
Bounds the start position (x0, y0) of one trial from its Fx, Fy, enc1, enc2 with every\n\
per-trial nuisance of the profile unknown (profile priors) and no prior on the start.\n\
Writes DIR/floor.json and DIR/floor_map.{png,svg}."
)]
pub struct FloorArgs {
    /// Simulator profile (TOML); default: the built-in paper profile.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Output folder for floor.json and the map (default: floor).
    #[arg(long, default_value = "floor")]
    pub out: PathBuf,
    /// Cross-check with 10 noise draws per position instead of 50.
    #[arg(long)]
    pub quick: bool,
    /// Noise draws per cross-check position (overrides --quick's 10 and the default 50).
    #[arg(long)]
    pub draws: Option<usize>,
    /// Print floor.json to stdout instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Instead of the cross-check: the floor without the torque ripple, and
    /// at the cross-check positions the ripple's aliases (their gaps, the
    /// Hammersley-Chapman-Robbins bound beside them, the capture radius and
    /// the chance of locking onto a wrong peak); writes DIR/ambiguity.json.
    #[arg(long)]
    pub ambiguity: bool,
}

/// `ambiguity.json`.
#[derive(serde::Serialize)]
struct AmbiguityFile<'a> {
    profile: String,
    /// The floor of the profile and of its copy without the torque ripple
    /// (`drive.ripple_fraction = 0`): the configuration-dependent dynamics
    /// alone, what a reader that does not use the ripple's phase can reach.
    floor_pooled_mm: [f64; 2],
    ripple_free_pooled_mm: [f64; 2],
    ripple_free: &'a FloorReport,
    positions: &'a [crate::floor::ambiguity::PositionAmbiguity],
    seconds: f64,
    threads: usize,
    load_average: Option<String>,
}

/// Runs `fivebar floor --ambiguity`.
fn run_ambiguity(args: &FloorArgs, profile: &Profile) -> anyhow::Result<()> {
    use crate::floor::ambiguity::{position_ambiguity, AmbiguityOptions};
    let t0 = Instant::now();
    let opts = FloorOptions::default();
    let report = pooled_floor(profile, &opts)?;
    let mut smooth = profile.clone();
    smooth.drive.ripple_fraction = 0.0;
    let free = pooled_floor(&smooth, &opts)?;
    let model = crate::floor::model::TrialModel::new(profile);
    let amb = AmbiguityOptions::default();
    let positions = CROSS_CHECK_POSITIONS_MM
        .iter()
        .map(|&p| position_ambiguity(&model, p, &amb, report.rel_steps[0]))
        .collect::<Result<Vec<_>, _>>()?;
    let seconds = t0.elapsed().as_secs_f64();
    let file = AmbiguityFile {
        profile: format!("{} rev {}", report.profile, report.profile_revision),
        floor_pooled_mm: report.pooled_mm,
        ripple_free_pooled_mm: free.pooled_mm,
        ripple_free: &free,
        positions: &positions,
        seconds,
        threads: rayon::current_num_threads(),
        load_average: load_average(),
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let json = serde_json::to_string_pretty(&file)? + "\n";
    let path = args.out.join("ambiguity.json");
    crate::fsio::write_atomic(&path, json.as_bytes())?;
    if args.json {
        print!("{json}");
        return Ok(());
    }
    let range = |r: &FloorReport, a: usize| {
        r.positions
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), p| {
                (lo.min(p.sigma_mm[a]), hi.max(p.sigma_mm[a]))
            })
    };
    let (fx, fy) = (range(&free, 0), range(&free, 1));
    println!(
        "Floor on the start, profile {}: X {:.5} mm, Y {:.5} mm; without the torque ripple X {:.5} mm, Y {:.5} mm (per position X {:.4}-{:.4}, Y {:.4}-{:.4} mm)",
        file.profile,
        report.pooled_mm[0],
        report.pooled_mm[1],
        free.pooled_mm[0],
        free.pooled_mm[1],
        fx.0,
        fx.1,
        fy.0,
        fy.1
    );
    let sigmas: Vec<String> = amb
        .sigma0_mm
        .iter()
        .map(|s| format!("P(lock) s0 = {s} mm"))
        .collect();
    println!(
        "| position (mm) | CRB X, Y (um) | nearest alias (mm) | smallest gap (chi2) | P(noise picks it) | HCR X, Y (um) | capture radius (mm) | {} |",
        sigmas.join(" | ")
    );
    println!(
        "|---|---|---:|---:|---:|---|---:|{}",
        "---:|".repeat(sigmas.len())
    );
    for p in &positions {
        let nearest = p
            .aliases
            .iter()
            .map(|a| a.offset_mm)
            .filter(|d| *d > amb.returned_mm)
            .fold(f64::INFINITY, f64::min);
        println!(
            "| ({:.0}, {:.0}) | {:.2}, {:.2} | {:.1} | {:.3e} | {:.1e} | {:.2}, {:.2} | {:.1} | {} |",
            p.x_mm,
            p.y_mm,
            1e3 * p.crb_mm[0],
            1e3 * p.crb_mm[1],
            nearest,
            p.smallest_gap,
            p.p_noise_flip,
            1e3 * p.hcr_mm[0],
            1e3 * p.hcr_mm[1],
            p.capture_radius_mm,
            p.p_lock
                .iter()
                .map(|l| format!("{:.1e}", l[1]))
                .collect::<Vec<_>>()
                .join(" | ")
        );
    }
    println!(
        "{seconds:.0} s on {} threads (load average {}); wrote {}",
        file.threads,
        file.load_average.as_deref().unwrap_or("?"),
        path.display()
    );
    Ok(())
}

#[derive(serde::Serialize)]
struct FloorFile<'a> {
    floor: &'a FloorReport,
    /// The physics baseline (search from the training grid, no test-grid knowledge).
    cross_check: &'a [CrossCheckRow],
    /// Gauss-Newton from the grid point (knows the grid; attainability of the bound).
    cross_check_local: &'a [CrossCheckRow],
    cross_check_draws: usize,
    cross_check_seed: u64,
    start_guess: &'static str,
    seconds: f64,
    minutes: f64,
    threads: usize,
    load_average: Option<String>,
}

/// The load averages of /proc/loadavg (1, 5, 15 min), for timings.
pub(crate) fn load_average() -> Option<String> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
}

/// Runs `fivebar floor`.
pub fn run(args: FloorArgs) -> anyhow::Result<()> {
    let profile = match &args.profile {
        Some(p) => Profile::from_toml_file(p).context("reading the simulator profile")?,
        None => Profile::paper(),
    };
    if args.ambiguity {
        return run_ambiguity(&args, &profile);
    }
    let t0 = Instant::now();
    let report = pooled_floor(&profile, &FloorOptions::default())?;
    let t_floor = t0.elapsed().as_secs_f64();
    let draws = args.draws.unwrap_or(if args.quick {
        CROSS_CHECK_DRAWS_QUICK
    } else {
        CROSS_CHECK_DRAWS
    });
    let check = |estimator| {
        cross_check(
            &profile,
            &CROSS_CHECK_POSITIONS_MM,
            draws,
            &FitOptions::default(),
            report.rel_steps[0],
            estimator,
        )
    };
    let t1 = Instant::now();
    let rows = check(Estimator::Baseline)?;
    let t_baseline = t1.elapsed().as_secs_f64();
    let local = check(Estimator::Local)?;
    let seconds = t0.elapsed().as_secs_f64();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    crate::plot::floor::floor_map(
        &args.out.join("floor_map"),
        &report,
        crate::eval::GRID_STEP_MM,
    )?;
    let file = FloorFile {
        floor: &report,
        cross_check: &rows,
        cross_check_local: &local,
        cross_check_draws: draws,
        cross_check_seed: crate::floor::CROSS_CHECK_SEED,
        start_guess:
            "best of the 152 training-grid points (nuisances at prior means), then Gauss-Newton",
        seconds,
        minutes: seconds / 60.0,
        threads: rayon::current_num_threads(),
        load_average: load_average(),
    };
    let json = serde_json::to_string_pretty(&file)?;
    crate::fsio::write_atomic(&args.out.join("floor.json"), json.as_bytes())?;
    if args.json {
        println!("{json}");
        return Ok(());
    }
    println!(
        "Cramér-Rao floor on the start (x0, y0), one trial, profile {} rev {}, {} positions:",
        report.profile,
        report.profile_revision,
        report.positions.len()
    );
    println!(
        "  pooled floor  X {:.5} mm  Y {:.5} mm   (step {:e}; step {:e}: X {:.5} Y {:.5}; largest variance disagreement {:.2e})",
        report.pooled_mm[0],
        report.pooled_mm[1],
        report.rel_steps[0],
        report.rel_steps[1],
        report.pooled_alt_mm[0],
        report.pooled_alt_mm[1],
        report.max_step_disagreement
    );
    let (lo, hi) =
        report
            .positions
            .iter()
            .fold(([f64::INFINITY; 2], [0.0f64; 2]), |(lo, hi), p| {
                (
                    [lo[0].min(p.sigma_mm[0]), lo[1].min(p.sigma_mm[1])],
                    [hi[0].max(p.sigma_mm[0]), hi[1].max(p.sigma_mm[1])],
                )
            });
    println!(
        "  per position  X {:.5}-{:.5} mm  Y {:.5}-{:.5} mm; {} position(s) stopped by the watchdog; {:.1} s",
        lo[0], hi[0], lo[1], hi[1], report.stopped_positions, t_floor
    );
    println!(
        "Cross-check 1, the physics baseline (training-grid search, ripple aliases, Gauss-Newton), {draws} noise draws per position, {t_baseline:.0} s:"
    );
    print_rows(&rows);
    println!("Cross-check 2, Gauss-Newton from the grid point (knows the grid: is the bound attainable?):");
    print_rows(&local);
    println!(
        "{:.2} min on {} threads (load average {}); wrote {}/floor.json, floor_map.png, floor_map.svg",
        seconds / 60.0,
        rayon::current_num_threads(),
        file.load_average.as_deref().unwrap_or("?"),
        args.out.display()
    );
    Ok(())
}

fn print_rows(rows: &[CrossCheckRow]) {
    println!("| position (mm) | fits (failed) | RMSE X | bound X | ratio X | RMSE Y | bound Y | ratio Y | mean err X, Y | converged |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        println!(
            "| ({:.0}, {:.0}) | {} ({}) | {:.5} | {:.5} | {:.2} | {:.5} | {:.5} | {:.2} | {:+.5}, {:+.5} | {} |",
            r.x_mm,
            r.y_mm,
            r.draws,
            r.failed,
            r.rmse_mm[0],
            r.bound_mm[0],
            r.ratio[0],
            r.rmse_mm[1],
            r.bound_mm[1],
            r.ratio[1],
            r.mean_error_mm[0],
            r.mean_error_mm[1],
            r.converged
        );
    }
}
