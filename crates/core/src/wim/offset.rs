//! Zero-level tracking: each channel's baseline while the bridge is empty.
//!
//! Strain gauges drift (temperature, creep of the glue), so SiWIM's first module keeps a running
//! zero per channel and subtracts it. The baseline is an exponential moving average with time
//! constant τ, updated only with samples taken while no lane has an event; it starts from the
//! median of the first block (robust to a vehicle crossing it). The same idle samples give each
//! channel's own noise floor (variance about its baseline, started from the robust (1.4826·MAD)²
//! of the first block) — what the dead-channel and FAD checks measure a response against, in
//! whatever units the channel is in — and the noise variance of each lane's weighing sum, used by
//! the trigger level and the reduced χ².
//!
//! The noise variances are winsorised (issue 14): each idle sample's squared deviation counts at
//! most (`CLIP_K` σ)², rescaled so that Gaussian noise is estimated without bias. Without the
//! clip the estimate chased a vehicle's slowly rising response before it crossed the trigger
//! level — at 0.6 µε of noise a light truck's sum, still below 8 σ, inflated σ faster than it
//! rose, the level ran away to ten times its value and the lane stopped triggering for the rest
//! of the stream (`light_trailer_axles_are_counted_at_three_times_the_noise`).
//!
//! Both trackers are serde types: their state goes into the daemon's checkpoint, so a restart
//! continues with the zero levels it had instead of re-estimating them from a first block that
//! may hold a vehicle (issue 15).

use serde::{Deserialize, Serialize};

/// A squared deviation counts at most `(CLIP_K·σ)²` in the noise variance (a Huber-type
/// winsorised estimate): a response below the trigger level moves σ by at most a few per cent.
pub(crate) const CLIP_K: f64 = 2.5;

/// E[min(Z², CLIP_K²)] for a standard normal Z, (2Φ(c) − 1) − 2cφ(c) + 2c²(1 − Φ(c)) at
/// c = 2.5: the clipped mean square of Gaussian noise, divided out so the estimate is unbiased.
pub(crate) const CLIPPED_SECOND_MOMENT: f64 = 0.977_559_983_452_806_9;

/// One EMA step of a noise variance `var` with deviation `d`: winsorised at `CLIP_K` σ once
/// there is a σ to clip against (a zero variance — noise-free data — takes `d²` as it comes).
#[inline]
fn noise_step(var: f64, d: f64, alpha: f64) -> f64 {
    let d2 = d * d;
    let limit = CLIP_K * CLIP_K * var;
    if var > 0.0 && d2 > limit {
        var + alpha * (limit / CLIPPED_SECOND_MOMENT - var)
    } else if var > 0.0 {
        var + alpha * (d2 / CLIPPED_SECOND_MOMENT - var)
    } else {
        var + alpha * (d2 - var)
    }
}

/// Per-channel running baselines and per-signal idle noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZeroTracker {
    alpha: f64,
    baseline: Vec<f64>,
    /// Idle-noise variance of each channel about its baseline (NaN before any sample; absent in
    /// checkpoints written before it existed, then re-estimated).
    #[serde(default, with = "nan_vec_as_null")]
    var: Vec<f64>,
    started: bool,
}

/// A `Vec<f64>` whose NaNs are `null` in JSON.
mod nan_vec_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(x.iter().map(|v| (!v.is_nan()).then_some(*v)))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Option<f64>>::deserialize(d)?
            .into_iter()
            .map(|v| v.unwrap_or(f64::NAN))
            .collect())
    }
}

/// Median and 1.4826·MAD of the finite values of `xs` (`None` when there are none).
fn median_mad(xs: &[f64]) -> Option<(f64, f64)> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let m = v.len() / 2;
    let med = *v.select_nth_unstable_by(m, f64::total_cmp).1;
    let mut d: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
    let mad = *d.select_nth_unstable_by(m, f64::total_cmp).1;
    Some((med, 1.4826 * mad))
}

impl ZeroTracker {
    /// `time_constant_s` at `sample_rate_hz`, for `channels` channels.
    pub fn new(channels: usize, time_constant_s: f64, sample_rate_hz: f64) -> Self {
        Self {
            alpha: 1.0 / (time_constant_s * sample_rate_hz).max(1.0),
            baseline: vec![0.0; channels],
            var: vec![f64::NAN; channels],
            started: false,
        }
    }

    pub fn started(&self) -> bool {
        self.started
    }

    /// Start every baseline at the median of the channel's valid samples, its noise variance at
    /// their (1.4826·MAD)² (both robust to a vehicle crossing the first block).
    pub fn start(&mut self, per_channel: &[Vec<f64>]) {
        self.var.resize(self.baseline.len(), f64::NAN);
        for ((b, var), xs) in self.baseline.iter_mut().zip(&mut self.var).zip(per_channel) {
            if let Some((med, s)) = median_mad(xs) {
                *b = med;
                *var = s * s;
            }
        }
        self.started = true;
    }

    /// Feed one idle sample of channel `ci`.
    #[inline]
    pub fn update(&mut self, ci: usize, x: f64) {
        if x.is_finite() {
            let d = x - self.baseline[ci];
            self.baseline[ci] += self.alpha * d;
            let var = &mut self.var[ci];
            *var = if var.is_nan() {
                d * d
            } else {
                noise_step(*var, d, self.alpha)
            };
        }
    }

    /// Idle-noise σ of channel `ci` in its own units (NaN before any idle sample).
    #[inline]
    pub fn sigma(&self, ci: usize) -> f64 {
        self.var.get(ci).map_or(f64::NAN, |v| v.sqrt())
    }

    /// Set channel `ci`'s baseline to `x` (finite only): the engine re-levels a lane whose zero
    /// levels could not follow the gauges' drift because the lane never went idle.
    pub(crate) fn relevel(&mut self, ci: usize, x: f64) {
        if let Some(b) = self.baseline.get_mut(ci)
            && x.is_finite()
        {
            *b = x;
        }
    }

    /// Baseline of channel `ci`.
    #[inline]
    pub fn baseline(&self, ci: usize) -> f64 {
        self.baseline[ci]
    }

    pub fn reset(&mut self) {
        self.started = false;
    }

    /// Continue from a saved tracker's baselines (its time constant is not taken: the
    /// configuration decides it). `false`, and nothing changed, when the channel counts differ.
    pub fn continue_from(&mut self, saved: &Self) -> bool {
        if saved.baseline.len() != self.baseline.len() {
            return false;
        }
        self.baseline.clone_from(&saved.baseline);
        self.var = if saved.var.len() == self.baseline.len() {
            saved.var.clone()
        } else {
            vec![f64::NAN; self.baseline.len()]
        };
        self.started = saved.started;
        true
    }
}

/// What a restarted engine needs to continue exactly where an uninterrupted one would be, at a
/// block boundary where no event is open ([`super::WimEngine::zero_state`]): the zero levels,
/// each lane's idle noise and its running reduced-χ² reference (the POOR_FIT flag), and the
/// stream position (global sample index, expected next block seq).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZeroState {
    pub zero: ZeroTracker,
    /// Per lane, in site order.
    pub noise: Vec<NoiseTracker>,
    /// Per lane: (sum, count) of the reduced χ² of the fits not flagged POOR_FIT.
    pub chi2: Vec<(f64, u64)>,
    /// Global index of the next sample.
    pub next_index: u64,
    pub expected_seq: Option<u64>,
    /// The latest reading of the site's temperature sensor from the temperature topic, so a
    /// restarted engine still knows the deck temperature until the next reading.
    #[serde(default)]
    pub temperature: Option<crate::model::TemperatureReading>,
    /// End of the last block, ns (a gap after it longer than the zero levels' time constant
    /// restarts them).
    #[serde(default)]
    pub last_end_ns: Option<i64>,
}

/// Running variance of an idle signal about its running mean (EMA of both), so a slowly
/// recovering offset does not count as noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseTracker {
    alpha: f64,
    mean: f64,
    /// NaN before the first sample (JSON `null`).
    #[serde(with = "nan_as_null")]
    var: f64,
}

/// An `f64` that may be NaN, as `null` in JSON (which has no NaN).
pub(crate) mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_nan() {
            s.serialize_none()
        } else {
            s.serialize_some(x)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

impl NoiseTracker {
    pub fn new(time_constant_s: f64, sample_rate_hz: f64) -> Self {
        Self {
            alpha: 1.0 / (time_constant_s * sample_rate_hz).max(1.0),
            mean: 0.0,
            var: f64::NAN,
        }
    }

    /// Robust start: median and (1.4826·MAD)² of the samples.
    pub fn start(&mut self, xs: &[f64]) {
        if let Some((med, s)) = median_mad(xs) {
            self.mean = med;
            self.var = s * s;
        }
    }

    #[inline]
    pub fn update(&mut self, x: f64) {
        if x.is_finite() {
            if self.var.is_nan() {
                self.mean = x;
                self.var = 0.0;
            } else {
                let d = x - self.mean;
                self.mean += self.alpha * d;
                self.var = noise_step(self.var, d, self.alpha);
            }
        }
    }

    /// Current variance (NaN before any sample).
    pub fn variance(&self) -> f64 {
        self.var
    }

    /// Continue from a saved tracker's mean and variance (the time constant stays this one's).
    pub fn continue_from(&mut self, saved: &Self) {
        self.mean = saved.mean;
        self.var = saved.var;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn baseline_follows_a_step_with_the_ema_time_constant() {
        // EMA after n samples of a unit step: 1 − (1 − α)^n; with τ·fs = 512 samples and n = 512,
        // 1 − (1 − 1/512)^512 = 0.63252 (≈ 1 − 1/e).
        let mut z = ZeroTracker::new(1, 1.0, 512.0);
        z.start(&[vec![0.0; 10]]);
        for _ in 0..512 {
            z.update(0, 1.0);
        }
        let expected = 1.0 - (1.0 - 1.0 / 512.0f64).powi(512);
        assert!((z.baseline(0) - expected).abs() < 1e-12);
        assert!((expected - 0.632_52).abs() < 1e-4);
    }

    #[test]
    fn start_uses_the_median_and_ignores_a_passing_vehicle() {
        // 400 samples at 5 plus a 100-sample bump to 50: the median stays 5.
        let mut xs = vec![5.0; 400];
        xs.extend(vec![50.0; 100]);
        let mut z = ZeroTracker::new(1, 1.0, 512.0);
        z.start(&[xs]);
        assert_eq!(z.baseline(0), 5.0);
    }

    #[test]
    fn trackers_round_trip_through_json_bit_exactly() {
        let mut z = ZeroTracker::new(2, 2.0, 512.0);
        z.start(&[vec![1.0 / 3.0, 0.1], vec![-7.25e-6]]);
        z.update(0, 0.7);
        let back: ZeroTracker = serde_json::from_str(&serde_json::to_string(&z).unwrap()).unwrap();
        assert_eq!(back, z);
        // A noise tracker before its first sample holds NaN, which JSON cannot: it is `null`.
        let fresh = NoiseTracker::new(2.0, 512.0);
        let text = serde_json::to_string(&fresh).unwrap();
        assert!(text.contains("null"), "{text}");
        let back: NoiseTracker = serde_json::from_str(&text).unwrap();
        assert!(back.variance().is_nan());
        let mut t = NoiseTracker::new(2.0, 512.0);
        t.start(&[1.0, 2.0, 4.0]);
        t.update(1.0 / 3.0);
        let back: NoiseTracker = serde_json::from_str(&serde_json::to_string(&t).unwrap()).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn the_clip_constant_is_the_clipped_gaussian_second_moment() {
        // Closed form with signal::special's Φ (erfc-based, ~1e-7) and φ.
        let c = CLIP_K;
        let phi = (-0.5 * c * c).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let cdf = crate::signal::special::normal_cdf(c);
        let m = (2.0 * cdf - 1.0) - 2.0 * c * phi + 2.0 * c * c * (1.0 - cdf);
        assert!((m - CLIPPED_SECOND_MOMENT).abs() < 1e-6, "{m}");
    }

    #[test]
    fn the_winsorised_noise_is_unbiased_on_gaussian_noise_and_ignores_a_slow_ramp() {
        // 200,000 samples of N(0, 2²) through a τ·fs = 1024 EMA from σ = 2: the mean of σ² over
        // the last 100,000 samples within 2 % of 4 (the EMA's own spread is √(α/2) ≈ 2 % per
        // sample, averaged over ~100 time constants → ~0.3 %).
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(5);
        let n = Normal::new(0.0, 2.0).unwrap();
        let mut t = NoiseTracker::new(2.0, 512.0);
        t.start(&[-2.0, 0.0, 2.0]);
        let mut acc = 0.0;
        for i in 0..200_000 {
            t.update(n.sample(&mut rng));
            if i >= 100_000 {
                acc += t.variance();
            }
        }
        let mean_var = acc / 100_000.0;
        assert!((mean_var / 4.0 - 1.0).abs() < 0.02, "{mean_var}");
        // A vehicle's response rising from 0 to 8 σ over 60 samples on that noise (a light truck
        // entering below the trigger level): σ grows by less than 20 % (≈ 12 % expected: at most
        // (1 + 5.4 α) per sample above 2.5 σ; the unclipped update grows it by ≈ 47 %, and faster
        // the higher the ramp goes — the runaway).
        let before = t.variance().sqrt();
        for k in 0..60 {
            t.update(16.0 * f64::from(k) / 60.0 + n.sample(&mut rng));
        }
        let after = t.variance().sqrt();
        assert!(after / before < 1.20, "{before} → {after}");
    }

    #[test]
    fn noise_start_recovers_gaussian_sigma() {
        // MAD × 1.4826 estimates σ of Gaussian noise; 20 000 samples → within 3 %.
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(9);
        let n = Normal::new(0.0, 2.0).unwrap();
        let xs: Vec<f64> = (0..20_000).map(|_| n.sample(&mut rng)).collect();
        let mut t = NoiseTracker::new(1.0, 512.0);
        t.start(&xs);
        assert!(
            (t.variance().sqrt() - 2.0).abs() < 0.06,
            "{}",
            t.variance().sqrt()
        );
    }
}
