//! The names of the files and folders a run writes and reads: the test draws of
//! a data folder, the per-sequence error tables, the training-time record and
//! the reference-row cache.

use std::path::{Path, PathBuf};

use crate::eval::error::PipelineError;

/// The run-folder file recording how long training took per epoch (so a
/// reused model still reports it).
pub(crate) const TRAIN_TIME_FILE: &str = "train_time.json";
/// Per-sequence errors of a model on every test draw (in a run folder and,
/// for the headline model, beside the report).
pub(crate) const SEQUENCES_CSV: &str = "test_sequences.csv";

/// The key suffix of an ensemble row: `direct-12-ensemble`.
/// The per-sequence errors of a row's ensemble, in `runs/<key>/`.
pub(crate) const ENSEMBLE_SEQUENCES_CSV: &str = "ensemble_test_sequences.csv";

/// The folder of a run's reference rows (`references/<hook>.json`), reused
/// like its data and models: the physics baseline's 630 fits take minutes.
pub(crate) const REFERENCES_DIR: &str = "references";

/// The file name of test draw `draw`: `test.safetensors` for draw 0 (the
/// paper's test set, what every command looks for in a data folder),
/// `test_<draw>.safetensors` for the others.
pub fn test_draw_file(draw: usize) -> String {
    if draw == 0 {
        "test.safetensors".into()
    } else {
        format!("test_{draw}.safetensors")
    }
}

/// The test draws in a data folder: `test.safetensors` and every
/// `test_<k>.safetensors`, in the order of k.
pub(crate) fn test_draw_files(dir: &Path) -> Result<Vec<PathBuf>, PipelineError> {
    let list = std::fs::read_dir(dir).map_err(|source| PipelineError::Dir {
        dir: dir.to_path_buf(),
        source,
    })?;
    let mut draws: Vec<(usize, PathBuf)> = list
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let k = if name == "test.safetensors" {
                0
            } else {
                name.strip_prefix("test_")?
                    .strip_suffix(".safetensors")?
                    .parse::<usize>()
                    .ok()
                    .filter(|&k| k > 0)?
            };
            Some((k, e.path()))
        })
        .collect();
    draws.sort();
    Ok(draws.into_iter().map(|(_, p)| p).collect())
}

pub(crate) fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn test_draw_files_are_named_and_found_in_draw_order() {
        assert_eq!(test_draw_file(0), "test.safetensors");
        assert_eq!(test_draw_file(3), "test_3.safetensors");
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "test_10.safetensors",
            "test_2.safetensors",
            "test.safetensors",
            "test_0.safetensors",
            "test_x.safetensors",
            "train.safetensors",
        ] {
            std::fs::write(dir.path().join(name), b"").unwrap();
        }
        let found: Vec<String> = test_draw_files(dir.path())
            .unwrap()
            .iter()
            .map(|p| file_name(p))
            .collect();
        assert_eq!(
            found,
            [
                "test.safetensors",
                "test_2.safetensors",
                "test_10.safetensors"
            ]
        );
    }
}
