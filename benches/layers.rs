//! Each layer on its own, forward and backward, at the paper's shapes (B=6,
//! T=256, f32): Conv1D 12->36 and 36->36 (K=5, per batch element as in the
//! model, sequential here), BatchNorm1d in training mode over 36 channels,
//! Linear 128->64 and 64->2, MSE. The BiLSTM is in `benches/lstm.rs`.
//! Run: `cargo bench --bench layers`.

#[path = "common/step.rs"]
mod step;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fivebar::nn::batchnorm::BatchNorm1d;
use fivebar::nn::conv1d::Conv1d;
use fivebar::nn::linear::Linear;
use fivebar::nn::{mse_backward, mse_forward};
use step::fill;

const B: usize = 6;
const T: usize = 256;
const K: usize = 5;
const F: usize = 36;

fn conv(cr: &mut Criterion, c_in: usize) {
    let conv = Conv1d {
        c_in,
        c_out: F,
        k: K,
        w: 0,
        b: F * c_in * K,
    };
    let p = fill(conv.b + F, 1);
    let mut wt = vec![0.0f32; conv.weight_len()];
    conv.pack_weight(&p, &mut wt);
    let x = fill(B * T * c_in, 2);
    let dy = fill(B * T * F, 3);
    let lp = conv.padded_rows(T) * c_in;
    let mut xpad = vec![0.0f32; B * lp];
    let mut y = vec![0.0f32; B * T * F];
    let mut g = vec![0.0f32; p.len()];
    let mut dwt = vec![0.0f32; conv.weight_len()];
    let mut dx = vec![0.0f32; B * T * c_in];
    let forward = |xpad: &mut [f32], y: &mut [f32]| {
        for e in 0..B {
            conv.forward(
                &p,
                &wt,
                &x[e * T * c_in..(e + 1) * T * c_in],
                &mut xpad[e * lp..(e + 1) * lp],
                &mut y[e * T * F..(e + 1) * T * F],
                T,
            );
        }
    };
    cr.bench_function(&format!("conv1d_{c_in}to{F}_k{K}_b6_t256/forward"), |bn| {
        bn.iter(|| forward(&mut xpad, &mut y))
    });
    forward(&mut xpad, &mut y);
    cr.bench_function(&format!("conv1d_{c_in}to{F}_k{K}_b6_t256/backward"), |bn| {
        bn.iter(|| {
            for e in 0..B {
                conv.backward(
                    &wt,
                    &xpad[e * lp..(e + 1) * lp],
                    black_box(&dy[e * T * F..(e + 1) * T * F]),
                    &mut g,
                    &mut dwt,
                    Some(&mut dx[e * T * c_in..(e + 1) * T * c_in]),
                    T,
                );
            }
        })
    });
}

fn convs(cr: &mut Criterion) {
    conv(cr, 12);
    conv(cr, F);
}

fn batchnorm(cr: &mut Criterion) {
    let bn = BatchNorm1d {
        c: F,
        gamma: 0,
        beta: F,
        running_mean: 0,
        running_var: F,
    };
    let n = B * T;
    let p = fill(2 * F, 1);
    let mut state = vec![0.0f32; 2 * F];
    state[F..].fill(1.0);
    let x = fill(n * F, 2);
    let dy = fill(n * F, 3);
    let mut y = vec![0.0f32; n * F];
    let (mut mean, mut rstd) = (vec![0.0f32; F], vec![0.0f32; F]);
    let mut acc = vec![0.0f64; 2 * F];
    let mut g = vec![0.0f32; 2 * F];
    let mut dx = vec![0.0f32; n * F];
    cr.bench_function("batchnorm1d_c36_b6_t256_train/forward", |b| {
        b.iter(|| {
            bn.forward_train(
                &p,
                &mut state,
                black_box(&x),
                &mut y,
                &mut mean,
                &mut rstd,
                &mut acc,
                n,
            )
        })
    });
    cr.bench_function("batchnorm1d_c36_b6_t256_train/backward", |b| {
        b.iter(|| {
            bn.backward(
                &p,
                &x,
                &mean,
                &rstd,
                black_box(&dy),
                &mut g,
                &mut dx,
                &mut acc,
                n,
                true,
            )
        })
    });
}

fn linear(cr: &mut Criterion, d_in: usize, d_out: usize) {
    let l = Linear {
        d_in,
        d_out,
        w: 0,
        b: d_in * d_out,
    };
    let n = B * T;
    let p = fill(l.b + d_out, 1);
    let x = fill(n * d_in, 2);
    let dy = fill(n * d_out, 3);
    let mut y = vec![0.0f32; n * d_out];
    let mut g = vec![0.0f32; p.len()];
    let mut dx = vec![0.0f32; n * d_in];
    cr.bench_function(&format!("linear_{d_in}to{d_out}_n1536/forward"), |b| {
        b.iter(|| l.forward(&p, black_box(&x), &mut y, n))
    });
    cr.bench_function(&format!("linear_{d_in}to{d_out}_n1536/backward"), |b| {
        b.iter(|| l.backward(&p, &x, black_box(&dy), &mut g, Some(&mut dx), n))
    });
}

fn linears(cr: &mut Criterion) {
    linear(cr, 128, 64);
    linear(cr, 64, 2);
}

fn mse(cr: &mut Criterion) {
    let n = B * T * 2;
    let (pred, target) = (fill(n, 1), fill(n, 2));
    let mut d = vec![0.0f32; n];
    cr.bench_function("mse_b6_t256_out2/forward", |b| {
        b.iter(|| mse_forward(black_box(&pred), &target))
    });
    cr.bench_function("mse_b6_t256_out2/backward", |b| {
        b.iter(|| mse_backward(black_box(&pred), &target, &mut d))
    });
}

criterion_group!(benches, convs, batchnorm, linears, mse);
criterion_main!(benches);
