//! Seed derivation: one independent, reproducible seed per item (a trial, an
//! epoch's shuffle) from a base seed and the item's indices, so any item can be
//! regenerated alone and nothing depends on the order or thread it ran on.

/// The data seed `fivebar simulate` and `fivebar reproduce` use unless told
/// otherwise (the year of the paper).
pub const DEFAULT_DATA_SEED: u64 = 2026;

/// The seed rule of the simulated data sets: what data seed S makes.
///
/// - The training set has seed S itself (its trial (p, t) then uses
///   `derive(S, [p, t])`, see `robot::experiment`).
/// - Test draw k (k = 0, 1, ...) has seed `derive(S, [1 + k])`. Draw 0 is the
///   paper's one test set; draws 1.. are independent sets of the same test grid,
///   for error bars.
///
/// `fivebar simulate --seed S` and `fivebar reproduce --data-seed S` both build
/// their sets through this rule, so they write the same files bit for bit.
/// Draw 0 keeps the seed reproduce has always given its test set
/// (`derive(S, [1])`), so existing test sets stay valid.
pub fn train_set_seed(data_seed: u64) -> u64 {
    data_seed
}

/// The seed of test draw `draw` of data seed `data_seed` (see [`train_set_seed`]).
pub fn test_draw_seed(data_seed: u64, draw: usize) -> u64 {
    derive(data_seed, &[1 + draw as u64])
}

/// Stream tag of the extra training seeds (spells "seeds").
const TRAINING_SEEDS_STREAM: u64 = 0x73_6565_6473;

/// Training seed `index` of a model configuration whose config seed is `base`:
/// index 0 is `base` itself (a one-seed run and the first seed of a three-seed
/// run are the same model), index j >= 1 is `derive(base, [stream, j])`.
pub fn training_seed(base: u64, index: usize) -> u64 {
    if index == 0 {
        base
    } else {
        derive(base, &[TRAINING_SEEDS_STREAM, index as u64])
    }
}

/// One round of splitmix64 (Steele, Lea, Flood 2014): a bijective mixer.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of the item at `indices` under `base`.
pub fn derive(base: u64, indices: &[u64]) -> u64 {
    indices
        .iter()
        .fold(splitmix64(base), |acc, &i| splitmix64(acc ^ splitmix64(i)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_seeds_differ_by_index_and_order() {
        let a = derive(7, &[1, 2]);
        assert_eq!(a, derive(7, &[1, 2]));
        assert_ne!(a, derive(7, &[2, 1]));
        assert_ne!(a, derive(8, &[1, 2]));
        assert_ne!(derive(7, &[0]), derive(7, &[0, 0]));
    }

    #[test]
    fn seed_rule_keeps_draw_zero_and_separates_everything() {
        // Draw 0 is the seed reproduce gave its one test set before test draws existed.
        assert_eq!(test_draw_seed(2026, 0), derive(2026, &[1]));
        assert_eq!(train_set_seed(2026), 2026);
        let mut all: Vec<u64> = (0..5).map(|k| test_draw_seed(2026, k)).collect();
        all.push(train_set_seed(2026));
        all.extend((0..3).map(|j| training_seed(2026, j)));
        assert_eq!(training_seed(2026, 0), 2026);
        // The training set and training seed 0 are both 2026 (different generators
        // use them); everything else differs.
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), 5 + 1 + 2);
    }
}
