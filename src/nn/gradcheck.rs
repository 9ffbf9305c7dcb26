//! Finite-difference gradient checks, in f64 on the same generic code the model
//! trains with in f32. Used by `tests/gradcheck.rs` and `fivebar gradcheck`.
//!
//! Every check builds a scalar loss `L = sum(w * out)` with random weights `w`
//! (so every output element gets a distinct, non-trivial gradient), runs the
//! analytic backward once, then compares each selected coordinate with the
//! Richardson-extrapolated central difference `fd = (4 D(h/2) - D(h)) / 3`,
//! where `D(h) = (L(x + h) - L(x - h)) / 2h`. The plain central difference is
//! off by `h^2 L''' / 6`, and `L'''` is large where BatchNorm normalises a
//! handful of values (a batch of 3 one-step sequences): there `D(1e-5)` missed a
//! correct gradient by 3.5e-6 relative, shrinking exactly as `h^2`.
//! Extrapolation cancels that term and leaves `O(h^4)` plus rounding, so the
//! step can be 1e-4 (rounding, which grows as `1/h`, ten times smaller). A
//! perturbation that changes which ReLU inputs are positive straddles a kink
//! and measures nothing: then the clean side alone is used (one-sided
//! differences), else the step is cut to a tenth and a hundredth, and only
//! then is the coordinate *skipped*; the number of skips is reported and the
//! tests bound it, so the check cannot hollow itself out. The loss is summed in
//! doubled precision so that rounding stays far below the tolerance.
//!
//! Pass criterion per coordinate: `|a - fd| <= rel * max(|a|, |fd|) + abs`.

use super::batchnorm::BatchNorm1d;
use super::conv1d::Conv1d;
use super::gru::GruCache;
use super::layout::Store;
use super::linear::Linear;
use super::lstm::{Lstm, LstmCache};
use super::model::{Mode, Model, ModelConfig};
use super::rnn::RnnCache;
use crate::seed::splitmix64;

/// Tolerances and step of a check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// Central-difference step h.
    pub step: f64,
    /// Relative tolerance.
    pub rel: f64,
    /// Absolute floor (for gradients near zero).
    pub abs: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self {
            step: 1e-4,
            rel: 1e-6,
            abs: 1e-8,
        }
    }
}

/// The outcome of checking one tensor (or a summary of several).
#[derive(Clone, Debug, PartialEq)]
pub struct CheckResult {
    /// What was checked (`conv1.weight`, `input`, a layer name...).
    pub name: String,
    /// Coordinates compared.
    pub checked: usize,
    /// Coordinates skipped because a perturbation crossed a ReLU kink.
    pub skipped: usize,
    /// Largest `|analytic - fd|`.
    pub max_abs: f64,
    /// Largest `|analytic - fd| / max(|analytic|, |fd|)` over coordinates whose
    /// gradient is above the absolute floor.
    pub max_rel: f64,
    /// Every coordinate met the criterion.
    pub pass: bool,
}

impl CheckResult {
    /// Combines several results into one row called `name`.
    pub fn summary(name: &str, parts: &[CheckResult]) -> CheckResult {
        CheckResult {
            name: name.to_string(),
            checked: parts.iter().map(|p| p.checked).sum(),
            skipped: parts.iter().map(|p| p.skipped).sum(),
            max_abs: parts.iter().map(|p| p.max_abs).fold(0.0, f64::max),
            max_rel: parts.iter().map(|p| p.max_rel).fold(0.0, f64::max),
            pass: parts.iter().all(|p| p.pass),
        }
    }
}

/// A small deterministic generator (splitmix64): the checks must build without
/// the `full` feature, where `rand` is absent.
#[derive(Clone, Debug)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(1);
        splitmix64(self.0)
    }
    /// Uniform in `[-1, 1)`.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    /// `n` values uniform in `[-s, s)`.
    pub fn vec(&mut self, n: usize, s: f64) -> Vec<f64> {
        (0..n).map(|_| s * self.uniform()).collect()
    }
    /// Uniform index in `0..n` (n > 0).
    pub fn index(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// Picks at most `max` coordinates of a tensor of `len` elements: all of them
/// if it is small enough, else `max` random ones.
pub fn pick(len: usize, max: usize, rng: &mut SplitMix) -> Vec<usize> {
    if len <= max {
        (0..len).collect()
    } else {
        (0..max).map(|_| rng.index(len)).collect()
    }
}

/// Compares `analytic[i]` with extrapolated central differences at `coords`.
/// `eval(i, delta)` returns the loss with coordinate `i` shifted by `delta` (and
/// restores it) and a fingerprint of the ReLU masks (0 where there are none).
/// A coordinate that misses at the step is judged again at a tenth of it
/// (see the body: truncation error shrinks 10^4-fold there, a wrong gradient
/// does not).
pub fn check_coords(
    name: &str,
    analytic: &[f64],
    coords: &[usize],
    tol: Tolerance,
    base_mask: u64,
    eval: &mut dyn FnMut(usize, f64) -> (f64, u64),
) -> CheckResult {
    let mut r = CheckResult {
        name: name.to_string(),
        checked: 0,
        skipped: 0,
        max_abs: 0.0,
        max_rel: 0.0,
        pass: true,
    };
    for &i in coords {
        // The step, or a tenth or a hundredth of it when a ReLU input sits
        // within reach of its kink (BatchNorm over a few values can amplify a
        // parameter's step 300x).
        let fd = [tol.step, tol.step / 10.0, tol.step / 100.0]
            .into_iter()
            .find_map(|h| Some((h, difference(&mut *eval, i, h, base_mask)?)));
        let Some((h, fd)) = fd else {
            r.skipped += 1;
            continue;
        };
        let a = analytic[i];
        let (mut err, mut scale) = ((a - fd).abs(), a.abs().max(fd.abs()));
        // A miss at h can be the extrapolation's O(h^4) truncation where the
        // loss bends sharply: BatchNorm over two values (B = 2, T = 1) gives
        // d / sqrt(d^2 + eps), whose derivatives grow like 1/d^k near d = 0.
        // At h/10 that error is 10^4 times smaller, while a wrong analytic
        // gradient misses by the same amount, so the coordinate is judged
        // there (observed: one CNN-GRU case, abs error 3.4e-8 at h = 1e-4,
        // 2.8e-10 at 3e-5, 2.2e-12 at 1e-5).
        if err > tol.rel * scale + tol.abs {
            if let Some(fine) = difference(&mut *eval, i, h / 10.0, base_mask) {
                let e = (a - fine).abs();
                if e < err {
                    (err, scale) = (e, a.abs().max(fine.abs()));
                }
            }
        }
        r.checked += 1;
        r.max_abs = r.max_abs.max(err);
        if scale > tol.abs {
            r.max_rel = r.max_rel.max(err / scale);
        }
        // Written so that a NaN error (or gradient) fails.
        let within = err <= tol.rel * scale + tol.abs;
        if !within {
            r.pass = false;
        }
    }
    r
}

/// The derivative at coordinate `i` from steps of `h`, or `None` when a ReLU
/// kink lies within `h` on both sides. Central differences at `h` and `h/2`,
/// extrapolated (error `O(h^4)`); when one side crosses a kink (a pre-activation
/// 1e-7 from zero that every upstream weight moves), the second-order one-sided
/// difference `D1(s) = (-3 L(0) + 4 L(s) - L(2s)) / 2s` on the other side at
/// `s = h/2` and `h/4`, extrapolated as `(4 D1(h/4) - D1(h/2)) / 3` (error
/// `O(h^3)`).
fn difference(
    eval: &mut dyn FnMut(usize, f64) -> (f64, u64),
    i: usize,
    h: f64,
    base_mask: u64,
) -> Option<f64> {
    let mut at = |d: f64| {
        let (l, m) = eval(i, d);
        (m == base_mask).then_some(l)
    };
    let (p1, p2, m1, m2) = (at(h), at(h / 2.0), at(-h), at(-h / 2.0));
    if let (Some(p1), Some(p2), Some(m1), Some(m2)) = (p1, p2, m1, m2) {
        let d_h = (p1 - m1) / (2.0 * h);
        let d_half = (p2 - m2) / h;
        return Some((4.0 * d_half - d_h) / 3.0);
    }
    let (s, l_s, l_2s) = match (p1, p2, m1, m2) {
        (Some(p1), Some(p2), _, _) => (h / 2.0, p2, p1),
        (_, _, Some(m1), Some(m2)) => (-h / 2.0, m2, m1),
        _ => return None,
    };
    let l0 = at(0.0)?;
    let l_half = at(s / 2.0)?;
    let d1 = (-3.0 * l0 + 4.0 * l_s - l_2s) / (2.0 * s);
    let d1_half = (-3.0 * l0 + 4.0 * l_half - l_s) / s;
    Some((4.0 * d1_half - d1) / 3.0)
}

/// `sum(a * b)` as if computed in twice the precision (Ogita, Rump and Oishi's
/// Dot2: error-free products by FMA, error-free sums by TwoSum). A plain sum of a
/// few thousand terms loses about `sqrt(n)` ulps of the loss, and a difference
/// quotient divides that by `h`: for a BatchNorm over 120 x 19 values this
/// alone put 6e-8 into a gradient of 1.5e-2.
pub fn dot2(a: &[f64], b: &[f64]) -> f64 {
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for (&x, &y) in a.iter().zip(b) {
        let p = x * y;
        let pe = x.mul_add(y, -p);
        let t = s + p;
        let z = t - s;
        c += (s - (t - z)) + (p - z) + pe;
        s = t;
    }
    s + c
}

/// Linear layer over `n` rows: weight, bias and input.
pub fn check_linear(
    seed: u64,
    n: usize,
    d_in: usize,
    d_out: usize,
    max_coords: usize,
    tol: Tolerance,
) -> Vec<CheckResult> {
    let mut rng = SplitMix(seed);
    let lin = Linear {
        d_in,
        d_out,
        w: 0,
        b: d_in * d_out,
    };
    let np = d_in * d_out + d_out;
    let mut p = rng.vec(np, 1.0 / (d_in as f64).sqrt());
    let mut x = rng.vec(n * d_in, 1.0);
    let w = rng.vec(n * d_out, 1.0);
    let mut y = vec![0.0; n * d_out];
    let mut g = vec![0.0; np];
    let mut dx = vec![0.0; n * d_in];
    lin.forward(&p, &x, &mut y, n);
    lin.backward(&p, &x, &w, &mut g, Some(&mut dx), n);
    let cp = pick(np, max_coords, &mut rng);
    let cx = pick(n * d_in, max_coords, &mut rng);
    let rp = check_coords("linear.params", &g, &cp, tol, 0, &mut |i, d| {
        p[i] += d;
        lin.forward(&p, &x, &mut y, n);
        p[i] -= d;
        (dot2(&y, &w), 0)
    });
    let rx = check_coords("linear.input", &dx, &cx, tol, 0, &mut |i, d| {
        x[i] += d;
        lin.forward(&p, &x, &mut y, n);
        x[i] -= d;
        (dot2(&y, &w), 0)
    });
    vec![rp, rx]
}

/// Conv1D over a batch of `b` sequences of `t` steps: weight, bias and input.
#[allow(clippy::too_many_arguments)]
pub fn check_conv1d(
    seed: u64,
    b: usize,
    t: usize,
    c_in: usize,
    c_out: usize,
    k: usize,
    max_coords: usize,
    tol: Tolerance,
) -> Vec<CheckResult> {
    let mut rng = SplitMix(seed);
    let conv = Conv1d {
        c_in,
        c_out,
        k,
        w: 0,
        b: c_out * c_in * k,
    };
    let np = conv.b + c_out;
    let mut p = rng.vec(np, 1.0 / ((c_in * k) as f64).sqrt());
    let mut x = rng.vec(b * t * c_in, 1.0);
    let w = rng.vec(b * t * c_out, 1.0);
    let lp = conv.padded_rows(t) * c_in;
    let mut wt = vec![0.0; conv.weight_len()];
    let mut xpad = vec![0.0; b * lp];
    let mut y = vec![0.0; b * t * c_out];
    let fwd = |p: &[f64], x: &[f64], wt: &mut [f64], xpad: &mut [f64], y: &mut [f64]| {
        conv.pack_weight(p, wt);
        for e in 0..b {
            conv.forward(
                p,
                wt,
                &x[e * t * c_in..],
                &mut xpad[e * lp..(e + 1) * lp],
                &mut y[e * t * c_out..(e + 1) * t * c_out],
                t,
            );
        }
    };
    fwd(&p, &x, &mut wt, &mut xpad, &mut y);
    let mut g = vec![0.0; np];
    let mut dx = vec![0.0; b * t * c_in];
    let mut scratch = vec![0.0; conv.weight_len()];
    for e in 0..b {
        conv.backward(
            &wt,
            &xpad[e * lp..(e + 1) * lp],
            &w[e * t * c_out..(e + 1) * t * c_out],
            &mut g,
            &mut scratch,
            Some(&mut dx[e * t * c_in..(e + 1) * t * c_in]),
            t,
        );
    }
    let cp = pick(np, max_coords, &mut rng);
    let cx = pick(x.len(), max_coords, &mut rng);
    let rp = check_coords("conv1d.params", &g, &cp, tol, 0, &mut |i, d| {
        p[i] += d;
        fwd(&p, &x, &mut wt, &mut xpad, &mut y);
        p[i] -= d;
        (dot2(&y, &w), 0)
    });
    let rx = check_coords("conv1d.input", &dx, &cx, tol, 0, &mut |i, d| {
        x[i] += d;
        fwd(&p, &x, &mut wt, &mut xpad, &mut y);
        x[i] -= d;
        (dot2(&y, &w), 0)
    });
    vec![rp, rx]
}

/// BatchNorm1d over `n` rows of `c` channels, training (batch statistics) or
/// eval (running statistics) mode: gamma, beta and input.
pub fn check_batchnorm(
    seed: u64,
    n: usize,
    c: usize,
    train: bool,
    max_coords: usize,
    tol: Tolerance,
) -> Vec<CheckResult> {
    let mut rng = SplitMix(seed);
    let bn = BatchNorm1d {
        c,
        gamma: 0,
        beta: c,
        running_mean: 0,
        running_var: c,
    };
    let mut p: Vec<f64> = (0..2 * c)
        .map(|i| {
            if i < c {
                1.0 + 0.5 * rng.uniform()
            } else {
                0.5 * rng.uniform()
            }
        })
        .collect();
    let mut x: Vec<f64> = (0..n * c)
        .map(|i| 2.0 * rng.uniform() + (i % c) as f64)
        .collect();
    let w = rng.vec(n * c, 1.0);
    let state0: Vec<f64> = (0..2 * c)
        .map(|i| {
            if i < c {
                rng.uniform()
            } else {
                0.5 + rng.uniform().abs()
            }
        })
        .collect();
    let mut state = state0.clone();
    let mut facc = vec![0.0; 2 * c];
    let (mut y, mut mean, mut rstd) = (vec![0.0; n * c], vec![0.0; c], vec![0.0; c]);
    let mut fwd = |p: &[f64], x: &[f64], y: &mut [f64], mean: &mut [f64], rstd: &mut [f64]| {
        if train {
            state.copy_from_slice(&state0);
            bn.forward_train(p, &mut state, x, y, mean, rstd, &mut facc, n);
        } else {
            bn.forward_eval(p, &state0, x, y, mean, rstd, n);
        }
    };
    fwd(&p, &x, &mut y, &mut mean, &mut rstd);
    let mut g = vec![0.0; 2 * c];
    let mut dx = vec![0.0; n * c];
    let mut acc = vec![0.0; 2 * c];
    bn.backward(
        &p, &x, &mean, &rstd, &w, &mut g, &mut dx, &mut acc, n, train,
    );
    let cp = pick(2 * c, max_coords, &mut rng);
    let cx = pick(n * c, max_coords, &mut rng);
    let rp = check_coords("batchnorm.params", &g, &cp, tol, 0, &mut |i, d| {
        p[i] += d;
        fwd(&p, &x, &mut y, &mut mean, &mut rstd);
        p[i] -= d;
        (dot2(&y, &w), 0)
    });
    let rx = check_coords("batchnorm.input", &dx, &cx, tol, 0, &mut |i, d| {
        x[i] += d;
        fwd(&p, &x, &mut y, &mut mean, &mut rstd);
        x[i] -= d;
        (dot2(&y, &w), 0)
    });
    vec![rp, rx]
}

/// ReLU over `n` values (inputs drawn away from the kink).
pub fn check_relu(seed: u64, n: usize, tol: Tolerance) -> Vec<CheckResult> {
    let mut rng = SplitMix(seed);
    let mut x: Vec<f64> = (0..n)
        .map(|_| {
            let u = rng.uniform();
            u.signum() * (0.01 + u.abs())
        })
        .collect();
    let w = rng.vec(n, 1.0);
    let mut y = x.clone();
    super::relu::forward_inplace(&mut y);
    let mut dx = vec![0.0; n];
    super::relu::backward(&y, &w, &mut dx);
    let coords: Vec<usize> = (0..n).collect();
    vec![check_coords(
        "relu.input",
        &dx,
        &coords,
        tol,
        0,
        &mut |i, d| {
            x[i] += d;
            let mut y = x.clone();
            x[i] -= d;
            super::relu::forward_inplace(&mut y);
            (dot2(&y, &w), 0)
        },
    )]
}

macro_rules! recurrent_check {
    ($(#[$doc:meta])* $fname:ident, $ty:ty, $cache:ident, $tag:literal) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        pub fn $fname(
            seed: u64,
            b: usize,
            t: usize,
            c: usize,
            h: usize,
            bidirectional: bool,
            max_coords: usize,
            tol: Tolerance,
        ) -> Vec<CheckResult> {
            let mut rng = SplitMix(seed);
            let layer = <$ty>::new(c, h, bidirectional, 0);
            let np = layer.num_params();
            let mut p = rng.vec(np, layer.init_bound() * 2.0);
            let mut x = rng.vec(b * t * c, 1.0);
            let w = rng.vec(b * t * layer.out_dim(), 1.0);
            let mut cache = $cache::new(&layer, b, t);
            let mut y = vec![0.0; b * t * layer.out_dim()];
            layer.forward(&p, &x, &mut y, &mut cache, b, t);
            let mut g = vec![0.0; np];
            let mut dx = vec![0.0; x.len()];
            layer.backward(&p, &x, &w, &mut cache, &mut g, Some(&mut dx), b, t);
            let mut out = Vec::new();
            for (name, _shape, range) in layer.tensors() {
                let coords: Vec<usize> = pick(range.len(), max_coords, &mut rng)
                    .into_iter()
                    .map(|i| range.start + i)
                    .collect();
                out.push(check_coords(
                    &format!(concat!($tag, ".{}"), name),
                    &g,
                    &coords,
                    tol,
                    0,
                    &mut |i, d| {
                        p[i] += d;
                        layer.forward(&p, &x, &mut y, &mut cache, b, t);
                        p[i] -= d;
                        (dot2(&y, &w), 0)
                    },
                ));
            }
            let cx = pick(x.len(), max_coords, &mut rng);
            out.push(check_coords(
                concat!($tag, ".input"),
                &dx,
                &cx,
                tol,
                0,
                &mut |i, d| {
                    x[i] += d;
                    layer.forward(&p, &x, &mut y, &mut cache, b, t);
                    x[i] -= d;
                    (dot2(&y, &w), 0)
                },
            ));
            out
        }
    };
}

recurrent_check!(
    /// LSTM (one or two directions) over `b` sequences of `t` steps: every
    /// parameter tensor and the input.
    check_lstm, Lstm, LstmCache, "lstm"
);
recurrent_check!(
    /// GRU (one or two directions) over `b` sequences of `t` steps: every
    /// parameter tensor and the input.
    check_gru,
    crate::nn::gru::Gru,
    GruCache,
    "gru"
);
recurrent_check!(
    /// Elman RNN (tanh; one or two directions) over `b` sequences of `t`
    /// steps: every parameter tensor and the input.
    check_rnn,
    crate::nn::rnn::Rnn,
    RnnCache,
    "rnn"
);

/// MSE loss: gradient with respect to the prediction.
pub fn check_mse(seed: u64, n: usize, tol: Tolerance) -> Vec<CheckResult> {
    let mut rng = SplitMix(seed);
    let mut pred = rng.vec(n, 1.0);
    let target = rng.vec(n, 1.0);
    let mut d = vec![0.0; n];
    super::loss::mse_backward(&pred, &target, &mut d);
    let coords: Vec<usize> = (0..n).collect();
    vec![check_coords(
        "mse.pred",
        &d,
        &coords,
        tol,
        0,
        &mut |i, delta| {
            pred[i] += delta;
            let l = super::loss::mse_forward(&pred, &target);
            pred[i] -= delta;
            (l, 0)
        },
    )]
}

/// A model of `cfg` with random parameters and running statistics drawn from
/// `seed` (a spread wider than PyTorch's init, so every term matters).
pub(crate) fn random_model(
    cfg: ModelConfig,
    seed: u64,
) -> Result<Model<f64>, super::model::ConfigError> {
    let mut m = Model::<f64>::zeroed(cfg)?;
    let mut rng = SplitMix(seed);
    for info in m.tensors() {
        let vals = match info.store {
            Store::Param => &mut m.params[info.range.clone()],
            Store::State => &mut m.state[info.range.clone()],
        };
        let fan_in: usize = info.shape.iter().skip(1).product::<usize>().max(1);
        let bn = info.name.starts_with("bn");
        for v in vals.iter_mut() {
            let u = rng.uniform();
            *v = if info.name.ends_with("running_var") {
                0.5 + u.abs()
            } else if bn && info.name.ends_with(".weight") {
                1.0 + 0.5 * u
            } else if bn {
                0.5 * u
            } else {
                u * 1.5 / (fan_in as f64).sqrt()
            };
        }
    }
    Ok(m)
}

/// The whole model over a batch `(b, t)` in `mode`: every parameter tensor and
/// the input, at most `max_coords` coordinates each. The loss is
/// `sum(w * out)`; each evaluation restarts from the same running statistics.
pub fn check_model(
    seed: u64,
    cfg: ModelConfig,
    b: usize,
    t: usize,
    mode: Mode,
    max_coords: usize,
    tol: Tolerance,
) -> Result<Vec<CheckResult>, super::model::ConfigError> {
    let mut m = random_model(cfg, seed)?;
    let mut rng = SplitMix(splitmix64(seed ^ 0x5eed));
    let mut x = rng.vec(b * t * m.cfg.c_in, 1.0);
    let w = rng.vec(b * t * m.cfg.out, 1.0);
    // The head's side input (the kinematic head's encoder angles, +-0.3 rad);
    // drawn only when there is one, so the other models' draws are unchanged.
    let side = match m.side_channels() {
        0 => Vec::new(),
        c => rng.vec(b * t * c, 0.3),
    };
    let mut ws = m.workspace(b, t);
    let state0 = m.state.clone();
    let eval =
        |m: &mut Model<f64>, ws: &mut super::model::Workspace<f64>, x: &[f64]| -> (f64, u64) {
            m.state.copy_from_slice(&state0);
            let out = m.forward_with_side(ws, x, &side, mode);
            (dot2(out, &w), ws.relu_fingerprint())
        };
    let (_, mask) = eval(&mut m, &mut ws, &x);
    m.zero_grad();
    m.backward(&mut ws, &w);
    let grads = m.grads.clone();
    let dx = ws.dx().to_vec();
    let mut out = Vec::new();
    for info in m.tensors().into_iter().filter(|i| i.store == Store::Param) {
        let coords: Vec<usize> = pick(info.len(), max_coords, &mut rng)
            .into_iter()
            .map(|i| info.range.start + i)
            .collect();
        out.push(check_coords(
            &info.name,
            &grads,
            &coords,
            tol,
            mask,
            &mut |i, d| {
                m.params[i] += d;
                let r = eval(&mut m, &mut ws, &x);
                m.params[i] -= d;
                r
            },
        ));
    }
    let cx = pick(x.len(), max_coords, &mut rng);
    out.push(check_coords("input", &dx, &cx, tol, mask, &mut |i, d| {
        x[i] += d;
        let r = eval(&mut m, &mut ws, &x);
        x[i] -= d;
        r
    }));
    Ok(out)
}

/// The kinematic head alone over a batch `(b, t)`: the gradient at its input
/// (the last FC's output, z-scored) through the pooling, IK and FK, with the
/// paper robot. `scale` is the spread of the inputs in z units: 1 keeps the
/// start estimates in the workspace (within about 110 mm, 45 mm of the grid
/// centre), 8 puts most of them beyond reach, where the smooth extension of
/// IK and FK ([`crate::robot::kinematics::SMOOTH_FLOOR`]) is what is checked.
pub fn check_kinematic_head(
    seed: u64,
    b: usize,
    t: usize,
    scale: f64,
    max_coords: usize,
    tol: Tolerance,
) -> Vec<CheckResult> {
    use super::kinematic::{KinematicCache, KinematicHead, KinematicParams};
    let mut rng = SplitMix(seed);
    let head = KinematicHead {
        params: KinematicParams::default(),
    };
    // One start per sequence plus a per-step scatter around it, as a trained
    // network's per-step estimates are.
    let mut y = vec![0.0; b * t * 2];
    for e in 0..b {
        let c = [scale * rng.uniform(), scale * rng.uniform()];
        for s in 0..t {
            let i = 2 * (e * t + s);
            y[i] = c[0] + 0.1 * rng.uniform();
            y[i + 1] = c[1] + 0.1 * rng.uniform();
        }
    }
    let dq = rng.vec(b * t * 2, 0.3);
    let w = rng.vec(b * t * 2, 1.0);
    let mut out = vec![0.0; b * t * 2];
    let mut cache = KinematicCache::<f64>::new(b, t);
    head.forward(&y, &dq, &mut out, &mut cache, b, t);
    let mut dy = vec![0.0; b * t * 2];
    head.backward(&w, &cache, &mut dy, b, t);
    let coords = pick(y.len(), max_coords, &mut rng);
    vec![check_coords("input", &dy, &coords, tol, 0, &mut |i, d| {
        y[i] += d;
        head.forward(&y, &dq, &mut out, &mut cache, b, t);
        y[i] -= d;
        (dot2(&out, &w), 0)
    })]
}
