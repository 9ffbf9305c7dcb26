//! Reference rows: estimators scored outside the learned models (the physics
//! baseline, the Cramér-Rao floor), the hooks that compute them and their
//! cache in `references/`.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use crate::data::store::Dataset;
use crate::eval::error::{mkdir, PipelineError};
use crate::eval::names::REFERENCES_DIR;
use crate::eval::report::{ReferenceResult, ReferenceRow};
use crate::robot::profile::Profile;
use crate::stats::Bootstrap;

/// What a reference hook is given.
pub struct ReferenceInput<'a> {
    /// The simulator profile of the run.
    pub profile: &'a Profile,
    /// The test draws, draw 0 first; their trials in grid order.
    pub test_draws: &'a [Dataset],
    /// Resampled length of a test sequence (the models' `seq_len`).
    pub seq_len: usize,
}

/// A function computing reference rows.
pub(crate) type ReferenceFn =
    fn(&ReferenceInput<'_>) -> Result<Vec<ReferenceRow>, Box<dyn std::error::Error + Send + Sync>>;

/// A named source of reference rows (the physics baseline, the Cramér-Rao
/// floor).
#[derive(Clone, Debug)]
pub struct ReferenceHook {
    /// Named in errors and in the wall-time table; its rows are cached in
    /// `references/` under this name, so two hooks that compute different
    /// rows need different names.
    pub name: &'static str,
    pub run: ReferenceFn,
}

/// What a reference row was computed from: it is reused only for the same.
/// The code of the hook is not in it: after changing an estimator, delete
/// `references/` (or its file) to recompute.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct ReferenceKey {
    hook: String,
    version: String,
    profile: crate::provenance::ProfileStamp,
    test_draw_seeds: Vec<u64>,
    test_positions: Vec<(f64, f64)>,
    seq_len: usize,
    bootstrap: Bootstrap,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct ReferenceCache {
    key: ReferenceKey,
    rows: Vec<ReferenceResult>,
}

/// The rows in `path` if it was written for `key`; none if it is missing,
/// unreadable or made from something else.
fn read_reference_cache(path: &Path, key: &ReferenceKey) -> Option<Vec<ReferenceResult>> {
    let bytes = std::fs::read(path).ok()?;
    let c: ReferenceCache = serde_json::from_slice(&bytes).ok()?;
    (c.key == *key).then_some(c.rows)
}

/// "physics baseline" -> "physics-baseline".
fn slug(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect()
}

/// Every hook's rows on `input`, each hook's from `out/references/` when it
/// was cached there for the same inputs, else computed and cached; the wall
/// time of each goes into `times` (0 when cached).
pub(crate) fn reference_rows(
    hooks: &[ReferenceHook],
    input: &ReferenceInput<'_>,
    test_positions: &[(f64, f64)],
    boot: &Bootstrap,
    out: &Path,
    times: &mut BTreeMap<String, f64>,
) -> Result<Vec<ReferenceResult>, PipelineError> {
    let mut references = Vec::new();
    let ref_dir = out.join(REFERENCES_DIR);
    mkdir(&ref_dir)?;
    for hook in hooks {
        let t0 = Instant::now();
        let key = ReferenceKey {
            hook: hook.name.to_string(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            profile: input.profile.stamp(),
            test_draw_seeds: input.test_draws.iter().map(|d| d.seed).collect(),
            test_positions: test_positions.to_vec(),
            seq_len: input.seq_len,
            bootstrap: *boot,
        };
        let path = ref_dir.join(format!("{}.json", slug(hook.name)));
        if let Some(cached) = read_reference_cache(&path, &key) {
            references.extend(cached);
            times.insert(format!("reference {}", hook.name), 0.0);
            continue;
        }
        let made = (hook.run)(input).map_err(|source| PipelineError::Reference {
            name: hook.name.to_string(),
            source,
        })?;
        let made: Vec<ReferenceResult> = made
            .into_iter()
            .map(|r| ReferenceResult::from_row(r, boot))
            .collect();
        let file = ReferenceCache {
            key,
            rows: made.clone(),
        };
        if let Ok(json) = serde_json::to_string_pretty(&file) {
            crate::fsio::write_atomic(&path, json.as_bytes())?;
        }
        references.extend(made);
        times.insert(
            format!("reference {}", hook.name),
            t0.elapsed().as_secs_f64(),
        );
    }
    Ok(references)
}
