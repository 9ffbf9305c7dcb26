//! A log's time stamps as a logger records them, and the log on the uniform grid
//! a model was trained on.
//!
//! A logger samples at a nominal rate, but what it writes differs from that rate in
//! three ways: the time stamps jitter around the instants the values were taken
//! (a host stamping a USB logger's packets), samples are dropped (the time axis
//! has a gap of two or more periods), and the rate itself is not the one the
//! model was trained on. The network reads its inputs on a fixed grid of
//! `seq_len` steps over the trial, through per-step features (DIFF, the encoder
//! increments) whose texture depends on where the new grid falls between the
//! recorded samples. So a log is first put back on a uniform grid of its own rate
//! (**ours**):
//!
//! - [`analyse`] fits a uniform grid `t_k = a + b k` to the stamps (the median
//!   spacing first, then least squares on the rounded slot numbers, twice) and
//!   measures the residuals in periods (the jitter) and the empty slots (the
//!   drops);
//! - [`regularise`] moves each sample onto its slot when the residuals are those
//!   of jitter (at most [`MAX_SNAP_JITTER`] of a period, RMS at most
//!   [`MAX_SNAP_JITTER_RMS`]), fills an empty slot from its two neighbours (linear
//!   in time), and then, when the log's rate differs from the model's, resamples
//!   it onto the model's rate (when the two differ by more than [`SAME_RATE`]) with a windowed-sinc (band-limited) kernel cut at the
//!   lower of the two Nyquist frequencies, normalised to unit gain so a constant
//!   stays constant. A log that is already uniform at the model's rate is returned
//!   as it is, bit for bit.
//!
//! Stamps whose residuals are larger than jitter (an event-driven logger, say)
//! are not moved: the trial keeps its stamps and the resampling onto the
//! model's grid interpolates between them as before.

use crate::data::inputs::{InputFacts, InputRanges};
use crate::data::trial::RawTrial;
use std::borrow::Cow;

/// The largest residual, in sample periods, that [`regularise`] treats as jitter
/// and removes (uniform jitter of +-25 % of the period reads 0.25).
pub const MAX_SNAP_JITTER: f64 = 0.45;

/// The largest RMS residual, in periods, treated as jitter (uniform jitter of
/// +-25 % has an RMS of 0.14; a log with no grid has about 0.29).
pub const MAX_SNAP_JITTER_RMS: f64 = 0.2;

/// Residuals below this, in periods, are the rounding of a uniform axis: the
/// stamps are kept as they are.
const EXACT: f64 = 1e-6;

/// A log whose fitted rate is within this fraction of the model's is taken to
/// be at the model's rate (the fit of a jittered 150-sample axis is good to about
/// 0.1 %).
pub const SAME_RATE: f64 = 0.002;

/// Half-width of the sinc kernel, in periods of the slower of the two rates.
const SINC_HALF_WIDTH: f64 = 8.0;

/// What a log's time stamps show.
#[derive(Clone, Debug, PartialEq)]
pub struct Timing {
    /// Samples in the log.
    pub samples: usize,
    /// The fitted rate, Hz (1 / period).
    pub rate_hz: f64,
    /// Last stamp minus first, s.
    pub duration_s: f64,
    /// The largest distance of a stamp from its slot of the fitted grid, in
    /// periods.
    pub jitter_max: f64,
    /// The RMS of those distances, in periods.
    pub jitter_rms: f64,
    /// Empty slots of the grid between the first sample and the last (dropped
    /// samples).
    pub dropped: usize,
    /// Whether the stamps are those of a uniform grid with jitter and drops (and
    /// [`regularise`] puts them back on it).
    pub on_grid: bool,
}

impl Timing {
    /// The fraction of the grid's slots that are empty.
    pub fn dropped_fraction(&self) -> f64 {
        self.dropped as f64 / (self.samples + self.dropped).max(1) as f64
    }
}

/// The least-squares line `t = a + b k` through the stamps `time` at slots `k`.
fn line_fit(time: &[f64], k: &[i64]) -> Option<(f64, f64)> {
    let n = time.len() as f64;
    let mk = k.iter().map(|&v| v as f64).sum::<f64>() / n;
    let mt = time.iter().sum::<f64>() / n;
    let (mut skk, mut skt) = (0.0, 0.0);
    for (&ki, &ti) in k.iter().zip(time) {
        let dk = ki as f64 - mk;
        skk += dk * dk;
        skt += dk * (ti - mt);
    }
    let b = skt / skk;
    (skk > 0.0 && b > 0.0 && b.is_finite()).then_some((mt - b * mk, b))
}

/// The grid `(a, b, slots)` of a strictly increasing time axis of at least two
/// samples, and what it shows. `None` for fewer than two samples or stamps that
/// do not increase (the resampler names those).
fn grid(time: &[f64]) -> Option<(f64, f64, Vec<i64>, Timing)> {
    let n = time.len();
    if n < 2 || time.iter().any(|t| !t.is_finite()) || time.windows(2).any(|w| w[1] <= w[0]) {
        return None;
    }
    let mut d: Vec<f64> = time.windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_by(f64::total_cmp);
    let period0 = d[d.len() / 2];
    // Slots first from one stamp to the next: the median spacing's error does
    // not add up along the log, as it would if each stamp were rounded from the
    // first. A gap is a dropped sample from 1.6 periods on: jitter of +-25 %
    // spaces two stamps by at most 1.5, and a median taken from jittered
    // stamps may be a little short. Then the line through the slots, and the
    // slots rounded from that line, three times.
    let mut k = vec![0i64; n];
    for i in 1..n {
        let gap = ((time[i] - time[i - 1]) / period0 + 0.4).floor() as i64;
        k[i] = k[i - 1] + gap.max(1);
    }
    let (mut a, mut b) = (time[0], period0);
    for _ in 0..3 {
        if let Some((a2, b2)) = line_fit(time, &k) {
            (a, b) = (a2, b2);
        }
        k = time.iter().map(|t| ((t - a) / b).round() as i64).collect();
    }
    // Slot numbers as the final fit rounds them, shifted to start at 0.
    let mut k: Vec<i64> = time.iter().map(|t| ((t - a) / b).round() as i64).collect();
    let k0 = k[0];
    k.iter_mut().for_each(|v| *v -= k0);
    a += k0 as f64 * b;
    let increasing = k.windows(2).all(|w| w[1] > w[0]);
    let res: Vec<f64> = time
        .iter()
        .zip(&k)
        .map(|(t, &ki)| (t - a - b * ki as f64) / b)
        .collect();
    let jitter_max = res.iter().fold(0.0f64, |m, r| m.max(r.abs()));
    let jitter_rms = (res.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
    let slots = k[n - 1] as usize + 1;
    let dropped = slots.saturating_sub(n);
    let on_grid = increasing
        && jitter_max <= MAX_SNAP_JITTER
        && jitter_rms <= MAX_SNAP_JITTER_RMS
        && dropped <= n;
    let timing = Timing {
        samples: n,
        rate_hz: 1.0 / b,
        duration_s: time[n - 1] - time[0],
        jitter_max,
        jitter_rms,
        dropped: if increasing { dropped } else { 0 },
        on_grid,
    };
    Some((a, b, k, timing))
}

/// What the time stamps `time` show; `None` for fewer than two samples or stamps
/// that do not increase strictly.
pub fn analyse(time: &[f64]) -> Option<Timing> {
    grid(time).map(|g| g.3)
}

/// `trial` on a uniform grid at `rate_hz` (or at its own rate, `None`): stamps
/// moved onto their slots, dropped samples filled, the rate converted (see the
/// module's doc), with what its stamps showed. The new grid starts at the
/// fitted first slot and covers the log's recording (its samples times the
/// period: a 0.15 s recording is 75 samples at 500 Hz and 150 at 1 kHz); when
/// `duration_s` (the model's trials' last stamp minus first) is given and within
/// two samples of that, the grid has the model's number of samples, the last
/// ones continued from the log's end. A trial that is not on a grid, or whose
/// stamps cannot be analysed, is returned unchanged (the resampler reports a
/// bad time axis).
pub fn regularise(
    trial: &RawTrial,
    rate_hz: Option<f64>,
    duration_s: Option<f64>,
) -> (Cow<'_, RawTrial>, Option<Timing>) {
    let Some((a, b, k, timing)) = grid(&trial.time) else {
        return (Cow::Borrowed(trial), None);
    };
    if !timing.on_grid {
        return (Cow::Borrowed(trial), Some(timing));
    }
    let (rate, same_rate) = match rate_hz {
        Some(r) => (r, (r * b - 1.0).abs() <= SAME_RATE),
        None => (1.0 / b, true),
    };
    let slots = k[k.len() - 1] as usize + 1;
    let mut m = if same_rate {
        slots
    } else {
        ((slots as f64 * b * rate).round() as usize).max(2)
    };
    if let Some(d) = duration_s {
        let wanted = (d * rate).round() as usize + 1;
        if wanted.abs_diff(m) <= 2 {
            m = wanted.max(2);
        }
    }
    let exact = timing.jitter_max <= EXACT && timing.dropped == 0;
    if exact && same_rate && m == slots {
        return (Cow::Borrowed(trial), Some(timing));
    }
    let mut out = trial.clone();
    let cutoff = 0.5 * rate.min(1.0 / b);
    let at: Vec<f64> = (0..m).map(|j| a + j as f64 / rate).collect();
    for (i, v) in out.signals_mut().into_iter().enumerate() {
        if i == 0 || v.len() != k.len() {
            continue;
        }
        let filled = fill_slots(&k, v, slots);
        *v = if same_rate {
            extend_to(filled, m)
        } else {
            sinc_resample(a, b, &filled, &at, cutoff)
        };
    }
    out.time = at;
    (Cow::Owned(out), Some(timing))
}

/// `v` cut or continued to `m` samples; a continuation follows the line through
/// the last two samples.
fn extend_to(mut v: Vec<f64>, m: usize) -> Vec<f64> {
    let n = v.len();
    if n >= 2 && m > n {
        let step = v[n - 1] - v[n - 2];
        let last = v[n - 1];
        v.extend((1..=m - n).map(|i| last + i as f64 * step));
    }
    v.truncate(m);
    v
}

/// The values `v` at slots `k` (increasing, from 0) spread onto `slots` slots,
/// each empty slot linear between its nearest filled neighbours.
fn fill_slots(k: &[i64], v: &[f64], slots: usize) -> Vec<f64> {
    let mut out = vec![0.0; slots];
    for w in 0..k.len() {
        let (s, val) = (k[w] as usize, v[w]);
        out[s] = val;
        if w + 1 < k.len() {
            let (s2, val2) = (k[w + 1] as usize, v[w + 1]);
            for (j, o) in out.iter_mut().enumerate().take(s2).skip(s + 1) {
                let f = (j - s) as f64 / (s2 - s) as f64;
                *o = val + f * (val2 - val);
            }
        }
    }
    out
}

/// The uniform samples `v` (at `t0 + i period`) at the times `at`, through a
/// Hann-windowed sinc low-pass at `cutoff` Hz, its weights normalised to sum to
/// one at each output time. Beyond its ends the signal is continued by point
/// reflection about the end sample (`2 v[0] - v[i]`), which keeps a straight
/// line straight, so the ends are not pulled towards the inside.
fn sinc_resample(t0: f64, period: f64, v: &[f64], at: &[f64], cutoff: f64) -> Vec<f64> {
    use std::f64::consts::PI;
    let half = SINC_HALF_WIDTH / (2.0 * cutoff);
    let last = v.len() as i64 - 1;
    let value = |i: i64| -> f64 {
        if last == 0 {
            v[0]
        } else if i < 0 {
            2.0 * v[0] - v[(-i).min(last) as usize]
        } else if i > last {
            2.0 * v[last as usize] - v[(2 * last - i).max(0) as usize]
        } else {
            v[i as usize]
        }
    };
    at.iter()
        .map(|&t| {
            let lo = ((t - half - t0) / period).ceil() as i64;
            let hi = ((t + half - t0) / period).floor() as i64;
            let (mut acc, mut wsum) = (0.0, 0.0);
            for i in lo..=hi {
                let x = t - (t0 + i as f64 * period);
                let u = 2.0 * cutoff * x;
                let sinc = if u.abs() < 1e-12 {
                    1.0
                } else {
                    (PI * u).sin() / (PI * u)
                };
                let w = sinc * (0.5 + 0.5 * (PI * x / half).cos());
                acc += w * value(i);
                wsum += w;
            }
            acc / wsum
        })
        .collect()
}

/// A trial's force channels as the model reads them: the first reading, taken
/// at rest before the torque step has moved the sensor's filter (the residual
/// bias of its tare, plus one sample of noise; only when the log starts at the
/// step, time 0, within half a sample), and the noise per sample,
/// estimated from the second differences (`median |F[i+1] - 2 F[i] + F[i-1]|`
/// over `0.6745 sqrt 6`, which is the noise's RMS for white noise and
/// insensitive to the smooth motion and the step's transient).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceFacts {
    /// Fx, Fy at the first sample, N (`None`: the log does not start at the
    /// torque step, e.g. its first sample was dropped).
    pub rest_n: Option<[f64; 2]>,
    /// Noise RMS of Fx, Fy, N.
    pub noise_n: [f64; 2],
}

impl ForceFacts {
    /// The facts of `trial` (at least three samples), `None` otherwise.
    pub fn of(trial: &RawTrial) -> Option<ForceFacts> {
        let noise = |f: &[f64]| -> Option<f64> {
            if f.len() < 3 {
                return None;
            }
            let mut d: Vec<f64> = f
                .windows(3)
                .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
                .collect();
            d.sort_by(f64::total_cmp);
            Some(d[d.len() / 2] / (0.6745 * 6f64.sqrt()))
        };
        let period = analyse(&trial.time).map(|t| 1.0 / t.rate_hz)?;
        let at_step = trial.time[0].abs() < 0.5 * period;
        Some(ForceFacts {
            rest_n: at_step.then(|| [trial.fx[0], trial.fy[0]]),
            noise_n: [noise(&trial.fx)?, noise(&trial.fy)?],
        })
    }
}

/// What the time stamps of a model's training data showed, stored with the model
/// (`data_record`) so that a log can be compared with it ([`DataRecord::check`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataRecord {
    /// Trials looked at.
    pub trials: usize,
    /// The median of the trials' fitted rates, Hz.
    pub rate_hz: f64,
    /// The shortest and the longest trial, s.
    pub duration_s: [f64; 2],
    /// The largest jitter of a trial, in periods.
    pub jitter_max: f64,
    /// The largest fraction of dropped samples of a trial.
    pub dropped_max: f64,
    /// Trials whose stamps were not on a uniform grid.
    pub off_grid: usize,
    /// The force channels over the trials (`None`: no trial had three samples).
    pub force: Option<ForceRecord>,
    /// The logger variations the model was trained on besides the trials as
    /// recorded (`[augment]` of the training config); `None`: none. The checks
    /// widen to them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augmented: Option<LoggerRanges>,
    /// The ranges of the trials' torques, force peaks and encoder travels
    /// (`None` in files written before them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<InputRanges>,
}

/// The logger variations a training run draws per trial (**ours**): each is
/// applied to a trial with probability `share`, its size drawn uniformly up to
/// the bound. In a training config as `[augment]`; stored with the model in
/// its [`DataRecord`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggerRanges {
    /// The probability that each variation is applied to a trial.
    pub share: f64,
    /// The slowest logger, as a whole divisor of the data's rate: a trial is
    /// recorded at rate / k, k uniform in 2..=`max_decimation` (4: 250 Hz from
    /// 1 kHz data); 1 for none.
    pub max_decimation: usize,
    /// Time-stamp jitter, up to +-this many periods (undone by [`regularise`]).
    pub jitter: f64,
    /// The probability that a sample is dropped, up to this.
    pub drop: f64,
    /// Force bias per axis, uniform in +-this, N.
    pub bias_n: f64,
    /// Force noise: the variance is multiplied by a factor uniform in 1..this
    /// (the added noise is scaled from the data's own noise level).
    pub noise_variance: f64,
}

impl Default for LoggerRanges {
    fn default() -> Self {
        LoggerRanges {
            share: 0.5,
            max_decimation: 4,
            jitter: 0.3,
            drop: 0.05,
            bias_n: 0.6,
            noise_variance: 4.0,
        }
    }
}

impl LoggerRanges {
    /// Whether the ranges are possible; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let bad = |name: &str, v: f64, what: &str| Err(format!("{name} = {v} must be {what}"));
        if !(0.0..=1.0).contains(&self.share) {
            return bad("share", self.share, "in [0, 1]");
        }
        if self.max_decimation == 0 || self.max_decimation > 16 {
            return bad("max_decimation", self.max_decimation as f64, "in 1..=16");
        }
        if !(0.0..0.45).contains(&self.jitter) {
            return bad("jitter", self.jitter, "in [0, 0.45) periods");
        }
        if !(0.0..=0.2).contains(&self.drop) {
            return bad("drop", self.drop, "in [0, 0.2]");
        }
        if !(self.bias_n >= 0.0 && self.bias_n.is_finite()) {
            return bad("bias_n", self.bias_n, "a finite bound >= 0");
        }
        if !(1.0..=100.0).contains(&self.noise_variance) {
            return bad("noise_variance", self.noise_variance, "in [1, 100]");
        }
        Ok(())
    }
}

/// The force channels of a model's training data, per axis Fx, Fy.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceRecord {
    /// The mean and the standard deviation of the first (at-rest) reading, N.
    pub rest_mean_n: [f64; 2],
    pub rest_sd_n: [f64; 2],
    /// The median and the largest per-trial noise RMS, N.
    pub noise_median_n: [f64; 2],
    pub noise_max_n: [f64; 2],
}

/// A trial's first reading is said to be off the training data's when it is
/// this many of their standard deviations from their mean (and at least
/// [`WARN_REST_MIN_N`] from it).
pub const WARN_REST_SD: f64 = 5.0;

/// The smallest offset of a first reading that is warned about, N.
pub const WARN_REST_MIN_N: f64 = 0.02;

/// A trial's noise is said to be above the training data's when it is this
/// factor above their largest; the median over a log's trials, when it is
/// [`WARN_NOISE_POOLED`] above their median.
pub const WARN_NOISE_TRIAL: f64 = 1.25;
pub const WARN_NOISE_POOLED: f64 = 1.2;

impl ForceRecord {
    /// The record of the trials' force facts; `None` for none.
    pub fn summarise(facts: &[ForceFacts]) -> Option<ForceRecord> {
        if facts.is_empty() {
            return None;
        }
        let rests: Vec<[f64; 2]> = facts.iter().filter_map(|f| f.rest_n).collect();
        let nr = rests.len().max(1) as f64;
        let mut r = ForceRecord {
            rest_mean_n: [0.0; 2],
            rest_sd_n: [0.0; 2],
            noise_median_n: [0.0; 2],
            noise_max_n: [0.0; 2],
        };
        for a in 0..2 {
            let mean = rests.iter().map(|f| f[a]).sum::<f64>() / nr;
            let var = rests.iter().map(|f| (f[a] - mean).powi(2)).sum::<f64>() / nr;
            let mut noise: Vec<f64> = facts.iter().map(|f| f.noise_n[a]).collect();
            noise.sort_by(f64::total_cmp);
            r.rest_mean_n[a] = mean;
            r.rest_sd_n[a] = var.sqrt();
            r.noise_median_n[a] = noise[noise.len() / 2];
            r.noise_max_n[a] = noise[noise.len() - 1];
        }
        Some(r)
    }

    /// Where one trial's force channels lie outside the record, one sentence
    /// each.
    pub fn check(&self, f: &ForceFacts, augmented: Option<&LoggerRanges>) -> Vec<String> {
        let (bias, wider) = widening(augmented);
        let mut out = Vec::new();
        for (a, axis) in ["Fx", "Fy"].into_iter().enumerate() {
            if let Some(rest) = f.rest_n {
                let off = rest[a] - self.rest_mean_n[a];
                if off.abs() > (WARN_REST_SD * self.rest_sd_n[a]).max(WARN_REST_MIN_N) + bias {
                    out.push(format!(
                        "{axis} reads {:.3} N at rest, the model's data {:.3} +- {:.3} N (a force bias: tare the sensor)",
                        rest[a], self.rest_mean_n[a], self.rest_sd_n[a]
                    ));
                }
            }
            if f.noise_n[a] > WARN_NOISE_TRIAL * wider * self.noise_max_n[a] {
                out.push(format!(
                    "{axis} noise {:.3} N RMS is above the model's data's (at most {:.3} N)",
                    f.noise_n[a],
                    wider * self.noise_max_n[a]
                ));
            }
        }
        out
    }

    /// Where the force channels of a log's trials, pooled, lie outside the
    /// record: a mean at-rest offset (a bias smaller than one trial shows) or a
    /// median noise above the record's. One sentence each.
    pub fn check_pooled(
        &self,
        facts: &[ForceFacts],
        augmented: Option<&LoggerRanges>,
    ) -> Vec<String> {
        let (bias, wider) = widening(augmented);
        let mut out = Vec::new();
        if facts.len() < 2 {
            return out;
        }
        let rests: Vec<[f64; 2]> = facts.iter().filter_map(|f| f.rest_n).collect();
        let n = rests.len() as f64;
        for (a, axis) in ["Fx", "Fy"].into_iter().enumerate() {
            let mean = rests.iter().map(|f| f[a]).sum::<f64>() / n.max(1.0);
            let off = mean - self.rest_mean_n[a];
            if rests.len() >= 2
                && off.abs() > (4.0 * self.rest_sd_n[a] / n.sqrt()).max(WARN_REST_MIN_N) + bias
            {
                out.push(format!(
                    "{axis} reads {mean:.3} N at rest on average over {} trials, the model's data {:.3} N (a force bias of about {off:+.3} N)",
                    rests.len(),
                    self.rest_mean_n[a]
                ));
            }
            let mut noise: Vec<f64> = facts.iter().map(|f| f.noise_n[a]).collect();
            noise.sort_by(f64::total_cmp);
            let med = noise[noise.len() / 2];
            if med > WARN_NOISE_POOLED * wider * self.noise_median_n[a] {
                out.push(format!(
                    "{axis} noise {med:.3} N RMS (median over {} trials) is {:.2}x the model's data's",
                    facts.len(),
                    med / self.noise_median_n[a]
                ));
            }
        }
        out
    }
}

/// How far the force checks widen for a model trained on `augmented`: the
/// bias bound, N, added to the at-rest offsets allowed, and the noise RMS
/// factor (the square root of the variance factor) the noise limits are
/// multiplied by.
fn widening(augmented: Option<&LoggerRanges>) -> (f64, f64) {
    augmented.map_or((0.0, 1.0), |r| (r.bias_n, r.noise_variance.sqrt()))
}

/// A log's jitter, in periods, above which it is said to be outside what a model
/// was checked on (uniform jitter of +-25 % of the period reads up to 0.30 with
/// the grid fit's own error; slots are assigned right up to +-30 %).
pub const WARN_JITTER: f64 = 0.35;

/// The highest rate, as a factor of the model's, that a log may be recorded at
/// without a warning (brought down to the model's rate, 2 and 4 kHz logs score
/// as 1 kHz ones do on the 1 kHz reference models). A log recorded more slowly
/// than the model's data lacks the bandwidth the model reads: warned.
pub const WARN_RATE_FACTOR: f64 = 4.0;

impl DataRecord {
    /// The summary of the trials' timings (`None` for a trial whose stamps could
    /// not be analysed is skipped); `None` when there is no timing at all.
    pub fn summarise<'a>(
        timings: impl IntoIterator<Item = &'a Timing>,
        force: &[ForceFacts],
    ) -> Option<DataRecord> {
        let mut rates = Vec::new();
        let mut d = DataRecord {
            trials: 0,
            rate_hz: 0.0,
            duration_s: [f64::INFINITY, 0.0],
            jitter_max: 0.0,
            dropped_max: 0.0,
            off_grid: 0,
            force: ForceRecord::summarise(force),
            augmented: None,
            inputs: None,
        };
        for t in timings {
            d.trials += 1;
            rates.push(t.rate_hz);
            d.duration_s = [
                d.duration_s[0].min(t.duration_s),
                d.duration_s[1].max(t.duration_s),
            ];
            d.jitter_max = d.jitter_max.max(t.jitter_max);
            d.dropped_max = d.dropped_max.max(t.dropped_fraction());
            d.off_grid += usize::from(!t.on_grid);
        }
        if rates.is_empty() {
            return None;
        }
        rates.sort_by(f64::total_cmp);
        d.rate_hz = rates[rates.len() / 2];
        Some(d)
    }

    /// Where a log's timing lies outside what the model was trained and checked
    /// on, one sentence each (empty: inside).
    pub fn check(&self, t: &Timing) -> Vec<String> {
        let mut out = Vec::new();
        let ratio = t.rate_hz / self.rate_hz;
        let slowest = self
            .augmented
            .as_ref()
            .map_or(1, |r| r.max_decimation.max(1)) as f64;
        if ratio < 1.0 / slowest - SAME_RATE {
            out.push(if slowest > 1.0 {
                format!(
                    "sample rate {:.0} Hz is below the slowest the model was trained on ({:.0} Hz)",
                    t.rate_hz,
                    self.rate_hz / slowest
                )
            } else {
                format!(
                    "sample rate {:.0} Hz is below the model's {:.0} Hz (the log lacks the bandwidth the model reads)",
                    t.rate_hz, self.rate_hz
                )
            });
        } else if ratio > WARN_RATE_FACTOR * (1.0 + SAME_RATE) {
            out.push(format!(
                "sample rate {:.0} Hz is {ratio:.1}x the model's {:.0} Hz (up to {WARN_RATE_FACTOR}x is handled)",
                t.rate_hz, self.rate_hz
            ));
        }
        if !t.on_grid {
            out.push(format!(
                "time stamps are not on a uniform grid (RMS {:.2} periods from the best one): resampled as recorded",
                t.jitter_rms
            ));
        } else if t.jitter_max > WARN_JITTER.max(self.jitter_max) {
            out.push(format!(
                "time-stamp jitter {:.0} % of the period (up to {:.0} % is handled)",
                100.0 * t.jitter_max,
                100.0 * WARN_JITTER.max(self.jitter_max)
            ));
        }
        // A drop probability of up to `drop` per sample drops up to about
        // twice that fraction of a trial's samples (the binomial's tail).
        let dropped_max = self
            .augmented
            .as_ref()
            .map_or(self.dropped_max, |r| self.dropped_max.max(2.0 * r.drop));
        if t.dropped > 0 && t.dropped_fraction() > dropped_max {
            out.push(format!(
                "{} samples ({:.1} %) are missing, filled by interpolation (the model's data: at most {:.1} %)",
                t.dropped,
                100.0 * t.dropped_fraction(),
                100.0 * dropped_max
            ));
        }
        let slack = 2.0 / self.rate_hz.min(t.rate_hz);
        let [lo, hi] = self.duration_s;
        if t.duration_s < lo - slack || t.duration_s > hi + slack {
            out.push(format!(
                "the trial lasts {:.4} s, the model's trials {lo:.4}..{hi:.4} s",
                t.duration_s
            ));
        }
        out
    }
}

/// Where `trial` lies outside what a model was trained on, one sentence each:
/// its time stamps ([`DataRecord::check`]) and its force channels as the model
/// reads them (brought to `rate_hz` and `duration_s`, [`ForceRecord::check`]).
/// `record` is the model's training data's; where only the model's rate is
/// known (a file written before the record), the rate alone is compared.
/// Empty when inside, or when neither the trial's stamps nor the model's rate
/// can be read.
pub fn warnings(
    record: Option<&DataRecord>,
    rate_hz: Option<f64>,
    duration_s: Option<f64>,
    trial: &RawTrial,
) -> Vec<String> {
    trial_warnings(record, rate_hz, duration_s, trial).0
}

/// [`warnings`], and the trial's force facts as the model reads them (`None`
/// without a force record to compare them with).
fn trial_warnings(
    record: Option<&DataRecord>,
    rate_hz: Option<f64>,
    duration_s: Option<f64>,
    trial: &RawTrial,
) -> (Vec<String>, Option<ForceFacts>) {
    let Some(t) = analyse(&trial.time) else {
        return (Vec::new(), None);
    };
    let mut out = match (record, rate_hz) {
        (Some(d), _) => d.check(&t),
        (None, Some(rate_hz)) => DataRecord {
            trials: 0,
            rate_hz,
            duration_s: [0.0, f64::INFINITY],
            jitter_max: 0.0,
            dropped_max: 0.0,
            off_grid: 0,
            force: None,
            augmented: None,
            inputs: None,
        }
        .check(&t),
        (None, None) => Vec::new(),
    };
    if let Some(r) = record {
        if let (Some(ranges), Some(f)) = (&r.inputs, InputFacts::of(trial)) {
            out.extend(ranges.check(&f, widening(r.augmented.as_ref()).0));
        }
    }
    let mut facts = None;
    if let Some(force) = record.and_then(|r| r.force.as_ref()) {
        facts = ForceFacts::of(&regularise(trial, rate_hz, duration_s).0);
        if let Some(f) = &facts {
            out.extend(force.check(f, record.and_then(|r| r.augmented.as_ref())));
        }
    }
    (out, facts)
}

/// One line about the trials of `source` that lie outside a model's training
/// data: how many, the first one's reasons, and what the trials show pooled
/// (a bias or a noise too small for one trial to show); `None` when all lie
/// inside.
pub fn summary_warning(
    record: Option<&DataRecord>,
    rate_hz: Option<f64>,
    duration_s: Option<f64>,
    trials: &[RawTrial],
    source: &str,
) -> Option<String> {
    let mut first: Option<(usize, Vec<String>)> = None;
    let mut count = 0;
    let mut facts = Vec::new();
    for (i, t) in trials.iter().enumerate() {
        let (w, f) = trial_warnings(record, rate_hz, duration_s, t);
        facts.extend(f);
        if !w.is_empty() {
            count += 1;
            first.get_or_insert((i, w));
        }
    }
    let pooled = match record.and_then(|r| r.force.as_ref()) {
        Some(force) => force.check_pooled(&facts, record.and_then(|r| r.augmented.as_ref())),
        None => Vec::new(),
    };
    if first.is_none() && pooled.is_empty() {
        return None;
    }
    let mut parts = Vec::new();
    if let Some((i, w)) = first {
        parts.push(format!(
            "{count} of {} trials lie outside the model's training data (trial {i}: {})",
            trials.len(),
            w.join("; ")
        ));
    }
    if !pooled.is_empty() {
        parts.push(format!("over all its trials, {}", pooled.join("; ")));
    }
    Some(format!(
        "warning: {source}: {}; expect a larger error",
        parts.join("; ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trial on `time` whose signals are all `f(t)`, but for constant torques
    /// +-1 and Fy = -Fx.
    fn trial(time: Vec<f64>, mut f: impl FnMut(f64) -> f64) -> RawTrial {
        let v: Vec<f64> = time.iter().map(|&t| f(t)).collect();
        let mut t = RawTrial::default();
        for (i, s) in t.signals_mut().into_iter().enumerate() {
            *s = match i {
                0 => time.clone(),
                1 => vec![1.0; v.len()],
                2 => vec![-1.0; v.len()],
                4 => v.iter().map(|a| -a).collect(),
                _ => v.clone(),
            };
        }
        t
    }

    fn axis(n: usize, rate: f64) -> Vec<f64> {
        (0..n).map(|k| k as f64 / rate).collect()
    }

    #[test]
    fn a_uniform_log_at_the_model_rate_is_returned_bit_for_bit() {
        let t = trial(axis(150, 1000.0), |t| (40.0 * t).sin());
        let (r, timing) = regularise(&t, Some(1000.0), None);
        assert!(matches!(r, Cow::Borrowed(_)));
        assert_eq!(*r, t);
        let timing = timing.unwrap();
        assert!(timing.on_grid && timing.dropped == 0);
        assert!((timing.rate_hz - 1000.0).abs() < 1e-6, "{timing:?}");
        assert!(timing.jitter_max < 1e-9);
    }

    #[test]
    fn jittered_stamps_go_back_onto_their_slots() {
        let clean = trial(axis(150, 1000.0), |t| (40.0 * t).sin());
        let mut jit = clean.clone();
        // Uniform in +-0.25 ms, independent from sample to sample.
        let mut s = 7u64;
        for t in jit.time.iter_mut() {
            s = crate::seed::splitmix64(s);
            *t += 0.00025 * ((s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0);
        }
        let timing = analyse(&jit.time).unwrap();
        assert!(timing.on_grid, "{timing:?}");
        // The grid is fitted to the jittered stamps, so the residuals are the
        // jitter plus the fit's own error (a few hundredths of a period).
        assert!(
            timing.jitter_max > 0.2 && timing.jitter_max <= 0.35,
            "{timing:?}"
        );
        assert!((timing.rate_hz - 1000.0).abs() < 2.0, "{timing:?}");
        let (r, _) = regularise(&jit, Some(1000.0), None);
        assert_eq!(r.fx, clean.fx, "values are kept, only the stamps move");
        let step = (r.time[149] - r.time[0]) / 149.0;
        for (i, (a, b)) in r.time.iter().zip(&clean.time).enumerate() {
            assert!((a - r.time[0] - i as f64 * step).abs() < 1e-12, "uniform");
            assert!((a - b).abs() < 1e-4, "{a} {b}");
        }
    }

    #[test]
    fn dropped_samples_are_counted_and_filled() {
        let clean = trial(axis(150, 1000.0), |t| 3.0 + 2.0 * t);
        let mut dropped = clean.clone();
        for s in dropped.signals_mut() {
            s.remove(100);
            s.remove(40);
            s.remove(39);
        }
        let timing = analyse(&dropped.time).unwrap();
        assert_eq!(timing.dropped, 3, "{timing:?}");
        let (r, _) = regularise(&dropped, Some(1000.0), None);
        assert_eq!(r.len(), 150);
        for (a, b) in r.fx.iter().zip(&clean.fx) {
            assert!((a - b).abs() < 1e-9, "a line is filled exactly");
        }
    }

    #[test]
    fn another_rate_is_resampled_band_limited() {
        // A 40 Hz sine recorded at 500 Hz and at 4 kHz, both onto 1 kHz.
        let f = |t: f64| (2.0 * std::f64::consts::PI * 40.0 * t).sin();
        for rate in [500.0, 4000.0] {
            let n = (0.15 * rate) as usize;
            let log = trial(axis(n, rate), f);
            let (r, timing) = regularise(&log, Some(1000.0), None);
            assert!((timing.unwrap().rate_hz - rate).abs() < 1e-6);
            assert!((r.time[1] - r.time[0] - 0.001).abs() < 1e-12);
            // Away from the ends (the kernel's half-width), the sine is kept.
            let edge = 16;
            for (t, v) in r.time.iter().zip(&r.fx).skip(edge).take(r.len() - 2 * edge) {
                assert!(
                    (v - f(*t)).abs() < 2e-3,
                    "{rate} Hz at {t}: {v} vs {}",
                    f(*t)
                );
            }
            // A constant stays a constant and a line a line, ends included.
            assert!(r.tau1.iter().all(|&v| (v - 1.0).abs() < 1e-12));
            let log = trial(axis(n, rate), |t| 2.0 + 30.0 * t);
            let line = regularise(&log, Some(1000.0), None).0;
            for (t, v) in line.time.iter().zip(&line.fx) {
                assert!((v - 2.0 - 30.0 * t).abs() < 1e-9, "{rate} Hz at {t}: {v}");
            }
        }
    }

    #[test]
    fn stamps_without_a_grid_are_left_alone() {
        // Random-looking spacing between 0.2 and 1.8 ms.
        let mut t = vec![0.0];
        for i in 0..149 {
            let u = ((i * 7919 + 13) % 97) as f64 / 96.0;
            t.push(t[i] + 0.0002 + 0.0016 * u);
        }
        let tr = trial(t, |t| t);
        let (r, timing) = regularise(&tr, Some(1000.0), None);
        assert!(!timing.unwrap().on_grid);
        assert_eq!(*r, tr);
        assert!(analyse(&[0.0]).is_none());
        assert!(analyse(&[0.0, 0.0]).is_none());
    }

    #[test]
    fn a_log_outside_the_training_timing_is_named() {
        let clean = analyse(&axis(150, 1000.0)).unwrap();
        let d = DataRecord::summarise([&clean, &clean], &[]).unwrap();
        assert_eq!((d.trials, d.off_grid), (2, 0));
        assert!((d.rate_hz - 1000.0).abs() < 1e-6);
        assert!(d.check(&clean).is_empty());
        let slow = analyse(&axis(30, 200.0)).unwrap();
        let w = d.check(&slow);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("sample rate 200 Hz is below"), "{w:?}");
        assert!(d.check(&analyse(&axis(600, 4000.0)).unwrap()).is_empty());
        let fast = d.check(&analyse(&axis(1200, 8000.0)).unwrap());
        assert!(fast.len() == 1 && fast[0].contains("8.0x"), "{fast:?}");
        // Every tenth sample missing: 10 %.
        let t: Vec<f64> = axis(150, 1000.0)
            .into_iter()
            .enumerate()
            .filter(|(i, _)| i % 10 != 5)
            .map(|(_, t)| t)
            .collect();
        let w = d.check(&analyse(&t).unwrap());
        assert!(w.iter().any(|m| m.contains("missing")), "{w:?}");
        let short = analyse(&axis(100, 1000.0)).unwrap();
        assert!(d.check(&short).iter().any(|m| m.contains("lasts")));
    }

    #[test]
    fn force_facts_read_the_rest_only_at_the_step() {
        // Noise +-0.02 N (uniform, independent), a ramp from 0.
        let mut z = 3u64;
        let mut noisy = |t: f64| {
            z = crate::seed::splitmix64(z);
            20.0 * t + 0.02 * ((z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0)
        };
        let t = trial(axis(150, 1000.0), &mut noisy);
        assert!(t.fx[0].abs() <= 0.02);
        let f = ForceFacts::of(&t).unwrap();
        assert_eq!(f.rest_n, Some([t.fx[0], t.fy[0]]));
        // Uniform noise of half-width w has an RMS of w / sqrt 3 = 0.0115.
        assert!((f.noise_n[0] - 0.0115).abs() < 0.004, "{:?}", f.noise_n);
        let mut late = t.clone();
        for s in late.signals_mut() {
            s.remove(0);
        }
        assert_eq!(ForceFacts::of(&late).unwrap().rest_n, None);
        let rec = ForceRecord::summarise(&[f, ForceFacts::of(&late).unwrap()]).unwrap();
        assert_eq!(
            rec.rest_mean_n,
            [t.fx[0], t.fy[0]],
            "only the trial at the step"
        );
        let mut biased = f;
        biased.rest_n = Some([t.fx[0] + 0.2, t.fy[0]]);
        let w = rec.check(&biased, None);
        assert!(w.len() == 1 && w[0].contains("Fx reads"), "{w:?}");
        assert!(rec.check(&f, None).is_empty());
    }
}
