//! Where data and models come from: the simulator profile that made a data set,
//! recorded in data-set files, model files and reports, so that a model meeting
//! data of another profile can say so.
//!
//! A [`ProfileStamp`] is a profile's name, its revision and a hash of its values
//! (every number and switch of the profile, but not the name and revision), so
//! an edited copy that kept its name is told apart from the original, and a
//! renamed copy with the same values is recognised as the same physics.

use serde::{Deserialize, Serialize};
use std::fmt;

/// The name, revision and value hash of the simulator profile some data were made
/// with.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProfileStamp {
    /// The profile's `name` (e.g. "paper").
    pub name: String,
    /// The profile's `revision` (for the paper profile: `src/doc/SIMULATOR.md` section
    /// "Revisions").
    pub revision: u32,
    /// FNV-1a 64 of the profile's values, 16 hex digits (see
    /// `robot::profile::Profile::stamp`).
    pub hash: String,
}

impl fmt::Display for ProfileStamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} r{} #{}", self.name, self.revision, self.hash)
    }
}

/// FNV-1a, 64 bit (Fowler, Noll, Vo): a small, stable, dependency-free hash for
/// telling profiles apart (not a cryptographic digest).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The warning to print when a model trained on data of profile `model` meets
/// data of profile `data`, or `None` when they agree or either is unknown
/// (data imported from logs carry no profile). `model_name` and `data_name`
/// name the two inputs (files).
pub fn mismatch_warning(
    model: Option<&ProfileStamp>,
    data: Option<&ProfileStamp>,
    model_name: &str,
    data_name: &str,
) -> Option<String> {
    let (m, d) = (model?, data?);
    if m.hash == d.hash {
        return None;
    }
    let what = if m.name == d.name && m.revision == d.revision {
        "the same name and revision but other values"
    } else {
        "another profile"
    };
    Some(format!(
        "warning: {model_name} was trained on data of simulator profile {m}; \
         {data_name} comes from {what}, {d}: its results say how far the model carries, \
         not what it does on its own profile"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stamp(name: &str, revision: u32, hash: &str) -> ProfileStamp {
        ProfileStamp {
            name: name.into(),
            revision,
            hash: hash.into(),
        }
    }

    #[test]
    fn fnv1a64_matches_the_reference_vectors() {
        // From the FNV reference test suite (IETF draft-eastlake-fnv).
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn warns_only_when_both_are_known_and_differ() {
        let a = stamp("paper", 2, "00000000000000aa");
        let b = stamp("friction-dominated", 1, "00000000000000bb");
        assert_eq!(mismatch_warning(Some(&a), Some(&a), "m", "d"), None);
        assert_eq!(mismatch_warning(Some(&a), None, "m", "d"), None);
        assert_eq!(mismatch_warning(None, Some(&b), "m", "d"), None);
        let w = mismatch_warning(Some(&a), Some(&b), "m.safetensors", "test.safetensors").unwrap();
        assert!(w.contains("paper r2 #00000000000000aa"), "{w}");
        assert!(w.contains("friction-dominated r1 #00000000000000bb"), "{w}");
        assert!(
            w.contains("m.safetensors") && w.contains("test.safetensors"),
            "{w}"
        );
        let edited = stamp("paper", 2, "00000000000000cc");
        let w = mismatch_warning(Some(&a), Some(&edited), "m", "d").unwrap();
        assert!(w.contains("same name and revision but other values"), "{w}");
    }
}
