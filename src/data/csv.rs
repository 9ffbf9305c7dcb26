//! CSV trials: the format a real robot's logs come in, and an export of simulated
//! data sets.
//!
//! Columns (header line required, any order, extra columns ignored):
//! `time,tau1,tau4,Fx,Fy,enc1,enc2,x,y` in s, N m, N m, N, N, rad, rad, mm, mm
//! (see [`RawTrial`]). One trial per file, or several in one file with an extra
//! integer `trial` column (rows of a trial contiguous). Lines starting with `#`
//! are comments; a comment `# fivebar-meta {json}` carries one trial's
//! [`TrialMeta`] (in trial order) so an export re-imports exactly. Without it the
//! metadata is inferred: grid and start position = the first (x, y) sample.
//! Within a trial, time must increase strictly; every cell must be a finite number.

use crate::data::trial::{RawTrial, TrialMeta, SIGNALS};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The comment prefix carrying a trial's metadata.
pub const META_PREFIX: &str = "# fivebar-meta ";

/// What is wrong with a CSV file; every variant names the file, line (1-based)
/// and column.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    /// The file could not be read or written.
    #[error(transparent)]
    Io(#[from] crate::fsio::FileError),
    /// The file has no header line.
    #[error("{file}: empty file (no header line)")]
    Empty { file: PathBuf },
    /// A required column is missing from the header.
    #[error("{file}:{line}: missing column {column:?} in the header")]
    MissingColumn {
        file: PathBuf,
        line: usize,
        column: String,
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
    #[error("{file}:{line}: column {column:?}: {cell:?} is not a number")]
    NotNumeric {
        file: PathBuf,
        line: usize,
        column: String,
        cell: String,
    },
    /// A cell is NaN or infinite.
    #[error("{file}:{line}: column {column:?}: {cell:?} is not finite")]
    NonFinite {
        file: PathBuf,
        line: usize,
        column: String,
        cell: String,
    },
    /// Time does not increase within a trial.
    #[error("{file}:{line}: column \"time\": {value} s does not increase after {previous} s")]
    TimeNotIncreasing {
        file: PathBuf,
        line: usize,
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
}

fn push_row(out: &mut String, trial: Option<usize>, t: &RawTrial, i: usize) {
    if let Some(k) = trial {
        let _ = write!(out, "{k},");
    }
    let s = t.signals();
    for (c, sig) in s.iter().enumerate() {
        // `{}` prints the shortest representation that parses back to the same f64.
        let _ = write!(out, "{}", sig[i]);
        out.push(if c + 1 == s.len() { '\n' } else { ',' });
    }
}

fn meta_line(out: &mut String, m: &TrialMeta) {
    out.push_str(META_PREFIX);
    out.push_str(&serde_json::to_string(m).unwrap_or_default());
    out.push('\n');
}

/// One trial as CSV text (metadata comment, header, rows).
pub fn trial_to_csv(t: &RawTrial) -> String {
    let mut out = String::new();
    meta_line(&mut out, &t.meta);
    out.push_str(&SIGNALS.join(","));
    out.push('\n');
    for i in 0..t.len() {
        push_row(&mut out, None, t, i);
    }
    out
}

/// Several trials in one CSV text with a leading `trial` column (0, 1, ...).
pub fn trials_to_csv(trials: &[RawTrial]) -> String {
    let mut out = String::new();
    for t in trials {
        meta_line(&mut out, &t.meta);
    }
    out.push_str("trial,");
    out.push_str(&SIGNALS.join(","));
    out.push('\n');
    for (k, t) in trials.iter().enumerate() {
        for i in 0..t.len() {
            push_row(&mut out, Some(k), t, i);
        }
    }
    out
}

/// Parses CSV text (from `file`, named in errors) into its trials.
pub fn parse_csv(text: &str, file: &Path) -> Result<Vec<RawTrial>, CsvError> {
    let file_buf = || file.to_path_buf();
    let mut metas: Vec<TrialMeta> = Vec::new();
    let mut header: Option<(usize, Vec<String>)> = None;
    let mut cols = [0usize; 9];
    let mut trial_col: Option<usize> = None;
    let mut trials: Vec<RawTrial> = Vec::new();
    let mut current_id: Option<String> = None;
    for (ln0, raw) in text.lines().enumerate() {
        let line = ln0 + 1;
        let l = raw.trim();
        if l.is_empty() {
            continue;
        }
        if let Some(rest) = l.strip_prefix('#') {
            if let Some(json) = l.strip_prefix(META_PREFIX.trim_end()) {
                let m: TrialMeta =
                    serde_json::from_str(json.trim()).map_err(|e| CsvError::BadMeta {
                        file: file_buf(),
                        line,
                        message: e.to_string(),
                    })?;
                metas.push(m);
            }
            let _ = rest;
            continue;
        }
        let cells: Vec<&str> = l.split(',').map(|c| c.trim()).collect();
        let Some((_, names)) = &header else {
            let names: Vec<String> = cells.iter().map(|c| c.to_string()).collect();
            for (k, want) in SIGNALS.iter().enumerate() {
                cols[k] = names.iter().position(|n| n == want).ok_or_else(|| {
                    CsvError::MissingColumn {
                        file: file_buf(),
                        line,
                        column: want.to_string(),
                    }
                })?;
            }
            trial_col = names.iter().position(|n| n == "trial");
            header = Some((line, names));
            continue;
        };
        if cells.len() != names.len() {
            return Err(CsvError::RowLength {
                file: file_buf(),
                line,
                got: cells.len(),
                expected: names.len(),
            });
        }
        let id = trial_col.map(|c| cells[c].to_string()).unwrap_or_default();
        if current_id.as_deref() != Some(id.as_str()) {
            current_id = Some(id);
            trials.push(RawTrial::default());
        }
        let mut v = [0.0; 9];
        for k in 0..9 {
            let cell = cells[cols[k]];
            let x: f64 = cell.parse().map_err(|_| CsvError::NotNumeric {
                file: file_buf(),
                line,
                column: SIGNALS[k].to_string(),
                cell: cell.to_string(),
            })?;
            if !x.is_finite() {
                return Err(CsvError::NonFinite {
                    file: file_buf(),
                    line,
                    column: SIGNALS[k].to_string(),
                    cell: cell.to_string(),
                });
            }
            v[k] = x;
        }
        let t = trials
            .last_mut()
            .ok_or_else(|| CsvError::Empty { file: file_buf() })?;
        if let Some(&prev) = t.time.last() {
            if v[0] <= prev {
                return Err(CsvError::TimeNotIncreasing {
                    file: file_buf(),
                    line,
                    column: "time".into(),
                    previous: prev,
                    value: v[0],
                });
            }
        }
        for (sig, x) in t.signals_mut().into_iter().zip(v) {
            sig.push(x);
        }
    }
    if header.is_none() {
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

/// Reads the trials of one CSV file.
pub fn read_csv_file(path: &Path) -> Result<Vec<RawTrial>, CsvError> {
    let bytes = crate::fsio::read(path)?;
    let text = String::from_utf8_lossy(&bytes);
    parse_csv(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_only_and_empty_files() {
        let f = Path::new("a.csv");
        assert!(parse_csv(&SIGNALS.join(","), f).unwrap().is_empty());
        assert!(matches!(
            parse_csv("# just a comment\n", f),
            Err(CsvError::Empty { .. })
        ));
    }
}
