//! Weight files: safetensors whose tensor names, layouts and dtypes are exactly
//! the `state_dict` of the PyTorch module `Net` (`fixtures/pytorch/model.py`;
//! `PaperNet` is its paper-sized instance), including the BatchNorm running
//! statistics and `bnN.num_batches_tracked` (an I64 scalar), plus a free string
//! metadata map whose `model_config` entry is the model's description
//! ([`ModelConfig`] as JSON; written with every model).
//!
//! Loading takes the description from `model_config` when the file has one,
//! else reads it from the tensor names and shapes ([`config_from_shapes`]: any
//! kind with the direct head and no input window, i.e. any plain PyTorch
//! state_dict of `Net` but the MLP's, whose window cannot be told from its first
//! layer's width). Then every expected tensor is checked (present, float dtype,
//! shape) and the first wrong one is named; a tensor the model does not have is
//! an error too (a foreign file).

use super::config::{ConfigError, ConvBlock, HeadKind, ModelConfig, Recurrent, RecurrentKind};
use super::layout::Store;
use super::model::Model;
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
    #[error("{path}: tensor {name} is not part of the model's state_dict")]
    Unexpected { path: PathBuf, name: String },
    /// No tensor of any model layer: not a weight file.
    #[error("{path}: tensor conv1.weight is missing, and so is every other model tensor (lstm.*, gru.*, rnn.*, fc1.weight): not a weight file")]
    NoModel { path: PathBuf },
    /// The `model_config` metadata is not a description.
    #[error("{path}: metadata `model_config`: {reason}")]
    Description { path: PathBuf, reason: String },
    /// The description (stored or read from the shapes) is unusable.
    #[error("{path}: the {origin} describes no valid model")]
    Config {
        path: PathBuf,
        origin: &'static str,
        source: ConfigError,
    },
    /// The description has no JSON form.
    #[error("the model's description cannot be written as JSON")]
    Encode {
        #[source]
        source: serde_json::Error,
    },
}

/// Serialises `model` (values in its own dtype) with `metadata`, to which the
/// model's description is added as `model_config` unless it has one; the same
/// model and metadata always give the same bytes. An error if the description
/// has no JSON form.
pub fn model_to_bytes<T: Real>(
    model: &Model<T>,
    metadata: &BTreeMap<String, String>,
) -> Result<Vec<u8>, WeightsError> {
    let mut blobs: Vec<(String, &'static str, Vec<usize>, Vec<u8>)> = Vec::new();
    for info in model.tensor_infos() {
        let mut bytes = Vec::with_capacity(info.len() * T::SIZE);
        for &v in model.values(info) {
            v.to_le_bytes_vec(&mut bytes);
        }
        blobs.push((info.name.clone(), T::DTYPE, info.shape.clone(), bytes));
    }
    for i in 1..=model.cfg.conv.len() {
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
    let mut metadata = metadata.clone();
    if !metadata.contains_key(CONFIG_KEY) {
        let json =
            serde_json::to_string(&model.cfg).map_err(|source| WeightsError::Encode { source })?;
        metadata.insert(CONFIG_KEY.to_string(), json);
    }
    Ok(crate::st::serialize(&entries, &metadata))
}

/// The metadata key of the model's description.
pub const CONFIG_KEY: &str = "model_config";

/// Saves `model` and `metadata` to `path` (atomically).
pub fn save_model<T: Real>(
    model: &Model<T>,
    metadata: &BTreeMap<String, String>,
    path: &Path,
) -> Result<(), WeightsError> {
    fsio::write_atomic(path, &model_to_bytes(model, metadata)?)?;
    Ok(())
}

/// Loads a weight file (a `Net` state_dict of any kind and sizes) as an f32 model.
pub fn load_model(path: &Path) -> Result<(Model<f32>, BTreeMap<String, String>), WeightsError> {
    load_model_as::<f32>(path)
}

/// [`load_model`] into any float type.
pub(crate) fn load_model_as<T: Real>(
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

/// Reads a description from the tensor names and shapes: conv blocks
/// `conv1..`, a recurrent stack under `lstm.`, `gru.` or `rnn.` (layers
/// `_l0..`, `_reverse` for two directions), FC layers `fc1..`. The head is
/// the direct one and the window 1 (neither has tensors).
pub fn config_from_shapes(st: &SafeTensors, path: &Path) -> Result<ModelConfig, WeightsError> {
    let has = |name: &str| st.tensor(name).is_ok();
    let mut conv = Vec::new();
    let mut c_in = None;
    while has(&format!("conv{}.weight", conv.len() + 1)) {
        let s = shape_of(st, &format!("conv{}.weight", conv.len() + 1), 3, path)?;
        c_in.get_or_insert(s[1]);
        conv.push(ConvBlock {
            filters: s[0],
            kernel: s[2],
        });
    }
    let kind = RecurrentKind::ALL
        .into_iter()
        .find(|k| has(&format!("{}.weight_ih_l0", k.module())));
    let recurrent = match kind {
        Some(kind) => {
            let m = kind.module();
            let ih = shape_of(st, &format!("{m}.weight_ih_l0"), 2, path)?;
            let hh = shape_of(st, &format!("{m}.weight_hh_l0"), 2, path)?;
            c_in.get_or_insert(ih[1]);
            let mut layers = 1;
            while has(&format!("{m}.weight_ih_l{layers}")) {
                layers += 1;
            }
            Some(Recurrent {
                kind,
                bidirectional: has(&format!("{m}.weight_ih_l0_reverse")),
                layers,
                hidden: hh[1],
            })
        }
        None => None,
    };
    if !has("fc1.weight") && conv.is_empty() && recurrent.is_none() {
        return Err(WeightsError::NoModel {
            path: path.to_path_buf(),
        });
    }
    let mut widths = Vec::new();
    loop {
        let s = shape_of(st, &format!("fc{}.weight", widths.len() + 1), 2, path)?;
        c_in.get_or_insert(s[1]);
        widths.push(s[0]);
        if !has(&format!("fc{}.weight", widths.len() + 1)) {
            break;
        }
    }
    let out = widths.pop().unwrap_or(0);
    Ok(ModelConfig {
        c_in: c_in.unwrap_or(0),
        window: 1,
        conv,
        recurrent,
        fc: widths,
        out,
        head: HeadKind::Direct,
        kinematic: None,
    })
}

/// The description of the model in a weight file: its `model_config`
/// metadata if it has one, else read from the shapes. Checked
/// ([`ModelConfig::validate`]) and bounded by the file's size
/// ([`check_size`]), so building it cannot ask for unbounded memory.
pub fn description(
    st: &SafeTensors,
    metadata: &BTreeMap<String, String>,
    file_len: usize,
    path: &Path,
) -> Result<ModelConfig, WeightsError> {
    let (cfg, origin) = match metadata.get(CONFIG_KEY) {
        Some(text) => (
            serde_json::from_str::<ModelConfig>(text).map_err(|e| WeightsError::Description {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })?,
            "stored description (metadata model_config)",
        ),
        None => (config_from_shapes(st, path)?, "tensor shapes"),
    };
    cfg.validate().map_err(|source| WeightsError::Config {
        path: path.to_path_buf(),
        origin,
        source,
    })?;
    check_size(&cfg, file_len, path)?;
    Ok(cfg)
}

/// A description says how large the model is; a crafted file could describe a
/// model of terabytes with small tensors (or none). Every value must be stored
/// in the file (at least 4 bytes each), so refuse larger models before
/// allocating them.
pub fn check_size(cfg: &ModelConfig, file_len: usize, path: &Path) -> Result<(), WeightsError> {
    let most = file_len / 4;
    match cfg.num_values() {
        Some(n) if n <= most => Ok(()),
        n => Err(WeightsError::Format {
            path: path.to_path_buf(),
            reason: format!(
                "the description implies a model of {} values, more than the file's {file_len} bytes can hold",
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
    let (st, metadata) = crate::st::parse(bytes).map_err(|e| WeightsError::Format {
        path: p(),
        reason: format!("{e:?}"),
    })?;
    let cfg = description(&st, &metadata, bytes.len(), path)?;
    let mut model = Model::<T>::zeroed(cfg).map_err(|source| WeightsError::Config {
        path: p(),
        origin: "description",
        source,
    })?;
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
    for i in 1..=model.cfg.conv.len() {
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

    fn small_cfg() -> ModelConfig {
        ModelConfig {
            c_in: 3,
            conv: ConvBlock::repeat(2, 4, 3),
            recurrent: Some(Recurrent::bilstm(5)),
            fc: vec![6],
            out: 2,
            ..ModelConfig::default()
        }
    }

    fn small() -> Model<f32> {
        with_values(small_cfg())
    }

    fn with_values(cfg: ModelConfig) -> Model<f32> {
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
        let bytes = model_to_bytes(&m, &meta).unwrap();
        let (back, meta2) = model_from_bytes::<f32>(&bytes, Path::new("w.safetensors")).unwrap();
        assert_eq!(back.cfg, m.cfg);
        assert_eq!(back.params, m.params);
        assert_eq!(back.state, m.state);
        assert_eq!(back.num_batches_tracked, 17);
        assert_eq!(meta2["epoch"], "3");
        assert_eq!(
            serde_json::from_str::<ModelConfig>(&meta2[CONFIG_KEY]).unwrap(),
            m.cfg
        );
    }

    /// The tensors of `m` as a plain PyTorch-style file: no metadata at all.
    fn bare_bytes(m: &Model<f32>) -> Vec<u8> {
        let blobs: Vec<(String, Vec<usize>, Vec<u8>)> = m
            .tensor_infos()
            .iter()
            .map(|i| {
                let bytes = m.values(i).iter().flat_map(|v| v.to_le_bytes()).collect();
                (i.name.clone(), i.shape.clone(), bytes)
            })
            .chain((1..=m.cfg.conv.len()).map(|i| {
                (
                    format!("bn{i}.num_batches_tracked"),
                    vec![],
                    5i64.to_le_bytes().to_vec(),
                )
            }))
            .collect();
        let views: Vec<_> = blobs
            .iter()
            .map(|(n, s, b)| {
                let dtype = if s.is_empty() { Dtype::I64 } else { Dtype::F32 };
                (n.as_str(), TensorView::new(dtype, s.clone(), b).unwrap())
            })
            .collect();
        safetensors::tensor::serialize(views, &None).unwrap()
    }

    #[test]
    fn every_kind_without_a_window_is_read_from_its_shapes() {
        let kinds = [
            small_cfg(),
            ModelConfig {
                conv: vec![],
                ..small_cfg()
            },
            ModelConfig {
                conv: vec![
                    ConvBlock {
                        filters: 4,
                        kernel: 3,
                    },
                    ConvBlock {
                        filters: 6,
                        kernel: 5,
                    },
                ],
                recurrent: None,
                fc: vec![5, 4],
                ..small_cfg()
            },
            ModelConfig {
                recurrent: Some(Recurrent {
                    kind: RecurrentKind::Lstm,
                    bidirectional: false,
                    layers: 2,
                    hidden: 3,
                }),
                fc: vec![],
                ..small_cfg()
            },
        ];
        for cfg in kinds {
            let m = with_values(cfg.clone());
            let (back, meta) = model_from_bytes::<f32>(&bare_bytes(&m), Path::new("b.st")).unwrap();
            assert!(meta.is_empty());
            assert_eq!(back.cfg, cfg);
            assert_eq!(back.params, m.params);
        }
    }

    #[test]
    fn the_stored_description_decides_and_is_checked_against_the_tensors() {
        let mlp = ModelConfig {
            window: 3,
            conv: vec![],
            recurrent: None,
            fc: vec![4],
            ..small_cfg()
        };
        let m = with_values(mlp.clone());
        let bytes = model_to_bytes(&m, &BTreeMap::new()).unwrap();
        let (back, _) = model_from_bytes::<f32>(&bytes, Path::new("m.st")).unwrap();
        assert_eq!(back.cfg, mlp);
        // Without the description the window cannot be told from fc1's width.
        let (guess, _) = model_from_bytes::<f32>(&bare_bytes(&m), Path::new("m.st")).unwrap();
        assert_eq!((guess.cfg.c_in, guess.cfg.window), (9, 1));
        // A description that the tensors do not follow names the first misfit.
        let wrong = ModelConfig {
            window: 5,
            ..mlp.clone()
        };
        // `m` saved with the description `text`, then loaded as file `path`.
        let load = |text: String, path: &str| {
            let meta: BTreeMap<String, String> = [(CONFIG_KEY.to_string(), text)].into();
            model_from_bytes::<f32>(&model_to_bytes(&m, &meta).unwrap(), Path::new(path))
        };
        let e = load(serde_json::to_string(&wrong).unwrap(), "w.st").unwrap_err();
        assert!(matches!(e, WeightsError::Shape { .. }), "{e}");
        assert!(e.to_string().contains("fc1.weight"), "{e}");
        let e = load("{\"c_in\": 3}".to_string(), "d.st").unwrap_err();
        assert!(
            matches!(e, WeightsError::Description { .. }) && e.to_string().contains("d.st"),
            "{e}"
        );
        // A description of a model larger than the file is refused before building it.
        let huge = ModelConfig {
            fc: vec![1 << 20, 1 << 20],
            ..mlp
        };
        let e = load(serde_json::to_string(&huge).unwrap(), "h.st").unwrap_err();
        assert!(e.to_string().contains("more than the file"), "{e}");
    }

    #[test]
    fn a_model_file_from_before_descriptions_still_loads() {
        let m = small();
        let old = r#"{"c_in":3,"conv_layers":2,"filters":4,"kernel":3,"hidden":5,"fc":6,"out":2}"#;
        let meta: BTreeMap<String, String> = [(CONFIG_KEY.to_string(), old.to_string())].into();
        let (back, _) =
            model_from_bytes::<f32>(&model_to_bytes(&m, &meta).unwrap(), Path::new("o.st"))
                .unwrap();
        assert_eq!(back.cfg, m.cfg);
        assert_eq!(back.params, m.params);
    }

    #[test]
    fn file_round_trip_and_missing_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        let m = small();
        save_model(&m, &BTreeMap::new(), &path).unwrap();
        let (back, meta) = load_model(&path).unwrap();
        assert_eq!(back.params, m.params);
        assert_eq!(meta.keys().collect::<Vec<_>>(), [CONFIG_KEY]);
        let e = load_model(&dir.path().join("nope.safetensors")).unwrap_err();
        assert!(e.to_string().contains("nope.safetensors"), "{e}");
    }

    #[test]
    fn truncated_and_foreign_files_are_rejected() {
        let m = small();
        let bytes = model_to_bytes(&m, &BTreeMap::new()).unwrap();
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
