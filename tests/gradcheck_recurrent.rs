//! The GRU and Elman RNN layers' gradients against finite differences in f64,
//! over every parameter of both directions and the input (the project's checker,
//! `fivebar::nn::gradcheck`); plus tests that pin their semantics (hand-computed
//! values, the reverse direction walking backwards, backward adding, bit-identical
//! results with 1 and 2 threads). One generic body per property, run for both
//! layers.

#[macro_use]
mod recurrent_common;

use fivebar::nn::gru::GruCell;
use fivebar::nn::rnn::RnnCell;
use recurrent_common::*;

kind_tests!(gru: GruCell, rnn: RnnCell);

/// H = 1, T = 2, C = 1, B = 1, by hand. Expected values from this Python (the
/// recurrence written out; `nn.GRU(1, 1, bidirectional=True, batch_first=True)`
/// in float64 with these weights gives the same to 1e-16):
/// ```python
/// sg = lambda v: 1 / (1 + math.exp(-v))
/// def gru(wih, whh, bih, bhh, xs):
///     h = 0.0; out = []
///     for x in xs:
///         r = sg(wih[0] * x + bih[0] + whh[0] * h + bhh[0])
///         z = sg(wih[1] * x + bih[1] + whh[1] * h + bhh[1])
///         n = math.tanh(wih[2] * x + bih[2] + r * (whh[2] * h + bhh[2]))
///         h = (1 - z) * n + z * h; out.append(h)
///     return out
/// gru(*F, [1.0, -2.0])              # forward direction
/// gru(*R, [-2.0, 1.0])[::-1]        # reverse direction: walks t = 1, then 0
/// ```
#[test]
fn gru_tiny_case_matches_hand_computation() {
    let fwd = [
        [0.5, -0.3, 0.8],
        [0.2, 0.4, -0.6],
        [0.1, 0.2, -0.1],
        [0.0, 0.1, 0.2],
    ];
    let rev = [
        [-0.4, 0.6, 0.3],
        [0.5, -0.1, 0.9],
        [0.0, -0.2, 0.1],
        [0.2, 0.0, -0.3],
    ];
    // Per direction: weight_ih (3,1), weight_hh (3,1), bias_ih (3), bias_hh (3).
    let p: Vec<f64> = fwd.iter().chain(&rev).flatten().copied().collect();
    tiny_case::<GruCell>(
        &p,
        [0.340004629472965, 0.0059058022739606475],
        [-0.2594734912270746, -0.4945354691099731],
    );
}

/// As above for `nn.RNN(1, 1, bidirectional=True, batch_first=True)`:
/// ```python
/// def rnn(wih, whh, bih, bhh, xs):
///     h = 0.0; out = []
///     for x in xs:
///         h = math.tanh(wih * x + bih + whh * h + bhh); out.append(h)
///     return out
/// rnn(0.5, -0.3, 0.2, 0.1, [1.0, -2.0]); rnn(-0.4, 0.6, 0.0, 0.3, [-2.0, 1.0])[::-1]
/// ```
#[test]
fn rnn_tiny_case_matches_hand_computation() {
    tiny_case::<RnnCell>(
        &[0.5, -0.3, 0.2, 0.1, -0.4, 0.6, 0.0, 0.3],
        [0.6640367702678489, -0.7159134903872377],
        [0.36296746259562834, 0.8004990217606297],
    );
}
