//! CSV trials: the format a real robot's logs come in, and an export of simulated
//! data sets.
//!
//! Canonical columns: `time,tau1,tau4,Fx,Fy,enc1,enc2` and the optional labels
//! `x,y`, in s, N m, N m, N, N, rad, rad, mm, mm (see [`RawTrial`]). A header
//! line is required; columns come in any order, extra columns are ignored,
//! names match exactly or else case-insensitively. One trial per file, or
//! several in one file with an extra integer `trial` column (rows of a trial
//! contiguous). Lines starting with `#` are comments; a comment
//! `# fivebar-meta {json}` carries one trial's [`TrialMeta`] (in trial order) so
//! an export re-imports exactly. Without it the metadata is inferred: grid and
//! start position = the first (x, y) sample (0, 0 for an unlabelled log).
//!
//! Logs are read as loggers and spreadsheets write them (the `csv` crate): a
//! UTF-8 byte-order mark, CRLF line ends, quoted fields, blank lines, the
//! separators `,` `;` or tab (detected from the header line unless given).
//! Real loggers' names and units are mapped by a [`LogFormat`]: column names
//! (`Fx=force_x`), time in ms, angles in degrees or encoder counts, torques at
//! the motor side (times the gear ratio), labels in m.
//!
//! Labels are optional: a log without both `x` and `y` gives unlabelled trials
//! (x, y empty), which `predict` and `import` accept and `train` and `evaluate`
//! refuse. Within a trial, time must increase strictly; every cell read must be
//! a finite number. Every error names the file, the line (1-based) and, for a
//! cell, the column (1-based) and its name.

use crate::data::trial::{RawTrial, TrialMeta, SIGNALS};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The comment prefix carrying a trial's metadata.
pub(crate) const META_PREFIX: &str = "# fivebar-meta ";

/// The column names a `--columns` mapping may rename: [`SIGNALS`] and `trial`.
pub const MAPPABLE: [&str; 10] = [
    "time", "tau1", "tau4", "Fx", "Fy", "enc1", "enc2", "x", "y", "trial",
];

/// What is wrong with a CSV file; every variant names the file and, where it
/// has one, the line (1-based) and the column.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    /// The file could not be read or written.
    #[error(transparent)]
    Io(#[from] crate::fsio::FileError),
    /// The file has no header line.
    #[error("{file}: empty file (no header line)")]
    Empty { file: PathBuf },
    /// A required column is missing from the header.
    #[error("{file}:{line}: missing column {column:?} in the header{hint}")]
    MissingColumn {
        file: PathBuf,
        line: usize,
        column: String,
        /// What the column was looked for as (a `--columns` mapping), or "".
        hint: String,
    },
    /// Two header cells match the same column.
    #[error("{file}:{line}: columns {first} and {second} are both {column:?}")]
    DuplicateColumn {
        file: PathBuf,
        line: usize,
        column: String,
        first: usize,
        second: usize,
    },
    /// The header has only one of the two label columns.
    #[error("{file}:{line}: column {present:?} without {missing:?}: give both labels or neither")]
    HalfLabelled {
        file: PathBuf,
        line: usize,
        present: String,
        missing: String,
    },
    /// A row has a different number of cells than the header.
    #[error("{file}:{line}: {got} cells, the header has {expected}")]
    RowLength {
        file: PathBuf,
        line: usize,
        got: usize,
        expected: usize,
    },
    /// A cell is not a number.
    #[error("{file}:{line}: column {index} {column:?}: {cell:?} is not a number")]
    NotNumeric {
        file: PathBuf,
        line: usize,
        index: usize,
        column: String,
        cell: String,
    },
    /// A cell is NaN or infinite.
    #[error("{file}:{line}: column {index} {column:?}: {cell:?} is not finite")]
    NonFinite {
        file: PathBuf,
        line: usize,
        index: usize,
        column: String,
        cell: String,
    },
    /// Time does not increase within a trial.
    #[error(
        "{file}:{line}: column {index} {column:?}: {value} s does not increase after {previous} s"
    )]
    TimeNotIncreasing {
        file: PathBuf,
        line: usize,
        index: usize,
        column: String,
        previous: f64,
        value: f64,
    },
    /// A `fivebar-meta` comment is malformed.
    #[error("{file}:{line}: bad fivebar-meta comment: {message}")]
    BadMeta {
        file: PathBuf,
        line: usize,
        message: String,
    },
    /// The CSV reader could not split a record (e.g. invalid UTF-8).
    #[error("{file}:{line}: {message}")]
    Syntax {
        file: PathBuf,
        line: usize,
        message: String,
    },
}

/// What is wrong with a log format (a `--columns` mapping or the units).
#[derive(Debug, thiserror::Error)]
pub enum LogFormatError {
    /// A mapping item is not `name=column`.
    #[error("--columns: {item:?} is not NAME=COLUMN (e.g. Fx=force_x)")]
    BadItem { item: String },
    /// A mapping key is not one of the columns fivebar reads.
    #[error("--columns: unknown column {key:?} (known: {known})")]
    UnknownKey { key: String, known: String },
    /// A column is mapped twice.
    #[error("--columns: {key:?} is mapped twice")]
    DuplicateKey { key: String },
    /// Angles in counts need the counts per revolution.
    #[error("--angle-unit counts needs --counts-per-rev N (encoder counts per link revolution)")]
    MissingCountsPerRev,
    /// Motor-side torques need the gear ratio.
    #[error("--torque-side motor needs --gear-ratio G (link torque = G x motor torque)")]
    MissingGearRatio,
    /// A scale factor is not a positive finite number.
    #[error("{option}: {value} must be a positive finite number")]
    BadFactor { option: &'static str, value: f64 },
}

/// The unit of the encoder columns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "full", derive(clap::ValueEnum))]
pub enum AngleUnit {
    /// Radians.
    #[default]
    Rad,
    /// Degrees.
    Deg,
    /// Encoder counts (with `--counts-per-rev`).
    Counts,
}

/// Where the logged torques act.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "full", derive(clap::ValueEnum))]
pub enum TorqueSide {
    /// At the link (output) side, after the gearbox.
    #[default]
    Link,
    /// At the motor side: link torque = gear ratio x motor torque.
    Motor,
}

/// The unit of the time column.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "full", derive(clap::ValueEnum))]
pub enum TimeUnit {
    /// Seconds.
    #[default]
    S,
    /// Milliseconds.
    Ms,
}

/// The unit of the label columns x, y.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "full", derive(clap::ValueEnum))]
pub enum LengthUnit {
    /// Millimetres.
    #[default]
    Mm,
    /// Metres.
    M,
}

/// The unit of the force columns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "full", derive(clap::ValueEnum))]
pub enum ForceUnit {
    /// Newtons.
    #[default]
    N,
    /// Kilonewtons.
    Kn,
}

/// How a log names and scales its columns; the default reads fivebar's own
/// CSV (canonical names, SI units, mm labels, separator detected).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LogFormat {
    /// The separator, or `None` to detect `,` `;` or tab from the header line.
    pub delimiter: Option<u8>,
    /// `(canonical name, name in the file)` pairs (see [`MAPPABLE`]).
    pub columns: Vec<(String, String)>,
    pub time_unit: TimeUnit,
    pub angle_unit: AngleUnit,
    /// Encoder counts per link revolution (with [`AngleUnit::Counts`]).
    pub counts_per_rev: Option<f64>,
    pub torque_side: TorqueSide,
    /// Gear ratio (with [`TorqueSide::Motor`]).
    pub gear_ratio: Option<f64>,
    pub force_unit: ForceUnit,
    pub length_unit: LengthUnit,
}

impl LogFormat {
    /// Parses a `--columns` mapping `Fx=force_x,enc1=motor1_rad` (keys from
    /// [`MAPPABLE`], each once).
    pub(crate) fn parse_columns(spec: &str) -> Result<Vec<(String, String)>, LogFormatError> {
        let mut out: Vec<(String, String)> = Vec::new();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (k, v) = item
                .split_once('=')
                .map(|(k, v)| (k.trim(), v.trim()))
                .filter(|(k, v)| !k.is_empty() && !v.is_empty())
                .ok_or_else(|| LogFormatError::BadItem { item: item.into() })?;
            let key = MAPPABLE
                .iter()
                .find(|m| **m == k)
                .or_else(|| MAPPABLE.iter().find(|m| m.eq_ignore_ascii_case(k)))
                .ok_or_else(|| LogFormatError::UnknownKey {
                    key: k.into(),
                    known: MAPPABLE.join(", "),
                })?;
            if out.iter().any(|(o, _)| o == key) {
                return Err(LogFormatError::DuplicateKey { key: k.into() });
            }
            out.push((key.to_string(), v.to_string()));
        }
        Ok(out)
    }

    /// Checks the unit options go together.
    pub fn validate(&self) -> Result<(), LogFormatError> {
        let positive = |option, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(LogFormatError::BadFactor { option, value: v })
            }
        };
        if self.angle_unit == AngleUnit::Counts {
            positive(
                "--counts-per-rev",
                self.counts_per_rev
                    .ok_or(LogFormatError::MissingCountsPerRev)?,
            )?;
        }
        if self.torque_side == TorqueSide::Motor {
            positive(
                "--gear-ratio",
                self.gear_ratio.ok_or(LogFormatError::MissingGearRatio)?,
            )?;
        }
        Ok(())
    }

    /// The name `canonical` is looked for as in the file.
    fn name_of<'a>(&'a self, canonical: &'a str) -> &'a str {
        self.columns
            .iter()
            .find(|(k, _)| k == canonical)
            .map_or(canonical, |(_, v)| v.as_str())
    }

    /// Factor from the file's unit to fivebar's, per [`SIGNALS`] column.
    fn scales(&self) -> [f64; 9] {
        let time = match self.time_unit {
            TimeUnit::S => 1.0,
            TimeUnit::Ms => 1e-3,
        };
        let torque = match self.torque_side {
            TorqueSide::Link => 1.0,
            TorqueSide::Motor => self.gear_ratio.unwrap_or(1.0),
        };
        let force = match self.force_unit {
            ForceUnit::N => 1.0,
            ForceUnit::Kn => 1e3,
        };
        let angle = match self.angle_unit {
            AngleUnit::Rad => 1.0,
            AngleUnit::Deg => std::f64::consts::PI / 180.0,
            AngleUnit::Counts => std::f64::consts::TAU / self.counts_per_rev.unwrap_or(1.0),
        };
        let length = match self.length_unit {
            LengthUnit::Mm => 1.0,
            LengthUnit::M => 1e3,
        };
        [
            time, torque, torque, force, force, angle, angle, length, length,
        ]
    }
}

fn push_row(out: &mut String, trial: Option<usize>, t: &RawTrial, i: usize) {
    if let Some(k) = trial {
        let _ = write!(out, "{k},");
    }
    let s = t.signals();
    let n = if t.is_labelled() { 9 } else { 7 };
    for (c, sig) in s.iter().take(n).enumerate() {
        // `{}` prints the shortest representation that parses back to the same f64.
        let _ = write!(out, "{}", sig[i]);
        out.push(if c + 1 == n { '\n' } else { ',' });
    }
}

fn meta_line(out: &mut String, m: &TrialMeta) {
    out.push_str(META_PREFIX);
    out.push_str(&serde_json::to_string(m).unwrap_or_default());
    out.push('\n');
}

fn header_names(labelled: bool) -> String {
    SIGNALS[..if labelled { 9 } else { 7 }].join(",")
}

/// One trial as CSV text (metadata comment, header, rows; no x, y columns if
/// the trial is unlabelled).
pub fn trial_to_csv(t: &RawTrial) -> String {
    let mut out = String::new();
    meta_line(&mut out, &t.meta);
    out.push_str(&header_names(t.is_labelled()));
    out.push('\n');
    for i in 0..t.len() {
        push_row(&mut out, None, t, i);
    }
    out
}

/// Several trials in one CSV text with a leading `trial` column (0, 1, ...);
/// the x, y columns are written if the first trial is labelled, so give
/// trials all labelled or all unlabelled.
pub fn trials_to_csv(trials: &[RawTrial]) -> String {
    let mut out = String::new();
    for t in trials {
        meta_line(&mut out, &t.meta);
    }
    let labelled = trials.first().is_none_or(|t| t.is_labelled());
    out.push_str("trial,");
    out.push_str(&header_names(labelled));
    out.push('\n');
    for (k, t) in trials.iter().enumerate() {
        for i in 0..t.len() {
            push_row(&mut out, Some(k), t, i);
        }
    }
    out
}

/// The separator of the header line (the first line that is neither blank
/// nor a comment): whichever of `,` `;` tab occurs most outside quotes, `,`
/// if none.
pub(crate) fn detect_delimiter(text: &str) -> u8 {
    let header = text
        .lines()
        .map(|l| l.trim_start_matches('\u{feff}').trim())
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or("");
    let mut counts = [0usize; 3];
    let mut quoted = false;
    for c in header.chars() {
        match c {
            '"' => quoted = !quoted,
            ',' if !quoted => counts[0] += 1,
            ';' if !quoted => counts[1] += 1,
            '\t' if !quoted => counts[2] += 1,
            _ => {}
        }
    }
    let best = (0..3).max_by_key(|&k| (counts[k], 3 - k)).unwrap_or(0);
    if counts[best] == 0 {
        b','
    } else {
        [b',', b';', b'\t'][best]
    }
}

/// Parses CSV text in fivebar's own format (from `file`, named in errors).
pub fn parse_csv(text: &str, file: &Path) -> Result<Vec<RawTrial>, CsvError> {
    parse_log(text, file, &LogFormat::default())
}

/// Where each wanted column is in the header.
struct Columns {
    /// Header index of each [`SIGNALS`] column (`None`: unlabelled x, y).
    at: [Option<usize>; 9],
    trial: Option<usize>,
    width: usize,
}

fn find_columns(
    names: &[String],
    fmt: &LogFormat,
    file: &Path,
    line: usize,
) -> Result<Columns, CsvError> {
    let find = |want: &str| -> Result<Option<usize>, CsvError> {
        let matching = |f: &dyn Fn(&str) -> bool| -> Vec<usize> {
            (0..names.len()).filter(|&i| f(&names[i])).collect()
        };
        let mut hits = matching(&|n| n == want);
        if hits.is_empty() {
            hits = matching(&|n| n.eq_ignore_ascii_case(want));
        }
        if hits.len() > 1 {
            return Err(CsvError::DuplicateColumn {
                file: file.to_path_buf(),
                line,
                column: want.into(),
                first: hits[0] + 1,
                second: hits[1] + 1,
            });
        }
        Ok(hits.first().copied())
    };
    let mut at = [None; 9];
    for (k, canonical) in SIGNALS.iter().enumerate() {
        let want = fmt.name_of(canonical);
        at[k] = find(want)?;
        let mapped = want != *canonical;
        if at[k].is_none() && (k < 7 || mapped) {
            return Err(CsvError::MissingColumn {
                file: file.to_path_buf(),
                line,
                column: want.into(),
                hint: if mapped {
                    format!(" (--columns {canonical}={want})")
                } else {
                    String::new()
                },
            });
        }
    }
    match (at[7], at[8]) {
        (Some(_), None) | (None, Some(_)) => {
            let (present, missing) = if at[7].is_some() { (7, 8) } else { (8, 7) };
            return Err(CsvError::HalfLabelled {
                file: file.to_path_buf(),
                line,
                present: fmt.name_of(SIGNALS[present]).into(),
                missing: fmt.name_of(SIGNALS[missing]).into(),
            });
        }
        _ => {}
    }
    let trial_name = fmt.name_of("trial");
    let trial = find(trial_name)?;
    if trial.is_none() && trial_name != "trial" {
        return Err(CsvError::MissingColumn {
            file: file.to_path_buf(),
            line,
            column: trial_name.into(),
            hint: format!(" (--columns trial={trial_name})"),
        });
    }
    Ok(Columns {
        at,
        trial,
        width: names.len(),
    })
}

/// Parses a log (CSV text from `file`, named in errors) written in `fmt`'s
/// names and units into trials in fivebar's units.
pub(crate) fn parse_log(
    text: &str,
    file: &Path,
    fmt: &LogFormat,
) -> Result<Vec<RawTrial>, CsvError> {
    let file_buf = || file.to_path_buf();
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // The metadata comments, which the CSV reader skips with the other comments.
    let mut metas: Vec<TrialMeta> = Vec::new();
    for (ln0, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if let Some(json) = l.strip_prefix(META_PREFIX.trim_end()) {
            let m: TrialMeta =
                serde_json::from_str(json.trim()).map_err(|e| CsvError::BadMeta {
                    file: file_buf(),
                    line: ln0 + 1,
                    message: e.to_string(),
                })?;
            metas.push(m);
        }
    }
    let delimiter = fmt.delimiter.unwrap_or_else(|| detect_delimiter(text));
    // Comment and blank lines become a one-cell record "#" that is skipped
    // below, rather than being dropped by the reader, whose line count would
    // then miss them: every record keeps its line number.
    let marked: String = text
        .split_inclusive('\n')
        .map(|l| {
            let body = l.trim();
            if body.is_empty() || body.starts_with('#') {
                let end = if l.ends_with("\r\n") {
                    "\r\n"
                } else if l.ends_with('\n') {
                    "\n"
                } else {
                    ""
                };
                std::borrow::Cow::Owned(format!("#{end}"))
            } else {
                std::borrow::Cow::Borrowed(l)
            }
        })
        .collect();
    let text = marked.as_str();
    let mut rdr = ::csv::ReaderBuilder::new()
        .has_headers(false)
        .delimiter(delimiter)
        .flexible(true)
        .trim(::csv::Trim::All)
        .from_reader(text.as_bytes());
    let scale = fmt.scales();
    // A record's line from its byte position (the reader's own line count
    // lags on CRLF): after a CRLF the position is that line's '\n', after an
    // LF the next line's first byte.
    let newlines: Vec<u64> = text
        .bytes()
        .enumerate()
        .filter(|(_, b)| *b == b'\n')
        .map(|(i, _)| i as u64)
        .collect();
    let line_at = |p: Option<&::csv::Position>| {
        p.map_or(0, |p| 1 + newlines.partition_point(|&nl| nl <= p.byte()))
    };
    let mut cols: Option<Columns> = None;
    let mut trials: Vec<RawTrial> = Vec::new();
    let mut current_id: Option<String> = None;
    let mut record = ::csv::StringRecord::new();
    loop {
        let more = rdr.read_record(&mut record).map_err(|e| {
            let line = line_at(e.position());
            CsvError::Syntax {
                file: file_buf(),
                line,
                message: match e.kind() {
                    ::csv::ErrorKind::Utf8 { err, .. } => {
                        format!("field {} is not valid UTF-8", err.field() + 1)
                    }
                    _ => e.to_string(),
                },
            }
        })?;
        if !more {
            break;
        }
        let line = line_at(record.position());
        // A comment or blank line (marked above), or a line of only separators
        // (a spreadsheet's empty row).
        if (record.len() == 1 && &record[0] == "#") || record.iter().all(str::is_empty) {
            continue;
        }
        let Some(c) = &cols else {
            let names: Vec<String> = record.iter().map(String::from).collect();
            cols = Some(find_columns(&names, fmt, file, line)?);
            continue;
        };
        if record.len() != c.width {
            return Err(CsvError::RowLength {
                file: file_buf(),
                line,
                got: record.len(),
                expected: c.width,
            });
        }
        let id = c.trial.map(|i| record[i].to_string()).unwrap_or_default();
        if current_id.as_deref() != Some(id.as_str()) {
            current_id = Some(id);
            trials.push(RawTrial::default());
        }
        let mut v = [0.0; 9];
        for k in 0..9 {
            let Some(i) = c.at[k] else { continue };
            let cell = &record[i];
            let column = fmt.name_of(SIGNALS[k]).to_string();
            let x: f64 = cell.parse().map_err(|_| CsvError::NotNumeric {
                file: file_buf(),
                line,
                index: i + 1,
                column: column.clone(),
                cell: cell.to_string(),
            })?;
            if !x.is_finite() {
                return Err(CsvError::NonFinite {
                    file: file_buf(),
                    line,
                    index: i + 1,
                    column,
                    cell: cell.to_string(),
                });
            }
            v[k] = if scale[k] == 1.0 { x } else { x * scale[k] };
        }
        let t = trials
            .last_mut()
            .ok_or_else(|| CsvError::Empty { file: file_buf() })?;
        if let Some(&prev) = t.time.last() {
            if v[0] <= prev {
                return Err(CsvError::TimeNotIncreasing {
                    file: file_buf(),
                    line,
                    index: c.at[0].map_or(0, |i| i + 1),
                    column: fmt.name_of("time").into(),
                    previous: prev,
                    value: v[0],
                });
            }
        }
        for (k, (sig, x)) in t.signals_mut().into_iter().zip(v).enumerate() {
            if c.at[k].is_some() {
                sig.push(x);
            }
        }
    }
    if cols.is_none() {
        return Err(CsvError::Empty { file: file_buf() });
    }
    let use_meta = metas.len() == trials.len();
    for (k, t) in trials.iter_mut().enumerate() {
        t.meta = if use_meta {
            metas[k].clone()
        } else {
            let (x0, y0) = (
                t.x.first().copied().unwrap_or(0.0),
                t.y.first().copied().unwrap_or(0.0),
            );
            TrialMeta {
                position_index: k,
                trial_index: 0,
                grid_x_mm: x0,
                grid_y_mm: y0,
                start_x_mm: x0,
                start_y_mm: y0,
                seed: 0,
                stopped: false,
            }
        };
    }
    Ok(trials)
}

/// Reads the trials of one CSV file in fivebar's own format.
pub fn read_csv_file(path: &Path) -> Result<Vec<RawTrial>, CsvError> {
    read_log_file(path, &LogFormat::default())
}

/// Reads the trials of one log file written in `fmt`'s names and units.
pub(crate) fn read_log_file(path: &Path, fmt: &LogFormat) -> Result<Vec<RawTrial>, CsvError> {
    let bytes = crate::fsio::read(path)?;
    match std::str::from_utf8(&bytes) {
        Ok(text) => parse_log(text, path, fmt),
        Err(e) => {
            let at = e.valid_up_to();
            let line = 1 + bytes[..at].iter().filter(|&&b| b == b'\n').count();
            Err(CsvError::Syntax {
                file: path.to_path_buf(),
                line,
                message: format!("not UTF-8 (byte {at})"),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four samples; signal k of [`SIGNALS`] holds k, k + 1, k + 2, k + 3 (time
    /// in ms), x and y only when `labelled`.
    fn sample(labelled: bool) -> RawTrial {
        let mut t = RawTrial::default();
        let present = if labelled { 9 } else { 7 };
        for (k, sig) in t.signals_mut().into_iter().enumerate().take(present) {
            *sig = (0..4).map(|i| k as f64 + i as f64).collect();
        }
        t.time.iter_mut().for_each(|t| *t *= 0.001);
        t
    }

    #[test]
    fn header_only_and_empty_files() {
        let f = Path::new("a.csv");
        assert!(parse_csv(&SIGNALS.join(","), f).unwrap().is_empty());
        assert!(matches!(
            parse_csv("# just a comment\n", f),
            Err(CsvError::Empty { .. })
        ));
    }

    #[test]
    fn spreadsheet_dialects_read_the_same() {
        let f = Path::new("a.csv");
        let t = sample(true);
        let base = parse_csv(&trial_to_csv(&t), f).unwrap();
        let plain: String = trial_to_csv(&t)
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| format!("{l}\n"))
            .collect();
        let variants = [
            format!("\u{feff}{plain}"),
            plain.replace('\n', "\r\n"),
            plain.replace(',', ";"),
            plain.replace(',', "\t"),
            plain
                .lines()
                .map(|l| {
                    l.split(',')
                        .map(|c| format!("\"{c}\""))
                        .collect::<Vec<_>>()
                        .join(",")
                })
                .collect::<Vec<_>>()
                .join("\n"),
            format!("# logger v2\n\n{}", plain.replace('\n', ",extra\n")),
        ];
        for v in &variants {
            let got = parse_csv(v, f).unwrap_or_else(|e| panic!("{e}\n{v}"));
            assert_eq!(got.len(), 1, "{v}");
            assert_eq!(got[0].signals(), base[0].signals(), "{v}");
        }
    }

    #[test]
    fn unlabelled_logs_and_units() {
        let f = Path::new("a.csv");
        let t = sample(false);
        let got = parse_csv(&trial_to_csv(&t), f).unwrap();
        assert!(!got[0].is_labelled());
        assert_eq!(got[0].fx, t.fx);
        let text = "ms;m1;m4;fx;fy;a;b\n0;1;1;0;0;0;0\n2;2;2;0;0;180;4096\n";
        let fmt = LogFormat {
            columns: LogFormat::parse_columns("time=ms,tau1=m1,tau4=m4,Fx=fx,Fy=fy,enc1=a,enc2=b")
                .unwrap(),
            time_unit: TimeUnit::Ms,
            angle_unit: AngleUnit::Deg,
            torque_side: TorqueSide::Motor,
            gear_ratio: Some(10.0),
            ..Default::default()
        };
        let got = parse_log(text, f, &fmt).unwrap();
        assert_eq!(got[0].time, vec![0.0, 0.002]);
        assert_eq!(got[0].tau1, vec![10.0, 20.0]);
        assert!((got[0].enc1[1] - std::f64::consts::PI).abs() < 1e-15);
        assert!(matches!(
            LogFormat::parse_columns("Fz=a"),
            Err(LogFormatError::UnknownKey { .. })
        ));
        let e = parse_csv("time,tau1,tau4,Fx,Fy,enc1,enc2,x\n", f).unwrap_err();
        assert!(matches!(e, CsvError::HalfLabelled { .. }), "{e}");
    }

    #[test]
    fn cells_are_named_by_line_and_column() {
        let f = Path::new("a.csv");
        let text =
            "# c\ntime;tau1;tau4;Fx;Fy;enc1;enc2\r\n0;0;0;0;0;0;0\r\n1;0;0;\"12,5\";0;0;0\r\n";
        let e = parse_csv(text, f).unwrap_err().to_string();
        assert_eq!(
            e, "a.csv:4: column 4 \"Fx\": \"12,5\" is not a number",
            "{e}"
        );
    }
}
