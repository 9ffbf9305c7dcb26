//! What the commands that read trials share: the options of robot logs (CSV:
//! separator, column names and units), reading a data set or a log, and the
//! warning when a model meets data of another simulator profile.

use std::path::Path;

use anyhow::Context;

use crate::data::csv::{AngleUnit, ForceUnit, LengthUnit, LogFormat, TimeUnit, TorqueSide};
use crate::data::dataset::Preprocess;
use crate::data::inputs::{InputFacts, InputRanges};
use crate::data::timing::{analyse, DataRecord, ForceFacts};
use crate::data::trial::RawTrial;
use crate::provenance::ProfileStamp;
use crate::robot::profile::Profile;

/// How the CSV logs name and scale their columns (`predict`, `import`, `evaluate`).
#[derive(clap::Args, Debug, Clone, Default)]
#[command(next_help_heading = "CSV logs")]
pub struct LogArgs {
    /// Column separator of CSV logs: ',', ';' or 'tab' (default: detected from the header line).
    #[arg(long, value_parser = parse_delimiter)]
    pub delimiter: Option<u8>,
    /// The log's names for fivebar's columns, NAME=COLUMN,...; NAME is one of
    /// time,tau1,tau4,Fx,Fy,enc1,enc2,x,y,trial (e.g. Fx=force_x,enc1=motor1_rad).
    #[arg(long, value_name = "NAME=COLUMN,...")]
    pub columns: Option<String>,
    /// Unit of the time column.
    #[arg(long, value_enum, default_value_t = TimeUnit::S)]
    pub time_unit: TimeUnit,
    /// Unit of the encoder columns enc1, enc2 (counts: with --counts-per-rev).
    #[arg(long, value_enum, default_value_t = AngleUnit::Rad)]
    pub angle_unit: AngleUnit,
    /// Encoder counts per link revolution (--angle-unit counts).
    #[arg(long, value_name = "N")]
    pub counts_per_rev: Option<f64>,
    /// Where the logged torques tau1, tau4 act (motor: with --gear-ratio; link = G x motor).
    #[arg(long, value_enum, default_value_t = TorqueSide::Link)]
    pub torque_side: TorqueSide,
    /// Gear ratio G of the joint drives (--torque-side motor).
    #[arg(long, value_name = "G")]
    pub gear_ratio: Option<f64>,
    /// Unit of the force columns Fx, Fy.
    #[arg(long, value_enum, default_value_t = ForceUnit::N)]
    pub force_unit: ForceUnit,
    /// Unit of the label columns x, y.
    #[arg(long, value_enum, default_value_t = LengthUnit::Mm)]
    pub length_unit: LengthUnit,
}

fn parse_delimiter(s: &str) -> Result<u8, String> {
    match s {
        "," | "comma" => Ok(b','),
        ";" | "semicolon" => Ok(b';'),
        "\t" | "tab" | "\\t" => Ok(b'\t'),
        other => Err(format!("{other:?} is not a separator (',', ';' or 'tab')")),
    }
}

impl LogArgs {
    /// The checked log format.
    pub fn format(&self) -> anyhow::Result<LogFormat> {
        let columns = match &self.columns {
            Some(spec) => LogFormat::parse_columns(spec)?,
            None => Vec::new(),
        };
        let f = LogFormat {
            delimiter: self.delimiter,
            columns,
            time_unit: self.time_unit,
            angle_unit: self.angle_unit,
            counts_per_rev: self.counts_per_rev,
            torque_side: self.torque_side,
            gear_ratio: self.gear_ratio,
            force_unit: self.force_unit,
            length_unit: self.length_unit,
        };
        f.validate()?;
        Ok(f)
    }
}

/// Whether `path` names a CSV log (by its extension).
pub(crate) fn is_csv(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

/// Reads the trials of a CSV log in `fmt`.
pub(crate) fn read_log(path: &Path, fmt: &LogFormat) -> anyhow::Result<Vec<RawTrial>> {
    crate::data::csv::read_log_file(path, fmt).context("reading the CSV log")
}

/// Reads the trials of a data set (.safetensors) or a CSV log (in `fmt`).
pub(crate) fn read_trials(path: &Path, fmt: &LogFormat) -> anyhow::Result<Vec<RawTrial>> {
    if is_csv(path) {
        return read_log(path, fmt);
    }
    let ds = crate::data::store::Dataset::read(path).context("reading the data set")?;
    Ok(ds.trials)
}

/// Prints a warning when a model trained on data of profile `model` meets
/// the data at `data_path` of another profile (`data`: theirs, if known).
pub(crate) fn warn_on_profile_mismatch(
    model: Option<&ProfileStamp>,
    model_path: &Path,
    data: Option<&ProfileStamp>,
    data_path: &Path,
) {
    if let Some(w) = crate::provenance::mismatch_warning(
        model,
        data,
        &model_path.display().to_string(),
        &data_path.display().to_string(),
    ) {
        eprintln!("{w}");
    }
}

/// Prints a warning when trials of `path` lie outside a model's training data:
/// their timing (rate, regularity, dropped samples, length), their force
/// channels (at-rest reading, noise) or their inputs (torques, force peaks,
/// encoder travel). `record` is the model file's; what a file that predates
/// the record (or its input ranges) and was trained on the built-in paper
/// profile lacks is taken from that profile's record ([`paper_record`]).
pub(crate) fn warn_on_data(
    record: Option<&DataRecord>,
    profile: Option<&ProfileStamp>,
    pre: &Preprocess,
    trials: &[RawTrial],
    path: &Path,
) {
    let filled = filled_record(record, profile);
    let record = filled.as_ref();
    if let Some(w) = crate::data::timing::summary_warning(
        record,
        pre.rate_hz,
        pre.duration_s,
        trials,
        &path.display().to_string(),
    ) {
        // Once per process: the models of an ensemble share their record.
        static SAID: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
        let mut said = SAID.lock().unwrap_or_else(|e| e.into_inner());
        if !said.contains(&w) {
            eprintln!("{w}");
            said.push(w);
        }
    }
}

/// A model file's data record as the checks use it: its own, with what a file
/// that predates the record (or its input ranges) and was trained on the
/// built-in paper profile lacks taken from that profile's record
/// ([`paper_record`]).
pub(crate) fn filled_record(
    record: Option<&DataRecord>,
    profile: Option<&ProfileStamp>,
) -> Option<DataRecord> {
    let paper = profile.is_some_and(|s| *s == Profile::paper().stamp());
    match record {
        None if paper => paper_record().cloned(),
        Some(r) if paper && r.inputs.is_none() => Some(DataRecord {
            inputs: paper_record().and_then(|p| p.inputs.clone()),
            ..r.clone()
        }),
        r => r.cloned(),
    }
}

/// The record of the built-in paper profile's training data, as `fivebar train`
/// stores it: its 152 training positions, one trial each, at the default data
/// seed (simulated once per process, about a second).
fn paper_record() -> Option<&'static DataRecord> {
    static RECORD: std::sync::OnceLock<Option<DataRecord>> = std::sync::OnceLock::new();
    RECORD
        .get_or_init(|| {
            let ds = crate::robot::experiment::simulate_dataset(
                &Profile::paper(),
                crate::robot::experiment::Grid::Train,
                1,
                crate::seed::DEFAULT_DATA_SEED,
                None,
            )
            .ok()?;
            let timings: Vec<_> = ds.trials.iter().filter_map(|t| analyse(&t.time)).collect();
            let force: Vec<_> = ds.trials.iter().filter_map(ForceFacts::of).collect();
            let inputs: Vec<_> = ds.trials.iter().filter_map(InputFacts::of).collect();
            DataRecord::summarise(&timings, &force).map(|d| DataRecord {
                inputs: InputRanges::summarise(&inputs),
                ..d
            })
        })
        .as_ref()
}

/// The simulator profile of the input at `path`: a data set's (read from its
/// header), or none for a CSV log or a file that is not a data set (reading the
/// trials reports that).
pub(crate) fn input_profile(path: &Path) -> Option<ProfileStamp> {
    if is_csv(path) {
        return None;
    }
    crate::data::store::DatasetReader::open(path)
        .ok()?
        .profile_stamp()
        .cloned()
}

/// The error of a command that needs labels given unlabelled trials from `path`.
pub(crate) fn require_labels(labelled: bool, path: &Path, command: &str) -> anyhow::Result<()> {
    if labelled {
        return Ok(());
    }
    anyhow::bail!(
        "{}: no labels (columns x, y): `fivebar {command}` needs the reference positions; \
         `fivebar predict` and `fivebar import` take logs without them",
        path.display()
    )
}
