//! Data-set files: many raw trials in one safetensors file.
//!
//! Layout (format "fivebar-dataset", version 1): one F64 tensor per signal, named
//! as in [`SIGNALS`] (`time`, `tau1`, ..., `y`), holding all trials concatenated,
//! plus `offsets` (I64, n_trials + 1): trial i is rows offsets[i]..offsets[i+1].
//! The header metadata (string map) holds `format`, `version`, `kind`
//! (train/test/imported), `seed`, `profile` (the simulator profile TOML, if any),
//! `signals` (JSON list of the tensor names in order) and `trials` (JSON list of
//! each trial's [`TrialMeta`]). numpy/PyTorch read it with the `safetensors` package.

use crate::data::trial::{RawTrial, TrialMeta, SIGNALS};
use safetensors::tensor::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The value of the `format` metadata key.
pub const FORMAT: &str = "fivebar-dataset";
/// The current file format version.
pub const VERSION: u32 = 1;

/// Where a data set came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetKind {
    /// Simulated training set (the training grid).
    Train,
    /// Simulated test set (the test grid).
    Test,
    /// Imported from CSV logs (e.g. a real robot).
    Imported,
}

impl DatasetKind {
    /// The lowercase name stored in files.
    pub fn as_str(self) -> &'static str {
        match self {
            DatasetKind::Train => "train",
            DatasetKind::Test => "test",
            DatasetKind::Imported => "imported",
        }
    }

    fn parse(s: &str) -> Option<DatasetKind> {
        match s {
            "train" => Some(DatasetKind::Train),
            "test" => Some(DatasetKind::Test),
            "imported" => Some(DatasetKind::Imported),
            _ => None,
        }
    }
}

impl std::fmt::Display for DatasetKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A set of raw trials with its provenance.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// Train, test or imported.
    pub kind: DatasetKind,
    /// The simulator profile (TOML text) the trials were made with, if simulated.
    pub profile: Option<String>,
    /// The data-set seed trial seeds were derived from (0 for imported data).
    pub seed: u64,
    /// The trials, in grid order (position-major, then trial index).
    pub trials: Vec<RawTrial>,
}

/// Errors reading or writing data-set files.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file could not be read or written.
    #[error(transparent)]
    Io(#[from] crate::fsio::FileError),
    /// The file is not a valid safetensors file.
    #[error("{path}: not a safetensors file: {message}")]
    Safetensors { path: PathBuf, message: String },
    /// The file is safetensors but not a fivebar data set of a supported version,
    /// or its contents are inconsistent.
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// A trial's signals have different lengths.
    #[error("trial {index}: signal {signal} has {got} samples, time has {expected}")]
    Ragged {
        index: usize,
        signal: &'static str,
        got: usize,
        expected: usize,
    },
}

impl Dataset {
    /// Total number of samples over all trials.
    pub fn total_samples(&self) -> usize {
        self.trials.iter().map(|t| t.len()).sum()
    }

    /// Serialises to safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, DataError> {
        for (index, t) in self.trials.iter().enumerate() {
            let n = t.len();
            for (signal, s) in SIGNALS.iter().zip(t.signals()) {
                if s.len() != n {
                    return Err(DataError::Ragged {
                        index,
                        signal,
                        got: s.len(),
                        expected: n,
                    });
                }
            }
        }
        // Signal bytes are streamed into the output after the header (no per-column
        // copies: a paper training set is ~270 MB).
        let column_bytes = self.total_samples() * 8;
        let mut offsets = vec![0i64];
        for t in &self.trials {
            offsets.push(offsets[offsets.len() - 1] + t.len() as i64);
        }
        let offset_bytes: Vec<u8> = offsets.iter().flat_map(|x| x.to_le_bytes()).collect();
        let metas: Vec<&TrialMeta> = self.trials.iter().map(|t| &t.meta).collect();
        // The header is written here rather than by `safetensors::serialize`, whose
        // metadata is a HashMap with a per-process random order: the same data set
        // must give the same bytes. serde_json maps are sorted by key.
        let mut md = serde_json::Map::new();
        let s = |v: &str| serde_json::Value::String(v.to_string());
        md.insert("format".into(), s(FORMAT));
        md.insert("version".into(), s(&VERSION.to_string()));
        md.insert("kind".into(), s(self.kind.as_str()));
        md.insert("seed".into(), s(&self.seed.to_string()));
        if let Some(p) = &self.profile {
            md.insert("profile".into(), s(p));
        }
        md.insert(
            "signals".into(),
            s(&serde_json::to_string(&SIGNALS).unwrap_or_default()),
        );
        let trials_json = serde_json::to_string(&metas).map_err(|e| DataError::Format {
            path: PathBuf::new(),
            message: format!("trial metadata: {e}"),
        })?;
        md.insert("trials".into(), serde_json::Value::String(trials_json));
        let mut header = serde_json::Map::new();
        header.insert("__metadata__".into(), serde_json::Value::Object(md));
        let total = self.total_samples();
        let mut at = 0usize;
        let mut entry = |dtype: &str, len: usize, bytes: usize| {
            let v = serde_json::json!({ "dtype": dtype, "shape": [len], "data_offsets": [at, at + bytes] });
            at += bytes;
            v
        };
        for name in SIGNALS {
            header.insert(name.to_string(), entry("F64", total, column_bytes));
        }
        header.insert(
            "offsets".into(),
            entry("I64", offsets.len(), offset_bytes.len()),
        );
        let mut head = serde_json::to_string(&serde_json::Value::Object(header))
            .map_err(|e| DataError::Format {
                path: PathBuf::new(),
                message: format!("header: {e}"),
            })?
            .into_bytes();
        // safetensors pads the header with spaces to a multiple of 8 bytes.
        while head.len() % 8 != 0 {
            head.push(b' ');
        }
        let mut out = Vec::with_capacity(8 + head.len() + at);
        out.extend((head.len() as u64).to_le_bytes());
        out.extend(head);
        for k in 0..SIGNALS.len() {
            for t in &self.trials {
                for v in t.signals()[k] {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
        out.extend(offset_bytes);
        Ok(out)
    }

    /// Writes the data set to `path` (atomically).
    pub fn write(&self, path: &Path) -> Result<(), DataError> {
        let bytes = self.to_bytes().map_err(|e| with_path(e, path))?;
        crate::fsio::write_atomic(path, &bytes)?;
        Ok(())
    }

    /// Reads a data set written by [`Dataset::write`].
    pub fn read(path: &Path) -> Result<Dataset, DataError> {
        let bytes = crate::fsio::read(path)?;
        Dataset::from_bytes(&bytes).map_err(|e| with_path(e, path))
    }

    /// Parses safetensors bytes (errors carry an empty path; [`Dataset::read`] fills it).
    pub fn from_bytes(bytes: &[u8]) -> Result<Dataset, DataError> {
        let fmt = |message: String| DataError::Format {
            path: PathBuf::new(),
            message,
        };
        let st = SafeTensors::deserialize(bytes).map_err(|e| DataError::Safetensors {
            path: PathBuf::new(),
            message: e.to_string(),
        })?;
        let (_, header) =
            SafeTensors::read_metadata(bytes).map_err(|e| DataError::Safetensors {
                path: PathBuf::new(),
                message: e.to_string(),
            })?;
        let md = header.metadata().clone().unwrap_or_default();
        let get = |k: &str| {
            md.get(k)
                .ok_or_else(|| fmt(format!("metadata key {k:?} missing")))
        };
        if get("format")? != FORMAT {
            return Err(fmt(format!(
                "format is {:?}, expected {FORMAT:?}",
                md["format"]
            )));
        }
        let version: u32 = get("version")?
            .parse()
            .map_err(|_| fmt("version is not a number".into()))?;
        if version != VERSION {
            return Err(fmt(format!(
                "unsupported version {version} (this build reads {VERSION})"
            )));
        }
        let kind = DatasetKind::parse(get("kind")?)
            .ok_or_else(|| fmt(format!("unknown kind {:?}", md["kind"])))?;
        let seed: u64 = get("seed")?
            .parse()
            .map_err(|_| fmt("seed is not a u64".into()))?;
        let metas: Vec<TrialMeta> = serde_json::from_str(get("trials")?)
            .map_err(|e| fmt(format!("metadata \"trials\": {e}")))?;
        let tensor = |name: &str, dtype: Dtype| -> Result<Vec<u8>, DataError> {
            let t = st
                .tensor(name)
                .map_err(|_| fmt(format!("tensor {name:?} missing")))?;
            if t.dtype() != dtype || t.shape().len() != 1 {
                return Err(fmt(format!(
                    "tensor {name:?} must be 1-D {dtype:?}, is {:?} {:?}",
                    t.dtype(),
                    t.shape()
                )));
            }
            Ok(t.data().to_vec())
        };
        let offsets: Vec<i64> = tensor("offsets", Dtype::I64)?
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect();
        if offsets.len() != metas.len() + 1 {
            return Err(fmt(format!(
                "{} offsets for {} trials",
                offsets.len(),
                metas.len()
            )));
        }
        let mut cols: Vec<Vec<f64>> = Vec::with_capacity(SIGNALS.len());
        for name in SIGNALS {
            let b = tensor(name, Dtype::F64)?;
            cols.push(
                b.chunks_exact(8)
                    .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                    .collect(),
            );
        }
        let total = cols[0].len();
        if cols.iter().any(|c| c.len() != total) {
            return Err(fmt("signal tensors differ in length".into()));
        }
        if offsets[0] != 0
            || offsets.windows(2).any(|w| w[1] < w[0])
            || offsets[offsets.len() - 1] as usize != total
        {
            return Err(fmt(format!(
                "offsets are not a partition of the {total} samples"
            )));
        }
        let mut trials = Vec::with_capacity(metas.len());
        for (i, meta) in metas.into_iter().enumerate() {
            let (a, b) = (offsets[i] as usize, offsets[i + 1] as usize);
            let s = |k: usize| cols[k][a..b].to_vec();
            trials.push(RawTrial {
                meta,
                time: s(0),
                tau1: s(1),
                tau4: s(2),
                fx: s(3),
                fy: s(4),
                enc1: s(5),
                enc2: s(6),
                x: s(7),
                y: s(8),
            });
        }
        Ok(Dataset {
            kind,
            profile: md.get("profile").cloned(),
            seed,
            trials,
        })
    }
}

fn with_path(e: DataError, path: &Path) -> DataError {
    match e {
        DataError::Safetensors { message, .. } => DataError::Safetensors {
            path: path.to_path_buf(),
            message,
        },
        DataError::Format { message, .. } => DataError::Format {
            path: path.to_path_buf(),
            message,
        },
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(i: usize, n: usize) -> RawTrial {
        let v = |k: f64| {
            (0..n)
                .map(|j| k + j as f64 * 0.1 + i as f64)
                .collect::<Vec<_>>()
        };
        RawTrial {
            meta: TrialMeta {
                position_index: i,
                trial_index: 1,
                grid_x_mm: -10.0,
                seed: 99,
                stopped: i == 1,
                ..Default::default()
            },
            time: v(0.0),
            tau1: v(1.0),
            tau4: v(2.0),
            fx: v(3.0),
            fy: v(4.0),
            enc1: v(5.0),
            enc2: v(6.0),
            x: v(7.0),
            y: v(8.0),
        }
    }

    #[test]
    fn round_trip_and_bad_files() {
        let ds = Dataset {
            kind: DatasetKind::Test,
            profile: Some("[a]\nb = 1\n".into()),
            seed: u64::MAX,
            trials: vec![trial(0, 5), trial(1, 0), trial(2, 3)],
        };
        let bytes = ds.to_bytes().unwrap();
        assert_eq!(
            bytes,
            ds.clone().to_bytes().unwrap(),
            "serialisation must be deterministic"
        );
        let back = Dataset::from_bytes(&bytes).unwrap();
        assert_eq!(back, ds);
        assert!(matches!(
            Dataset::from_bytes(b"garbage"),
            Err(DataError::Safetensors { .. })
        ));
        let mut ragged = ds.clone();
        ragged.trials[0].fy.pop();
        assert!(matches!(
            ragged.to_bytes(),
            Err(DataError::Ragged {
                index: 0,
                signal: "Fy",
                ..
            })
        ));
    }
}
