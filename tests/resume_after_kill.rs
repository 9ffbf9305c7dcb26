//! Training survives a crash: a run killed with SIGKILL in the middle
//! of an epoch and continued with `--resume` ends with exactly the weights of an
//! uninterrupted run with the same seed; a run whose loss turns NaN stops with a
//! clear message and keeps its last good checkpoint.
//!
//! (NaN/Inf in the input data is refused with the file and position by
//! `tests/bad_input.rs`: "data set: NaN sample", "csv: NaN cell".)

use fivebar::data::store::{Dataset, DatasetKind};
use fivebar::robot::experiment::simulate_positions;
use fivebar::robot::profile::Profile;
use fivebar::train::checkpoint::Checkpoint;
use safetensors::SafeTensors;
use std::path::Path;
use std::process::Stdio;

mod common;
use common::{fivebar, run_err, run_ok, stderr};
use std::time::{Duration, Instant};

/// Long enough epochs (30 steps) and enough of them that the kill lands while
/// most of the run is still ahead.
const CONFIG: &str = "seed = 7\nepochs = 16\nbatch_size = 2\n[data]\nseq_len = 128\n\
[model]\nconv_layers = 1\nfilters = 16\nkernel = 3\nhidden = 32\nfc = 16\n";

fn train_args<'a>(data: &'a str, out: &'a str, config: &'a str) -> Vec<&'a str> {
    vec!["train", "--data", data, "--out", out, "--config", config]
}

/// 60 sequences: 12 simulated trials, each repeated five times (the copies
/// only make epochs longer).
fn write_data(path: &Path) {
    let ds = simulate_positions(
        &Profile::paper(),
        &[
            (30.0, -300.0),
            (-10.0, -320.0),
            (150.0, -320.0),
            (-50.0, -260.0),
        ],
        DatasetKind::Train,
        3,
        21,
        None,
    )
    .unwrap();
    let mut trials = Vec::new();
    for _ in 0..5 {
        trials.extend(ds.trials.iter().cloned());
    }
    Dataset { trials, ..ds }.write(path).unwrap();
}

/// One tensor of a weight file: name, dtype, shape, bytes.
type Tensor = (String, String, Vec<usize>, Vec<u8>);

/// Every tensor's dtype, shape and bytes, and the metadata, of a weight file.
fn contents(path: &Path) -> (Vec<Tensor>, Vec<(String, String)>) {
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<_> = st
        .tensors()
        .into_iter()
        .map(|(name, v)| {
            (
                name,
                format!("{:?}", v.dtype()),
                v.shape().to_vec(),
                v.data().to_vec(),
            )
        })
        .collect();
    tensors.sort();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let mut meta: Vec<_> = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    meta.sort();
    (tensors, meta)
}

#[test]
fn sigkill_mid_epoch_then_resume_gives_the_same_bits() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    write_data(Path::new(&p("train.safetensors")));
    std::fs::write(p("train.toml"), CONFIG).unwrap();
    let (data, config) = (p("train.safetensors"), p("train.toml"));

    let (a, b) = (p("uninterrupted"), p("killed"));
    run_ok(&mut fivebar(train_args(&data, &a, &config)));

    // Start again, wait for the first checkpoint (end of epoch 1), kill at once:
    // epoch 2 has begun and is not finished.
    let mut child = fivebar(train_args(&data, &b, &config))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let ckpt = Path::new(&b).join("checkpoint.safetensors");
    let start = Instant::now();
    while !ckpt.exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "training ended before its first checkpoint"
        );
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "no checkpoint after 300 s"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    // A second writer of the folder is refused, naming the holder's pid.
    let err = run_err(&mut fivebar(train_args(&data, &b, &config)));
    assert!(
        err.contains(&format!("pid {}", child.id())) && err.contains("another process"),
        "{err}"
    );
    child.kill().unwrap(); // SIGKILL on unix
    let status = child.wait().unwrap();
    // The killed run leaves its lock file (with its pid) behind: a stale lock,
    // released by the system, which must not block the resume below.
    let lock = std::fs::read_to_string(Path::new(&b).join(".lock")).unwrap();
    assert_eq!(lock.trim(), child.id().to_string());
    assert!(!status.success(), "the run finished before it was killed");
    assert!(
        !Path::new(&b).join("model.safetensors").exists(),
        "the run finished before it was killed"
    );
    let c = Checkpoint::load(&ckpt).unwrap();
    assert!(
        c.next_epoch >= 1 && c.next_epoch < 16,
        "killed after epoch {}",
        c.next_epoch
    );

    let mut resume = train_args(&data, &b, &config);
    resume.push("--resume");
    run_ok(&mut fivebar(&resume));

    let (ta, ma) = contents(&Path::new(&a).join("model.safetensors"));
    let (tb, mb) = contents(&Path::new(&b).join("model.safetensors"));
    assert_eq!(ta.len(), tb.len());
    for (x, y) in ta.iter().zip(&tb) {
        assert_eq!(x.0, y.0);
        assert!(x == y, "tensor {} differs after resume", x.0);
    }
    assert_eq!(
        ma, mb,
        "metadata (loss history, normaliser, config) differs"
    );
    // Model files are written deterministically, so the whole files agree too.
    assert!(
        std::fs::read(Path::new(&a).join("model.safetensors")).unwrap()
            == std::fs::read(Path::new(&b).join("model.safetensors")).unwrap(),
        "the model files differ byte for byte"
    );
    let losses: Vec<f64> = serde_json::from_str(
        &ma.iter()
            .find(|(k, _)| k == "loss_history")
            .expect("loss_history")
            .1,
    )
    .unwrap();
    assert_eq!(losses.len(), 16);
    assert!(losses.iter().all(|l| l.is_finite()));

    // A finished run folder is refused without --resume or --overwrite; with
    // --overwrite the run starts over and, being seeded, gives the same file.
    let err = run_err(&mut fivebar(train_args(&data, &a, &config)));
    assert!(
        err.contains("holds a run") && err.contains("--overwrite"),
        "{err}"
    );
    let before = std::fs::read(Path::new(&a).join("model.safetensors")).unwrap();
    let mut over = train_args(&data, &a, &config);
    over.push("--overwrite");
    let err = stderr(&run_ok(&mut fivebar(&over)));
    assert!(
        err.contains("removed the run") && err.contains("epochs"),
        "{err}"
    );
    assert!(
        std::fs::read(Path::new(&a).join("model.safetensors")).unwrap() == before,
        "--overwrite did not retrain the same model"
    );
}

#[test]
fn a_nan_loss_stops_training_and_keeps_the_last_good_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let ds = simulate_positions(
        &Profile::paper(),
        &[(30.0, -300.0), (-10.0, -320.0)],
        DatasetKind::Train,
        2,
        3,
        None,
    )
    .unwrap();
    ds.write(Path::new(&p("train.safetensors"))).unwrap();
    // One step per epoch (batch = all 4 sequences); a learning rate of 1e30 moves
    // every weight by ~1e30 in that step, so the loss of epoch 2 overflows.
    std::fs::write(
        p("diverge.toml"),
        "epochs = 5\nbatch_size = 4\n[data]\nseq_len = 32\n[optim]\nlearning_rate = 1e30\n\
         [model]\nconv_layers = 1\nfilters = 4\nkernel = 3\nhidden = 4\nfc = 4\n",
    )
    .unwrap();
    let run = p("run");
    let stderr = run_err(&mut fivebar(train_args(
        &p("train.safetensors"),
        &run,
        &p("diverge.toml"),
    )));
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        stderr.contains("non-finite") && stderr.contains("epoch 2") && stderr.contains(&run),
        "{stderr}"
    );
    assert!(stderr.contains("checkpoint"), "{stderr}");
    let c = Checkpoint::load(&Path::new(&run).join("checkpoint.safetensors")).unwrap();
    assert_eq!(c.next_epoch, 1, "the checkpoint is not epoch 1's");
    assert!(c.trained.losses.iter().all(|l| l.is_finite()));
    assert!(
        !Path::new(&run).join("model.safetensors").exists(),
        "a diverged run wrote a final model"
    );
}
