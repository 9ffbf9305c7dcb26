//! The data of a run: the training set and the test draws, simulated into
//! `data/` or reused from there.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use crate::data::store::{Dataset, DatasetKind, DatasetReader};
use crate::eval::error::{mkdir, PipelineError};
use crate::eval::names::test_draw_file;
use crate::eval::protocol::Protocol;
use crate::robot::experiment::simulate_positions;
use crate::robot::profile::Profile;

/// Opens `path` if it holds `trials` trials per position of `positions` made
/// with `profile` and `seed`, else simulates them, writes them there (atomic)
/// and opens the file written; returns the reader and the simulation time, s
/// (0 when reused).
#[allow(clippy::too_many_arguments)]
pub fn simulated_set(
    path: &Path,
    profile: &Profile,
    progress: bool,
    positions: &[(f64, f64)],
    kind: DatasetKind,
    trials: usize,
    seed: u64,
    what: &str,
) -> Result<(DatasetReader, f64), PipelineError> {
    let open = |context: &str| {
        DatasetReader::open(path).map_err(|source| PipelineError::Data {
            context: format!("{context} {}", path.display()),
            source,
        })
    };
    if path.exists() {
        let ds = open("reading")?;
        let same_grid = ds.len() == positions.len() * trials
            && ds.seed() == seed
            && ds.kind() == kind
            && ds.metas().iter().all(|m| {
                m.trial_index < trials
                    && positions.get(m.position_index).is_some_and(|&(x, y)| {
                        (x - m.grid_x_mm).abs() < 1e-9 && (y - m.grid_y_mm).abs() < 1e-9
                    })
            });
        if same_grid && ds.profile() == Some(profile.to_toml().as_str()) {
            return Ok((ds, 0.0));
        }
    }
    let t0 = Instant::now();
    let bar = if progress {
        indicatif::ProgressBar::new((positions.len() * trials) as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "simulating {prefix} set [{bar:30}] {pos}/{len} trials, ETA {eta}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(what.to_string());
    let cb = |done: usize, _total: usize| bar.set_position(done as u64);
    let ds = simulate_positions(profile, positions, kind, trials, seed, Some(&cb)).map_err(
        |source| PipelineError::Sim {
            what: what.to_string(),
            source,
        },
    )?;
    bar.finish_and_clear();
    ds.write(path).map_err(|source| PipelineError::Data {
        context: format!("writing {}", path.display()),
        source,
    })?;
    drop(ds);
    let seconds = t0.elapsed().as_secs_f64();
    Ok((open("reading back")?, seconds))
}

/// The training set and every test draw of `p` in `out/data/` (simulated or
/// reused), with the simulation times. Of the training set only the header is
/// kept (its trials are read again when needed), so it is not held in memory
/// while training.
pub(crate) fn prepare_data(
    p: &Protocol,
    out: &Path,
    times: &mut BTreeMap<String, f64>,
) -> Result<(DatasetReader, Vec<Dataset>), PipelineError> {
    let data = out.join("data");
    mkdir(&data)?;
    let (train, t) = simulated_set(
        &data.join("train.safetensors"),
        &p.profile,
        p.progress,
        &p.train_positions,
        DatasetKind::Train,
        p.trials_per_position,
        crate::seed::train_set_seed(p.data_seed),
        "train",
    )?;
    times.insert("simulate train".to_string(), t);
    let mut draws = Vec::with_capacity(p.test_draws);
    for k in 0..p.test_draws {
        let path = data.join(test_draw_file(k));
        let (file, t) = simulated_set(
            &path,
            &p.profile,
            p.progress,
            &p.test_positions,
            DatasetKind::Test,
            1,
            crate::seed::test_draw_seed(p.data_seed, k),
            &format!("test draw {k}"),
        )?;
        times.insert(format!("simulate test {k}"), t);
        // A test draw (126 trials) is read whole; the training set is streamed.
        draws.push(file.read_all().map_err(|source| PipelineError::Data {
            context: format!("reading {}", path.display()),
            source,
        })?);
    }
    Ok((train, draws))
}
