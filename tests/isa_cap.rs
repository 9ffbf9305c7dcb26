//! The instruction-set paths of the kernels, end to end, with the kernels
//! capped to AVX2 and to portable code (`FIVEBAR_ISA`, `kernels/src/cpu.rs`)
//! beside everything this CPU has. On an AVX-512 machine the capped paths would
//! otherwise never run a whole model. The kernels' own tests show each path
//! gives the same bits as the others, one kernel at a time; a whole model does
//! not, by design: on AVX-512 the tall products (B T rows) also go to the own
//! kernel, elsewhere to faer, which sums in another order. What holds on every
//! path, and is tested here: the same seed gives the same bits with 1 and 2
//! threads (each recurrent kind, one training epoch), training gives the same
//! loss to float rounding, and the committed reference model predicts the same
//! figures to the digits `predict` prints.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

mod common;

const MODEL: &str = "fixtures/reference-full/model_12.safetensors";
/// Native first: the others are compared with it.
const CAPS: [&str; 3] = ["native", "avx2", "portable"];

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fivebar-isa-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `fivebar args` with the kernels capped to `cap` on `threads` threads.
fn fivebar_on(cap: &str, threads: &str, args: &[&str]) {
    common::run_ok(
        common::fivebar(args)
            .env("FIVEBAR_ISA", cap)
            .env("RAYON_NUM_THREADS", threads),
    );
}

fn fivebar(cap: &str, args: &[&str]) {
    fivebar_on(cap, "2", args)
}

/// The data set both tests use, simulated once per test binary (the tests
/// only read it).
fn data() -> &'static Path {
    static DATA: OnceLock<PathBuf> = OnceLock::new();
    DATA.get_or_init(|| {
        let d = scratch("data").join("data");
        fivebar(
            "native",
            &[
                "simulate",
                "--out",
                d.to_str().unwrap(),
                "--seed",
                "11",
                "--train-trials",
                "1",
            ],
        );
        d
    })
}

fn train(cap: &str, threads: &str, data: &Path, config: &Path, run: &Path) -> (Vec<u8>, f64) {
    let path = |p: &Path| p.to_str().unwrap().to_string();
    let (data, config, run_s) = (path(data), path(config), path(run));
    fivebar_on(
        cap,
        threads,
        &[
            "train", "--epochs", "1", "--data", &data, "--config", &config, "--out", &run_s,
        ],
    );
    let loss = std::fs::read_to_string(run.join("loss.csv")).unwrap();
    // Last line: epoch,loss,learning rate.
    let last = loss.lines().last().unwrap();
    let value: f64 = last.split(',').nth(1).unwrap().parse().unwrap();
    (std::fs::read(run.join("model.safetensors")).unwrap(), value)
}

#[test]
fn every_path_trains_to_the_same_bits_with_one_and_two_threads() {
    let dir = scratch("train");
    let data = data();
    for preset in ["cnn-bilstm", "cnn-bigru", "cnn-birnn"] {
        let config = dir.join(format!("{preset}.toml"));
        std::fs::write(&config, format!("[model]\npreset = \"{preset}\"\n")).unwrap();
        let mut native_loss = None;
        for cap in CAPS {
            let run = |threads: &str| {
                let out = dir.join(format!("{preset}-{cap}-{threads}"));
                train(cap, threads, data, &config, &out)
            };
            let (one, loss) = run("1");
            let (two, _) = run("2");
            assert!(
                one == two,
                "{preset}, FIVEBAR_ISA={cap}: 1 and 2 threads train different models"
            );
            assert!(
                loss.is_finite() && loss > 0.0,
                "{preset}, {cap}: loss {loss}"
            );
            let native = *native_loss.get_or_insert(loss);
            assert!(
                (loss - native).abs() <= 1e-3 * native,
                "{preset}: the first epoch's loss is {loss} with FIVEBAR_ISA={cap}, {native} natively"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_reference_model_predicts_the_same_figures_on_every_path() {
    let dir = scratch("predict");
    let data = data();
    let input = data.join("test.safetensors");
    let mut outs: Vec<(String, Vec<u8>)> = Vec::new();
    for cap in CAPS {
        let out = dir.join(format!("pred-{cap}.csv"));
        fivebar(
            cap,
            &[
                "predict",
                "--model",
                MODEL,
                "--input",
                input.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
        );
        outs.push((cap.to_string(), std::fs::read(&out).unwrap()));
    }
    assert!(outs[0].1.len() > 1000, "predict wrote almost nothing");
    for (cap, bytes) in &outs[1..] {
        assert!(
            *bytes == outs[0].1,
            "predictions with FIVEBAR_ISA={cap} differ from the native ones"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
