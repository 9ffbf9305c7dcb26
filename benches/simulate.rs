//! Simulator throughput: 100 paper trials (0.5 s each, RK4 at 10 kHz x 4 substeps,
//! payload, sensors), parallel over trials as in `fivebar simulate`. The whole
//! paper data set is 7,726 trials, so its time is about 77 x this.

use criterion::{criterion_group, criterion_main, Criterion};
use fivebar::data::store::DatasetKind;
use fivebar::robot::experiment::{simulate_positions, Grid};
use fivebar::robot::profile::Profile;

fn bench(c: &mut Criterion) {
    let profile = Profile::paper();
    // 10 training positions spread over the grid x 10 trials.
    let positions: Vec<(f64, f64)> = Grid::Train
        .positions_mm()
        .into_iter()
        .step_by(15)
        .take(10)
        .collect();
    let mut g = c.benchmark_group("simulate");
    g.sample_size(10);
    g.bench_function("100 paper trials", |b| {
        b.iter(|| {
            simulate_positions(&profile, &positions, DatasetKind::Train, 10, 1, None)
                .map(|d| d.trials.len())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
