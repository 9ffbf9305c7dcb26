//! PyTorch parity: the engine against tensors PyTorch computed for the reference
//! module `Net` (`fixtures/pytorch/model.py`, made by
//! `fixtures/pytorch/make_fixtures.py`; see `fixtures/pytorch/README.md`).
//!
//! For each fixture (every model kind: the paper's CNN-BiLSTM, `nn.LSTM(num_layers
//! = 2)`, `nn.GRU`, `nn.RNN`, the MLP over a window, no conv blocks, no
//! recurrence; the paper's sizes
//! at B=6, T=256 and odd shapes) the PyTorch `state_dict` is loaded through
//! [`fivebar::nn::weights::load_model`] (with its description, as a model file
//! has it, and without, as PyTorch saves it), then, in training mode (batch statistics) and inference mode (running
//! statistics): output, MSE loss, every parameter gradient, the input gradient and
//! the running statistics after the forward; and 5 Adam steps (lr 1e-3) with
//! per-tensor L2 clipping at 1: the loss after each step, every tensor's gradient
//! norm before clipping (the targets are offset so that some tensors are clipped
//! and others not) and the final state.
//! f32, element-wise `|ours - torch| <= max(1e-4 |torch|, floor)`, except
//! `adam.final.*` (see [`ADAM_FINAL_SLACK`]). The floor is 1e-5 in units of the
//! quantity's scale, capped at 1e-5 absolute (see [`floor`]): the mean over
//! B*T*out elements makes gradients small (at B=6, T=256 the input gradient is
//! below 1e-4 everywhere), and a bare 1e-5 floor would pass a zero gradient.
//!
//! Also runs the `fivebar parity` command on a fixture and checks what it writes.

use fivebar::cli::parity::forward_backward;
use fivebar::nn::layout::{Store, TensorInfo};
use fivebar::nn::loss::{mse_backward, mse_forward};
use fivebar::nn::model::{Mode, Model, ModelConfig};
use fivebar::nn::weights::{load_model, CONFIG_KEY};
use fivebar::nn::Workspace;
use fivebar::train::adam::Adam;
use fivebar::train::clip::{clip, ClipMethod};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const REL: f64 = 1e-4;
const ABS: f64 = 1e-5;

/// The absolute floor for a tensor whose scale (largest |value|) is `scale`:
/// `ABS * min(scale, 1)`. Parameter gradients use the largest gradient of the
/// whole model as their scale, so a gradient that is zero in exact arithmetic
/// (the conv biases in training mode, cancelled by BatchNorm) is measured
/// against the gradients around it, not against its own rounding noise.
fn floor(scale: f64) -> f64 {
    ABS * scale.min(1.0)
}

/// Largest |value|.
fn scale(v: &[f32]) -> f64 {
    v.iter().fold(0.0f64, |m, &x| m.max((x as f64).abs()))
}
/// After 5 Adam steps PyTorch's own float32 run differs from its float64 run by
/// far more than 1e-4 in some tensors (the conv biases have an exactly-zero
/// gradient in training mode, so Adam steps them by rounding noise, and the
/// difference spreads). `adam.final.<name>` is therefore held to this many times
/// the fixture's recorded f32-vs-f64 difference of that tensor (or the usual
/// floor if larger). The losses after each step get the usual tolerance.
const ADAM_FINAL_SLACK: f64 = 8.0;
const ADAM_LR: f64 = 1e-3;
const ADAM_STEPS: usize = 5;
const CLIP: f64 = 1.0;

fn fixture_path(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/pytorch")
        .join(format!("{case}.safetensors"))
}

/// A fixture file, its tensors decoded on demand.
struct Fixture {
    case: String,
    bytes: Vec<u8>,
    meta: HashMap<String, String>,
}

impl Fixture {
    fn open(case: &str) -> Self {
        Self::from_file(&fixture_path(case), case)
    }

    fn from_file(path: &Path, case: &str) -> Self {
        let bytes =
            std::fs::read(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
        let (_, header) = SafeTensors::read_metadata(&bytes)
            .unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
        let meta = header.metadata().clone().unwrap_or_default();
        Self {
            case: case.to_string(),
            bytes,
            meta,
        }
    }

    fn st(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).unwrap_or_else(|e| panic!("{}: {e:?}", self.case))
    }

    fn names(&self) -> Vec<String> {
        self.st().names().into_iter().cloned().collect()
    }

    fn shape(&self, name: &str) -> Vec<usize> {
        let st = self.st();
        let t = st
            .tensor(name)
            .unwrap_or_else(|e| panic!("{}: tensor {name}: {e:?}", self.case));
        t.shape().to_vec()
    }

    /// Tensor `name` as f32 values (F32 stored, or I64 converted).
    fn get(&self, name: &str) -> Vec<f32> {
        let st = self.st();
        let t = st
            .tensor(name)
            .unwrap_or_else(|e| panic!("{}: tensor {name}: {e:?}", self.case));
        match t.dtype() {
            Dtype::F32 => t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::I64 => t
                .data()
                .chunks_exact(8)
                .map(|c| {
                    i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })
                .collect(),
            d => panic!("{}: tensor {name}: unexpected dtype {d:?}", self.case),
        }
    }

    fn scalar(&self, name: &str) -> f32 {
        let v = self.get(name);
        assert_eq!(v.len(), 1, "{}: {name} is not a scalar", self.case);
        v[0]
    }

    /// (B, T) of the batch `x`.
    fn batch(&self) -> (usize, usize) {
        let s = self.shape("x");
        assert_eq!(
            s.len(),
            3,
            "{}: x must be (B, T, c_in), is {s:?}",
            self.case
        );
        (s[0], s[1])
    }

    /// The largest |f32 - f64| PyTorch itself showed for `name`.
    fn f32_vs_f64(&self, name: &str) -> f64 {
        let all: HashMap<String, f64> =
            serde_json::from_str(self.meta.get("f32_vs_f64").map_or("{}", |s| s.as_str()))
                .unwrap_or_else(|e| panic!("{}: metadata f32_vs_f64: {e}", self.case));
        all.get(name).copied().unwrap_or(0.0)
    }

    /// The state_dict part of the fixture: names without one of the result
    /// prefixes and other than the batch.
    fn state_dict_names(&self) -> Vec<String> {
        let result = |n: &str| {
            n == "x"
                || n == "y"
                || ["train.", "eval.", "adam."]
                    .iter()
                    .any(|p| n.starts_with(p))
        };
        self.names().into_iter().filter(|n| !result(n)).collect()
    }

    /// The description PyTorch's module was built from.
    fn description(&self) -> ModelConfig {
        let text = self
            .meta
            .get(CONFIG_KEY)
            .unwrap_or_else(|| panic!("{}: metadata {CONFIG_KEY} is missing", self.case));
        serde_json::from_str(text)
            .unwrap_or_else(|e| panic!("{}: metadata {CONFIG_KEY}: {e}", self.case))
    }

    /// Writes the tensors `names` (as stored) to a safetensors file at `path`,
    /// with the metadata `meta`.
    fn write_subset_with(
        &self,
        names: &[String],
        meta: Option<HashMap<String, String>>,
        path: &Path,
    ) {
        let st = self.st();
        let views: Vec<(String, TensorView<'_>)> = names
            .iter()
            .map(|n| {
                (
                    n.clone(),
                    st.tensor(n)
                        .unwrap_or_else(|e| panic!("{}: tensor {n}: {e:?}", self.case)),
                )
            })
            .collect();
        let bytes =
            safetensors::serialize(views, &meta).unwrap_or_else(|e| panic!("serialising: {e:?}"));
        std::fs::write(path, bytes).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
    }

    /// Writes the tensors `names` without metadata.
    fn write_subset(&self, names: &[String], path: &Path) {
        self.write_subset_with(names, None, path);
    }

    /// The state_dict with its description, as `model.save` in `model.py`
    /// (and a fivebar model file) has it.
    fn write_weights(&self, path: &Path) {
        let meta = [(CONFIG_KEY.to_string(), self.meta[CONFIG_KEY].clone())];
        self.write_subset_with(&self.state_dict_names(), Some(meta.into()), path);
    }

    /// The PyTorch state_dict loaded through the engine's weight loader, with
    /// its description; loaded without it too (a plain PyTorch `state_dict`),
    /// every kind but the windowed MLP gives the same model.
    fn model(&self, dir: &Path) -> Model<f32> {
        let path = dir.join(format!("{}.weights.safetensors", self.case));
        self.write_weights(&path);
        let (model, _meta) =
            load_model(&path).unwrap_or_else(|e| panic!("{}: load_model: {e}", self.case));
        assert_eq!(
            model.cfg,
            self.description(),
            "{}: the loaded description",
            self.case
        );
        let bare = dir.join(format!("{}.bare.safetensors", self.case));
        self.write_subset(&self.state_dict_names(), &bare);
        let (inferred, _) =
            load_model(&bare).unwrap_or_else(|e| panic!("{}: load_model (bare): {e}", self.case));
        if model.cfg.window == 1 {
            assert_eq!(
                inferred.cfg, model.cfg,
                "{}: description from the shapes",
                self.case
            );
            assert_eq!(inferred.params, model.params, "{}", self.case);
        } else {
            assert_eq!(inferred.cfg.c_in, model.cfg.c_in * model.cfg.window);
        }
        model
    }

    /// `bn1.num_batches_tracked` of the starting state_dict, if the model has BatchNorm.
    fn tracked(&self, prefix: &str) -> Option<u64> {
        let name = format!("{prefix}bn1.num_batches_tracked");
        self.names()
            .contains(&name)
            .then(|| self.scalar(&name) as u64)
    }
}

/// One compared tensor.
struct Row {
    name: String,
    n: usize,
    max_abs: f64,
    max_rel: f64,
    /// Largest error / allowed error: below 1 passes.
    used: f64,
    worst_at: usize,
    ok: bool,
}

/// Comparisons of one test, reported together so a failure shows every tensor.
#[derive(Default)]
struct Report {
    rows: Vec<Row>,
}

impl Report {
    /// `|ours - reference| <= max(rel * |reference|, abs)` element-wise.
    fn check(&mut self, name: &str, ours: &[f32], reference: &[f32], rel: f64, abs: f64) {
        let abs = abs.max(f64::MIN_POSITIVE);
        assert_eq!(
            ours.len(),
            reference.len(),
            "{name}: {} values, PyTorch has {}",
            ours.len(),
            reference.len()
        );
        let mut row = Row {
            name: name.to_string(),
            n: ours.len(),
            max_abs: 0.0,
            max_rel: 0.0,
            used: 0.0,
            worst_at: 0,
            ok: true,
        };
        let mut worst_excess = 0.0f64;
        for (i, (&o, &r)) in ours.iter().zip(reference).enumerate() {
            let (o, r) = (o as f64, r as f64);
            let err = (o - r).abs();
            let allowed = (rel * r.abs()).max(abs);
            if !err.is_finite() || err > allowed {
                row.ok = false;
            }
            row.max_abs = row.max_abs.max(err);
            row.max_rel = row.max_rel.max(err / r.abs().max(abs));
            let excess = if err.is_finite() {
                err / allowed
            } else {
                f64::INFINITY
            };
            if excess > worst_excess {
                worst_excess = excess;
                row.worst_at = i;
            }
        }
        row.used = worst_excess;
        self.rows.push(row);
    }

    /// The parity tolerance, the floor from the reference's own scale.
    fn strict(&mut self, name: &str, ours: &[f32], reference: &[f32]) {
        self.check(name, ours, reference, REL, floor(scale(reference)));
    }

    /// The parity tolerance with the floor from `scale`.
    fn scaled(&mut self, name: &str, ours: &[f32], reference: &[f32], scale: f64) {
        self.check(name, ours, reference, REL, floor(scale));
    }

    /// Rows beyond tolerance, described.
    fn failures(&self) -> Vec<String> {
        self.rows
            .iter()
            .filter(|r| !r.ok)
            .map(|r| {
                format!(
                    "{} (max abs {:.3e}, max rel {:.3e}, error/tolerance {:.2} at flat index {})",
                    r.name, r.max_abs, r.max_rel, r.used, r.worst_at
                )
            })
            .collect()
    }

    /// Prints every row (visible with `--nocapture`) and fails naming the bad ones.
    fn finish(self, what: &str) {
        println!(
            "{what}: {:<44} {:>7} {:>10} {:>10} {:>9}",
            "tensor", "n", "max abs", "max rel", "err/tol"
        );
        for r in &self.rows {
            println!(
                "{what}: {:<44} {:>7} {:>10.2e} {:>10.2e} {:>9.3} {}",
                r.name,
                r.n,
                r.max_abs,
                r.max_rel,
                r.used,
                if r.ok { "ok" } else { "FAIL" }
            );
        }
        let bad = self.failures();
        assert!(
            bad.is_empty(),
            "{what}: differs from PyTorch beyond tolerance: {}",
            bad.join("; ")
        );
    }
}

fn trainable(model: &Model<f32>) -> Vec<TensorInfo> {
    model
        .tensors()
        .into_iter()
        .filter(|t| t.store == Store::Param)
        .collect()
}

/// The largest |gradient| over every trainable tensor `{prefix}<param>` of the
/// fixture (not `grad.x`).
fn grad_scale(fx: &Fixture, prefix: &str) -> f64 {
    let names = fx
        .names()
        .into_iter()
        .filter(|n| n.starts_with(prefix) && !n.ends_with("grad.x"));
    names.map(|n| scale(&fx.get(&n))).fold(0.0, f64::max)
}

/// A case's fixture, its model, its batch `x`, `y` and a workspace for it.
struct Setup {
    fx: Fixture,
    model: Model<f32>,
    x: Vec<f32>,
    y: Vec<f32>,
    ws: Workspace<f32>,
}

fn setup(case: &str) -> Setup {
    let fx = Fixture::open(case);
    let dir = tempfile::tempdir().expect("temporary directory");
    let model = fx.model(dir.path());
    let (b, t) = fx.batch();
    let (x, y) = (fx.get("x"), fx.get("y"));
    let ws = model.workspace(b, t);
    Setup {
        fx,
        model,
        x,
        y,
        ws,
    }
}

/// Forward, MSE, backward in `mode` (as `fivebar parity`); compares against
/// `{prefix}.*`.
fn check_mode(case: &str, mode: Mode, prefix: &str) {
    let Setup {
        fx,
        mut model,
        x,
        y,
        mut ws,
    } = setup(case);
    let (out, loss) = forward_backward(&mut model, &mut ws, &x, &y, mode);

    let mut rep = Report::default();
    rep.strict(
        &format!("{prefix}.out"),
        &out,
        &fx.get(&format!("{prefix}.out")),
    );
    rep.strict(
        &format!("{prefix}.loss"),
        &[loss],
        &[fx.scalar(&format!("{prefix}.loss"))],
    );
    rep.strict(
        &format!("{prefix}.grad.x"),
        ws.dx(),
        &fx.get(&format!("{prefix}.grad.x")),
    );
    let gscale = grad_scale(&fx, &format!("{prefix}.grad."));
    let mut seen = 0;
    for info in model.tensors() {
        match info.store {
            Store::Param => {
                let name = format!("{prefix}.grad.{}", info.name);
                rep.scaled(
                    &name,
                    &model.grads[info.range.clone()],
                    &fx.get(&name),
                    gscale,
                );
                seen += 1;
            }
            Store::State => {
                let name = format!("{prefix}.{}", info.name);
                rep.strict(&name, &model.state[info.range.clone()], &fx.get(&name));
            }
        }
    }
    let expected = fx
        .names()
        .iter()
        .filter(|n| n.starts_with(&format!("{prefix}.grad.")) && *n != &format!("{prefix}.grad.x"))
        .count();
    assert_eq!(
        seen, expected,
        "{case}: the engine has {seen} trainable tensors, PyTorch {expected}"
    );
    if let Some(start) = fx.tracked("") {
        let after = start + u64::from(mode == Mode::Train);
        assert_eq!(
            model.num_batches_tracked, after,
            "{case}: num_batches_tracked after one {prefix} forward"
        );
    }
    rep.finish(&format!("{case} {prefix}"));
}

/// The fixture's Adam run: six training-mode forwards on the same batch, the
/// first five followed by backward, per-tensor clipping and an Adam step.
fn check_adam(case: &str) {
    let Setup {
        fx,
        mut model,
        x,
        y,
        mut ws,
    } = setup(case);
    let (b, t) = fx.batch();
    let tensors = trainable(&model);
    let mut adam = Adam::new(model.num_params(), ADAM_LR);
    assert_eq!(
        (adam.beta1, adam.beta2, adam.eps),
        (0.9, 0.999, 1e-8),
        "Adam defaults must be PyTorch's"
    );
    let mut dout = vec![0.0f32; b * t * model.cfg.out];
    let mut losses = Vec::new();
    let mut norms = Vec::new();
    for k in 0..=ADAM_STEPS {
        model.zero_grad();
        model.forward(&mut ws, &x, Mode::Train);
        let loss = mse_forward(ws.out(), &y);
        if k > 0 {
            losses.push(loss);
        }
        if k < ADAM_STEPS {
            mse_backward(ws.out(), &y, &mut dout);
            model.backward(&mut ws, &dout);
            for info in &tensors {
                let g = &model.grads[info.range.clone()];
                norms.push(
                    g.iter()
                        .map(|&v| (v as f64) * (v as f64))
                        .sum::<f64>()
                        .sqrt() as f32,
                );
            }
            clip(
                &mut model.grads,
                &tensors,
                ClipMethod::PerTensorL2 { threshold: CLIP },
            );
            adam.step(&mut model.params, &model.grads);
        }
    }
    let mut rep = Report::default();
    rep.strict("adam.losses", &losses, &fx.get("adam.losses"));
    let ref_norms = fx.get("adam.grad_norms");
    rep.strict("adam.grad_norms", &norms, &ref_norms);
    let first = &ref_norms[..tensors.len()];
    assert!(
        first.iter().any(|&n| n as f64 > CLIP) && first.iter().any(|&n| (n as f64) < CLIP),
        "{case}: the fixture should clip some tensors at the first step and not others: {first:?}"
    );
    for info in model.tensors() {
        let name = format!("adam.final.{}", info.name);
        let reference = fx.get(&name);
        let abs = (ADAM_FINAL_SLACK * fx.f32_vs_f64(&name)).max(floor(scale(&reference)));
        rep.check(&name, model.values(&info), &reference, REL, abs);
    }
    if let Some(tracked) = fx.tracked("adam.final.") {
        assert_eq!(
            model.num_batches_tracked, tracked,
            "{case}: num_batches_tracked after the Adam run"
        );
    }
    rep.finish(&format!("{case} adam"));
}

macro_rules! parity_cases {
    ($($case:ident),*) => {$(
        mod $case {
            #[test]
            fn train_mode_matches_pytorch() {
                super::check_mode(stringify!($case), super::Mode::Train, "train");
            }
            #[test]
            fn eval_mode_matches_pytorch() {
                super::check_mode(stringify!($case), super::Mode::Eval, "eval");
            }
            #[test]
            fn adam_steps_match_pytorch() {
                super::check_adam(stringify!($case));
            }
        }
    )*};
}

parity_cases!(
    paper,
    odd_small,
    odd_wide_kernel,
    lstm2_paper,
    lstm2_odd,
    mlp_paper,
    mlp_odd,
    bilstm_odd,
    cnn_odd,
    gru_paper,
    gru_odd,
    rnn_paper,
    rnn_odd
);

/// Every fixture case.
const CASES: [&str; 13] = [
    "paper",
    "odd_small",
    "odd_wide_kernel",
    "lstm2_paper",
    "lstm2_odd",
    "mlp_paper",
    "mlp_odd",
    "bilstm_odd",
    "cnn_odd",
    "gru_paper",
    "gru_odd",
    "rnn_paper",
    "rnn_odd",
];

/// The fixtures are what the README says: every trainable parameter has a
/// gradient in both modes, and the files stay small.
#[test]
fn fixtures_are_complete_and_small() {
    let mut total = 0;
    for case in CASES {
        let len = std::fs::metadata(fixture_path(case))
            .expect("fixture exists")
            .len();
        assert!(len < 3_500_000, "{case}: {len} bytes");
        total += len;
        let fx = Fixture::open(case);
        let dir = tempfile::tempdir().expect("temporary directory");
        let model = fx.model(dir.path());
        for info in model.tensors() {
            assert_eq!(fx.shape(&info.name), info.shape, "{case}: {}", info.name);
            for prefix in ["train.grad.", "eval.grad.", "adam.final."] {
                if info.store == Store::Param || prefix == "adam.final." {
                    assert_eq!(
                        fx.shape(&format!("{prefix}{}", info.name)),
                        info.shape,
                        "{case}: {prefix}{}",
                        info.name
                    );
                }
            }
        }
        assert_eq!(fx.shape("adam.losses"), vec![ADAM_STEPS]);
    }
    assert!(total < 14_000_000, "fixtures total {total} bytes");
}

/// The comparison can fail: PyTorch's own input gradient is accepted, but not
/// all zeros (within a bare 1e-5 floor of most of it at the paper's shapes) nor the same
/// with its largest element off by 1e-3 relative.
#[test]
fn comparison_rejects_wrong_gradients() {
    let fx = Fixture::open("paper");
    let g = fx.get("train.grad.x");
    assert!(
        scale(&g) < 10.0 * ABS,
        "the point of the scaled floor: grad.x is as small as a bare floor"
    );
    let mut rep = Report::default();
    rep.strict("same", &g, &g);
    rep.strict("zeros", &vec![0.0; g.len()], &g);
    let mut off = g.clone();
    let i = (0..g.len())
        .max_by(|&a, &b| g[a].abs().total_cmp(&g[b].abs()))
        .expect("non-empty");
    off[i] *= 1.001;
    rep.strict("one off", &off, &g);
    let f = rep.failures();
    assert_eq!(f.len(), 2, "{f:?}");
    assert!(
        f[0].starts_with("zeros") && f[1].starts_with("one off"),
        "{f:?}"
    );
}

/// `fivebar parity` on an odd fixture of every model kind in both modes: what
/// it writes matches PyTorch's tensors.
#[test]
fn parity_command_matches_pytorch() {
    for case in [
        "odd_small",
        "lstm2_odd",
        "mlp_odd",
        "bilstm_odd",
        "cnn_odd",
        "gru_odd",
        "rnn_odd",
    ] {
        parity_command_case(case);
    }
}

fn parity_command_case(case: &str) {
    let fx = Fixture::open(case);
    let dir = tempfile::tempdir().expect("temporary directory");
    let weights = dir.path().join("w.safetensors");
    let input = dir.path().join("x.safetensors");
    fx.write_weights(&weights);
    fx.write_subset(&["x".to_string(), "y".to_string()], &input);
    for (flag, prefix) in [(Some("--train"), "train"), (None, "eval")] {
        let out = dir.path().join(format!("r.{prefix}.safetensors"));
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_fivebar"));
        cmd.arg("parity")
            .arg("--weights")
            .arg(&weights)
            .arg("--input")
            .arg(&input)
            .arg("--out")
            .arg(&out);
        if let Some(f) = flag {
            cmd.arg(f);
        }
        let run = cmd.output().expect("running fivebar parity");
        assert!(
            run.status.success(),
            "fivebar parity failed: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        let res = Fixture::from_file(&out, "parity output");
        let mut rep = Report::default();
        let mut names = vec!["out".to_string(), "loss".to_string(), "grad.x".to_string()];
        let params = fx
            .names()
            .into_iter()
            .filter(|n| n.starts_with("train.grad.") && n != "train.grad.x");
        names.extend(params.map(|n| n.trim_start_matches("train.").to_string()));
        let gscale = grad_scale(&fx, &format!("{prefix}.grad."));
        for name in &names {
            let reference = fx.get(&format!("{prefix}.{name}"));
            if name.starts_with("grad.") && name != "grad.x" {
                rep.scaled(name, &res.get(name), &reference, gscale);
            } else {
                rep.strict(name, &res.get(name), &reference);
            }
        }
        let mut written = res.names();
        written.sort();
        names.sort();
        assert_eq!(
            written, names,
            "fivebar parity writes exactly out, loss, grad.x and grad.<param>"
        );
        assert!(
            res.shape("loss").iter().product::<usize>() == 1,
            "loss is a scalar"
        );
        rep.finish(&format!("fivebar parity {case} {prefix}"));
    }
}

/// A bad input file is reported with its name and the tensor at fault.
#[test]
fn parity_command_names_the_bad_input() {
    let fx = Fixture::open("odd_small");
    let dir = tempfile::tempdir().expect("temporary directory");
    let weights = dir.path().join("w.safetensors");
    let input = dir.path().join("only_x.safetensors");
    fx.write_subset(&fx.state_dict_names(), &weights);
    fx.write_subset(&["x".to_string()], &input);
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_fivebar"))
        .arg("parity")
        .arg("--weights")
        .arg(&weights)
        .arg("--input")
        .arg(&input)
        .arg("--out")
        .arg(dir.path().join("r.safetensors"))
        .output()
        .expect("running fivebar parity");
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("only_x.safetensors") && err.contains("`y`"),
        "error should name the file and tensor `y`: {err}"
    );
    assert!(
        !dir.path().join("r.safetensors").exists(),
        "no output on failure"
    );
}
