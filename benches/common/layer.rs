//! The recurrent layers' benches at the paper's sizes (B=6, T=256, C=36, H=64,
//! bidirectional, f32), shared by `benches/lstm.rs` and `benches/recurrent.rs`:
//! deterministic inputs, one layer kind's forward, backward and both together,
//! and a cell's loop over the B rows of one time step.

use criterion::black_box;
use criterion::measurement::{Measurement, WallTime};
use criterion::Criterion;
use fivebar::nn::recurrent::{Cell, RecurrentCache, RecurrentLayer};

pub const B: usize = 6;
pub const T: usize = 256;
pub const C: usize = 36;
pub const H: usize = 64;

/// Deterministic values in [-scale, scale) without pulling a generator in.
pub fn fill(n: usize, seed: u64, scale: f32) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = fivebar::seed::splitmix64(s);
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

/// Benches `cell(r)` run for each of the batch's B rows: one time step of a
/// cell (sub-microsecond, below the resolution of the CPU-time counter, so wall
/// clock only).
pub fn bench_rows(cr: &mut Criterion<WallTime>, id: &str, mut cell: impl FnMut(usize)) {
    cr.bench_function(id, |bn| bn.iter(|| (0..B).for_each(&mut cell)));
}

/// Benches `forward`, `backward` and `fwd_bwd` (gradients zeroed, forward,
/// backward: the layer's share of a training step) of one layer kind.
pub fn bench_layer<K: Cell, M: Measurement + 'static>(cr: &mut Criterion<M>, tag: &str) {
    let layer = RecurrentLayer::<K>::new(C, H, true, 0);
    let p = fill(layer.num_params(), 1, layer.init_bound() as f32);
    let x = fill(B * T * C, 2, 1.0);
    let dy = fill(B * T * 2 * H, 3, 1.0);
    let mut cache = RecurrentCache::<K, f32>::new(&layer, B, T);
    let mut y = vec![0.0f32; B * T * 2 * H];
    let mut g = vec![0.0f32; p.len()];
    let mut dx = vec![0.0f32; x.len()];
    let id = |what: &str| format!("{tag}/{}_{what}_b6_t256_c36_h64_bi", K::NAME);
    cr.bench_function(&id("forward"), |bn| {
        bn.iter(|| layer.forward(&p, black_box(&x), &mut y, &mut cache, B, T))
    });
    layer.forward(&p, &x, &mut y, &mut cache, B, T);
    cr.bench_function(&id("backward"), |bn| {
        bn.iter(|| {
            layer.backward(
                &p,
                &x,
                black_box(&dy),
                &mut cache,
                &mut g,
                Some(&mut dx),
                B,
                T,
            )
        })
    });
    cr.bench_function(&id("fwd_bwd"), |bn| {
        bn.iter(|| {
            g.fill(0.0);
            dx.fill(0.0);
            layer.forward(&p, black_box(&x), &mut y, &mut cache, B, T);
            layer.backward(&p, &x, &dy, &mut cache, &mut g, Some(&mut dx), B, T);
            black_box(g[0])
        })
    });
}
