//! Data-set files: many raw trials in one safetensors file.
//!
//! Layout (format "fivebar-dataset", version 1): one F64 tensor per signal, named
//! as in [`SIGNALS`] (`time`, `tau1`, ..., `y`), holding all trials concatenated,
//! plus `offsets` (I64, n_trials + 1): trial i is rows `offsets[i]..offsets[i+1]`.
//! The header metadata (string map) holds `format`, `version`, `kind`
//! (train/test/imported), `seed`, `profile` (the simulator profile TOML, if any),
//! `profile_stamp` (JSON [`ProfileStamp`]: the profile's name, revision and value
//! hash, if any),
//! `signals` (JSON list of the tensor names in order) and `trials` (JSON list of
//! each trial's [`TrialMeta`]). numpy/PyTorch read it with the `safetensors` package.
//!
//! A set of unlabelled trials (imported from logs without x, y) has the key
//! `labelled` = `false` and NaN in its `x`, `y` tensors (same shapes, so the
//! layout is unchanged); its trials read back with empty x, y. Without the key
//! a set is labelled (every file written before the key existed).

use crate::data::trial::{RawTrial, TrialMeta, SIGNALS};
use crate::provenance::ProfileStamp;
use crate::st::{self, Dtype, HeaderError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, Cursor, Read, Seek, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The value of the `format` metadata key.
pub(crate) const FORMAT: &str = "fivebar-dataset";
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
    /// That profile's name, revision and value hash, if simulated.
    pub profile_stamp: Option<ProfileStamp>,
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
    /// Labelled and unlabelled trials in one set.
    #[error(
        "trial {index} is {this}, trial 0 is {first}: a data set is all labelled or all unlabelled"
    )]
    MixedLabels {
        index: usize,
        this: &'static str,
        first: &'static str,
    },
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
    pub(crate) fn total_samples(&self) -> usize {
        self.trials.iter().map(|t| t.len()).sum()
    }

    /// Whether the trials carry labels x, y (an empty set counts as labelled).
    pub fn is_labelled(&self) -> bool {
        self.trials.iter().all(|t| t.is_labelled())
    }

    /// The safetensors header (length prefix, JSON, padding) and the `offsets`
    /// tensor's bytes; the signal bytes go between them.
    fn header(&self) -> Result<(Vec<u8>, Vec<u8>), DataError> {
        let labelled = self.trials.first().is_none_or(|t| t.is_labelled());
        let word = |l: bool| if l { "labelled" } else { "unlabelled" };
        for (index, t) in self.trials.iter().enumerate() {
            let n = t.len();
            if t.is_labelled() != labelled {
                return Err(DataError::MixedLabels {
                    index,
                    this: word(t.is_labelled()),
                    first: word(labelled),
                });
            }
            for (k, (signal, s)) in SIGNALS.iter().zip(t.signals()).enumerate() {
                if s.len() != n && !(k >= 7 && !labelled && s.is_empty()) {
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
        let json = |what: &str, e: serde_json::Error| DataError::Format {
            path: PathBuf::new(),
            message: format!("{what}: {e}"),
        };
        let mut md = BTreeMap::new();
        md.insert("format".to_string(), FORMAT.to_string());
        md.insert("version".into(), VERSION.to_string());
        md.insert("kind".into(), self.kind.as_str().to_string());
        if !labelled {
            md.insert("labelled".into(), "false".into());
        }
        md.insert("seed".into(), self.seed.to_string());
        if let Some(stamp) = &self.profile_stamp {
            let text = serde_json::to_string(stamp).map_err(|e| json("profile stamp", e))?;
            md.insert("profile_stamp".into(), text);
        }
        if let Some(p) = &self.profile {
            md.insert("profile".into(), p.clone());
        }
        let signals = serde_json::to_string(&SIGNALS).map_err(|e| json("signal names", e))?;
        md.insert("signals".into(), signals);
        let trials = serde_json::to_string(&metas).map_err(|e| json("trial metadata", e))?;
        md.insert("trials".into(), trials);
        let total = self.total_samples();
        let column = |name| st::Slot {
            name,
            dtype: "F64",
            shape: vec![total],
            len: column_bytes,
        };
        let offsets_slot = st::Slot {
            name: "offsets",
            dtype: "I64",
            shape: vec![offsets.len()],
            len: offset_bytes.len(),
        };
        let slots = SIGNALS.iter().map(|&n| column(n)).chain([offsets_slot]);
        let out = st::header(slots, &md);
        Ok((out, offset_bytes))
    }

    /// Writes the file's bytes to `w`: `header`, each signal of every trial, `offsets`.
    fn write_body(&self, header: &[u8], offsets: &[u8], w: &mut dyn Write) -> io::Result<()> {
        w.write_all(header)?;
        let mut buf = Vec::new();
        for k in 0..SIGNALS.len() {
            for t in &self.trials {
                buf.clear();
                let sig = t.signals()[k];
                if sig.len() == t.len() {
                    buf.extend(sig.iter().flat_map(|v| v.to_le_bytes()));
                } else {
                    // Unlabelled x, y: NaN of the trial's length.
                    buf.extend((0..t.len()).flat_map(|_| f64::NAN.to_le_bytes()));
                }
                w.write_all(&buf)?;
            }
        }
        w.write_all(offsets)
    }

    /// Serialises to safetensors bytes (the bytes [`Dataset::write`] writes).
    pub fn to_bytes(&self) -> Result<Vec<u8>, DataError> {
        let (header, offsets) = self.header()?;
        let mut out =
            Vec::with_capacity(header.len() + self.total_samples() * 8 * 9 + offsets.len());
        self.write_body(&header, &offsets, &mut out)
            .map_err(|e| DataError::Format {
                path: PathBuf::new(),
                message: format!("serialising: {e}"),
            })?;
        Ok(out)
    }

    /// Writes the data set to `path` (atomically), streaming the signals into
    /// the temporary file rather than building the whole file in memory first.
    pub fn write(&self, path: &Path) -> Result<(), DataError> {
        let (header, offsets) = self.header().map_err(|e| with_path(e, path))?;
        crate::fsio::write_atomic_with(path, |w| self.write_body(&header, &offsets, w))?;
        Ok(())
    }

    /// Reads a data set written by [`Dataset::write`] (through a
    /// [`DatasetReader`], so only the trials are held, not the file's bytes too).
    pub fn read(path: &Path) -> Result<Dataset, DataError> {
        DatasetReader::open(path)?.read_all()
    }

    /// Parses safetensors bytes (errors carry an empty path; [`Dataset::read`]
    /// names the file). The same parser and checks as [`DatasetReader`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Dataset, DataError> {
        let mut src = Cursor::new(bytes);
        let layout = Layout::parse(&mut src).map_err(|e| e.into_data_error(Path::new("")))?;
        let trials = layout
            .read_trials(&mut src, 0..layout.metas.len())
            .map_err(|e| e.into_data_error(Path::new("")))?;
        Ok(layout.into_dataset(trials))
    }
}

/// At most this many samples per signal are read at once when visiting a file's
/// trials (whole trials: a longer trial is read alone).
const CHUNK_SAMPLES: usize = 1 << 16;

/// A parse failure before the path is known: the file's own error or an I/O one.
enum ParseError {
    Data(DataError),
    Io(io::Error),
}

impl From<DataError> for ParseError {
    fn from(e: DataError) -> Self {
        ParseError::Data(e)
    }
}

impl From<io::Error> for ParseError {
    fn from(e: io::Error) -> Self {
        ParseError::Io(e)
    }
}

impl From<HeaderError> for ParseError {
    fn from(e: HeaderError) -> Self {
        match e {
            HeaderError::Io(e) => ParseError::Io(e),
            HeaderError::Format(e) => ParseError::Data(DataError::Safetensors {
                path: PathBuf::new(),
                message: e.to_string(),
            }),
        }
    }
}

impl ParseError {
    fn into_data_error(self, path: &Path) -> DataError {
        match self {
            ParseError::Data(e) => with_path(e, path),
            ParseError::Io(source) => DataError::Io(crate::fsio::FileError {
                path: path.to_path_buf(),
                source,
            }),
        }
    }
}

/// A validated data-set header: provenance, trial metadata and where each
/// trial's samples are.
#[derive(Clone, Debug)]
struct Layout {
    kind: DatasetKind,
    profile: Option<String>,
    profile_stamp: Option<ProfileStamp>,
    seed: u64,
    /// False for a set of unlabelled trials (metadata `labelled` = `false`).
    labelled: bool,
    metas: Vec<TrialMeta>,
    /// n_trials + 1 row offsets: trial i is rows offsets[i]..offsets[i + 1].
    offsets: Vec<usize>,
    /// Byte position in the file of each signal's first sample, [`SIGNALS`] order.
    columns: [u64; 9],
}

impl Layout {
    /// Reads and checks the header and the `offsets` tensor (not the samples).
    fn parse<R: Read + Seek + ?Sized>(src: &mut R) -> Result<Layout, ParseError> {
        let fmt = |message: String| DataError::Format {
            path: PathBuf::new(),
            message,
        };
        let (n, header) = st::read_header(src)?;
        let data_start = 8 + n as u64;
        let md = header.metadata().clone().unwrap_or_default();
        let get = |k: &str| {
            md.get(k)
                .ok_or_else(|| fmt(format!("metadata key {k:?} missing")))
        };
        if get("format")? != FORMAT {
            return Err(fmt(format!("format is {:?}, expected {FORMAT:?}", md["format"])).into());
        }
        let version: u32 = get("version")?
            .parse()
            .map_err(|_| fmt("version is not a number".into()))?;
        if version != VERSION {
            return Err(fmt(format!(
                "unsupported version {version} (this build reads {VERSION})"
            ))
            .into());
        }
        let kind = DatasetKind::parse(get("kind")?)
            .ok_or_else(|| fmt(format!("unknown kind {:?}", md["kind"])))?;
        let seed: u64 = get("seed")?
            .parse()
            .map_err(|_| fmt("seed is not a u64".into()))?;
        let labelled = match md.get("labelled").map(String::as_str) {
            None | Some("true") => true,
            Some("false") => false,
            Some(other) => {
                return Err(fmt(format!(
                    "labelled is {other:?}, expected \"true\" or \"false\""
                ))
                .into())
            }
        };
        let metas: Vec<TrialMeta> = serde_json::from_str(get("trials")?)
            .map_err(|e| fmt(format!("metadata \"trials\": {e}")))?;
        let profile_stamp = md
            .get("profile_stamp")
            .map(|v| serde_json::from_str::<ProfileStamp>(v))
            .transpose()
            .map_err(|e| fmt(format!("metadata \"profile_stamp\": {e}")))?;
        // (byte position, element count) of a 1-D tensor of `dtype`; the range
        // lies inside the file (checked by `st::read_header`).
        let tensor = |name: &str, dtype: Dtype| -> Result<(u64, usize), DataError> {
            let t = header
                .info(name)
                .ok_or_else(|| fmt(format!("tensor {name:?} missing")))?;
            if t.dtype != dtype || t.shape.len() != 1 {
                return Err(fmt(format!(
                    "tensor {name:?} must be 1-D {dtype:?}, is {:?} {:?}",
                    t.dtype, t.shape
                )));
            }
            let (s, e) = t.data_offsets;
            Ok((data_start + s as u64, (e - s) / dtype.size()))
        };
        let (at, count) = tensor("offsets", Dtype::I64)?;
        if count != metas.len() + 1 {
            return Err(fmt(format!("{count} offsets for {} trials", metas.len())).into());
        }
        let mut raw = vec![0u8; count * 8];
        st::read_at(src, &mut raw, at)?;
        let offsets: Vec<i64> = raw
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect();
        drop(raw);
        let mut columns = [0u64; 9];
        let mut lens = [0usize; 9];
        for (k, name) in SIGNALS.iter().enumerate() {
            (columns[k], lens[k]) = tensor(name, Dtype::F64)?;
        }
        let total = lens[0];
        if lens.iter().any(|&l| l != total) {
            return Err(fmt("signal tensors differ in length".into()).into());
        }
        if offsets[0] != 0
            || offsets.windows(2).any(|w| w[1] < w[0])
            || offsets[offsets.len() - 1] as usize != total
        {
            return Err(fmt(format!(
                "offsets are not a partition of the {total} samples"
            ))
            .into());
        }
        Ok(Layout {
            kind,
            profile: md.get("profile").cloned(),
            profile_stamp,
            seed,
            labelled,
            metas,
            offsets: offsets.iter().map(|&o| o as usize).collect(),
            columns,
        })
    }

    /// Reads the trials `range` (each signal's samples for the whole range in
    /// one read).
    fn read_trials<R: Read + Seek + ?Sized>(
        &self,
        src: &mut R,
        range: Range<usize>,
    ) -> Result<Vec<RawTrial>, ParseError> {
        let (first, rows) = (
            self.offsets[range.start],
            self.offsets[range.end] - self.offsets[range.start],
        );
        let mut trials: Vec<RawTrial> = self.metas[range.clone()]
            .iter()
            .map(|meta| RawTrial {
                meta: meta.clone(),
                ..Default::default()
            })
            .collect();
        let mut buf = vec![0u8; rows * 8];
        for (k, &column) in self.columns.iter().enumerate() {
            if k >= 7 && !self.labelled {
                // Unlabelled: x, y stay empty (the file holds NaN).
                continue;
            }
            st::read_at(src, &mut buf, column + first as u64 * 8)?;
            for (t, i) in trials.iter_mut().zip(range.clone()) {
                let (a, b) = (self.offsets[i] - first, self.offsets[i + 1] - first);
                *t.signals_mut()[k] = buf[a * 8..b * 8]
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                    .collect();
            }
        }
        Ok(trials)
    }

    /// Consecutive ranges of whole trials of at most [`CHUNK_SAMPLES`] samples
    /// each (or one longer trial).
    fn chunks(&self) -> Vec<Range<usize>> {
        let mut out = Vec::new();
        let mut a = 0;
        while a < self.metas.len() {
            let mut b = a + 1;
            while b < self.metas.len() && self.offsets[b + 1] - self.offsets[a] <= CHUNK_SAMPLES {
                b += 1;
            }
            out.push(a..b);
            a = b;
        }
        out
    }

    fn into_dataset(self, trials: Vec<RawTrial>) -> Dataset {
        Dataset {
            kind: self.kind,
            profile: self.profile,
            profile_stamp: self.profile_stamp,
            seed: self.seed,
            trials,
        }
    }
}

/// A data-set file opened for reading a few trials at a time.
///
/// [`DatasetReader::open`] reads and checks only the header, the trial
/// metadata and the `offsets` tensor (the same checks and errors as
/// [`Dataset::read`]); the samples are read on demand (seek and read), so
/// training on the paper's 275 MB training set never holds the whole file.
#[derive(Debug)]
pub struct DatasetReader {
    path: PathBuf,
    /// Locked for each read: a read is a seek and then reads from there.
    file: Mutex<File>,
    layout: Layout,
}

impl DatasetReader {
    /// Opens `path` and checks its header; errors name the file.
    pub fn open(path: &Path) -> Result<DatasetReader, DataError> {
        let file = File::open(path).map_err(|source| {
            DataError::Io(crate::fsio::FileError {
                path: path.to_path_buf(),
                source,
            })
        })?;
        let mut file = file;
        let layout = Self::check_file(&file)
            .and_then(|()| Layout::parse(&mut file))
            .map_err(|e| e.into_data_error(path))?;
        Ok(DatasetReader {
            path: path.to_path_buf(),
            file: Mutex::new(file),
            layout,
        })
    }

    /// A folder opens like a file on some systems; it is refused before reading.
    fn check_file(file: &File) -> Result<(), ParseError> {
        if file.metadata()?.is_dir() {
            return Err(io::Error::from(io::ErrorKind::IsADirectory).into());
        }
        Ok(())
    }

    /// The file this reads.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Train, test or imported.
    pub fn kind(&self) -> DatasetKind {
        self.layout.kind
    }

    /// The simulator profile (TOML text) the trials were made with, if simulated.
    pub fn profile(&self) -> Option<&str> {
        self.layout.profile.as_deref()
    }

    /// That profile's name, revision and value hash, if simulated.
    pub fn profile_stamp(&self) -> Option<&ProfileStamp> {
        self.layout.profile_stamp.as_ref()
    }

    /// Whether the trials carry labels x, y (see the module docs).
    pub fn is_labelled(&self) -> bool {
        self.layout.labelled
    }

    /// The data-set seed.
    pub fn seed(&self) -> u64 {
        self.layout.seed
    }

    /// The metadata of every trial, in file order.
    pub fn metas(&self) -> &[TrialMeta] {
        &self.layout.metas
    }

    /// Number of trials.
    pub fn len(&self) -> usize {
        self.layout.metas.len()
    }

    /// Whether the file holds no trials.
    pub fn is_empty(&self) -> bool {
        self.layout.metas.is_empty()
    }

    /// Reads the trials `range` (indices into [`DatasetReader::metas`]).
    pub(crate) fn read_trials(&self, range: Range<usize>) -> Result<Vec<RawTrial>, DataError> {
        if range.start > range.end || range.end > self.len() {
            return Err(DataError::Format {
                path: self.path.clone(),
                message: format!("trials {range:?} asked of {} trials", self.len()),
            });
        }
        // A panic while the lock was held leaves the file's position
        // anywhere, which does not matter: every read seeks first.
        let mut file = self.file.lock().unwrap_or_else(|e| e.into_inner());
        self.layout
            .read_trials(&mut *file, range)
            .map_err(|e| e.into_data_error(&self.path))
    }

    /// Calls `f(index, trial)` on every trial in file order, reading a chunk of
    /// trials at a time; stops at the first error (`f`'s, or a read's).
    pub fn for_each<E: From<DataError>>(
        &self,
        mut f: impl FnMut(usize, &RawTrial) -> Result<(), E>,
    ) -> Result<(), E> {
        for range in self.layout.chunks() {
            let first = range.start;
            for (k, t) in self.read_trials(range)?.iter().enumerate() {
                f(first + k, t)?;
            }
        }
        Ok(())
    }

    /// Reads every trial into an in-memory [`Dataset`].
    pub(crate) fn read_all(self) -> Result<Dataset, DataError> {
        let trials = self.read_trials(0..self.len())?;
        Ok(self.layout.into_dataset(trials))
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
        DataError::Io(crate::fsio::FileError { path: p, source }) if p.as_os_str().is_empty() => {
            DataError::Io(crate::fsio::FileError {
                path: path.to_path_buf(),
                source,
            })
        }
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
            profile_stamp: Some(ProfileStamp {
                name: "toy".into(),
                revision: 3,
                hash: "0123456789abcdef".into(),
            }),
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

    fn sample_set(trials: Vec<RawTrial>) -> Dataset {
        Dataset {
            kind: DatasetKind::Train,
            profile: Some("p".into()),
            profile_stamp: None,
            seed: 7,
            trials,
        }
    }

    /// The message of a safetensors-level error, or "" for any other result.
    fn st_message(r: Result<Dataset, DataError>) -> String {
        match r {
            Err(DataError::Safetensors { message, .. }) => message,
            other => format!("not a safetensors error: {other:?}"),
        }
    }

    #[test]
    fn reader_round_trips_in_chunks_and_writes_the_same_bytes() {
        // 100 000 samples: more than one chunk of CHUNK_SAMPLES, split between trials.
        let ds = sample_set(
            (0..5)
                .map(|i| trial(i, 20_000))
                .chain([trial(5, 0)])
                .collect(),
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.safetensors");
        ds.write(&path).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), ds.to_bytes().unwrap());
        let r = DatasetReader::open(&path).unwrap();
        assert!(r.layout.chunks().len() > 1);
        assert_eq!(
            (r.len(), r.kind(), r.seed(), r.profile()),
            (6, DatasetKind::Train, 7, Some("p"))
        );
        let mut seen = Vec::new();
        r.for_each(|i, t| {
            seen.push((i, t.clone()));
            Ok::<(), DataError>(())
        })
        .unwrap();
        assert_eq!(seen.len(), 6);
        for (k, (i, t)) in seen.iter().enumerate() {
            assert_eq!((*i, t), (k, &ds.trials[k]));
        }
        assert_eq!(r.read_trials(2..4).unwrap(), ds.trials[2..4].to_vec());
        assert!(r.read_trials(4..9).is_err());
        assert_eq!(r.read_all().unwrap(), ds);
        assert_eq!(Dataset::read(&path).unwrap(), ds);
    }

    #[test]
    fn header_checks_match_the_safetensors_crate() {
        let bytes = sample_set(vec![trial(0, 4), trial(1, 3)])
            .to_bytes()
            .unwrap();
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let head = std::str::from_utf8(&bytes[8..8 + n]).unwrap().to_string();
        let with_head = |h: &str| {
            let mut h = h.as_bytes().to_vec();
            while !h.len().is_multiple_of(8) {
                h.push(b' ');
            }
            let mut out = (h.len() as u64).to_le_bytes().to_vec();
            out.extend(h);
            out.extend(&bytes[8 + n..]);
            out
        };
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut h: serde_json::Value = serde_json::from_str(&head).unwrap();
            f(&mut h);
            with_head(&serde_json::to_string(&h).unwrap())
        };
        let mut longer = bytes.clone();
        longer.extend([0u8; 8]);
        let mut huge = bytes.clone();
        huge[..8].copy_from_slice(&(u64::MAX - 7).to_le_bytes());
        let cases: Vec<(&str, Vec<u8>)> = vec![
            ("empty", vec![]),
            ("short", bytes[..5].to_vec()),
            ("truncated", bytes[..bytes.len() - 1].to_vec()),
            ("header cut", bytes[..8 + n / 2].to_vec()),
            ("longer", longer),
            ("huge header", huge),
            ("not json", with_head(&head.replacen('{', "z", 1))),
            // `y` claims more samples than the file has: its range ends outside.
            (
                "range outside",
                edit(&|h| {
                    h["y"]["shape"][0] = 9.into();
                    let end = h["y"]["data_offsets"][1].as_u64().unwrap();
                    h["y"]["data_offsets"][1] = (end + 16).into();
                    h["offsets"]["data_offsets"][0] = (end + 16).into();
                    let oe = h["offsets"]["data_offsets"][1].as_u64().unwrap();
                    h["offsets"]["data_offsets"][1] = (oe + 16).into();
                }),
            ),
            ("gap", edit(&|h| h["time"]["data_offsets"][0] = 8.into())),
            ("bad size", edit(&|h| h["Fx"]["shape"][0] = 6.into())),
        ];
        for (name, b) in cases {
            let want = safetensors::SafeTensors::deserialize(&b)
                .err()
                .map(|e| e.to_string());
            assert!(want.is_some(), "{name}: the crate accepts it");
            assert_eq!(st_message(Dataset::from_bytes(&b)), want.unwrap(), "{name}");
        }
    }

    #[test]
    fn bad_files_name_the_file() {
        let ds = sample_set(vec![trial(0, 4), trial(1, 3)]);
        let bytes = ds.to_bytes().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let put = |name: &str, b: &[u8]| {
            let p = dir.path().join(name);
            std::fs::write(&p, b).unwrap();
            p
        };
        let open_err = |p: &Path| DatasetReader::open(p).unwrap_err().to_string();
        let p = put("trunc.safetensors", &bytes[..bytes.len() - 3]);
        let e = open_err(&p);
        assert!(
            e.contains("trunc.safetensors") && e.contains("not a safetensors file"),
            "{e}"
        );
        assert_eq!(e, Dataset::read(&p).unwrap_err().to_string());
        // The last offset (the file's last 8 bytes) no longer matches the samples.
        let mut bad = bytes.clone();
        let end = bad.len();
        bad[end - 8..].copy_from_slice(&5i64.to_le_bytes());
        let p = put("offsets.safetensors", &bad);
        let e = open_err(&p);
        assert!(
            e.contains("offsets.safetensors") && e.contains("not a partition"),
            "{e}"
        );
        assert!(Dataset::from_bytes(&bad)
            .unwrap_err()
            .to_string()
            .ends_with("offsets are not a partition of the 7 samples"));
        // Decreasing offsets.
        let mut bad = bytes.clone();
        bad[end - 16..end - 8].copy_from_slice(&9i64.to_le_bytes());
        assert!(open_err(&put("dec.safetensors", &bad)).contains("not a partition"));
        let e = open_err(&dir.path().join("missing.safetensors"));
        assert!(e.contains("missing.safetensors"), "{e}");
        let e = open_err(dir.path());
        assert!(!e.is_empty());
        // A file cut after opening: the read fails with an I/O error naming it.
        let p = put("shrinks.safetensors", &bytes);
        let r = DatasetReader::open(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = r.read_trials(0..2).unwrap_err().to_string();
        assert!(e.contains("shrinks.safetensors"), "{e}");
    }

    #[cfg(feature = "full")]
    #[test]
    fn streamed_tensors_equal_the_in_memory_ones_bit_for_bit() {
        use crate::data::dataset::{self, Preprocess, Sequences};
        use crate::data::features::FeatureSet;
        let profile = crate::robot::profile::Profile::paper();
        let ds = crate::robot::experiment::simulate_positions(
            &profile,
            &[(30.0, -300.0), (-10.0, -320.0), (150.0, -320.0)],
            DatasetKind::Train,
            3,
            5,
            None,
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.safetensors");
        ds.write(&path).unwrap();
        let reader = DatasetReader::open(&path).unwrap();
        for features in FeatureSet::ALL {
            let pre = Preprocess {
                seq_len: 64,
                features,
                ..Default::default()
            };
            let seqs = Sequences::from_trials(&ds.trials, &pre).unwrap();
            let norm = seqs.fit_normaliser().unwrap();
            let want = seqs.normalised(&norm).unwrap();
            for got_norm in [
                dataset::fit_normaliser(&reader, &pre).unwrap(),
                dataset::fit_normaliser(&ds.trials, &pre).unwrap(),
            ] {
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got_norm.inputs.mean), bits(&norm.inputs.mean));
                assert_eq!(bits(&got_norm.inputs.std), bits(&norm.inputs.std));
                assert_eq!(bits(&got_norm.outputs.mean), bits(&norm.outputs.mean));
                assert_eq!(bits(&got_norm.outputs.std), bits(&norm.outputs.std));
            }
            for got in [
                dataset::tensors(&reader, &pre, &norm).unwrap(),
                dataset::tensors(&ds.trials, &pre, &norm).unwrap(),
            ] {
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    (got.n, got.seq_len, got.c_in),
                    (want.n, want.seq_len, want.c_in)
                );
                assert_eq!(bits(&got.x), bits(&want.x));
                assert_eq!(bits(&got.y), bits(&want.y));
            }
        }
        // A bad trial in the file is named with the file, as in the in-memory path.
        let mut bad = ds.clone();
        bad.trials[4].fx[17] = f64::NAN;
        let p = dir.path().join("nan.safetensors");
        bad.write(&p).unwrap();
        let e = dataset::fit_normaliser(&DatasetReader::open(&p).unwrap(), &Preprocess::default())
            .unwrap_err();
        let inner = Sequences::from_trials(&bad.trials, &Preprocess::default()).unwrap_err();
        assert_eq!(e.to_string(), format!("preprocessing {}", p.display()));
        let source = std::error::Error::source(&e).map(|s| s.to_string());
        assert_eq!(source, Some(inner.to_string()));
    }
}
