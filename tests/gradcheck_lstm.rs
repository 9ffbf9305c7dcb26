//! The LSTM layer's gradients against finite differences in f64, over
//! every parameter of both directions and the input; plus tests that pin its
//! semantics (hand-computed values, the reverse direction walking backwards,
//! bit-identical results with 1 and 2 threads). The bodies are shared with the
//! GRU and the RNN (`tests/recurrent_common`).

#[macro_use]
mod recurrent_common;

use fivebar::nn::lstm::LstmCell;
use recurrent_common::*;

kind_tests!(lstm: LstmCell);

/// H = 1, T = 2, C = 1, B = 1, by hand. Expected values from this Python
/// (the recurrence written out; PyTorch's `nn.LSTM(1, 1, bidirectional=True,
/// batch_first=True)` with these weights gives the same):
/// ```python
/// sg = lambda z: 1 / (1 + math.exp(-z))
/// def run(wih, whh, bih, bhh, xs):
///     h = c = 0.0; out = []
///     for x in xs:
///         p = [wih[k] * x + whh[k] * h + bih[k] + bhh[k] for k in range(4)]
///         i, f, g, o = sg(p[0]), sg(p[1]), math.tanh(p[2]), sg(p[3])
///         c = f * c + i * g; h = o * math.tanh(c); out.append(h)
///     return out
/// run(*F, [1.0, -2.0])              # forward direction
/// run(*R, [-2.0, 1.0])[::-1]        # reverse direction: walks t = 1, then 0
/// ```
#[test]
fn tiny_case_matches_hand_computation() {
    let fwd = [
        [0.5, -0.3, 0.8, 0.1],
        [0.2, 0.4, -0.6, 0.7],
        [0.1, 0.2, -0.1, 0.05],
        [0.0, 0.1, 0.2, -0.05],
    ];
    let rev = [
        [-0.4, 0.6, 0.3, -0.2],
        [0.5, -0.1, 0.9, 0.3],
        [0.0, -0.2, 0.1, 0.3],
        [0.2, 0.0, -0.3, 0.1],
    ];
    // Layout per direction: weight_ih (4,1), weight_hh (4,1), bias_ih, bias_hh.
    let p: Vec<f64> = fwd.iter().chain(&rev).flatten().copied().collect();
    tiny_case::<LstmCell>(
        &p,
        [0.22684620602857572, 0.029641959940757318],
        [-0.18530372615565918, -0.3109007925987397],
    );
}
