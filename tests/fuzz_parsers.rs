//! Fuzzing every parser a user's file reaches: CSV trials, data-set
//! files, weight files, trained-model files, checkpoints, simulator profiles and
//! training configs. Inputs are random bytes and mutations of valid files
//! (truncation, byte flips, insertions, deletions, and edits of the numbers in a
//! safetensors JSON header: shapes, offsets, the header length). The property is
//! that parsing returns `Ok` or `Err` and never panics; whatever parses is also
//! pushed through the next stage (preprocessing, a prediction), which must not
//! panic either.
//!
//! CI runs 256 cases per parser; `FIVEBAR_FUZZ_CASES=10000 cargo test --release
//! --test fuzz_parsers` runs longer.

use fivebar::data::csv::{parse_csv, trial_to_csv};
use fivebar::data::dataset::{Preprocess, Sequences};
use fivebar::data::features::FeatureSet;
use fivebar::data::normalise::Normaliser;
use fivebar::data::store::{Dataset, DatasetKind};
use fivebar::data::trial::{RawTrial, TrialMeta};
use fivebar::nn::weights::model_from_bytes;
use fivebar::nn::{Model, ModelConfig};
use fivebar::robot::profile::Profile;
use fivebar::train::checkpoint::{Checkpoint, OptimState, TrainedModel};
use fivebar::train::config::TrainConfig;
use proptest::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

const PAPER_TOML: &str = include_str!("../fixtures/profiles/paper.toml");
const TRAIN_TOML: &str = include_str!("../fixtures/train.toml");

fn cases() -> u32 {
    std::env::var("FIVEBAR_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(256)
}

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: cases(),
        // A failure is a panic; shrinking it is cheap and makes it readable.
        max_shrink_iters: 2048,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

fn trial(i: usize, n: usize) -> RawTrial {
    let s = |k: f64| -> Vec<f64> {
        (0..n)
            .map(|j| (k + 0.3 * j as f64 + i as f64).sin())
            .collect()
    };
    RawTrial {
        meta: TrialMeta {
            position_index: i,
            grid_x_mm: 10.0 * i as f64,
            grid_y_mm: -300.0,
            ..Default::default()
        },
        time: (0..n).map(|j| j as f64 * 1e-3).collect(),
        tau1: s(1.0),
        tau4: s(2.0),
        fx: s(3.0),
        fy: s(4.0),
        enc1: s(5.0),
        enc2: s(6.0),
        x: s(7.0).iter().map(|v| 10.0 * v).collect(),
        y: s(8.0).iter().map(|v| -300.0 + 10.0 * v).collect(),
    }
}

fn preprocess() -> Preprocess {
    Preprocess {
        seq_len: 8,
        ma_window: 3,
        features: FeatureSet::Two,
        rate_hz: None,
        duration_s: None,
    }
}

fn trained() -> TrainedModel {
    let cfg = ModelConfig {
        c_in: 2,
        conv: fivebar::nn::ConvBlock::repeat(2, 3, 3),
        recurrent: Some(fivebar::nn::Recurrent::bilstm(4)),
        fc: vec![5],
        out: 2,
        ..ModelConfig::default()
    };
    let seqs = Sequences::from_trials(&[trial(0, 12), trial(1, 12)], &preprocess()).unwrap();
    let normaliser: Normaliser = seqs.fit_normaliser().unwrap();
    TrainedModel {
        model: Model::new(cfg, 3),
        normaliser,
        preprocess: preprocess(),
        config: TrainConfig::default(),
        losses: vec![1.0, 0.5],
        profile: None,
        timing: None,
    }
}

struct Bases {
    csv: String,
    dataset: Vec<u8>,
    model: Vec<u8>,
    checkpoint: Vec<u8>,
    seqs: Sequences,
}

fn bases() -> &'static Bases {
    static B: OnceLock<Bases> = OnceLock::new();
    B.get_or_init(|| {
        let trials = vec![trial(0, 12), trial(1, 9), trial(2, 15)];
        let ds = Dataset {
            kind: DatasetKind::Train,
            profile: Some("[x]\na = 1\n".into()),
            profile_stamp: None,
            seed: 4,
            trials: trials.clone(),
        };
        let t = trained();
        let dir = tempfile::tempdir().unwrap();
        let (mp, cp) = (dir.path().join("m.st"), dir.path().join("c.st"));
        t.save(&mp).unwrap();
        let n = t.model.num_params();
        Checkpoint {
            trained: t,
            optim: OptimState {
                m: vec![0.1; n],
                v: vec![0.2; n],
                t: 5,
            },
            next_epoch: 2,
        }
        .save(&cp)
        .unwrap();
        Bases {
            csv: trial_to_csv(&trials[0]),
            dataset: ds.to_bytes().unwrap(),
            model: std::fs::read(&mp).unwrap(),
            checkpoint: std::fs::read(&cp).unwrap(),
            seqs: Sequences::from_trials(&trials, &preprocess()).unwrap(),
        }
    })
}

/// One edit of a byte string.
#[derive(Clone, Debug)]
enum Mutation {
    Truncate(usize),
    Flip(usize, u8),
    Set(usize, u8),
    Insert(usize, u8),
    Delete(usize, usize),
    /// Overwrite the 8-byte safetensors header length.
    HeaderLen(u64),
    /// Replace the k-th number of the safetensors JSON header.
    HeaderNumber(usize, u64),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let pos = any::<usize>();
    prop_oneof![
        pos.prop_map(Mutation::Truncate),
        (pos, 0u8..8).prop_map(|(p, b)| Mutation::Flip(p, b)),
        (pos, any::<u8>()).prop_map(|(p, b)| Mutation::Set(p, b)),
        (pos, any::<u8>()).prop_map(|(p, b)| Mutation::Insert(p, b)),
        (pos, 1usize..16).prop_map(|(p, n)| Mutation::Delete(p, n)),
        prop_oneof![
            Just(u64::MAX),
            Just(u64::MAX - 7),
            Just(0u64),
            0u64..100_000
        ]
        .prop_map(Mutation::HeaderLen),
        (
            pos,
            prop_oneof![
                Just(0u64),
                Just(1u64),
                Just(u64::MAX),
                Just(1u64 << 62),
                0u64..1_000_000
            ]
        )
            .prop_map(|(k, v)| Mutation::HeaderNumber(k, v)),
    ]
}

/// Replaces the `k`-th number (depth-first) of a JSON value; returns whether
/// it was found, counting `k` down through the numbers it passes.
fn replace_number(v: &mut serde_json::Value, k: &mut usize, value: u64) -> bool {
    match v {
        serde_json::Value::Number(_) => {
            if *k == 0 {
                *v = serde_json::Value::from(value);
                return true;
            }
            *k -= 1;
            false
        }
        serde_json::Value::Array(a) => a.iter_mut().any(|x| replace_number(x, k, value)),
        serde_json::Value::Object(o) => o.values_mut().any(|x| replace_number(x, k, value)),
        _ => false,
    }
}

fn count_numbers(v: &serde_json::Value) -> usize {
    match v {
        serde_json::Value::Number(_) => 1,
        serde_json::Value::Array(a) => a.iter().map(count_numbers).sum(),
        serde_json::Value::Object(o) => o.values().map(count_numbers).sum(),
        _ => 0,
    }
}

fn edit_header_number(bytes: &mut Vec<u8>, k: usize, value: u64) {
    if bytes.len() < 8 {
        return;
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    if n > bytes.len() - 8 {
        return;
    }
    let Ok(mut header) = serde_json::from_slice::<serde_json::Value>(&bytes[8..8 + n]) else {
        return;
    };
    let total = count_numbers(&header);
    if total == 0 {
        return;
    }
    replace_number(&mut header, &mut (k % total), value);
    let mut head = serde_json::to_vec(&header).unwrap();
    while head.len() % 8 != 0 {
        head.push(b' ');
    }
    let rest = bytes[8 + n..].to_vec();
    bytes.clear();
    bytes.extend((head.len() as u64).to_le_bytes());
    bytes.extend(head);
    bytes.extend(rest);
}

fn apply(base: &[u8], muts: &[Mutation]) -> Vec<u8> {
    let mut b = base.to_vec();
    for m in muts {
        let len = b.len().max(1);
        match *m {
            Mutation::Truncate(p) => b.truncate(p % len),
            Mutation::Flip(p, bit) => {
                if !b.is_empty() {
                    b[p % len] ^= 1 << bit;
                }
            }
            Mutation::Set(p, v) => {
                if !b.is_empty() {
                    b[p % len] = v;
                }
            }
            Mutation::Insert(p, v) => b.insert(p % (b.len() + 1), v),
            Mutation::Delete(p, n) => {
                let s = p % len;
                let e = (s + n).min(b.len());
                if s < e {
                    b.drain(s..e);
                }
            }
            Mutation::HeaderLen(v) => {
                if b.len() >= 8 {
                    b[..8].copy_from_slice(&v.to_le_bytes());
                }
            }
            Mutation::HeaderNumber(k, v) => edit_header_number(&mut b, k, v),
        }
    }
    b
}

/// One to five mutations applied in order.
fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(mutation(), 1..6)
}

fn text_mutation(text: &str, muts: &[Mutation]) -> String {
    String::from_utf8_lossy(&apply(text.as_bytes(), muts)).into_owned()
}

/// Loads a model file's bytes through the trained-model loader, then predicts.
fn load_and_predict(bytes: &[u8], file: &Path) {
    std::fs::write(file, bytes).unwrap();
    if let Ok(mut m) = TrainedModel::load(file) {
        let _ = m.predict(&bases().seqs, 2);
    }
}

fn scratch() -> &'static Path {
    static D: OnceLock<tempfile::TempDir> = OnceLock::new();
    D.get_or_init(|| tempfile::tempdir().unwrap()).path()
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn csv_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        let text = String::from_utf8_lossy(&bytes);
        if let Ok(trials) = parse_csv(&text, Path::new("random.csv")) {
            let _ = Sequences::from_trials(&trials, &preprocess());
        }
    }

    #[test]
    fn csv_mutated(muts in mutations()) {
        let text = text_mutation(&bases().csv, &muts);
        if let Ok(trials) = parse_csv(&text, Path::new("mutated.csv")) {
            let _ = Sequences::from_trials(&trials, &preprocess());
        }
    }

    #[test]
    fn dataset_mutated(muts in mutations()) {
        let b = apply(&bases().dataset, &muts);
        if let Ok(ds) = Dataset::from_bytes(&b) {
            let _ = Sequences::from_trials(&ds.trials, &preprocess());
        }
    }

    #[test]
    fn dataset_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        let _ = Dataset::from_bytes(&bytes);
    }

    #[test]
    fn weights_mutated(muts in mutations()) {
        let b = apply(&bases().model, &muts);
        let _ = model_from_bytes::<f32>(&b, Path::new("w.safetensors"));
    }

    #[test]
    fn model_file_mutated(muts in mutations()) {
        let b = apply(&bases().model, &muts);
        load_and_predict(&b, &scratch().join("model.safetensors"));
    }

    #[test]
    fn checkpoint_mutated(muts in mutations()) {
        let b = apply(&bases().checkpoint, &muts);
        let f = scratch().join("checkpoint.safetensors");
        std::fs::write(&f, &b).unwrap();
        if let Ok(mut c) = Checkpoint::load(&f) {
            let _ = c.trained.predict(&bases().seqs, 2);
        }
    }

    #[test]
    fn profile_mutated(muts in mutations()) {
        let _ = Profile::from_toml_str(&text_mutation(PAPER_TOML, &muts), "fuzz.toml");
    }

    #[test]
    fn train_config_mutated(muts in mutations()) {
        let _ = TrainConfig::from_toml_str(&text_mutation(TRAIN_TOML, &muts), "fuzz.toml");
    }
}
