//! `fivebar rehome`, `fivebar calibrate` and `fivebar coverage`: the absolute
//! reference of a robot that lost it (the paper's future work 3), its
//! calibrated region and verdict, and how well that region covers. The work is
//! in [`crate::rehome`].

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Serialize;

use crate::data::trial::RawTrial;
use crate::rehome::{
    self, Calibration, LabelledStart, Limits, Measure, Member, Rehomed, TrialStart, ValidationInfo,
    Verdict,
};

/// The exit code of `fivebar rehome` when the verdict is `unreliable` (1 is an
/// error, 2 a usage error).
pub const EXIT_UNRELIABLE: u8 = 3;

/// The error `fivebar rehome` ends with when its verdict is `unreliable`: the
/// answer is printed, the exit code is [`EXIT_UNRELIABLE`].
#[derive(Debug)]
pub struct Unreliable;

impl std::fmt::Display for Unreliable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the verdict is unreliable")
    }
}

impl std::error::Error for Unreliable {}

/// Arguments of `fivebar rehome`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  fivebar rehome --model A.safetensors B.safetensors C.safetensors --calibration cal.json --input lost.csv\n  fivebar rehome --model A.safetensors --calibration cal.json --input lost.csv lost_again.csv --json\n\n\
Each log is one trial as a CSV file with columns time,tau1,tau4,Fx,Fy,enc1,enc2 (x and y may\n\
be absent: they are not used); several logs are trials taken at the same unknown start. Prints\n\
the absolute start, theta1 and theta4 at t = 0, the offsets to add to each log's encoder\n\
readings, the calibrated 95 % region and the verdict. Exit code 0: ok; 3: unreliable (the\n\
reasons are printed); 1: an error. Without --calibration the verdict is unreliable (the\n\
region is not known); `fivebar calibrate` makes one."
)]
pub struct RehomeArgs {
    /// Trained models (model.safetensors from `fivebar train`); several: their
    /// ensemble, the mean of their starts.
    #[arg(long, required = true, num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// The logs of one or more trials at the same start (CSV; a data set of one
    /// trial also reads).
    #[arg(long, required = true, num_args = 1..)]
    pub input: Vec<PathBuf>,
    /// The calibration of these models' region (`fivebar calibrate`).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// The verdict is unreliable when the start's 95 % ellipse reaches further
    /// than this from the estimate, mm.
    #[arg(long, default_value_t = rehome::DEFAULT_MAX_REGION_MM)]
    pub max_region_mm: f64,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// How the logs name and scale their columns.
    #[command(flatten)]
    pub log: super::logs::LogArgs,
}

/// Loads the models of a re-home, with the data record the checks use (a
/// paper-profile file that predates it takes the profile's).
pub(crate) fn load_members(paths: &[PathBuf]) -> anyhow::Result<Vec<Member>> {
    paths
        .iter()
        .map(|p| {
            let mut m = Member::load(p).with_context(|| format!("--model {}", p.display()))?;
            m.predictor.timing = super::logs::filled_record(
                m.predictor.timing.as_ref(),
                m.predictor.profile.as_ref(),
            );
            Ok(m)
        })
        .collect()
}

fn limits(max_region_mm: f64) -> anyhow::Result<Limits> {
    if !(max_region_mm.is_finite() && max_region_mm > 0.0) {
        bail!("--max-region-mm {max_region_mm}: a positive distance in mm is needed");
    }
    Ok(Limits { max_region_mm })
}

/// Reads one trial from a CSV log (x and y optional, in `fmt`) or a data set.
pub fn read_one_trial(path: &Path, fmt: &crate::data::csv::LogFormat) -> anyhow::Result<RawTrial> {
    let trials = super::logs::read_trials(path, fmt)?;
    match trials.len() {
        1 => Ok(trials.into_iter().next().unwrap_or_default()),
        n => bail!(
            "{}: holds {n} trials; each --input is the log of one trial",
            path.display()
        ),
    }
}

/// Runs `fivebar rehome`.
pub fn run(args: RehomeArgs) -> anyhow::Result<()> {
    let lim = limits(args.max_region_mm)?;
    let mut members = load_members(&args.model)?;
    let cal = match &args.calibration {
        Some(p) => Some(Calibration::load(p)?),
        None => None,
    };
    let fmt = args.log.format()?;
    let trials = args
        .input
        .iter()
        .map(|p| read_one_trial(p, &fmt))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let profiles: Vec<_> = args
        .input
        .iter()
        .filter_map(|p| super::logs::input_profile(p))
        .collect();
    let cal_name = args
        .calibration
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    let r = rehome::rehome(
        &mut members,
        &trials,
        cal.as_ref().map(|c| (c, cal_name.as_str())),
        profiles.first(),
        lim,
    )?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print_text(&r, &args);
    }
    match r.verdict {
        Verdict::Ok => Ok(()),
        Verdict::Unreliable => Err(Unreliable.into()),
    }
}

fn print_text(r: &Rehomed, args: &RehomeArgs) {
    let deg = |v: f64| v.to_degrees();
    let names: Vec<String> = args.model.iter().map(|m| m.display().to_string()).collect();
    println!(
        "models: {} ({} head{}); trials: {}",
        names.join(", "),
        r.head,
        if r.models > 1 {
            ", mean of their starts"
        } else {
            ""
        },
        r.trials
    );
    match &r.region {
        Some(g) => println!(
            "absolute start: x = {:.2} +- {:.2} mm, y = {:.2} +- {:.2} mm ({:.0} % region; the point within the ellipse of semi-axes {:.2}, {:.2} mm)",
            r.start_mm[0],
            g.half_width_mm[0],
            r.start_mm[1],
            g.half_width_mm[1],
            100.0 * g.level,
            g.ellipse_mm[0],
            g.ellipse_mm[1]
        ),
        None => println!(
            "absolute start: x = {:.2} mm, y = {:.2} mm (no calibrated region)",
            r.start_mm[0], r.start_mm[1]
        ),
    }
    let th = r
        .region
        .as_ref()
        .map(|g| {
            format!(
                " (+- {:.2e}, {:.2e} rad)",
                g.theta_half_width_rad[0], g.theta_half_width_rad[1]
            )
        })
        .unwrap_or_default();
    println!(
        "theta1(0) = {:.6} rad ({:.3} deg), theta4(0) = {:.6} rad ({:.3} deg){th}; working mode {}, assembly mode {}",
        r.theta_rad[0],
        deg(r.theta_rad[0]),
        r.theta_rad[1],
        deg(r.theta_rad[1]),
        r.working_mode,
        r.assembly_mode
    );
    for (i, (o, e)) in r
        .encoder_offsets_rad
        .iter()
        .zip(&r.encoder_at_start_rad)
        .enumerate()
    {
        println!(
            "encoder offsets of {} (add to enc1, enc2): {:+.6} rad, {:+.6} rad (enc(0) = {:.6}, {:.6} rad)",
            args.input
                .get(i)
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
            o[0],
            o[1],
            e[0],
            e[1]
        );
    }
    if r.models > 1 {
        println!(
            "models' starts: {}; disagreement {:.2}, {:.2} mm",
            r.member_starts_mm
                .iter()
                .map(|s| format!("({:.2}, {:.2})", s[0], s[1]))
                .collect::<Vec<_>>()
                .join(", "),
            r.disagreement_mm[0],
            r.disagreement_mm[1]
        );
    }
    if let Some(g) = &r.region {
        println!("region: {}", g.what);
    }
    match r.verdict {
        Verdict::Ok => println!("verdict: ok"),
        Verdict::Unreliable => {
            println!("verdict: unreliable");
            for reason in &r.reasons {
                println!("  - {reason}");
            }
        }
    }
}

/// Arguments of `fivebar calibrate`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar simulate --out val --seed 4242 --train-trials 1 --test-positions uniform:200 --test-trials 8\n  fivebar calibrate --model A.safetensors B.safetensors C.safetensors --data val/test.safetensors --out cal.json\n\n\
The validation trials must be labelled and should start at positions that are neither the\n\
models' training nor their test positions (uniform:N above), several trials per position\n\
for the regions of k trials. The measure and floor are chosen on every other position, the\n\
quantiles measured on the rest (split-conformal); see `src/rehome.rs`."
)]
pub struct CalibrateArgs {
    /// The models, as `fivebar rehome` will be given them.
    #[arg(long, required = true, num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// Validation data: data-set files, labelled CSV logs, or folders of test draws.
    #[arg(long, required = true, num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// Only this uncertainty measure (default: the best on the selection half).
    #[arg(long, value_enum)]
    pub measure: Option<MeasureArg>,
    /// The calibration file to write (JSON).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub log: super::logs::LogArgs,
}

/// [`Measure`] on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeasureArg {
    Constant,
    Disagreement,
    Spread,
}

impl From<MeasureArg> for Measure {
    fn from(m: MeasureArg) -> Measure {
        match m {
            MeasureArg::Constant => Measure::Constant,
            MeasureArg::Disagreement => Measure::Disagreement,
            MeasureArg::Spread => Measure::Spread,
        }
    }
}

/// The labelled trials of `files` with the ensemble's starts; simulated trials
/// at the same grid point, and imported ones that start at the same point (to
/// 0.01 mm), share a position.
pub(crate) struct Labelled {
    pub trials: Vec<LabelledStart>,
    pub files: Vec<String>,
    pub profile: Option<crate::provenance::ProfileStamp>,
}

pub(crate) fn labelled_starts(
    members: &mut [Member],
    data: &[PathBuf],
    log: &super::logs::LogArgs,
    command: &str,
) -> anyhow::Result<Labelled> {
    let files = super::evaluate::draw_files(data)?;
    let draws = super::evaluate::read_draws(&files, &log.format()?, command)?;
    let mut keys: Vec<(i64, i64)> = Vec::new();
    let mut trials = Vec::new();
    for (ds, file) in draws.iter().zip(&files) {
        for (i, t) in ds.trials.iter().enumerate() {
            if t.is_empty() {
                continue;
            }
            let truth = [t.x[0], t.y[0]];
            // Simulated trials at one grid point start within the profile's
            // start error of it (0.05 mm in the paper profile): one position.
            let at = if ds.kind == crate::data::store::DatasetKind::Imported {
                truth
            } else {
                [t.meta.grid_x_mm, t.meta.grid_y_mm]
            };
            let key = (
                (at[0] * 100.0).round() as i64,
                (at[1] * 100.0).round() as i64,
            );
            let position = match keys.iter().position(|k| *k == key) {
                Some(p) => p,
                None => {
                    keys.push(key);
                    keys.len() - 1
                }
            };
            let start = rehome::trial_start(members, t, i)
                .with_context(|| format!("{}: trial {i}", file.display()))?;
            trials.push(LabelledStart {
                position,
                truth_mm: truth,
                start,
            });
        }
    }
    Ok(Labelled {
        trials,
        files: files.iter().map(|f| f.display().to_string()).collect(),
        profile: draws.first().and_then(|d| d.profile_stamp.clone()),
    })
}

/// Runs `fivebar calibrate`.
pub fn run_calibrate(args: CalibrateArgs) -> anyhow::Result<()> {
    let mut members = load_members(&args.model)?;
    let l = labelled_starts(&mut members, &args.data, &args.log, "calibrate")?;
    let positions = l
        .trials
        .iter()
        .map(|t| t.position)
        .max()
        .map_or(0, |p| p + 1);
    let info = ValidationInfo {
        files: l.files.clone(),
        positions,
        trials: l.trials.len(),
        selection_positions: 0,
        profile: l.profile.clone(),
    };
    let cal = rehome::calibrate(&members, &l.trials, info, args.measure.map(Measure::from))
        .map_err(anyhow::Error::msg)
        .context("calibrating")?;
    let text = serde_json::to_string_pretty(&cal)? + "\n";
    crate::fsio::write_atomic(&args.out, text.as_bytes())
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "{} validation trials at {} positions ({} chose the measure)",
        cal.validation.trials, cal.validation.positions, cal.validation.selection_positions
    );
    println!("| measure | floor x, y (mm) | mean 95 % ellipse area (mm^2) | mean larger semi-axis (mm) |");
    println!("|---|---|---:|---:|");
    for c in &cal.candidates {
        let chosen = c.measure == cal.measure && c.floor_mm == cal.floor_mm;
        println!(
            "| {}{} | {:.3}, {:.3} | {:.2} | {:.2} |",
            c.measure,
            if chosen { " (chosen)" } else { "" },
            c.floor_mm[0],
            c.floor_mm[1],
            c.mean_area_mm2,
            c.mean_radius_mm
        );
    }
    for q in &cal.quantiles {
        println!(
            "k = {}: {} groups, quantiles x {:.3}, y {:.3}, point {:.3}",
            q.k, q.groups, q.axis[0], q.axis[1], q.point
        );
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

/// Arguments of `fivebar coverage`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Example:\n  fivebar coverage --model A.safetensors B.safetensors C.safetensors --calibration cal.json --data data --k 1 2 4 --out coverage\n\n\
Re-homes every group of k trials at one start of labelled data (test draws: the same\n\
position in each draw) and measures how often the calibrated region holds the true start\n\
(per axis and the point), the region's size, and the verdicts: the share `unreliable`, and\n\
of the groups whose start is more than --bad-mm off, the share `unreliable`. Writes\n\
coverage.md and coverage.json."
)]
pub struct CoverageArgs {
    #[arg(long, required = true, num_args = 1..)]
    pub model: Vec<PathBuf>,
    #[arg(long)]
    pub calibration: PathBuf,
    /// Labelled data: data-set files, labelled CSV logs, or folders of test draws.
    #[arg(long, required = true, num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// Trials per re-home (each a row).
    #[arg(long, num_args = 1.., default_values_t = [1usize])]
    pub k: Vec<usize>,
    #[arg(long, default_value_t = rehome::DEFAULT_MAX_REGION_MM)]
    pub max_region_mm: f64,
    /// A start error (distance) above this is a bad answer, mm.
    #[arg(long, default_value_t = 5.0)]
    pub bad_mm: f64,
    /// Treat the data as a robot's logs, which carry no simulator profile: a
    /// profile unlike the models' is then not a reason of the verdict.
    #[arg(long)]
    pub as_logs: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub log: super::logs::LogArgs,
}

/// One row of `fivebar coverage`.
#[derive(Clone, Debug, Serialize)]
pub struct CoverageRow {
    pub k: usize,
    pub groups: usize,
    /// Share of groups whose region holds the true start: x, y, the point.
    pub coverage: [f64; 3],
    /// The same over the groups judged `ok` (`None`: none).
    pub coverage_ok: Option<[f64; 3]>,
    /// RMS start error x, y, mm.
    pub rmse_mm: [f64; 2],
    /// Mean half-widths x, y and mean larger ellipse semi-axis, mm.
    pub mean_half_width_mm: [f64; 2],
    pub mean_radius_mm: f64,
    /// Groups judged `unreliable`, and how many of them for data reasons
    /// (outside the training data) and for the region.
    pub unreliable: usize,
    pub unreliable_data: usize,
    pub unreliable_region: usize,
    /// Groups whose start error exceeds `bad_mm`, and of them `unreliable`.
    pub bad: usize,
    pub bad_unreliable: usize,
}

/// `coverage.json`.
#[derive(Serialize)]
struct CoverageFile<'a> {
    models: Vec<String>,
    calibration: String,
    data: &'a [String],
    max_region_mm: f64,
    bad_mm: f64,
    as_logs: bool,
    rows: &'a [CoverageRow],
}

/// The coverage row of groups of k trials.
pub(crate) fn coverage_row(
    members: &[Member],
    cal: &Calibration,
    trials: &[LabelledStart],
    data_profile: Option<&crate::provenance::ProfileStamp>,
    k: usize,
    lim: Limits,
    bad_mm: f64,
) -> anyhow::Result<CoverageRow> {
    let groups = rehome::groups(trials, k);
    if groups.is_empty() {
        bail!("no position has {k} trials");
    }
    let mut row = CoverageRow {
        k,
        groups: groups.len(),
        coverage: [0.0; 3],
        coverage_ok: None,
        rmse_mm: [0.0; 2],
        mean_half_width_mm: [0.0; 2],
        mean_radius_mm: 0.0,
        unreliable: 0,
        unreliable_data: 0,
        unreliable_region: 0,
        bad: 0,
        bad_unreliable: 0,
    };
    let (mut ok_n, mut ok_cov) = (0usize, [0usize; 3]);
    let mut cov = [0usize; 3];
    for g in &groups {
        let starts: Vec<&TrialStart> = g.iter().map(|t| &t.start).collect();
        let r = rehome::assess(members, &starts, Some(cal), data_profile, lim)?;
        let region = r
            .region
            .as_ref()
            .context("a calibrated re-home has a region")?;
        let truth = rehome::group_truth(g);
        let e = [r.start_mm[0] - truth[0], r.start_mm[1] - truth[1]];
        let inside = [
            e[0].abs() <= region.half_width_mm[0],
            e[1].abs() <= region.half_width_mm[1],
            (e[0] / region.ellipse_mm[0]).hypot(e[1] / region.ellipse_mm[1]) <= 1.0,
        ];
        for (c, i) in cov.iter_mut().zip(inside) {
            *c += i as usize;
        }
        for (c, ec) in e.iter().enumerate() {
            row.rmse_mm[c] += ec * ec;
            row.mean_half_width_mm[c] += region.half_width_mm[c];
        }
        row.mean_radius_mm += region.ellipse_mm[0].max(region.ellipse_mm[1]);
        let unreliable = r.verdict == Verdict::Unreliable;
        if unreliable {
            row.unreliable += 1;
            let data = starts.iter().any(|s| !s.warnings.is_empty());
            row.unreliable_data += data as usize;
            row.unreliable_region += r.region_too_wide as usize;
        } else {
            ok_n += 1;
            for (c, i) in ok_cov.iter_mut().zip(inside) {
                *c += i as usize;
            }
        }
        if e[0].hypot(e[1]) > bad_mm {
            row.bad += 1;
            row.bad_unreliable += unreliable as usize;
        }
    }
    let n = groups.len() as f64;
    row.coverage = cov.map(|c| c as f64 / n);
    if ok_n > 0 {
        row.coverage_ok = Some(ok_cov.map(|c| c as f64 / ok_n as f64));
    }
    for c in 0..2 {
        row.rmse_mm[c] = (row.rmse_mm[c] / n).sqrt();
        row.mean_half_width_mm[c] /= n;
    }
    row.mean_radius_mm /= n;
    Ok(row)
}

/// The coverage table in Markdown.
pub(crate) fn coverage_markdown(rows: &[CoverageRow]) -> String {
    let pct = |v: f64| format!("{:.1}", 100.0 * v);
    let mut s = String::from(
        "| k | groups | coverage x / y / point (%) | coverage when ok (%) | RMSE x / y (mm) | mean half-width x / y (mm) | mean ellipse radius (mm) | unreliable (data, region) | error > bad: unreliable |\n|---:|---:|---|---|---|---|---:|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} / {} / {} | {} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} | {} ({}, {}) | {} of {} |\n",
            r.k,
            r.groups,
            pct(r.coverage[0]),
            pct(r.coverage[1]),
            pct(r.coverage[2]),
            r.coverage_ok
                .map(|c| format!("{} / {} / {}", pct(c[0]), pct(c[1]), pct(c[2])))
                .unwrap_or_else(|| "-".into()),
            r.rmse_mm[0],
            r.rmse_mm[1],
            r.mean_half_width_mm[0],
            r.mean_half_width_mm[1],
            r.mean_radius_mm,
            r.unreliable,
            r.unreliable_data,
            r.unreliable_region,
            r.bad_unreliable,
            r.bad
        ));
    }
    s
}

/// Runs `fivebar coverage`.
pub fn run_coverage(args: CoverageArgs) -> anyhow::Result<()> {
    let lim = limits(args.max_region_mm)?;
    let mut members = load_members(&args.model)?;
    let cal = Calibration::load(&args.calibration)?;
    let cal_name = args.calibration.display().to_string();
    cal.check_members(&members, &cal_name)?;
    let l = labelled_starts(&mut members, &args.data, &args.log, "coverage")?;
    let rows = args
        .k
        .iter()
        .map(|&k| {
            let profile = if args.as_logs {
                None
            } else {
                l.profile.as_ref()
            };
            coverage_row(&members, &cal, &l.trials, profile, k, lim, args.bad_mm)
                .with_context(|| format!("k = {k}"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let md = format!(
        "# Re-home coverage\n\nModels: {}. Calibration: `{}` ({} measure). Data: {}. Limit {:.2} mm; bad: start error above {:.2} mm.\n\n{}",
        args.model
            .iter()
            .map(|m| format!("`{}`", m.display()))
            .collect::<Vec<_>>()
            .join(", "),
        cal_name,
        cal.measure,
        l.files
            .iter()
            .map(|f| format!("`{f}`"))
            .collect::<Vec<_>>()
            .join(", "),
        lim.max_region_mm,
        args.bad_mm,
        coverage_markdown(&rows)
    );
    let json = serde_json::to_string_pretty(&CoverageFile {
        models: args.model.iter().map(|m| m.display().to_string()).collect(),
        calibration: cal_name,
        data: &l.files,
        max_region_mm: lim.max_region_mm,
        bad_mm: args.bad_mm,
        as_logs: args.as_logs,
        rows: &rows,
    })? + "\n";
    for (name, text) in [
        ("coverage.md", md.as_str()),
        ("coverage.json", json.as_str()),
    ] {
        let path = args.out.join(name);
        crate::fsio::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    print!("{}", coverage_markdown(&rows));
    println!("wrote {}", args.out.join("coverage.md").display());
    Ok(())
}
