//! Edge validation of sample blocks: the one place where a block from a recording or a live feed
//! is checked against the site and the clock before anything downstream sees it.
//!
//! Why here: a block with NaN, ±Inf or 1e30 samples, with 7 or 200,000 samples per channel, or
//! whose time runs backwards (or far ahead of the wall clock) decodes fine as protobuf but is not
//! data — downstream it poisons filters, zero levels and, for a future-dated block, the daemon's
//! checkpoint. [`BlockValidator`] refuses such a block, counts it by [`RefusalReason`] (the counts
//! are shared, [`RefusalCounts`], so the daemon can export them as metrics) and logs it,
//! summarised: the 1st, 10th, 100th, … refusal of each reason is logged with the running count.
//! The limits are [`BlockLimits`], documented in `docs/mcap.md` ("Block validation") and
//! `docs/tcp-feed.md`. The clock is passed in (`now_ns`), so the checks are deterministic in tests.
//!
//! Samples the logger marked invalid are not checked: their value means nothing and the weighing
//! engine never uses it. A saturated-but-plausible sample (a strain gauge at its range) is the
//! engine's business (`[wim] saturation_level`, per sample); the edge bounds here are far above
//! any sensor's range and only catch values that cannot be a measurement. They follow each
//! channel's own scale (issue 14: a logger exports its own units, peaks of 0.1–1.0, which an
//! absolute strain bound of 0.1 refused): the physical bound divided by the channel's
//! `scale_to_si`, or, when the site gives the logger's full scale (`[wim] saturation_level`, in
//! the channels' own units, which also covers a scale nobody knows), ten times that full scale —
//! a logger cannot write a valid sample beyond its range.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::config::{ChannelKind, Site};
use crate::model::{Block, NS_PER_S};

/// The documented limits of [`BlockValidator`].
#[derive(Debug, Clone, PartialEq)]
pub struct BlockLimits {
    /// A block starting more than this far ahead of the wall clock is refused (`future_dated`), s.
    pub future_margin_s: f64,
    /// A block may start this much before the end of the previous accepted block (clock jitter);
    /// more overlap — or a time going backwards, or a repeated block — is refused
    /// (`time_backwards`), s.
    pub overlap_tolerance_s: f64,
    /// Largest |strain| (plain ratio) of a valid sample: 0.1 = 100,000 µε, no material survives it.
    /// In a channel's own units the bound is this over its `scale_to_si` (see [`Self::bound`]).
    pub max_abs_strain: f64,
    /// Largest |acceleration| of a valid sample, m/s² (10,000 m/s² ≈ 1,000 g).
    pub max_abs_acceleration_mps2: f64,
    /// Largest |deflection| of a valid sample, m.
    pub max_abs_deflection_m: f64,
    /// With the logger's full scale known (`[wim] saturation_level`, channels' own units), a
    /// strain sample beyond this many full scales is refused instead.
    pub full_scales: f64,
}

impl BlockLimits {
    /// The plausibility bound of a valid sample of `channel`, in the channel's own units: the
    /// physical bound of its kind over its `scale_to_si` (so a channel in µε, in logger units of
    /// 1e-4 strain or in strain gets the same physical bound), or — for strain, when the site
    /// gives the logger's full scale `saturation_level` — `full_scales` times that full scale.
    pub(crate) fn bound(
        &self,
        channel: &crate::config::Channel,
        saturation_level: Option<f64>,
    ) -> f64 {
        let physical = match channel.kind {
            ChannelKind::Strain => self.max_abs_strain,
            ChannelKind::Acceleration => self.max_abs_acceleration_mps2,
            ChannelKind::Deflection => self.max_abs_deflection_m,
        };
        let full_scale = saturation_level.filter(|s| s.is_finite() && *s > 0.0);
        match (channel.kind, full_scale) {
            (ChannelKind::Strain, Some(s)) => self.full_scales * s,
            _ if channel.scale_to_si.is_finite() && channel.scale_to_si > 0.0 => {
                physical / channel.scale_to_si
            }
            _ => physical,
        }
    }
}

impl Default for BlockLimits {
    fn default() -> Self {
        Self {
            future_margin_s: 60.0,
            overlap_tolerance_s: 0.01,
            max_abs_strain: 0.1,
            max_abs_acceleration_mps2: 1e4,
            max_abs_deflection_m: 10.0,
            full_scales: 10.0,
        }
    }
}

/// Why a block was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RefusalReason {
    /// The block's sample rate is not the site's.
    SampleRate,
    /// The block's channels are not the site's channels in the site's order.
    Channels,
    /// The samples per channel differ from the site's block length.
    SampleCount,
    /// A sample marked valid is NaN or infinite.
    NonFinite,
    /// A sample marked valid exceeds the physical plausibility bound of its channel kind.
    Saturated,
    /// The block starts before the end of the previous accepted block (time went backwards, the
    /// block overlaps it, or it is a repeat).
    TimeBackwards,
    /// The block starts more than the margin ahead of the wall clock.
    FutureDated,
}

impl RefusalReason {
    /// Every reason, in the order of the checks.
    pub(crate) const ALL: [RefusalReason; 7] = [
        RefusalReason::SampleRate,
        RefusalReason::Channels,
        RefusalReason::SampleCount,
        RefusalReason::NonFinite,
        RefusalReason::Saturated,
        RefusalReason::TimeBackwards,
        RefusalReason::FutureDated,
    ];

    /// The reason as a metric label / JSON key.
    pub(crate) fn as_str(self) -> &'static str {
        match self {
            RefusalReason::SampleRate => "sample_rate",
            RefusalReason::Channels => "channels",
            RefusalReason::SampleCount => "sample_count",
            RefusalReason::NonFinite => "non_finite",
            RefusalReason::Saturated => "saturated",
            RefusalReason::TimeBackwards => "time_backwards",
            RefusalReason::FutureDated => "future_dated",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// A refused block: the reason and a sentence naming the offending value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("block seq {seq} at {start_ns} ns refused ({}): {detail}", reason.as_str())]
pub struct Refusal {
    pub reason: RefusalReason,
    pub seq: u64,
    pub start_ns: i64,
    pub detail: String,
}

/// Refused blocks by reason; shared between the validator and whoever exports metrics.
#[derive(Debug, Default)]
pub struct RefusalCounts {
    counts: [AtomicU64; 7],
}

impl RefusalCounts {
    /// Blocks refused for `reason` so far.
    pub(crate) fn get(&self, reason: RefusalReason) -> u64 {
        self.counts[reason.index()].load(Ordering::Relaxed)
    }

    /// Blocks refused for any reason.
    pub fn total(&self) -> u64 {
        RefusalReason::ALL.iter().map(|r| self.get(*r)).sum()
    }

    /// The non-zero counts by reason label.
    pub fn snapshot(&self) -> BTreeMap<&'static str, u64> {
        RefusalReason::ALL
            .iter()
            .map(|r| (r.as_str(), self.get(*r)))
            .filter(|(_, n)| *n > 0)
            .collect()
    }

    fn bump(&self, reason: RefusalReason) -> u64 {
        self.counts[reason.index()].fetch_add(1, Ordering::Relaxed) + 1
    }
}

/// Checks blocks against a site, the limits, the previous accepted block and the wall clock.
#[derive(Debug, Clone)]
pub struct BlockValidator {
    sample_rate_hz: u32,
    block_samples: usize,
    /// Site channel ids in order, with the plausibility bound of each.
    channels: Vec<(u16, f32)>,
    future_margin_ns: i64,
    overlap_tolerance_ns: i64,
    /// Start and end (ns) of the last accepted block.
    previous: Option<(i64, i64)>,
    counts: Arc<RefusalCounts>,
    source: String,
}

impl BlockValidator {
    /// A validator for `site`'s blocks; `source` names the stream in log lines.
    pub fn new(site: &Site, limits: &BlockLimits, source: &str) -> Self {
        let channels = site
            .channels
            .iter()
            .map(|c| (c.id, limits.bound(c, site.wim.saturation_level) as f32))
            .collect();
        Self {
            sample_rate_hz: site.sample_rate_hz,
            block_samples: site.block_samples,
            channels,
            future_margin_ns: (limits.future_margin_s * NS_PER_S as f64) as i64,
            overlap_tolerance_ns: (limits.overlap_tolerance_s * NS_PER_S as f64) as i64,
            previous: None,
            counts: Arc::new(RefusalCounts::default()),
            source: source.to_string(),
        }
    }

    /// The shared refusal counts (for metrics and summaries).
    pub fn counts(&self) -> Arc<RefusalCounts> {
        Arc::clone(&self.counts)
    }

    /// Count into `counts` instead of counts of its own (the daemon shares one set between the
    /// source's validator, which is rebuilt on a reconnection, and `/metrics`).
    pub fn with_counts(mut self, counts: Arc<RefusalCounts>) -> Self {
        self.counts = counts;
        self
    }

    /// Check `block` at wall-clock time `now_ns`. An accepted block becomes the previous block;
    /// a refused one is counted and logged (summarised) and leaves the previous block unchanged.
    pub fn check(&mut self, block: &Block, now_ns: i64) -> Result<(), Refusal> {
        match self.inspect(block, now_ns) {
            Ok(()) => {
                self.previous = Some((
                    block.start_ns,
                    block.start_ns.saturating_add(block.duration_ns()),
                ));
                Ok(())
            }
            Err(refusal) => {
                let n = self.counts.bump(refusal.reason);
                // The 1st, 10th, 100th, … of each reason: a flood costs a handful of lines.
                if is_power_of_ten(n) {
                    tracing::warn!(
                        source = %self.source,
                        reason = refusal.reason.as_str(),
                        refused_so_far = n,
                        "{refusal}"
                    );
                }
                Err(refusal)
            }
        }
    }

    /// The checks alone, without counting or remembering the block.
    pub fn inspect(&self, block: &Block, now_ns: i64) -> Result<(), Refusal> {
        let refuse = |reason, detail: String| {
            Err(Refusal {
                reason,
                seq: block.seq,
                start_ns: block.start_ns,
                detail,
            })
        };
        if block.sample_rate_hz != self.sample_rate_hz {
            return refuse(
                RefusalReason::SampleRate,
                format!(
                    "sample rate {} Hz, the site's is {} Hz",
                    block.sample_rate_hz, self.sample_rate_hz
                ),
            );
        }
        if block.channels.len() != self.channels.len() {
            return refuse(
                RefusalReason::Channels,
                format!(
                    "{} channels, the site has {}",
                    block.channels.len(),
                    self.channels.len()
                ),
            );
        }
        if let Some((k, c)) = block
            .channels
            .iter()
            .enumerate()
            .find(|(k, c)| c.channel != self.channels[*k].0)
        {
            return refuse(
                RefusalReason::Channels,
                format!(
                    "channel {} at position {k}, the site's is {}",
                    c.channel, self.channels[k].0
                ),
            );
        }
        if let Some(c) = block
            .channels
            .iter()
            .find(|c| c.samples.len() != self.block_samples || c.valid.len() != c.samples.len())
        {
            return refuse(
                RefusalReason::SampleCount,
                format!(
                    "channel {} has {} samples, the site's block length is {}",
                    c.channel,
                    c.samples.len(),
                    self.block_samples
                ),
            );
        }
        for (c, &(_, bound)) in block.channels.iter().zip(&self.channels) {
            for (i, (&x, &v)) in c.samples.iter().zip(&c.valid).enumerate() {
                if !v {
                    continue;
                }
                if !x.is_finite() {
                    return refuse(
                        RefusalReason::NonFinite,
                        format!("channel {} sample {i} is {x}", c.channel),
                    );
                }
                if x.abs() > bound {
                    return refuse(
                        RefusalReason::Saturated,
                        format!(
                            "channel {} sample {i} is {x:e}, beyond the plausibility bound {bound:e}",
                            c.channel
                        ),
                    );
                }
            }
        }
        if let Some((prev_start, prev_end)) = self.previous
            && block.start_ns < prev_end.saturating_sub(self.overlap_tolerance_ns)
        {
            return refuse(
                RefusalReason::TimeBackwards,
                format!(
                    "it starts {:.3} s before the end of the previous block (which started at \
                     {prev_start} ns)",
                    (prev_end - block.start_ns) as f64 / 1e9
                ),
            );
        }
        if block.start_ns > now_ns.saturating_add(self.future_margin_ns) {
            return refuse(
                RefusalReason::FutureDated,
                format!(
                    "it starts {:.1} s ahead of the wall clock (the margin is {:.0} s)",
                    (block.start_ns - now_ns) as f64 / 1e9,
                    self.future_margin_ns as f64 / 1e9
                ),
            );
        }
        Ok(())
    }
}

fn is_power_of_ten(mut n: u64) -> bool {
    while n >= 10 && n.is_multiple_of(10) {
        n /= 10;
    }
    n == 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ChannelSamples;

    const T0: i64 = 1_797_192_000 * NS_PER_S;

    fn site() -> Site {
        Site::default_site()
    }

    fn block(site: &Site, seq: u64, start_ns: i64) -> Block {
        Block {
            seq,
            start_ns,
            sample_rate_hz: site.sample_rate_hz,
            channels: site
                .channels
                .iter()
                .map(|c| ChannelSamples::all_valid(c.id, vec![1e-6; site.block_samples]))
                .collect(),
            temperature_c: Some(12.0),
            temperature_age_s: Some(1.0),
        }
    }

    fn validator(site: &Site) -> BlockValidator {
        BlockValidator::new(site, &BlockLimits::default(), "test")
    }

    /// A good stream passes; one of each bad kind is refused with its reason and counted, and a
    /// refused block does not become the previous block.
    #[test]
    fn refuses_each_bad_kind_and_counts_it() {
        let s = site();
        let mut v = validator(&s);
        let now = T0 + 3600 * NS_PER_S;
        let step = NS_PER_S * s.block_samples as i64 / i64::from(s.sample_rate_hz);
        assert_eq!(v.check(&block(&s, 0, T0), now), Ok(()));
        assert_eq!(v.check(&block(&s, 1, T0 + step), now), Ok(()));
        let t = T0 + 2 * step;
        let mut cases: Vec<(RefusalReason, Block)> = Vec::new();
        for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut b = block(&s, 2, t);
            b.channels[3].samples[17] = x;
            cases.push((RefusalReason::NonFinite, b));
        }
        let mut b = block(&s, 2, t);
        b.channels[0].samples[0] = 1e30;
        cases.push((RefusalReason::Saturated, b));
        for n in [7, 200_000] {
            let mut b = block(&s, 2, t);
            for c in &mut b.channels {
                c.samples = vec![0.0; n];
                c.valid = vec![true; n];
            }
            cases.push((RefusalReason::SampleCount, b));
        }
        let mut b = block(&s, 2, t);
        b.sample_rate_hz = 256;
        cases.push((RefusalReason::SampleRate, b));
        let mut b = block(&s, 2, t);
        b.channels.pop();
        cases.push((RefusalReason::Channels, b));
        let mut b = block(&s, 2, t);
        b.channels.swap(0, 1);
        cases.push((RefusalReason::Channels, b));
        // Backwards, a repeat of the previous block, and an overlap of 20 ms.
        cases.push((RefusalReason::TimeBackwards, block(&s, 2, T0)));
        cases.push((RefusalReason::TimeBackwards, block(&s, 1, T0 + step)));
        cases.push((RefusalReason::TimeBackwards, block(&s, 2, t - 20_000_000)));
        // 61 s ahead of the wall clock.
        cases.push((
            RefusalReason::FutureDated,
            block(&s, 2, now + 61 * NS_PER_S),
        ));
        for (reason, b) in &cases {
            let err = v.check(b, now).expect_err("must be refused");
            assert_eq!(err.reason, *reason, "{err}");
        }
        let counts = v.counts();
        assert_eq!(counts.get(RefusalReason::NonFinite), 3);
        assert_eq!(counts.get(RefusalReason::SampleCount), 2);
        assert_eq!(counts.get(RefusalReason::Channels), 2);
        assert_eq!(counts.get(RefusalReason::TimeBackwards), 3);
        assert_eq!(counts.get(RefusalReason::FutureDated), 1);
        assert_eq!(counts.total(), cases.len() as u64);
        // The refusals left the previous block at seq 1: the true next block is fine, and so is
        // 5 ms of overlap (clock jitter within the tolerance) and a block 59 s ahead.
        assert_eq!(v.check(&block(&s, 2, t - 5_000_000), now), Ok(()));
        assert_eq!(v.check(&block(&s, 3, now + 59 * NS_PER_S), now), Ok(()));
        // The next block after a seq gap (an imported event's next run) is fine.
        assert_eq!(
            v.check(
                &block(&s, 6, now + 59 * NS_PER_S + 2 * NS_PER_S),
                now + 62 * NS_PER_S
            ),
            Ok(())
        );
    }

    /// Samples the logger marked invalid are not judged by their value.
    #[test]
    fn invalid_samples_are_not_checked() {
        let s = site();
        let mut v = validator(&s);
        let mut b = block(&s, 0, T0);
        b.channels[2].samples[5] = f32::NAN;
        b.channels[2].valid[5] = false;
        b.channels[2].samples[6] = 1e30;
        b.channels[2].valid[6] = false;
        assert_eq!(v.check(&b, T0), Ok(()));
    }

    /// A long outage (forward jump) is accepted: only the wall clock bounds the future.
    #[test]
    fn forward_gaps_are_accepted() {
        let s = site();
        let mut v = validator(&s);
        let now = T0 + 400 * 86_400 * NS_PER_S;
        assert!(v.check(&block(&s, 0, T0), now).is_ok());
        assert!(
            v.check(&block(&s, 1, T0 + 365 * 86_400 * NS_PER_S), now)
                .is_ok()
        );
    }

    /// A logger-unit recording (issue 14: SiWIM exports its own units, a loaded truck peaks at
    /// 0.1–1.0, here 1 unit = 1e-4 strain on channels that say "microstrain") is accepted: the
    /// bound follows the channel's scale (0.1 strain over 1e-6 = 1e5 units), not the absolute
    /// 0.1 that refused every truck. Garbage is still refused, and a channel declared in plain
    /// strain keeps the 0.1 bound. With the logger's full scale known (`saturation_level` = 1.0
    /// unit) the bound is ten full scales: 9.5 passes, 10.5 is refused.
    #[test]
    fn the_bound_follows_each_channel_scale_and_logger_units_pass() {
        let s = site();
        let now = T0 + 3600 * NS_PER_S;
        let step = NS_PER_S * s.block_samples as i64 / i64::from(s.sample_rate_hz);
        let logger_block = |seq: u64, peak: f32| {
            let mut b = block(&s, seq, T0 + seq as i64 * step);
            for (k, c) in b.channels.iter_mut().enumerate() {
                let n = c.samples.len();
                for (i, x) in c.samples.iter_mut().enumerate() {
                    // A truck's half-sine in logger units, channel by channel 0.2–1.0 of `peak`.
                    let shape = (std::f32::consts::PI * i as f32 / n as f32).sin();
                    *x = 0.01 + peak * (0.2 + 0.05 * k as f32) * shape;
                }
            }
            b
        };
        let mut v = validator(&s);
        for (seq, peak) in [(0, 0.1), (1, 0.45), (2, 1.0)] {
            assert_eq!(
                v.check(&logger_block(seq, peak), now),
                Ok(()),
                "peak {peak}"
            );
        }
        let mut garbage = logger_block(3, 0.5);
        garbage.channels[5].samples[100] = 2e5;
        let err = v.check(&garbage, now).expect_err("2e5 units = 20 strain");
        assert_eq!(err.reason, RefusalReason::Saturated, "{err}");
        assert!(err.detail.contains("1e5"), "{}", err.detail);

        // The same numbers on a site whose channels are in strain: 0.45 strain is garbage.
        let mut strain_site = site();
        for c in &mut strain_site.channels {
            if c.kind == ChannelKind::Strain {
                c.scale_to_si = 1.0;
                c.units = "strain".into();
            }
        }
        let mut v = validator(&strain_site);
        let err = v
            .check(&logger_block(0, 0.45), now)
            .expect_err("beyond 0.1 strain");
        assert_eq!(err.reason, RefusalReason::Saturated);

        // The logger's full scale known: ten of them.
        let mut fs_site = site();
        fs_site.wim.saturation_level = Some(1.0);
        let mut v = validator(&fs_site);
        let mut b = logger_block(0, 1.0);
        b.channels[0].samples[3] = 9.5;
        assert_eq!(v.check(&b, now), Ok(()));
        let mut b = logger_block(1, 1.0);
        b.channels[0].samples[3] = -10.5;
        let err = v.check(&b, now).expect_err("beyond ten full scales");
        assert_eq!(err.reason, RefusalReason::Saturated);
    }

    #[test]
    fn decades() {
        let hits: Vec<u64> = (1..=1000).filter(|n| is_power_of_ten(*n)).collect();
        assert_eq!(hits, vec![1, 10, 100, 1000]);
    }
}
