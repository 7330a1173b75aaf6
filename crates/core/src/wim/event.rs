//! The event: one lane's samples while something crosses the bridge, as the weighing stages read
//! them.
//!
//! [`super::split`] decides where an event starts and ends (global sample indices); this module
//! holds what the stages after it need from that window as plain values: the lane's weighing and
//! FAD samples with the zero levels removed, the detector's band-pass of the FAD pair, the
//! acceleration source's samples, the deck temperature and the clock that turns sample indices
//! into time. Its first check (dead and flat channels, invalid samples → the weighing sum) and
//! the cross-talk comparison between lanes live here too, because they read only the event.

use super::Reject;
use super::axles::{self, AxleParams};
use super::offset::ZeroTracker;
use super::split::SampleRing;
use crate::model::{NS_PER_S, RejectReason, WarningFlags};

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
/// per channel), and the detector's band-pass of its FAD pair: extracted once per event for the
/// cross-talk check and the weighing.
#[derive(Debug, Clone)]
pub struct LaneSamples {
    pub weigh: Vec<(Vec<f64>, usize)>,
    pub fad: [(Vec<f64>, usize); 2],
    /// [`axles::filtered`] of the two FAD signals.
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
    /// zero levels; `None` when the samples are gone.
    pub fn extract(
        ring: &SampleRing,
        zero: &ZeroTracker,
        weigh_idx: &[usize],
        fad_idx: [usize; 2],
        (start, end): (u64, u64),
        p: &AxleParams,
    ) -> Option<Self> {
        let get = |ci: usize| ring.extract_offset(ci, start, end, zero.baseline(ci));
        let weigh = weigh_idx
            .iter()
            .map(|&ci| get(ci))
            .collect::<Option<Vec<_>>>()?;
        let fad = [get(fad_idx[0])?, get(fad_idx[1])?];
        let filtered = [0, 1].map(|j| axles::filtered(&fad[j].0, p));
        Some(Self {
            weigh,
            fad,
            filtered,
        })
    }

    /// The response's peaks, for the cross-talk check.
    pub fn response_peaks(&self) -> ResponsePeaks {
        let mut sum: Vec<f64> = Vec::new();
        for (x, _) in &self.weigh {
            if sum.is_empty() {
                sum = x.clone();
            } else {
                sum.iter_mut().zip(x).for_each(|(a, b)| *a += b);
            }
        }
        let peak_sum = sum.iter().fold(0.0f64, |m, v| m.max(v.abs()));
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
    /// Sum of the live weighing channels, rescaled to the full channel count.
    pub sum: Vec<f64>,
    /// That rescaling, n / n_alive.
    pub scale: f64,
    /// `DEAD_CHANNEL` and `INVALID_SAMPLES` as found.
    pub flags: WarningFlags,
}

/// The event's channel checks: a weighing channel that is flat (range below 2 % of the lane's
/// largest) or half invalid is dropped and the sum rescaled (`DEAD_CHANNEL`); no live weighing
/// channel, a FAD channel more than 20 % invalid or flat rejects; any invalid sample flags
/// `INVALID_SAMPLES`.
pub fn weighing_sum(samples: &LaneSamples) -> Result<WeighingSum, Reject> {
    let len = samples.fad[0].0.len();
    let mut flags = WarningFlags::default();
    let mut invalid = 0usize;
    let mut chans = Vec::new();
    for (x, bad) in &samples.weigh {
        invalid += bad;
        let range = x.iter().fold(f64::NEG_INFINITY, |m, v| m.max(*v))
            - x.iter().fold(f64::INFINITY, |m, v| m.min(*v));
        chans.push((x, *bad, range));
    }
    let max_range = chans.iter().map(|c| c.2).fold(0.0, f64::max);
    let alive: Vec<&Vec<f64>> = chans
        .iter()
        .filter(|c| c.1 < len / 2 && c.2 > 0.02 * max_range)
        .map(|c| c.0)
        .collect();
    if alive.is_empty() {
        return Err(Reject::new(
            RejectReason::DeadChannel,
            "every weighing channel of the lane is dead or flat",
        ));
    }
    if alive.len() < chans.len() {
        flags.set(WarningFlags::DEAD_CHANNEL);
    }
    let scale = chans.len() as f64 / alive.len() as f64;
    let sum: Vec<f64> = (0..len)
        .map(|i| scale * alive.iter().map(|c| c[i]).sum::<f64>())
        .collect();
    let [(fad1, b1), (fad2, b2)] = &samples.fad;
    let (b1, b2) = (*b1, *b2);
    invalid += b1 + b2;
    if b1 > len / 5 || b2 > len / 5 {
        return Err(Reject::new(
            RejectReason::InvalidSamples,
            format!("FAD channels hold {b1}/{b2} invalid samples of {len}"),
        ));
    }
    let range = |x: &[f64]| x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if range(fad1) < 1e-3 * range(&sum) || range(fad2) < 1e-3 * range(&sum) {
        return Err(Reject::new(
            RejectReason::DeadChannel,
            "a FAD channel of the lane is dead or flat",
        ));
    }
    if invalid > 0 {
        flags.set(WarningFlags::INVALID_SAMPLES);
    }
    Ok(WeighingSum { sum, scale, flags })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lane(weigh: Vec<(Vec<f64>, usize)>, fad: [(Vec<f64>, usize); 2]) -> LaneSamples {
        LaneSamples {
            weigh,
            fad,
            filtered: [Vec::new(), Vec::new()],
        }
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
        let w = weighing_sum(&s).unwrap();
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
        let r = weighing_sum(&s).unwrap_err();
        assert_eq!(r.reason, RejectReason::InvalidSamples);
        assert_eq!(r.detail, "FAD channels hold 0/3 invalid samples of 10");
        // 2 invalid pass, flagged.
        let s = lane(vec![(up.clone(), 0)], [(up.clone(), 0), (up.clone(), 2)]);
        assert!(
            weighing_sum(&s)
                .unwrap()
                .flags
                .has(WarningFlags::INVALID_SAMPLES)
        );
        // A FAD peak below 1e-3 of the sum's: dead_channel.
        let s = lane(vec![(up.clone(), 0)], [(up, 0), (vec![1e-4; 10], 0)]);
        assert_eq!(
            weighing_sum(&s).unwrap_err().reason,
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
