//! Weight files: safetensors whose tensor names, layouts and dtypes are exactly
//! the `state_dict` of `PaperNet` (`fixtures/pytorch/model.py`), including the
//! BatchNorm running statistics and `bnN.num_batches_tracked` (an I64 scalar),
//! plus a free string metadata map.
//!
//! Loading reads every size from the tensor shapes, so a `PaperNet(c_in,
//! filters, kernel, hidden, fc, out)` of any sizes loads; then every expected
//! tensor is checked (present, float dtype, shape) and the first wrong one is
//! named; a tensor the model does not have is an error too (a foreign file).

use super::layout::Store;
use super::model::{ConfigError, Model, ModelConfig};
use crate::fsio::{self, FileError};
use crate::Real;
use safetensors::tensor::{Dtype, SafeTensors};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a weight file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The file could not be read or written.
    #[error(transparent)]
    File(#[from] FileError),
    /// Not parseable as safetensors.
    #[error("{path}: not a safetensors file (truncated or foreign): {reason}")]
    Format { path: PathBuf, reason: String },
    /// An expected tensor is absent.
    #[error("{path}: tensor {name} is missing")]
    Missing { path: PathBuf, name: String },
    /// A tensor has the wrong element type.
    #[error("{path}: tensor {name} has dtype {found}, expected {expected}")]
    Dtype {
        path: PathBuf,
        name: String,
        found: String,
        expected: &'static str,
    },
    /// A tensor has the wrong shape.
    #[error("{path}: tensor {name} has shape {found:?}, expected {expected:?}")]
    Shape {
        path: PathBuf,
        name: String,
        found: Vec<usize>,
        expected: Vec<usize>,
    },
    /// A tensor the model does not have.
    #[error("{path}: tensor {name} is not part of a PaperNet state_dict")]
    Unexpected { path: PathBuf, name: String },
    /// The shapes give an unusable configuration.
    #[error("{path}: the tensor shapes describe no valid model")]
    Config { path: PathBuf, source: ConfigError },
}

/// Serialises `model` (values in its own dtype) with `metadata`; the same model
/// and metadata always give the same bytes.
pub fn model_to_bytes<T: Real>(model: &Model<T>, metadata: &BTreeMap<String, String>) -> Vec<u8> {
    let mut blobs: Vec<(String, &'static str, Vec<usize>, Vec<u8>)> = Vec::new();
    for info in model.tensor_infos() {
        let mut bytes = Vec::with_capacity(info.len() * T::SIZE);
        for &v in model.values(info) {
            v.to_le_bytes_vec(&mut bytes);
        }
        blobs.push((info.name.clone(), T::DTYPE, info.shape.clone(), bytes));
    }
    for i in 1..=model.cfg.conv_layers {
        let n = model.num_batches_tracked as i64;
        blobs.push((
            format!("bn{i}.num_batches_tracked"),
            "I64",
            vec![],
            n.to_le_bytes().to_vec(),
        ));
    }
    let entries: Vec<crate::st::Entry<'_>> = blobs
        .iter()
        .map(|(name, dtype, shape, bytes)| crate::st::Entry {
            name,
            dtype,
            shape: shape.clone(),
            bytes,
        })
        .collect();
    crate::st::serialize(&entries, metadata)
}

/// Saves `model` and `metadata` to `path` (atomically).
pub fn save_model<T: Real>(
    model: &Model<T>,
    metadata: &BTreeMap<String, String>,
    path: &Path,
) -> Result<(), WeightsError> {
    fsio::write_atomic(path, &model_to_bytes(model, metadata))?;
    Ok(())
}

/// Loads a `PaperNet` state_dict of any sizes as an f32 model.
pub fn load_model(path: &Path) -> Result<(Model<f32>, BTreeMap<String, String>), WeightsError> {
    load_model_as::<f32>(path)
}

/// [`load_model`] into any float type.
pub fn load_model_as<T: Real>(
    path: &Path,
) -> Result<(Model<T>, BTreeMap<String, String>), WeightsError> {
    let bytes = fsio::read(path)?;
    model_from_bytes(&bytes, path)
}

fn shape_of(
    st: &SafeTensors,
    name: &str,
    rank: usize,
    path: &Path,
) -> Result<Vec<usize>, WeightsError> {
    let view = st.tensor(name).map_err(|_| WeightsError::Missing {
        path: path.to_path_buf(),
        name: name.to_string(),
    })?;
    if view.shape().len() != rank {
        return Err(WeightsError::Shape {
            path: path.to_path_buf(),
            name: name.to_string(),
            found: view.shape().to_vec(),
            expected: vec![0; rank],
        });
    }
    Ok(view.shape().to_vec())
}

/// Reads the model sizes from the tensor shapes.
pub fn config_from_shapes(st: &SafeTensors, path: &Path) -> Result<ModelConfig, WeightsError> {
    let conv1 = shape_of(st, "conv1.weight", 3, path)?;
    let mut conv_layers = 1;
    while st
        .tensor(&format!("conv{}.weight", conv_layers + 1))
        .is_ok()
    {
        conv_layers += 1;
    }
    let hh = shape_of(st, "lstm.weight_hh_l0", 2, path)?;
    let fc1 = shape_of(st, "fc1.weight", 2, path)?;
    let fc2 = shape_of(st, "fc2.weight", 2, path)?;
    Ok(ModelConfig {
        c_in: conv1[1],
        conv_layers,
        filters: conv1[0],
        kernel: conv1[2],
        hidden: hh[1],
        fc: fc1[0],
        out: fc2[0],
    })
}

/// Values (parameters and running statistics) a model of `cfg` holds, or
/// `None` on overflow.
fn num_values(cfg: &ModelConfig) -> Option<usize> {
    let (f, k, h) = (cfg.filters, cfg.kernel, cfg.hidden);
    let mut n = f
        .checked_mul(cfg.c_in)?
        .checked_mul(k)?
        .checked_add(5 * f)?;
    let later = f.checked_mul(f)?.checked_mul(k)?.checked_add(5 * f)?;
    n = n.checked_add(later.checked_mul(cfg.conv_layers.saturating_sub(1))?)?;
    // Two LSTM directions: W_ih (4H, C), W_hh (4H, H), two biases (4H).
    let dir = h
        .checked_mul(4)?
        .checked_mul(f.checked_add(h)?.checked_add(2)?)?;
    n = n.checked_add(dir.checked_mul(2)?)?;
    let fc1 = cfg.fc.checked_mul(h.checked_mul(2)?.checked_add(1)?)?;
    let fc2 = cfg.out.checked_mul(cfg.fc.checked_add(1)?)?;
    n.checked_add(fc1)?.checked_add(fc2)
}

/// The shapes of a few tensors decide the whole model's size; a crafted file
/// could declare small tensors that imply a model of terabytes. Every value
/// must be stored in the file (at least 4 bytes each), so refuse larger models
/// before allocating them.
pub fn check_size(cfg: &ModelConfig, file_len: usize, path: &Path) -> Result<(), WeightsError> {
    let most = file_len / 4;
    match num_values(cfg) {
        Some(n) if n <= most => Ok(()),
        n => Err(WeightsError::Format {
            path: path.to_path_buf(),
            reason: format!(
                "the tensor shapes imply a model of {} values, more than the file's {file_len} bytes can hold",
                n.map_or_else(|| "too many".to_string(), |n| n.to_string())
            ),
        }),
    }
}

/// Parses a weight file's bytes (`path` only names it in errors).
pub fn model_from_bytes<T: Real>(
    bytes: &[u8],
    path: &Path,
) -> Result<(Model<T>, BTreeMap<String, String>), WeightsError> {
    let p = || path.to_path_buf();
    let st = SafeTensors::deserialize(bytes).map_err(|e| WeightsError::Format {
        path: p(),
        reason: format!("{e:?}"),
    })?;
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| WeightsError::Format {
        path: p(),
        reason: format!("{e:?}"),
    })?;
    let metadata: BTreeMap<String, String> = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    let cfg = config_from_shapes(&st, path)?;
    check_size(&cfg, bytes.len(), path)?;
    let mut model =
        Model::<T>::zeroed(cfg).map_err(|source| WeightsError::Config { path: p(), source })?;
    let mut known: Vec<String> = Vec::new();
    for info in model.tensors() {
        let view = st.tensor(&info.name).map_err(|_| WeightsError::Missing {
            path: p(),
            name: info.name.clone(),
        })?;
        if view.shape() != info.shape.as_slice() {
            return Err(WeightsError::Shape {
                path: p(),
                name: info.name.clone(),
                found: view.shape().to_vec(),
                expected: info.shape.clone(),
            });
        }
        let dst = match info.store {
            Store::Param => &mut model.params[info.range.clone()],
            Store::State => &mut model.state[info.range.clone()],
        };
        let data = view.data();
        match view.dtype() {
            Dtype::F32 => {
                for (d, c) in dst.iter_mut().zip(data.chunks_exact(4)) {
                    *d = T::from_f64(f32::from_le_slice(c) as f64);
                }
            }
            Dtype::F64 => {
                for (d, c) in dst.iter_mut().zip(data.chunks_exact(8)) {
                    *d = T::from_f64(f64::from_le_slice(c));
                }
            }
            other => {
                return Err(WeightsError::Dtype {
                    path: p(),
                    name: info.name.clone(),
                    found: format!("{other:?}"),
                    expected: "F32 or F64",
                });
            }
        }
        known.push(info.name);
    }
    let mut tracked: Option<u64> = None;
    for i in 1..=model.cfg.conv_layers {
        let name = format!("bn{i}.num_batches_tracked");
        let view = st.tensor(&name).map_err(|_| WeightsError::Missing {
            path: p(),
            name: name.clone(),
        })?;
        if view.dtype() != Dtype::I64 {
            return Err(WeightsError::Dtype {
                path: p(),
                name,
                found: format!("{:?}", view.dtype()),
                expected: "I64",
            });
        }
        if !view.shape().is_empty() {
            return Err(WeightsError::Shape {
                path: p(),
                name,
                found: view.shape().to_vec(),
                expected: vec![],
            });
        }
        let mut b8 = [0u8; 8];
        b8.copy_from_slice(&view.data()[..8]);
        let n = i64::from_le_bytes(b8).max(0) as u64;
        tracked = Some(tracked.map_or(n, |t| t.max(n)));
        known.push(name);
    }
    model.num_batches_tracked = tracked.unwrap_or(0);
    let mut names: Vec<&String> = st.names();
    names.sort();
    if let Some(extra) = names.into_iter().find(|n| !known.contains(n)) {
        return Err(WeightsError::Unexpected {
            path: p(),
            name: extra.clone(),
        });
    }
    Ok((model, metadata))
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::tensor::TensorView;

    fn small() -> Model<f32> {
        let cfg = ModelConfig {
            c_in: 3,
            conv_layers: 2,
            filters: 4,
            kernel: 3,
            hidden: 5,
            fc: 6,
            out: 2,
        };
        let mut m = Model::<f32>::zeroed(cfg).unwrap();
        for (i, v) in m.params.iter_mut().enumerate() {
            *v = (i as f32 * 0.37).sin();
        }
        for (i, v) in m.state.iter_mut().enumerate() {
            *v = 1.0 + i as f32;
        }
        m.num_batches_tracked = 17;
        m
    }

    #[test]
    fn round_trip_keeps_everything() {
        let m = small();
        let meta: BTreeMap<String, String> = [("epoch".to_string(), "3".to_string())].into();
        let bytes = model_to_bytes(&m, &meta);
        let (back, meta2) = model_from_bytes::<f32>(&bytes, Path::new("w.safetensors")).unwrap();
        assert_eq!(back.cfg, m.cfg);
        assert_eq!(back.params, m.params);
        assert_eq!(back.state, m.state);
        assert_eq!(back.num_batches_tracked, 17);
        assert_eq!(meta2, meta);
    }

    #[test]
    fn file_round_trip_and_missing_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        let m = small();
        save_model(&m, &BTreeMap::new(), &path).unwrap();
        let (back, meta) = load_model(&path).unwrap();
        assert_eq!(back.params, m.params);
        assert!(meta.is_empty());
        let e = load_model(&dir.path().join("nope.safetensors")).unwrap_err();
        assert!(e.to_string().contains("nope.safetensors"), "{e}");
    }

    #[test]
    fn truncated_and_foreign_files_are_rejected() {
        let m = small();
        let bytes = model_to_bytes(&m, &BTreeMap::new());
        let e = model_from_bytes::<f32>(&bytes[..bytes.len() - 3], Path::new("t.st")).unwrap_err();
        assert!(matches!(e, WeightsError::Format { .. }), "{e}");
        let e = model_from_bytes::<f32>(b"hello world, no header", Path::new("f.st")).unwrap_err();
        assert!(matches!(e, WeightsError::Format { .. }), "{e}");
    }

    #[test]
    fn first_wrong_tensor_is_named() {
        let m = small();
        // Rebuild the file with bn1.bias of the wrong length.
        let mut blobs: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for info in m.tensor_infos() {
            let mut shape = info.shape.clone();
            let mut n = info.len();
            if info.name == "bn1.bias" {
                shape = vec![n + 1];
                n += 1;
            }
            blobs.push((info.name.clone(), shape, vec![0u8; 4 * n]));
        }
        let views: Vec<_> = blobs
            .iter()
            .map(|(n, s, b)| {
                (
                    n.as_str(),
                    TensorView::new(Dtype::F32, s.clone(), b).unwrap(),
                )
            })
            .collect();
        let bytes = safetensors::tensor::serialize(views, &None).unwrap();
        let e = model_from_bytes::<f32>(&bytes, Path::new("x.st")).unwrap_err();
        assert!(e.to_string().contains("bn1.bias"), "{e}");
        assert!(matches!(e, WeightsError::Shape { .. }));
    }
}
