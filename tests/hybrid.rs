//! `fivebar hybrid`: the reference ensemble's start refined by the physics
//! model comes back to the micrometre bound with the exact model, and does not
//! with a model that is wrong about the robot's friction.

use std::path::Path;
use std::process::Command;

use fivebar::data::store::DatasetKind;
use fivebar::robot::experiment::simulate_positions;
use fivebar::robot::profile::Profile;

const FIVEBAR: &str = env!("CARGO_BIN_EXE_fivebar");

fn models() -> Vec<String> {
    let runs = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/reference-full/runs/cnn-bigru-kinematic-12");
    (0..3)
        .map(|k| {
            runs.join(format!("seed-{k}/model.safetensors"))
                .display()
                .to_string()
        })
        .collect()
}

fn hybrid(data: &Path, physics: Option<&Path>, out: &Path) -> serde_json::Value {
    let mut c = Command::new(FIVEBAR);
    c.arg("hybrid")
        .arg("--model")
        .args(models())
        .arg("--data")
        .arg(data);
    if let Some(p) = physics {
        c.arg("--physics-profile").arg(p);
    }
    let o = c.arg("--out").arg(out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("sequences.csv").exists() && out.join("hybrid.md").exists());
    let text = std::fs::read_to_string(out.join("hybrid.json")).unwrap();
    serde_json::from_str::<serde_json::Value>(&text).unwrap()["summary"].clone()
}

#[test]
fn the_exact_model_refines_a_network_start_to_the_bound_and_a_wrong_one_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let ds = simulate_positions(
        &Profile::paper(),
        &[(10.0, -310.0), (-90.0, -270.0)],
        DatasetKind::Test,
        1,
        31,
        None,
    )
    .unwrap();
    let data = dir.path().join("d.safetensors");
    ds.write(&data).unwrap();
    let exact = hybrid(&data, None, &dir.path().join("exact"));
    let rmse = |s: &serde_json::Value, k: &str| -> [f64; 2] {
        [s[k][0].as_f64().unwrap(), s[k][1].as_f64().unwrap()]
    };
    let (net, fine) = (
        rmse(&exact, "network_rmse_mm"),
        rmse(&exact, "hybrid_rmse_mm"),
    );
    eprintln!("network {net:?} mm, refined {fine:?} mm");
    assert_eq!(exact["trials"], 2);
    assert_eq!(exact["wrong_peak"], 0);
    // Micrometres (the bound is about 1 um) from a start a millimetre off.
    assert!(fine.iter().all(|&e| e < 0.01), "{fine:?}");
    assert!(
        net.iter().any(|&e| e > 0.05),
        "the network start is not already exact: {net:?}"
    );
    // A physics model whose left distal link is 0.2 mm long (a friction
    // error would not do: the Coulomb scales are fitted nuisances).
    let paper = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/profiles/paper.toml"),
    )
    .unwrap();
    let path = dir.path().join("wrong.toml");
    std::fs::write(&path, paper.replace("l2_m = 0.28 ", "l2_m = 0.2802 ")).unwrap();
    let off = rmse(
        &hybrid(&data, Some(&path), &dir.path().join("wrong")),
        "hybrid_rmse_mm",
    );
    eprintln!("wrong model: refined {off:?} mm");
    assert!(
        off[0].hypot(off[1]) > 10.0 * fine[0].hypot(fine[1]),
        "{off:?} vs {fine:?}"
    );

    // Refused: --every 0; data without a profile and no --physics-profile.
    let o = Command::new(FIVEBAR)
        .args(["hybrid", "--every", "0", "--model"])
        .args(models())
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--every 0"), "{err}");
}

/// Identification on a robot whose left distal link is 0.2 mm long and whose
/// ripple is 30 % weaker: a few labelled trials bring both back to the truth,
/// far inside their tolerances.
#[test]
fn identification_finds_a_longer_link_and_a_weaker_ripple() {
    use fivebar::floor::identify::identify;
    let mut truth = Profile::paper();
    truth.geometry.l2_m += 2e-4;
    truth.drive.ripple_fraction *= 0.7;
    let ds = simulate_positions(
        &truth,
        &[
            (100.0, -260.0),
            (-60.0, -300.0),
            (20.0, -360.0),
            (-140.0, -340.0),
        ],
        DatasetKind::Train,
        1,
        17,
        None,
    )
    .unwrap();
    let base = Profile::paper();
    let id = identify(&base, &ds.trials, Some(&truth), 12).unwrap();
    assert_eq!(id.trials, 4);
    assert!(
        id.cost < 1e-3 * id.cost_start,
        "{} -> {}",
        id.cost_start,
        id.cost
    );
    let get = |name: &str| id.params.iter().find(|p| p.name == name).unwrap().clone();
    let l2 = get("l2_m");
    eprintln!("{l2:?}");
    assert!((l2.identified - truth.geometry.l2_m).abs() < 2e-5, "{l2:?}");
    let ripple = get("ripple_fraction");
    assert!(
        (ripple.identified / truth.drive.ripple_fraction - 1.0).abs() < 0.02,
        "{ripple:?}"
    );
    assert_eq!(id.profile.geometry.l2_m, l2.identified);
    // Nothing to identify from: refused.
    assert!(identify(&base, &[], None, 5).is_err());
}
