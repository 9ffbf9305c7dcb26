//! `fivebar simulate`, `export-csv`, `import` and `plot-trials`: make the paper's
//! data sets with the simulator, move trials between data sets and CSV, and look
//! at a few trials.

use crate::data::csv::{trial_to_csv, trials_to_csv};
use crate::data::store::{Dataset, DatasetKind};
use crate::robot::experiment::{simulate_positions, summarize, Grid, Summary};
use crate::robot::profile::Profile;
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};

/// Arguments of `fivebar simulate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  fivebar simulate --out data                        # the paper's data set, data seed 2026\n  fivebar simulate --out data --test-draws 5         # and four more independent test draws\n  fivebar simulate --out data/small --seed 7 --train-trials 6\n\n\
Seed rule (src/seed.rs): data seed S gives the training set seed S and test draw k the\n\
seed derive(S, [1 + k]); draw 0 is test.safetensors, draw k >= 1 test_<k>.safetensors.\n\
`fivebar reproduce --data-seed S` builds its data/ with the same rule, so both write the\n\
same files bit for bit and a published model can be re-evaluated on its own test draws."
)]
pub struct SimulateArgs {
    /// Simulator profile (TOML); default: the built-in paper profile.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Output directory for `train.safetensors`, `test.safetensors` and `test_<k>.safetensors`.
    #[arg(long)]
    pub out: PathBuf,
    /// Data seed (the seed rule above).
    #[arg(long, default_value_t = crate::seed::DEFAULT_DATA_SEED)]
    pub seed: u64,
    /// Trials per training position (paper: 50).
    #[arg(long, default_value_t = crate::eval::paper::TRIALS_PER_POSITION)]
    pub train_trials: usize,
    /// Trials per test position in each test draw (paper: 1).
    #[arg(long, default_value_t = 1)]
    pub test_trials: usize,
    /// Independent test draws of the test grid (draw 0 is test.safetensors).
    #[arg(long, default_value_t = 1)]
    pub test_draws: usize,
    /// Where the test trials start: `grid` (the paper's 126 test positions),
    /// `uniform:N` (N positions drawn uniformly in the test grid's rectangle,
    /// X -170..170 mm, Y -370..-250 mm, from the data seed: a validation set of
    /// positions that are neither training nor test positions) or a CSV file of
    /// positions with columns x_mm,y_mm.
    #[arg(long, default_value = "grid")]
    pub test_positions: String,
    /// Also draw a figure of a few training trials to DIR/trials.png.
    #[arg(long)]
    pub figures: bool,
}

/// The stream of the data seed that draws `uniform:N` test positions (test
/// draws use streams 1 + k, so this one is far from them).
pub const UNIFORM_POSITIONS_STREAM: u64 = 0x706f_7369_7469_6f6e;

/// The test grid's rectangle, mm: X from, to; Y from, to.
pub const TEST_AREA_MM: [[f64; 2]; 2] = [[-170.0, 170.0], [-370.0, -250.0]];

/// The test positions `spec` names (see [`SimulateArgs::test_positions`]).
pub fn test_positions(spec: &str, data_seed: u64) -> anyhow::Result<Grid> {
    if spec == "grid" {
        return Ok(Grid::Test);
    }
    if let Some(n) = spec.strip_prefix("uniform:") {
        let n: usize = n
            .parse()
            .ok()
            .filter(|&n| n > 0)
            .with_context(|| format!("--test-positions {spec}: N must be a positive count"))?;
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(crate::seed::derive(
            data_seed,
            &[UNIFORM_POSITIONS_STREAM],
        ));
        let [[x0, x1], [y0, y1]] = TEST_AREA_MM;
        let v = (0..n)
            .map(|_| {
                let x = x0 + (x1 - x0) * rng.gen::<f64>();
                let y = y0 + (y1 - y0) * rng.gen::<f64>();
                // 0.01 mm: a position a CSV log and a figure can name exactly.
                ((x * 100.0).round() / 100.0, (y * 100.0).round() / 100.0)
            })
            .collect();
        return Ok(Grid::Custom(v));
    }
    let path = Path::new(spec);
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--test-positions {spec}: reading the positions (a CSV file with columns x_mm,y_mm, or `grid`, or `uniform:N`)"))?;
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers = rdr
        .headers()
        .with_context(|| format!("{}: reading the header", path.display()))?
        .clone();
    let col = |name: &str| {
        headers.iter().position(|h| h == name).with_context(|| {
            format!(
                "{}: no column {name} (columns x_mm,y_mm are needed)",
                path.display()
            )
        })
    };
    let (cx, cy) = (col("x_mm")?, col("y_mm")?);
    let mut v = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let rec = rec.with_context(|| format!("{}: row {}", path.display(), i + 2))?;
        let num = |c: usize, name: &str| -> anyhow::Result<f64> {
            let s = rec.get(c).unwrap_or("");
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| {
                    format!(
                        "{}: row {}: {name} {s:?} is not a finite number",
                        path.display(),
                        i + 2
                    )
                })
        };
        v.push((num(cx, "x_mm")?, num(cy, "y_mm")?));
    }
    if v.is_empty() {
        bail!("{}: no positions", path.display());
    }
    Ok(Grid::Custom(v))
}

fn load_profile(path: &Option<PathBuf>) -> anyhow::Result<Profile> {
    match path {
        Some(p) => Profile::from_toml_file(p).context("reading the simulator profile"),
        None => Ok(Profile::paper()),
    }
}

fn print_summary(name: &str, s: &Summary) {
    println!(
        "{name}: {} trials, {} stopped by the watchdog, {} moved less than 1 mm; displacement min/mean/max {:.1}/{:.1}/{:.1} mm, mean (dx, dy) = ({:.1}, {:.1}) mm; force RMS Fx {:.3} N, Fy {:.3} N, max |F| {:.2} N",
        s.trials,
        s.stopped,
        s.barely_moved,
        s.displacement_mm[0],
        s.displacement_mm[1],
        s.displacement_mm[2],
        s.mean_delta_mm[0],
        s.mean_delta_mm[1],
        s.force_rms_n[0],
        s.force_rms_n[1],
        s.force_max_n
    );
}

fn simulate_with_bar(
    profile: &Profile,
    grid: Grid,
    kind: DatasetKind,
    trials: usize,
    seed: u64,
    label: &str,
) -> anyhow::Result<Dataset> {
    let positions = grid.positions_mm();
    let total = positions.len() * trials;
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>6} [{elapsed_precise}] {wide_bar} {pos}/{len} trials (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(label.to_string());
    let progress = |done: usize, _total: usize| bar.set_position(done as u64);
    let ds = simulate_positions(profile, &positions, kind, trials, seed, Some(&progress))
        .with_context(|| format!("simulating the {label} set"))?;
    bar.finish();
    Ok(ds)
}

/// Refuses a count of zero for `arg` (it would write an empty set).
fn at_least_one(arg: &str, n: usize, what: &str) -> anyhow::Result<()> {
    if n == 0 {
        bail!("{arg} 0: at least 1 is needed ({what})");
    }
    Ok(())
}

/// Runs `fivebar simulate`.
pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    at_least_one(
        "--train-trials",
        args.train_trials,
        "0 would write an empty training set",
    )?;
    at_least_one(
        "--test-trials",
        args.test_trials,
        "0 would write empty test sets",
    )?;
    at_least_one("--test-draws", args.test_draws, "draw 0 is the test set")?;
    let profile = load_profile(&args.profile)?;
    let test_grid = test_positions(&args.test_positions, args.seed)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let start = std::time::Instant::now();
    let train = simulate_with_bar(
        &profile,
        Grid::Train,
        DatasetKind::Train,
        args.train_trials,
        crate::seed::train_set_seed(args.seed),
        "train",
    )?;
    let path = args.out.join("train.safetensors");
    train
        .write(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", path.display());
    let mut simulated = train.trials.len();
    let mut first_test = None;
    for k in 0..args.test_draws {
        let label = if args.test_draws == 1 {
            "test".to_string()
        } else {
            format!("test {k}")
        };
        let test = simulate_with_bar(
            &profile,
            test_grid.clone(),
            DatasetKind::Test,
            args.test_trials,
            crate::seed::test_draw_seed(args.seed, k),
            &label,
        )?;
        let path = args.out.join(crate::eval::pipeline::test_draw_file(k));
        test.write(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
        simulated += test.trials.len();
        if k == 0 {
            first_test = Some(test);
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    println!("simulated {simulated} trials in {elapsed:.1} s");
    print_summary("train", &summarize(&train));
    if let Some(test) = &first_test {
        print_summary("test", &summarize(test));
    }
    if args.figures {
        let path = args.out.join("trials.png");
        let picks = crate::plot::trials::default_picks(&train);
        crate::plot::trials::plot_trials(&train, &picks, &path)
            .with_context(|| format!("drawing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// Arguments of `fivebar export-csv`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example: fivebar export-csv --data data/paper/test.safetensors --out data/test-csv\n\
Writes one file per trial (trial_PPPP_TTT.csv), or with --single-file one trials.csv with a trial column."
)]
pub struct ExportCsvArgs {
    /// Data set (safetensors) to export.
    #[arg(long)]
    pub data: PathBuf,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// One file `trials.csv` with a `trial` column instead of one file per trial.
    #[arg(long)]
    pub single_file: bool,
}

/// Runs `fivebar export-csv`.
pub(crate) fn run_export_csv(args: ExportCsvArgs) -> anyhow::Result<()> {
    let ds = Dataset::read(&args.data).context("reading the data set")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let write = |path: &Path, text: String| {
        crate::fsio::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    };
    if args.single_file {
        write(&args.out.join("trials.csv"), trials_to_csv(&ds.trials))?;
    } else {
        for t in &ds.trials {
            let name = format!(
                "trial_{:04}_{:03}.csv",
                t.meta.position_index, t.meta.trial_index
            );
            write(&args.out.join(name), trial_to_csv(t))?;
        }
    }
    println!(
        "exported {} trials to {}",
        ds.trials.len(),
        args.out.display()
    );
    Ok(())
}

/// Arguments of `fivebar import`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example: fivebar import logs/*.csv --out data/robot.safetensors\n\
Columns: time,tau1,tau4,Fx,Fy,enc1,enc2 (s, N m, N m, N, N, rad, rad), optional labels x,y (mm)\n\
and trial column; other names and units with the CSV log options, e.g.\n\
  fivebar import log.csv --out robot.safetensors --columns time=t_ms,Fx=force_x --time-unit ms\n\
A directory argument imports every *.csv in it (sorted by name). Logs without x,y make an\n\
unlabelled data set: predict takes it, train and evaluate refuse it."
)]
pub struct ImportArgs {
    /// CSV files or directories of CSV files.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output data set (safetensors).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub log: super::logs::LogArgs,
}

/// Runs `fivebar import`.
pub(crate) fn run_import(args: ImportArgs) -> anyhow::Result<()> {
    let mut files = Vec::new();
    for p in &args.inputs {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("listing {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "csv"))
                .collect();
            v.sort();
            files.extend(v);
        } else {
            files.push(p.clone());
        }
    }
    if files.is_empty() {
        bail!("no CSV files found in the inputs");
    }
    let fmt = args.log.format()?;
    let mut trials: Vec<crate::data::trial::RawTrial> = Vec::new();
    let mut first_labelled: Option<(bool, &PathBuf)> = None;
    for f in &files {
        let got = super::logs::read_log(f, &fmt)?;
        let labelled = got.iter().all(|t| t.is_labelled());
        match first_labelled {
            None if !got.is_empty() => first_labelled = Some((labelled, f)),
            Some((l, g)) if l != labelled && !got.is_empty() => {
                let word = |l: bool| {
                    if l {
                        "has labels x, y"
                    } else {
                        "has no labels"
                    }
                };
                bail!(
                    "{} {} but {} {}: import labelled and unlabelled logs into separate data sets",
                    f.display(),
                    word(labelled),
                    g.display(),
                    word(l)
                );
            }
            _ => {}
        }
        trials.extend(got);
    }
    let ds = Dataset {
        kind: DatasetKind::Imported,
        profile: None,
        profile_stamp: None,
        seed: 0,
        trials,
    };
    ds.write(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "imported {} {}trials from {} files into {}",
        ds.trials.len(),
        if ds.is_labelled() { "" } else { "unlabelled " },
        files.len(),
        args.out.display()
    );
    Ok(())
}

/// Arguments of `fivebar plot-trials`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example: fivebar plot-trials --data data/paper/train.safetensors --out trials.png --trials 0,400,3750"
)]
pub struct PlotTrialsArgs {
    /// Data set (safetensors).
    #[arg(long)]
    pub data: PathBuf,
    /// Output figure (.png or .svg).
    #[arg(long)]
    pub out: PathBuf,
    /// Trial indices (positions in the file) to draw; default: a few spread over the grid.
    #[arg(long, value_delimiter = ',')]
    pub trials: Vec<usize>,
}

/// Runs `fivebar plot-trials`.
pub(crate) fn run_plot_trials(args: PlotTrialsArgs) -> anyhow::Result<()> {
    let ds = Dataset::read(&args.data).context("reading the data set")?;
    let picks = if args.trials.is_empty() {
        crate::plot::trials::default_picks(&ds)
    } else {
        args.trials
    };
    crate::plot::trials::plot_trials(&ds, &picks, &args.out)
        .with_context(|| format!("drawing {}", args.out.display()))?;
    println!("wrote {}", args.out.display());
    Ok(())
}
