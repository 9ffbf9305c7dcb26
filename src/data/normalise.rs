//! Per-channel z-score of inputs and outputs, fitted on the training set only.
//!
//! z = (v - mean_c) / std_c with the mean and the population standard deviation
//! (divide by n) of channel c over every time step of every training sequence.
//! The same numbers are applied to validation, test and deployment data, and
//! they travel with the model (JSON in the weight file's metadata), so a
//! prediction never depends on the data it is asked about.

use serde::{Deserialize, Serialize};

/// A channel whose training-set standard deviation is below this is treated as
/// constant and only centred (std set to 1), instead of dividing by ~0.
pub(crate) const MIN_STD: f64 = 1e-12;

/// Why a normaliser could not be fitted or applied.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NormaliseError {
    #[error("cannot fit a normaliser on no samples")]
    Empty,
    #[error("{what}: buffer of {len} values is not a whole number of rows of {channels} channels")]
    Shape {
        what: &'static str,
        len: usize,
        channels: usize,
    },
    #[error("{what} channel {channel} has non-finite statistics")]
    NotFinite { what: &'static str, channel: usize },
    #[error("{what}: normaliser has {expected} channels, data has {got}")]
    Channels {
        what: &'static str,
        expected: usize,
        got: usize,
    },
}

/// The mean and standard deviation of each channel of a `(rows, C)` buffer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChannelStats {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl ChannelStats {
    /// Two-pass mean and population std per channel (the second pass over the
    /// centred values avoids the cancellation of sum(x^2) - n mean^2).
    pub fn fit(data: &[f64], channels: usize, what: &'static str) -> Result<Self, NormaliseError> {
        if channels == 0 || !data.len().is_multiple_of(channels) {
            return Err(NormaliseError::Shape {
                what,
                len: data.len(),
                channels,
            });
        }
        let mut fit = StatsFit::new(channels);
        fit.add_to_mean(data);
        fit.end_mean();
        fit.add_to_var(data);
        fit.finish(what)
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.mean.len()
    }

    /// The channel count, when a buffer of `len` values is whole rows of it.
    fn check_rows(&self, len: usize, what: &'static str) -> Result<usize, NormaliseError> {
        let c = self.channels();
        if c == 0 || !len.is_multiple_of(c) {
            return Err(NormaliseError::Shape {
                what,
                len,
                channels: c,
            });
        }
        Ok(c)
    }

    /// z = (v - mean) / std, channel by channel, into `f32` (the training type).
    pub fn apply(&self, data: &[f64], what: &'static str) -> Result<Vec<f32>, NormaliseError> {
        self.check_rows(data.len(), what)?;
        let mut out = Vec::with_capacity(data.len());
        self.apply_to(data, &mut out);
        Ok(out)
    }

    /// [`ChannelStats::apply`] appending to `out`, for a buffer of whole rows
    /// (the caller checks the shape): the same arithmetic, so a set normalised
    /// block by block has the same bits as one normalised at once.
    pub(crate) fn apply_to(&self, data: &[f64], out: &mut Vec<f32>) {
        let c = self.channels();
        if c == 0 {
            return;
        }
        out.extend(data.chunks_exact(c).flat_map(|row| {
            row.iter()
                .enumerate()
                .map(|(i, v)| ((v - self.mean[i]) / self.std[i]) as f32)
        }));
    }

    /// v = z std + mean: back to physical units.
    pub(crate) fn invert(&self, z: &[f32], what: &'static str) -> Result<Vec<f64>, NormaliseError> {
        let c = self.check_rows(z.len(), what)?;
        Ok(z.chunks_exact(c)
            .flat_map(|row| {
                row.iter()
                    .enumerate()
                    .map(|(i, &v)| v as f64 * self.std[i] + self.mean[i])
            })
            .collect())
    }
}

/// [`ChannelStats::fit`] fed a block of rows at a time, for data too large to
/// hold at once: pass 1 gives every row to [`StatsFit::add_to_mean`], then
/// [`StatsFit::end_mean`]; pass 2 gives the same rows in the same order to
/// [`StatsFit::add_to_var`]; [`StatsFit::finish`] checks and returns the
/// statistics. The additions are those of `fit` in the same order, so the
/// result has the same bits however the rows are split into blocks.
#[derive(Clone, Debug)]
pub(crate) struct StatsFit {
    rows: usize,
    /// Per channel: the running sum in pass 1, the mean after `end_mean`.
    mean: Vec<f64>,
    /// Per channel: the running sum of squared deviations (pass 2).
    var: Vec<f64>,
}

impl StatsFit {
    /// An empty fit of `channels` channels.
    pub fn new(channels: usize) -> StatsFit {
        StatsFit {
            rows: 0,
            mean: vec![0.0; channels],
            var: vec![0.0; channels],
        }
    }

    /// Pass 1: adds whole rows (`data.len()` a multiple of the channels) to the sums.
    pub(crate) fn add_to_mean(&mut self, data: &[f64]) {
        let c = self.mean.len().max(1);
        for row in data.chunks_exact(c) {
            for (m, v) in self.mean.iter_mut().zip(row) {
                *m += v;
            }
            self.rows += 1;
        }
    }

    /// Ends pass 1: the sums become means.
    pub(crate) fn end_mean(&mut self) {
        let rows = self.rows as f64;
        self.mean.iter_mut().for_each(|m| *m /= rows);
    }

    /// Pass 2: adds the squared deviations of the same rows, in the same order.
    pub(crate) fn add_to_var(&mut self, data: &[f64]) {
        let c = self.mean.len().max(1);
        for row in data.chunks_exact(c) {
            for ((s, v), m) in self.var.iter_mut().zip(row).zip(&self.mean) {
                *s += (v - m) * (v - m);
            }
        }
    }

    /// The mean and population standard deviation per channel (std 1 for a
    /// channel below [`MIN_STD`]); errors for no rows or non-finite statistics.
    pub fn finish(self, what: &'static str) -> Result<ChannelStats, NormaliseError> {
        if self.rows == 0 {
            return Err(NormaliseError::Empty);
        }
        let rows = self.rows as f64;
        let std: Vec<f64> = self
            .var
            .iter()
            .map(|s| {
                let sd = (s / rows).sqrt();
                if sd < MIN_STD {
                    1.0
                } else {
                    sd
                }
            })
            .collect();
        let mean = self.mean;
        for channel in 0..mean.len() {
            if !mean[channel].is_finite() || !std[channel].is_finite() {
                return Err(NormaliseError::NotFinite { what, channel });
            }
        }
        Ok(ChannelStats { mean, std })
    }
}

/// The normaliser stored with a model: input and output statistics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    /// Per input channel (in model-input order).
    pub inputs: ChannelStats,
    /// Per output channel: X, Y in mm.
    pub outputs: ChannelStats,
}

impl Normaliser {
    /// Fits on the training inputs `(rows, c_in)` and targets `(rows, c_out)`.
    pub fn fit(
        inputs: &[f64],
        c_in: usize,
        targets: &[f64],
        c_out: usize,
    ) -> Result<Self, NormaliseError> {
        Ok(Normaliser {
            inputs: ChannelStats::fit(inputs, c_in, "inputs")?,
            outputs: ChannelStats::fit(targets, c_out, "targets")?,
        })
    }

    /// Checks the normaliser matches a model's input and output widths.
    pub fn check(&self, c_in: usize, c_out: usize) -> Result<(), NormaliseError> {
        // A file may carry means and standard deviations of different lengths;
        // `apply`/`invert` index both by channel.
        for (what, s) in [("inputs std", &self.inputs), ("outputs std", &self.outputs)] {
            if s.std.len() != s.mean.len() {
                return Err(NormaliseError::Channels {
                    what,
                    expected: s.mean.len(),
                    got: s.std.len(),
                });
            }
        }
        if self.inputs.channels() != c_in {
            return Err(NormaliseError::Channels {
                what: "inputs",
                expected: self.inputs.channels(),
                got: c_in,
            });
        }
        if self.outputs.channels() != c_out {
            return Err(NormaliseError::Channels {
                what: "outputs",
                expected: self.outputs.channels(),
                got: c_out,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_score_by_hand() {
        // Channel 0: 1, 3, 5 -> mean 3, var (4 + 0 + 4) / 3 = 8/3.
        // Channel 1: 10, 10, 10 -> constant: mean 10, std forced to 1.
        let data = [1.0, 10.0, 3.0, 10.0, 5.0, 10.0];
        let s = ChannelStats::fit(&data, 2, "inputs").unwrap();
        assert!((s.mean[0] - 3.0).abs() < 1e-12);
        assert!((s.std[0] - (8.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!((s.mean[1], s.std[1]), (10.0, 1.0));
        let z = s.apply(&data, "inputs").unwrap();
        let sd = (8.0f64 / 3.0).sqrt();
        let want = [-2.0 / sd, 0.0, 0.0, 0.0, 2.0 / sd, 0.0];
        for (a, b) in z.iter().zip(want) {
            assert!((*a as f64 - b).abs() < 1e-6, "{z:?}");
        }
        let back = s.invert(&z, "inputs").unwrap();
        for (a, b) in back.iter().zip(data) {
            assert!((a - b).abs() < 1e-5, "{back:?}");
        }
    }

    #[test]
    fn errors_name_the_problem() {
        assert_eq!(
            ChannelStats::fit(&[1.0, 2.0, 3.0], 2, "inputs"),
            Err(NormaliseError::Shape {
                what: "inputs",
                len: 3,
                channels: 2
            })
        );
        assert_eq!(
            ChannelStats::fit(&[], 2, "inputs"),
            Err(NormaliseError::Empty)
        );
        assert!(matches!(
            ChannelStats::fit(&[f64::INFINITY, 1.0], 1, "targets"),
            Err(NormaliseError::NotFinite {
                what: "targets",
                channel: 0
            })
        ));
        let n = Normaliser::fit(&[1.0, 2.0], 1, &[1.0, 2.0, 3.0, 4.0], 2).unwrap();
        assert!(n.check(1, 2).is_ok());
        assert_eq!(
            n.check(12, 2),
            Err(NormaliseError::Channels {
                what: "inputs",
                expected: 1,
                got: 12
            })
        );
    }

    #[test]
    fn round_trips_through_json() {
        let n = Normaliser::fit(&[1.0, 2.0, 4.0], 1, &[1.0, 2.0, 3.0, 5.0], 2).unwrap();
        let j = serde_json::to_string(&n).unwrap();
        assert_eq!(serde_json::from_str::<Normaliser>(&j).unwrap(), n);
    }
}
