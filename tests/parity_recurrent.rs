//! Layer-level PyTorch parity of the GRU and the Elman RNN: `nn::gru::Gru` against
//! `nn.GRU` and `nn::rnn::Rnn` against `nn.RNN(nonlinearity="tanh")`, one-way and
//! bidirectional, at the paper's sizes (B=6, T=256, C=36, H=64, PyTorch's own
//! initialisation) and at an odd small shape (B=3, T=11, C=5, H=7, wide weights).
//! Fixtures made by `fixtures/pytorch/make_recurrent_fixtures.py` (its docstring
//! says what each file holds).
//!
//! Each layer loads PyTorch's state_dict by name into its flat parameter buffer
//! (shapes checked against `tensors()`), runs forward and backward in f32 with the
//! fixture's upstream gradient `dy[i] = sin(0.37 i + 0.1)`, and compares the output,
//! the input gradient and every parameter gradient element-wise:
//! `|ours - torch| <= max(1e-4 |torch|, 1e-5 * max|torch|)`, the tolerance of
//! `tests/parity.rs` with the floor scaled by the tensor's own largest value (the
//! loss here is a plain sum, so gradients are O(1)-O(100) rather than the mean
//! loss's O(1e-3)). PyTorch's own float32 run differs from its float64 run by at
//! most 1.1e-6 of each tensor's largest value (metadata `f32_vs_f64`), so the floor
//! leaves room for two exact f32 implementations and nothing more.

use fivebar::nn::gru::GruCell;
use fivebar::nn::recurrent::{Cell, RecurrentCache, RecurrentLayer};
use fivebar::nn::rnn::RnnCell;
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::Path;

const REL: f64 = 1e-4;
const ABS_OF_MAX: f64 = 1e-5;

/// One fixture file, its tensors decoded on demand.
struct Fixture {
    file: String,
    bytes: Vec<u8>,
    f32_vs_f64: HashMap<String, f64>,
}

impl Fixture {
    fn open(kind: &str, case: &str) -> Self {
        let file = format!("recurrent_{kind}_{case}.safetensors");
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fixtures/pytorch")
            .join(&file);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("reading {file}: {e}"));
        let (_, header) =
            SafeTensors::read_metadata(&bytes).unwrap_or_else(|e| panic!("{file}: {e:?}"));
        let meta = header.metadata().clone().unwrap_or_default();
        let f32_vs_f64 = meta
            .get("f32_vs_f64")
            .map(|s| serde_json::from_str(s).unwrap_or_else(|e| panic!("{file}: f32_vs_f64: {e}")))
            .unwrap_or_default();
        Self {
            file,
            bytes,
            f32_vs_f64,
        }
    }

    /// Tensor `name`: its shape and f32 values.
    fn get(&self, name: &str) -> (Vec<usize>, Vec<f32>) {
        let st = SafeTensors::deserialize(&self.bytes)
            .unwrap_or_else(|e| panic!("{}: {e:?}", self.file));
        let t = st
            .tensor(name)
            .unwrap_or_else(|e| panic!("{}: tensor {name}: {e:?}", self.file));
        assert_eq!(t.dtype(), Dtype::F32, "{}: {name} is not F32", self.file);
        let v = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        (t.shape().to_vec(), v)
    }
}

/// The fixture's upstream gradient: `float32(sin(0.37 i + 0.1))` of the flat index.
fn upstream(n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (0.37 * i as f64 + 0.1).sin() as f32)
        .collect()
}

/// Element-wise comparisons of one layer, printed together (visible with
/// `--nocapture`) so that a failure shows every tensor.
#[derive(Default)]
struct Report {
    rows: Vec<String>,
    bad: Vec<String>,
}

impl Report {
    fn check(&mut self, name: &str, ours: &[f32], torch: &[f32], torch_rounding: f64) {
        assert_eq!(ours.len(), torch.len(), "{name}: length");
        let max = torch.iter().fold(0.0f64, |m, &v| m.max((v as f64).abs()));
        let floor = (ABS_OF_MAX * max).max(f64::MIN_POSITIVE);
        let (mut worst, mut max_abs) = (0.0f64, 0.0f64);
        for (&o, &r) in ours.iter().zip(torch) {
            let err = (o as f64 - r as f64).abs();
            let allowed = (REL * (r as f64).abs()).max(floor);
            // Written so that NaN fails.
            let used = if err.is_finite() {
                err / allowed
            } else {
                f64::INFINITY
            };
            worst = worst.max(used);
            max_abs = max_abs.max(err);
        }
        let row = format!(
            "{name:<36} n {:>7}  max|torch| {max:9.3e}  max abs err {max_abs:9.2e}  \
             err/tol {worst:6.3}  torch f32-vs-f64 {torch_rounding:9.2e}",
            ours.len()
        );
        if worst > 1.0 {
            self.bad.push(row.clone());
        }
        self.rows.push(row);
    }

    fn finish(self, what: &str) {
        for r in &self.rows {
            println!("{what}: {r}");
        }
        assert!(
            self.bad.is_empty(),
            "{what}: differs from PyTorch beyond tolerance:\n{}",
            self.bad.join("\n")
        );
    }
}

/// The parameters, forward and backward of one layer kind, so both kinds share
/// the comparison.
struct Run {
    tensors: Vec<(String, Vec<usize>, core::ops::Range<usize>)>,
    num_params: usize,
    out_dim: usize,
    #[allow(clippy::type_complexity)]
    exec: Box<dyn Fn(&[f32], &[f32], &[f32], &mut [f32], &mut [f32], &mut [f32])>,
}

fn run<C: Cell>(c: usize, h: usize, bi: bool, b: usize, t: usize) -> Run {
    let l = RecurrentLayer::<C>::new(c, h, bi, 0);
    Run {
        tensors: l.tensors(),
        num_params: l.num_params(),
        out_dim: l.out_dim(),
        exec: Box::new(move |p, x, dy, y, g, dx| {
            let mut cache = RecurrentCache::<C, f32>::new(&l, b, t);
            l.forward(p, x, y, &mut cache, b, t);
            l.backward(p, x, dy, &mut cache, g, Some(dx), b, t);
        }),
    }
}

/// The `dirs` layer (`uni` or `bi`) of fixture `kind`/`case` against PyTorch.
fn check(kind: &str, case: &str, dirs: &str) {
    let fx = Fixture::open(kind, case);
    let (xs, x) = fx.get("x");
    let (b, t, c) = (xs[0], xs[1], xs[2]);
    let (ws, _) = fx.get(&format!("{dirs}.weight_hh_l0"));
    let h = ws[1];
    let bi = dirs == "bi";
    let run = match kind {
        "gru" => run::<GruCell>(c, h, bi, b, t),
        _ => run::<RnnCell>(c, h, bi, b, t),
    };
    // PyTorch's state_dict into the flat buffer, by name, shapes checked.
    let mut p = vec![f32::NAN; run.num_params];
    for (name, shape, range) in &run.tensors {
        let (s, v) = fx.get(&format!("{dirs}.{name}"));
        assert_eq!(&s, shape, "{}: {dirs}.{name} shape", fx.file);
        p[range.clone()].copy_from_slice(&v);
    }
    assert!(
        p.iter().all(|v| v.is_finite()),
        "every parameter was loaded"
    );
    let n_out = b * t * run.out_dim;
    let dy = upstream(n_out);
    let mut y = vec![f32::NAN; n_out];
    let mut g = vec![0.0f32; p.len()];
    let mut dx = vec![0.0f32; x.len()];
    (run.exec)(&p, &x, &dy, &mut y, &mut g, &mut dx);

    let mut rep = Report::default();
    let rounding = |n: &str| fx.f32_vs_f64.get(n).copied().unwrap_or(f64::NAN);
    let name = format!("{dirs}.out");
    rep.check(&name, &y, &fx.get(&name).1, rounding(&name));
    let name = format!("{dirs}.grad.x");
    rep.check(&name, &dx, &fx.get(&name).1, rounding(&name));
    for (tn, _, range) in &run.tensors {
        let name = format!("{dirs}.grad.{tn}");
        rep.check(&name, &g[range.clone()], &fx.get(&name).1, rounding(&name));
    }
    rep.finish(&format!("{kind} {case}"));
}

/// One kind at the paper's size and at an odd shape, bidirectional and not.
fn check_kind(kind: &str) {
    for case in ["paper", "odd"] {
        for dirs in ["bi", "uni"] {
            check(kind, case, dirs);
        }
    }
}

#[test]
fn gru_matches_pytorch() {
    check_kind("gru");
}

#[test]
fn rnn_matches_pytorch() {
    check_kind("rnn");
}
