//! The event: one lane's samples while something crosses the bridge, as the weighing stages read
//! them.
//!
//! [`super::split`] decides where an event starts and ends (global sample indices); this module
//! holds what the stages after it need from that window as plain values: the lane's weighing and
//! FAD samples with the zero levels removed, the FAD pair with the logger's declared low-pass
//! equalised out (`signal::equalise`, when the site declares it), the detector's band-pass of
//! that pair, the
//! acceleration source's samples, the deck temperature and the clock that turns sample indices
//! into time. Its first check (dead and flat channels, invalid samples → the weighing sum) and
//! the cross-talk comparison between lanes live here too, because they read only the event (and,
//! for the dead-channel test, each channel's own history: [`ChannelHistory`]).
//!
//! A channel is dead when it is flat, or when it shows only its own noise in an event where its
//! history says it should respond clearly — never because it is small: a far-edge gauge at 2 % of
//! the largest channel's range, or a channel in other units, is as alive as any other.

use super::Reject;
use super::axles::{self, AxleParams};
use super::offset::ZeroTracker;
use super::split::SampleRing;
use crate::model::{NS_PER_S, RejectReason, WarningFlags};
use crate::signal::equalise::Equaliser;

/// Sample index ↔ time: the latest block's first global index and its time stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clock {
    pub index: u64,
    pub ns: i64,
    pub fs: f64,
}

impl Clock {
    /// Time of (fractional) global sample `idx`, ns.
    pub fn time_ns(&self, idx: f64) -> i64 {
        self.ns + ((idx - self.index as f64) * NS_PER_S as f64 / self.fs).round() as i64
    }
}

/// One lane's samples of an event, zero levels removed (invalid samples as 0, with their count
/// per channel), the FAD pair equalised when the site declares its logger's low-pass, and the
/// detector's band-pass of that pair: extracted once per event for the cross-talk check and the
/// weighing.
#[derive(Debug, Clone)]
pub struct LaneSamples {
    pub weigh: Vec<(Vec<f64>, usize)>,
    /// The FAD samples as the logger wrote them (the channel checks and the stored signals read
    /// these).
    pub fad: [(Vec<f64>, usize); 2],
    /// The FAD pair with the logger's low-pass equalised out ([`Equaliser`]), `None` when the
    /// site declares no filter (then [`Self::detector_fad`] is the raw pair).
    pub equalised: Option<[Vec<f64>; 2]>,
    /// Idle-noise σ of each weighing channel, then of the two FADs, in their own units (NaN when
    /// not yet known).
    pub sigma: Vec<f64>,
    /// [`axles::filtered`] of [`Self::detector_fad`].
    pub filtered: [Vec<f64>; 2],
}

/// How strong and how local a lane's response is over an event's samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ResponsePeaks {
    /// Highest band-passed FAD value.
    pub fad: f64,
    /// Largest |weighing sum|.
    pub sum: f64,
}

impl ResponsePeaks {
    /// FAD peak per unit weighing sum: FAD peaks are local (a wheel right over the gauge), so
    /// the lane that carries the vehicle has the larger one.
    fn locality(self) -> f64 {
        if self.sum > 0.0 {
            self.fad / self.sum
        } else {
            0.0
        }
    }

    /// Cross-talk: this response is the other lane's echo when its weighing sum is below
    /// `ratio` of the other's and its FAD peaks are less local.
    pub fn is_echo_of(self, other: ResponsePeaks, ratio: f64) -> bool {
        self.sum < ratio * other.sum && self.locality() < other.locality()
    }
}

impl LaneSamples {
    /// Channels `weigh_idx` and `fad_idx` of `ring` on global samples `[start, end)`, less their
    /// zero levels, the FAD pair equalised by `eq` when the site declares its logger's filter;
    /// `None` when the samples are gone.
    pub fn extract(
        ring: &SampleRing,
        zero: &ZeroTracker,
        weigh_idx: &[usize],
        fad_idx: [usize; 2],
        (start, end): (u64, u64),
        p: &AxleParams,
        eq: Option<&Equaliser>,
    ) -> Option<Self> {
        let get = |ci: usize| ring.extract_offset(ci, start, end, zero.baseline(ci));
        let weigh = weigh_idx
            .iter()
            .map(|&ci| get(ci))
            .collect::<Option<Vec<_>>>()?;
        let fad = [get(fad_idx[0])?, get(fad_idx[1])?];
        // Invalid samples are zeros here, so the pair is finite and of one length: the
        // equaliser cannot fail on it (were it to, the raw pair is used).
        let equalised = eq.and_then(|e| e.apply_pair(&fad[0].0, &fad[1].0).ok());
        let filtered = match &equalised {
            Some(q) => [0, 1].map(|j| axles::filtered(&q[j], p)),
            None => [0, 1].map(|j| axles::filtered(&fad[j].0, p)),
        };
        let sigma = weigh_idx
            .iter()
            .chain(&fad_idx)
            .map(|&ci| zero.sigma(ci))
            .collect();
        Some(Self {
            weigh,
            fad,
            equalised,
            sigma,
            filtered,
        })
    }

    /// The FAD pair the detector, the joint fit and the speed read: equalised when the site
    /// declares its logger's low-pass, else as written.
    pub fn detector_fad(&self) -> [&[f64]; 2] {
        match &self.equalised {
            Some([a, b]) => [a, b],
            None => [&self.fad[0].0, &self.fad[1].0],
        }
    }

    /// The sum of the lane's weighing channels at every sample, each as it enters the lane's
    /// response (with its weight; a plain lane's plain sum).
    pub fn channel_sum(&self) -> Vec<f64> {
        let mut sum: Vec<f64> = Vec::new();
        for (x, _) in &self.weigh {
            if sum.is_empty() {
                sum = x.clone();
            } else {
                sum.iter_mut().zip(x).for_each(|(a, b)| *a += b);
            }
        }
        sum
    }

    /// The response's peaks, for the cross-talk check.
    pub fn response_peaks(&self) -> ResponsePeaks {
        let peak_sum = self
            .channel_sum()
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let top = self
            .filtered
            .iter()
            .flatten()
            .fold(0.0f64, |m, v| m.max(*v));
        ResponsePeaks {
            fad: top,
            sum: peak_sum,
        }
    }
}

/// One event of one lane, ready to weigh.
#[derive(Debug, Clone)]
pub struct Event {
    /// Lane id.
    pub lane: u8,
    /// Global sample indices `[start, end)`.
    pub start: u64,
    pub end: u64,
    pub samples: LaneSamples,
    /// The acceleration source's samples (zero level removed), when the lane has one.
    pub acceleration: Option<Vec<f64>>,
    /// Deck temperature, °C, when a fresh reading exists.
    pub temperature_c: Option<f64>,
    pub clock: Clock,
}

impl Event {
    /// Number of samples.
    pub fn len(&self) -> usize {
        (self.end - self.start) as usize
    }

    pub fn is_empty(&self) -> bool {
        self.end <= self.start
    }

    /// Time of the event's (fractional) sample `i`, ns.
    pub fn time_ns(&self, i: f64) -> i64 {
        self.clock.time_ns(self.start as f64 + i)
    }
}

/// The lane's weighing sum over an event, after the channel checks.
#[derive(Debug, Clone, PartialEq)]
pub struct WeighingSum {
    /// Sum of the live weighing channels, rescaled to the full channel set.
    pub sum: Vec<f64>,
    /// That rescaling: the channels' summed response share over the live ones' (from the
    /// history; n / n_alive before there is one).
    pub scale: f64,
    /// `DEAD_CHANNEL` and `INVALID_SAMPLES` as found.
    pub flags: WarningFlags,
    /// Each channel's (weighing, then the two FADs) peak |x| over the event and whether it was
    /// judged alive: what [`ChannelHistory::learn`] takes.
    pub peaks: Vec<f64>,
    pub alive: Vec<bool>,
    /// Peak |sum of all weighing channels| (before any is dropped).
    pub peak_sum: f64,
}

/// Events a channel history needs before it judges a noise-only channel dead.
pub const HISTORY_EVENTS: u32 = 5;

/// Each channel's share of its lane's response (peak |x| over the peak |weighing sum|) over past
/// events: what an event's response on that channel should be. Shares are dimensionless only
/// per channel, so channels in different units are fine.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChannelHistory {
    share: Vec<f64>,
    events: u32,
}

impl ChannelHistory {
    /// The response channel `c` should show when the lane's weighing sum peaks at `peak_sum`;
    /// `None` until [`HISTORY_EVENTS`] events were learnt.
    pub fn expected(&self, c: usize, peak_sum: f64) -> Option<f64> {
        (self.events >= HISTORY_EVENTS)
            .then(|| self.share.get(c).map(|s| s * peak_sum))
            .flatten()
            .filter(|e| e.is_finite())
    }

    /// Learn one event: each live channel's share (an exponential mean over about ten events).
    pub fn learn(&mut self, w: &WeighingSum) {
        let peak_sum = w.peak_sum;
        if !(peak_sum.is_finite() && peak_sum > 0.0) {
            return;
        }
        if self.share.len() != w.peaks.len() {
            self.share = vec![f64::NAN; w.peaks.len()];
        }
        for ((s, p), alive) in self.share.iter_mut().zip(&w.peaks).zip(&w.alive) {
            if *alive && p.is_finite() {
                let r = p / peak_sum;
                *s = if s.is_nan() { r } else { *s + 0.1 * (r - *s) };
            }
        }
        self.events = self.events.saturating_add(1);
    }
}

/// Peak |x| and range of a channel.
fn peak_range(x: &[f64]) -> (f64, f64) {
    let (lo, hi, pk) = x.iter().fold(
        (f64::INFINITY, f64::NEG_INFINITY, 0.0f64),
        |(lo, hi, pk), v| (lo.min(*v), hi.max(*v), pk.max(v.abs())),
    );
    (pk, hi - lo)
}

/// The event's channel checks. A channel (weighing or FAD) is dead when it is flat (no change at
/// all), half invalid (weighing; a FAD more than 20 % invalid rejects), or noise-only — its peak
/// below `k_sigma` × its own idle σ — while its `history` says it should have shown at least
/// twice that. A dead weighing channel is dropped and the sum rescaled by the channels' summed
/// shares over the live ones' (`DEAD_CHANNEL`); no live weighing channel or a dead FAD rejects;
/// any invalid sample flags `INVALID_SAMPLES`.
pub fn weighing_sum(
    samples: &LaneSamples,
    history: &ChannelHistory,
    k_sigma: f64,
) -> Result<WeighingSum, Reject> {
    let len = samples.fad[0].0.len();
    let nw = samples.weigh.len();
    let mut flags = WarningFlags::default();
    let mut invalid = 0usize;
    let mut full = vec![0.0; len];
    for (x, _) in &samples.weigh {
        full.iter_mut().zip(x).for_each(|(a, b)| *a += b);
    }
    let peak_sum = peak_range(&full).0;
    let channels = samples.weigh.iter().chain(samples.fad.iter());
    let mut peaks = Vec::with_capacity(nw + 2);
    let mut alive = Vec::with_capacity(nw + 2);
    for (c, (x, bad)) in channels.enumerate() {
        let (peak, range) = peak_range(x);
        let sigma = samples.sigma.get(c).copied().unwrap_or(f64::NAN);
        let noise_only = sigma.is_finite()
            && peak < k_sigma * sigma
            && history
                .expected(c, peak_sum)
                .is_some_and(|e| e >= 2.0 * k_sigma * sigma);
        let half_invalid = c < nw && *bad >= len / 2;
        peaks.push(peak);
        alive.push(!(range == 0.0 || !range.is_finite() || half_invalid || noise_only));
    }
    invalid += samples.weigh.iter().map(|c| c.1).sum::<usize>();
    let n_alive = alive[..nw].iter().filter(|a| **a).count();
    if n_alive == 0 {
        return Err(Reject::new(
            RejectReason::DeadChannel,
            "every weighing channel of the lane is dead or flat",
        ));
    }
    if n_alive < nw {
        flags.set(WarningFlags::DEAD_CHANNEL);
    }
    let scale = if n_alive == nw {
        1.0
    } else {
        let shares: Option<Vec<f64>> = (0..nw)
            .map(|c| history.expected(c, 1.0).filter(|s| *s > 0.0))
            .collect();
        match shares {
            Some(s) => {
                let live: f64 = (0..nw).filter(|c| alive[*c]).map(|c| s[c]).sum();
                s.iter().sum::<f64>() / live
            }
            None => nw as f64 / n_alive as f64,
        }
    };
    let sum: Vec<f64> = if n_alive == nw {
        full
    } else {
        let live: Vec<&Vec<f64>> = (0..nw)
            .filter(|c| alive[*c])
            .map(|c| &samples.weigh[c].0)
            .collect();
        (0..len)
            .map(|i| scale * live.iter().map(|x| x[i]).sum::<f64>())
            .collect()
    };
    let [(_, b1), (_, b2)] = &samples.fad;
    let (b1, b2) = (*b1, *b2);
    invalid += b1 + b2;
    if b1 > len / 5 || b2 > len / 5 {
        return Err(Reject::new(
            RejectReason::InvalidSamples,
            format!("FAD channels hold {b1}/{b2} invalid samples of {len}"),
        ));
    }
    if let Some(k) = (0..2).find(|k| !alive[nw + k]) {
        return Err(Reject::new(
            RejectReason::DeadChannel,
            format!(
                "FAD{} of the lane is flat or shows only its noise (peak {:.3e}, idle σ {:.3e})",
                k + 1,
                peaks[nw + k],
                samples.sigma.get(nw + k).copied().unwrap_or(f64::NAN)
            ),
        ));
    }
    if invalid > 0 {
        flags.set(WarningFlags::INVALID_SAMPLES);
    }
    Ok(WeighingSum {
        sum,
        scale,
        flags,
        peaks,
        alive,
        peak_sum,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lane(weigh: Vec<(Vec<f64>, usize)>, fad: [(Vec<f64>, usize); 2]) -> LaneSamples {
        let n = weigh.len() + 2;
        LaneSamples {
            weigh,
            fad,
            equalised: None,
            sigma: vec![f64::NAN; n],
            filtered: [Vec::new(), Vec::new()],
        }
    }

    /// A triangle pulse of height `h` over 40 samples plus ±`noise` alternating.
    fn pulse(h: f64, noise: f64) -> Vec<f64> {
        (0..40)
            .map(|i| {
                let t = 1.0 - (f64::from(i) - 20.0).abs() / 20.0;
                h * t + if i % 2 == 0 { noise } else { -noise }
            })
            .collect()
    }

    #[test]
    fn a_small_channel_is_alive_and_a_noise_only_one_is_dead_against_its_history() {
        // Three weighing channels: peaks 1.0, 1.0 and 0.02 (a far-edge gauge at 2 % of the
        // largest), each with idle σ 1e-4 (the small one's peak is 200 σ); FADs peak 0.5.
        let h = ChannelHistory::default();
        let mk = |third: Vec<f64>| {
            let mut s = lane(
                vec![(pulse(1.0, 0.0), 0), (pulse(1.0, 0.0), 0), (third, 0)],
                [(pulse(0.5, 0.0), 0), (pulse(0.5, 0.0), 0)],
            );
            s.sigma = vec![1e-4; 5];
            s
        };
        let small = mk(pulse(0.02, 0.0));
        let w = weighing_sum(&small, &h, 6.0).unwrap();
        assert_eq!(w.alive, vec![true; 5]);
        assert_eq!(w.scale, 1.0);
        assert!(!w.flags.has(WarningFlags::DEAD_CHANNEL));
        // Learn five such events: the small channel's share is 0.02 / 2.02.
        let mut h = ChannelHistory::default();
        for _ in 0..HISTORY_EVENTS {
            h.learn(&weighing_sum(&small, &h, 6.0).unwrap());
        }
        let share = h.expected(2, 1.0).unwrap();
        assert!((share - 0.02 / 2.02).abs() < 1e-12, "{share}");
        // Still alive with that history.
        assert!(
            !weighing_sum(&small, &h, 6.0)
                .unwrap()
                .flags
                .has(WarningFlags::DEAD_CHANNEL)
        );
        // Now it shows only noise (±2e-4 = 2 σ < 6 σ) where it should show 0.0198 (198 σ ≥ 12 σ):
        // dead, and the sum rescaled by the shares, (1 + 1 + 0.02)/(1 + 1) = 1.01 (by hand).
        let dead = mk(pulse(0.0, 2e-4));
        let w = weighing_sum(&dead, &h, 6.0).unwrap();
        assert_eq!(w.alive, vec![true, true, false, true, true]);
        assert!(w.flags.has(WarningFlags::DEAD_CHANNEL));
        assert!((w.scale - 2.02 / 2.0).abs() < 1e-9, "{}", w.scale);
        // Without a history the same noise-only channel cannot be told from a small one: alive.
        let w = weighing_sum(&dead, &ChannelHistory::default(), 6.0).unwrap();
        assert!(!w.flags.has(WarningFlags::DEAD_CHANNEL));
        // The test is in the channel's own units: the same event ×1e4 (σ too) gives the same.
        let mut big = mk(pulse(0.0, 2e-4));
        for (x, _) in big.weigh.iter_mut().chain(big.fad.iter_mut()) {
            x.iter_mut().for_each(|v| *v *= 1e4);
        }
        big.sigma = vec![1.0; 5];
        let w = weighing_sum(&big, &h, 6.0).unwrap();
        assert_eq!(w.alive, vec![true, true, false, true, true]);
    }

    #[test]
    fn a_flat_weighing_channel_is_dropped_and_the_sum_rescaled() {
        // Channels 0..10 and 10..0 (range 10) and a flat one (range 0 < 2 % of 10): the sum of
        // the two live ones is 10 everywhere, × 3/2 = 15 (by hand); DEAD_CHANNEL.
        let up: Vec<f64> = (0..10).map(f64::from).collect();
        let down: Vec<f64> = (0..10).map(|i| f64::from(10 - i)).collect();
        let fad = (up.clone(), 0);
        let s = lane(
            vec![(up.clone(), 0), (vec![0.5; 10], 0), (down, 0)],
            [fad.clone(), fad],
        );
        let w = weighing_sum(&s, &ChannelHistory::default(), 6.0).unwrap();
        assert_eq!(w.scale, 1.5);
        assert_eq!(w.sum, vec![15.0; 10]);
        assert!(w.flags.has(WarningFlags::DEAD_CHANNEL));
        assert!(!w.flags.has(WarningFlags::INVALID_SAMPLES));
    }

    #[test]
    fn invalid_and_flat_fad_channels_reject() {
        let up: Vec<f64> = (0..10).map(f64::from).collect();
        // 3 invalid of 10 on FAD2 (more than 10 / 5 = 2): invalid_samples.
        let s = lane(vec![(up.clone(), 0)], [(up.clone(), 0), (up.clone(), 3)]);
        let h = ChannelHistory::default();
        let r = weighing_sum(&s, &h, 6.0).unwrap_err();
        assert_eq!(r.reason, RejectReason::InvalidSamples);
        assert_eq!(r.detail, "FAD channels hold 0/3 invalid samples of 10");
        // 2 invalid pass, flagged.
        let s = lane(vec![(up.clone(), 0)], [(up.clone(), 0), (up.clone(), 2)]);
        assert!(
            weighing_sum(&s, &h, 6.0)
                .unwrap()
                .flags
                .has(WarningFlags::INVALID_SAMPLES)
        );
        // A flat FAD (however small or large): dead_channel.
        let s = lane(vec![(up.clone(), 0)], [(up, 0), (vec![1e-4; 10], 0)]);
        assert_eq!(
            weighing_sum(&s, &h, 6.0).unwrap_err().reason,
            RejectReason::DeadChannel
        );
    }

    #[test]
    fn an_echo_is_weaker_and_less_local() {
        let truck = ResponsePeaks {
            fad: 4.0,
            sum: 10.0,
        };
        // A third of the truck's sum, FAD peaks 0.2 per unit sum (the truck's: 0.4): 3.33 is not
        // below 0.3 × 10, so no echo at ratio 0.3; below 0.4 × 10, so an echo at 0.4.
        let echo = ResponsePeaks {
            fad: 0.666,
            sum: 3.33,
        };
        assert!(!echo.is_echo_of(truck, 0.3));
        assert!(echo.is_echo_of(truck, 0.4));
        // A light car with its own sharp FAD peaks (0.8 per unit sum) is not an echo.
        let car = ResponsePeaks { fad: 2.0, sum: 2.5 };
        assert!(!car.is_echo_of(truck, 0.3));
        assert!(!truck.is_echo_of(car, 0.3));
    }

    #[test]
    fn the_clock_counts_from_the_latest_block() {
        // Block at global index 1000, 5 s: index 1512 at 512 Hz is 1 s later; 1000.5 is
        // 976 562.5 ns later, rounded to 976 563.
        let c = Clock {
            index: 1000,
            ns: 5_000_000_000,
            fs: 512.0,
        };
        assert_eq!(c.time_ns(1512.0), 6_000_000_000);
        assert_eq!(c.time_ns(1000.5), 5_000_976_563);
    }
}
