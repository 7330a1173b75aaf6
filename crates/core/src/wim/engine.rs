//! The streaming B-WIM engine: blocks in, vehicle records and rejected events out.
//!
//! [`WimEngine::push_block`] runs the stages of this room over every sample: zero-level tracking
//! ([`super::offset`]), per-lane triggers over a sample ring ([`super::split`]); when an event
//! closes it runs FAD axle detection ([`super::axles`]), speed ([`super::speed`]), strain Moses
//! ([`super::weigh`], dropping ghost axles of almost no load), the first natural frequency of the
//! free vibration after the vehicle (`signal::modal`) and acceleration Moses ([`super::accel`]),
//! and emits one [`WimOutput::Vehicle`] per vehicle (an event holding two vehicles separated by a
//! long gap is split) or a [`WimOutput::Rejected`] with its reason. An event that is only another
//! lane's cross-talk (the deck spreads a heavy truck's load across its width) is dropped.
//! Deterministic; bad data gives flags or rejections, never a panic.

use super::axles::{self, AxleParams};
use super::calibration::Calibration;
use super::fadfit::{self, FadFitParams};
use super::il::{InfluenceLine, lane_s, theoretical_strain};
use super::offset::{NoiseTracker, ZeroTracker};
use super::split::{LaneTrigger, SampleRing, TriggerEvent, TriggerParams};
use super::weigh::{self, MosesParams};
use super::{WimError, accel, speed};
use crate::config::{ChannelKind, Lane, Site, WimConfig};
use crate::model::{
    Block, EventSignals, NS_PER_S, RejectReason, RejectedEvent, VehicleRecord, VehicleTruth,
    WarningFlags, WeighResult,
};
use crate::signal::modal::{DampedFitParams, fit_damped_sinusoid};
use crate::signal::savgol::SavitzkyGolay;

/// What the engine emits.
#[derive(Debug, Clone, PartialEq)]
pub enum WimOutput {
    Vehicle {
        record: Box<VehicleRecord>,
        signals: Box<EventSignals>,
    },
    Rejected(RejectedEvent),
}

#[derive(Debug, Clone)]
struct LaneState {
    lane: Lane,
    trigger: LaneTrigger,
    noise: NoiseTracker,
    weigh_idx: Vec<usize>,
    fad_idx: [usize; 2],
    /// Lane coordinate of the two FAD sensors, m.
    fad_s: [f64; 2],
    /// Distance between the FAD sensors used for speed, m (geometric, or calibrated).
    fad_distance_m: f64,
    /// First-mode curvature at FAD1 over that at FAD2 (simply supported span: sin(πx/L)).
    fad_beta: f64,
    accel: Option<(usize, ChannelKind)>,
    strain_il: InfluenceLine,
    /// Theoretical strain line of the acceleration source channel (uncalibrated accel path).
    single_il: Option<InfluenceLine>,
    /// Calibrated acceleration line per unit v².
    accel_il: Option<InfluenceLine>,
    /// Calibrated acceleration lines per speed band, (band speed, line), increasing speed.
    accel_bands: Vec<(f64, InfluenceLine)>,
    calibrated: bool,
    chi2_sum: f64,
    chi2_n: u64,
    /// Last closed event range, for multiple presence across lanes.
    last_event: Option<(u64, u64)>,
}

/// One lane's samples of an event, zero levels removed (invalid samples as 0, with their count
/// per channel), and the detector's band-pass of its FAD pair: extracted once per event for the
/// cross-talk check and the weighing.
struct LaneSamples {
    weigh: Vec<(Vec<f64>, usize)>,
    fad: [(Vec<f64>, usize); 2],
    /// [`axles::filtered`] of the two FAD signals.
    filtered: [Vec<f64>; 2],
}

impl LaneSamples {
    /// (highest band-passed FAD value, largest |weighing sum|): how strong and how local the
    /// lane's response is.
    fn response_peaks(&self) -> (f64, f64) {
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
        (top, peak_sum)
    }
}

/// The B-WIM engine for one site.
#[derive(Debug, Clone)]
pub struct WimEngine {
    site: Site,
    cfg: WimConfig,
    fs: f64,
    lanes: Vec<LaneState>,
    ring: SampleRing,
    zero: ZeroTracker,
    expected_seq: Option<u64>,
    /// (global index, ns) of the latest block start.
    anchor: (u64, i64),
    temperature: Option<f64>,
    trig: TriggerParams,
    axle_p: AxleParams,
    fadfit: FadFitParams,
    moses: MosesParams,
    /// Second-derivative filter of acceleration B-WIM.
    sg: Option<SavitzkyGolay>,
    /// Per-sample lane sums of the block being walked (empty between blocks).
    scratch: Vec<f64>,
    /// The block being walked, channel-major, invalid samples as NaN (empty between blocks).
    block_vals: Vec<f32>,
}

impl WimEngine {
    /// An engine for `site`, with influence lines from `calibration` where it has them.
    pub fn new(site: &Site, calibration: Option<Calibration>) -> Result<Self, WimError> {
        let cfg = site.wim.clone();
        let fs = f64::from(site.sample_rate_hz);
        let l = site.bridge.length_m();
        let idx = |c: u16| site.channel_index(c).ok_or(WimError::UnknownChannel(c));
        if let Some(cal) = &calibration {
            cal.check_site(site)?;
        }
        let mut lanes = Vec::new();
        for lane in &site.lanes {
            let weigh_idx = lane
                .weighing_channels
                .iter()
                .map(|c| idx(*c))
                .collect::<Result<Vec<_>, _>>()?;
            let fad_idx = [idx(lane.fad_channels[0])?, idx(lane.fad_channels[1])?];
            let fad_s = [0, 1].map(|k| lane_s(lane.direction, l, site.channels[fad_idx[k]].x_m));
            let accel = match cfg.accel_sources.iter().find(|a| a.lane == lane.id) {
                Some(a) => {
                    let ci = idx(a.channel)?;
                    Some((ci, site.channels[ci].kind))
                }
                None => None,
            };
            let cal = calibration.as_ref().and_then(|c| c.lane(lane.id));
            let fad_distance_m = cal
                .and_then(|c| c.fad_distance_m)
                .filter(|d| d.is_finite() && *d > 0.0)
                .unwrap_or((fad_s[1] - fad_s[0]).abs());
            let strain_il = match cal {
                Some(c) => c.strain.clone(),
                None => theoretical_strain(site, lane.direction, &lane.weighing_channels, 0.01),
            };
            let single_il = accel
                .filter(|(_, k)| *k == ChannelKind::Strain)
                .map(|(ci, _)| {
                    theoretical_strain(site, lane.direction, &[site.channels[ci].id], 0.01)
                });
            lanes.push(LaneState {
                lane: lane.clone(),
                trigger: LaneTrigger::default(),
                noise: NoiseTracker::new(cfg.offset_time_constant_s, fs),
                weigh_idx,
                fad_idx,
                fad_s,
                fad_distance_m,
                fad_beta: {
                    let m = |ci: usize| (std::f64::consts::PI * site.channels[ci].x_m / l).sin();
                    let b = m(fad_idx[0]) / m(fad_idx[1]);
                    if b.is_finite() && b > 0.05 { b } else { 1.0 }
                },
                accel,
                strain_il,
                single_il,
                accel_il: cal.and_then(|c| c.acceleration.clone()),
                accel_bands: cal.map_or_else(Vec::new, |c| {
                    c.acceleration_bands
                        .iter()
                        .map(|b| (b.speed_mps, b.line.clone()))
                        .collect()
                }),
                calibrated: cal.is_some(),
                chi2_sum: 0.0,
                chi2_n: 0,
                last_event: None,
            });
        }
        let s = |t: f64| (t * fs).round().max(1.0) as u64;
        let trig = TriggerParams {
            release_ratio: cfg.release_ratio,
            min_idle: s(cfg.min_idle_s),
            pre: s(cfg.pre_margin_s),
            post: s(cfg.post_margin_s).min(s(cfg.min_idle_s)),
            max_len: s(cfg.max_event_s),
        };
        let odd = |x: f64| (x.round() as usize) | 1;
        let axle_p = AxleParams {
            short_window: odd(0.006 * fs),
            long_window: odd(0.03 * fs),
            tophat_window: odd(0.04 * fs),
            heavy_ratio: 0.3,
            light_ratio: 0.07,
            k_sigma: 6.0,
            dip: 0.7,
            min_separation: cfg.min_axle_spacing_m * fs / 50.0,
            min_spacing_over_fad: cfg.min_axle_spacing_m
                / lanes
                    .iter()
                    .map(|l: &LaneState| l.fad_distance_m)
                    .fold(f64::INFINITY, f64::min)
                    .max(1e-3),
            single_sensor_ratio: 0.5,
            lag_range: (1, (fs * 3.0) as usize),
        };
        let cap = (trig.max_len + trig.pre + trig.post) as usize + 2 * site.block_samples + 16;
        Ok(Self {
            ring: SampleRing::new(site.channels.len(), cap),
            zero: ZeroTracker::new(site.channels.len(), cfg.offset_time_constant_s, fs),
            moses: MosesParams {
                condition_threshold: cfg.condition_threshold,
                tikhonov_relative: cfg.tikhonov_relative,
            },
            site: site.clone(),
            cfg,
            fs,
            lanes,
            expected_seq: None,
            anchor: (0, 0),
            temperature: None,
            trig,
            fadfit: FadFitParams::new(axle_p.short_window, axle_p.long_window),
            axle_p,
            sg: accel::differentiator(site.wim.accel_sg_window, fs),
            scratch: Vec::new(),
            block_vals: Vec::new(),
        })
    }

    fn time_ns(&self, idx: f64) -> i64 {
        self.anchor.1 + ((idx - self.anchor.0 as f64) * NS_PER_S as f64 / self.fs).round() as i64
    }

    fn reject(
        &self,
        lane: Option<u8>,
        start: u64,
        end: u64,
        reason: RejectReason,
        detail: String,
    ) -> WimOutput {
        tracing::debug!(?lane, %reason, %detail, "event rejected");
        WimOutput::Rejected(RejectedEvent {
            start_ns: self.time_ns(start as f64),
            end_ns: self.time_ns(end as f64),
            lane,
            reason,
            detail,
        })
    }

    /// Feed one block; returns every vehicle and rejected event that closed within it.
    pub fn push_block(&mut self, block: &Block) -> Vec<WimOutput> {
        let mut out = Vec::new();
        let nch = self.site.channels.len();
        let bad = |reason: RejectReason, detail: String| {
            WimOutput::Rejected(RejectedEvent {
                start_ns: block.start_ns,
                end_ns: block.start_ns + block.duration_ns(),
                lane: None,
                reason,
                detail,
            })
        };
        if block.sample_rate_hz != self.site.sample_rate_hz {
            out.push(bad(
                RejectReason::BadBlock,
                WimError::SampleRate {
                    expected: self.site.sample_rate_hz,
                    got: block.sample_rate_hz,
                }
                .to_string(),
            ));
            return out;
        }
        if block.channels.len() != nch {
            out.push(bad(
                RejectReason::BadBlock,
                WimError::ChannelCount {
                    expected: nch,
                    got: block.channels.len(),
                }
                .to_string(),
            ));
            return out;
        }
        if let Some((k, c)) = block
            .channels
            .iter()
            .enumerate()
            .find(|(k, c)| c.channel != self.site.channels[*k].id)
        {
            out.push(bad(
                RejectReason::UnknownChannel,
                format!(
                    "block channel {} at position {k} is not site channel {}",
                    c.channel, self.site.channels[k].id
                ),
            ));
            return out;
        }
        let n = block.len();
        if block
            .channels
            .iter()
            .any(|c| c.samples.len() != n || c.valid.len() != n)
        {
            out.push(bad(
                RejectReason::BadBlock,
                "channels of unequal length".into(),
            ));
            return out;
        }
        if n == 0 {
            return out;
        }
        // Gaps in seq: drop running events, restart the triggers (baselines survive).
        if let Some(exp) = self.expected_seq
            && block.seq != exp
        {
            let next = self.ring.next_index();
            for k in 0..self.lanes.len() {
                if let Some(s) = self.lanes[k].trigger.active_start(&self.trig) {
                    let id = self.lanes[k].lane.id;
                    out.push(self.reject(
                        Some(id),
                        s,
                        next,
                        RejectReason::Gap,
                        format!("blocks lost: expected seq {exp}, got {}", block.seq),
                    ));
                }
                self.lanes[k].trigger.reset();
            }
            self.ring.reset(next + 1);
        }
        self.expected_seq = Some(block.seq.wrapping_add(1));
        self.anchor = (self.ring.next_index(), block.start_ns);
        let fresh = matches!((block.temperature_c, block.temperature_age_s), (Some(t), Some(a)) if t.is_finite() && a <= self.site.temperature.max_age_s)
            || matches!((block.temperature_c, block.temperature_age_s), (Some(t), None) if t.is_finite());
        self.temperature = if fresh { block.temperature_c } else { None };

        let sat = self.cfg.saturation_strain;
        let ok = |x: f32, v: bool, kind: ChannelKind| {
            v && x.is_finite() && (kind != ChannelKind::Strain || f64::from(x).abs() <= sat)
        };
        if !self.zero.started() {
            let per: Vec<Vec<f64>> = block
                .channels
                .iter()
                .enumerate()
                .map(|(ci, c)| {
                    let kind = self.site.channels[ci].kind;
                    c.samples
                        .iter()
                        .zip(&c.valid)
                        .filter(|(x, v)| ok(**x, **v, kind))
                        .map(|(x, _)| f64::from(*x))
                        .collect()
                })
                .collect();
            self.zero.start(&per);
            for ls in &mut self.lanes {
                let sums: Vec<f64> = (0..n)
                    .map(|i| {
                        ls.weigh_idx
                            .iter()
                            .map(|&ci| {
                                f64::from(block.channels[ci].samples[i]) - self.zero.baseline(ci)
                            })
                            .sum()
                    })
                    .collect();
                ls.noise.start(&sums);
            }
        }
        // Channel by channel: each sample checked once (an invalid one becomes NaN).
        let mut vals = std::mem::take(&mut self.block_vals);
        vals.clear();
        vals.reserve(nch * n);
        for (ci, c) in block.channels.iter().enumerate() {
            let kind = self.site.channels[ci].kind;
            vals.extend(
                c.samples
                    .iter()
                    .zip(&c.valid)
                    .map(|(&x, &v)| if ok(x, v, kind) { x } else { f32::NAN }),
            );
        }
        // Sample by sample: the lanes' trigger sums, the triggers, and (while no lane is
        // active) the zero levels and the idle noise. A NaN sample is an invalid one. The ring
        // is written ahead of the walk, at most one nominal block at a time (its capacity holds
        // two blocks beyond the longest event, so no sample an event can still need is lost).
        let base = self.ring.next_index();
        let chunk = self.site.block_samples.max(1);
        let mut sums = std::mem::take(&mut self.scratch);
        let mut written = 0;
        for i in 0..n {
            if i == written {
                written = (i + chunk).min(n);
                for ci in 0..nch {
                    self.ring
                        .write_ahead(ci, &vals[ci * n + i..ci * n + written]);
                }
            }
            let idx = base + i as u64;
            self.ring.advance();
            let mut any_active = false;
            let mut closed = Vec::new();
            sums.clear();
            for (k, ls) in self.lanes.iter_mut().enumerate() {
                let mut sum = 0.0;
                for &ci in &ls.weigh_idx {
                    let x = vals[ci * n + i];
                    if x.is_finite() {
                        sum += f64::from(x) - self.zero.baseline(ci);
                    }
                }
                let sigma = ls.noise.variance().sqrt();
                let on = self
                    .cfg
                    .trigger_on_strain
                    .max(self.cfg.trigger_k_sigma * if sigma.is_finite() { sigma } else { 0.0 });
                match ls.trigger.step(idx, sum, on, &self.trig) {
                    TriggerEvent::None => {}
                    e => closed.push((k, e)),
                }
                any_active |= ls.trigger.is_active();
                sums.push(sum);
            }
            if !any_active {
                for (ci, x) in vals[i..].iter().step_by(n).enumerate() {
                    if x.is_finite() {
                        self.zero.update(ci, f64::from(*x));
                    }
                }
                for (ls, sum) in self.lanes.iter_mut().zip(&sums) {
                    ls.noise.update(*sum);
                }
            }
            for (k, e) in closed {
                match e {
                    TriggerEvent::Closed { start, end } => {
                        out.extend(self.process_event(k, start, end))
                    }
                    TriggerEvent::TooLong { start, end } => {
                        let id = self.lanes[k].lane.id;
                        out.push(self.reject(
                            Some(id),
                            start,
                            end,
                            RejectReason::TooLong,
                            format!("event longer than {} s", self.cfg.max_event_s),
                        ));
                    }
                    TriggerEvent::None => {}
                }
            }
        }
        // Kept empty between blocks (an engine clone copies no stale samples).
        vals.clear();
        sums.clear();
        self.block_vals = vals;
        self.scratch = sums;
        out
    }

    /// End of stream: events still open are closed where the data ends.
    pub fn flush(&mut self) -> Vec<WimOutput> {
        let mut out = Vec::new();
        let end = self.ring.next_index();
        for k in 0..self.lanes.len() {
            if let Some(start) = self.lanes[k].trigger.active_start(&self.trig) {
                self.lanes[k].trigger.reset();
                out.extend(self.process_event(k, start, end));
            }
        }
        out
    }

    /// Weigh one closed event of lane `k` on global samples `[start, end)`.
    fn process_event(&mut self, k: usize, start: u64, end: u64) -> Vec<WimOutput> {
        let id = self.lanes[k].lane.id;
        let start = start.max(self.ring.oldest());
        if end <= start + 8 {
            return vec![self.reject(
                Some(id),
                start,
                end,
                RejectReason::TooShort,
                "event shorter than 8 samples".into(),
            )];
        }
        // Lanes whose events overlap this one: their trigger is running or closed recently.
        let overlapping: Vec<usize> = (0..self.lanes.len())
            .filter(|&j| {
                let o = &self.lanes[j];
                j != k
                    && (o.trigger.active_start(&self.trig).is_some_and(|s| s < end)
                        || o.last_event.is_some_and(|(s, e)| s < end && e > start))
            })
            .collect();
        // Cross-talk: a heavy vehicle in one lane loads the other lane's weighing sensors too
        // (the deck spreads the load across its width) and triggers that lane. Two signs tell
        // the echo from a vehicle: its weighing sum is a small fraction of the overlapping
        // lane's (the transverse distribution falls off across the width), and its FAD peaks are
        // weaker relative to that sum (FAD peaks are local: a wheel right over the gauge). An
        // event showing both is the other lane's echo and is dropped (not a reject).
        let mut other_busy = false;
        let samples = self.lane_samples(k, start, end);
        let own = samples
            .as_ref()
            .map_or((0.0, 0.0), LaneSamples::response_peaks);
        let locality = |(fad, sum): (f64, f64)| if sum > 0.0 { fad / sum } else { 0.0 };
        let mut others = Vec::new();
        for &j in &overlapping {
            let theirs = self
                .lane_samples(j, start, end)
                .as_ref()
                .map_or((0.0, 0.0), LaneSamples::response_peaks);
            others.push((self.lanes[j].lane.id, theirs.1 / own.1.max(1e-300)));
            let echo_of = |a: (f64, f64), b: (f64, f64)| {
                a.1 < self.cfg.cross_talk_ratio * b.1 && locality(a) < locality(b)
            };
            if echo_of(own, theirs) {
                tracing::debug!(
                    lane = id,
                    other = self.lanes[j].lane.id,
                    "event dropped as cross-talk of another lane"
                );
                return Vec::new();
            }
            if !echo_of(theirs, own) {
                other_busy = true;
            }
        }
        self.lanes[k].last_event = Some((start, end));
        let weighed = match samples {
            Some(samples) => self.weigh(k, start, end, other_busy, samples),
            None => Err((
                RejectReason::LostSamples,
                "event no longer in the ring".to_string(),
            )),
        };
        match weighed {
            Ok(v) => v,
            Err((reason, detail)) => vec![self.reject(
                Some(id),
                start,
                end,
                reason,
                format!("{detail} (overlapping lanes with their weighing-sum ratio: {others:.3?})"),
            )],
        }
    }

    /// First natural frequency from the free vibration of the weighing sum once the last axle
    /// (`last_offset_m` behind the first) has left the bridge: a damped-sinusoid fit
    /// (`signal::modal`) started from the FFT peak in the configured band. `None` when the record
    /// after the vehicle is too short or the fit does not find an oscillation in the band.
    fn free_vibration(&self, sum: &[f64], s_first: &[f64], last_offset_m: f64) -> Option<f64> {
        let l = self.site.bridge.length_m();
        let i = s_first.iter().position(|s| s - last_offset_m > l + 0.05)?;
        // At most 0.15 s: enough cycles of a short span's first mode, and a bounded cost.
        let x = &sum[i..sum.len().min(i + (0.15 * self.fs) as usize)];
        if (x.len() as f64) < self.cfg.free_vibration_min_s * self.fs {
            return None;
        }
        let [lo, hi] = self.cfg.free_vibration_band_hz;
        let params = DampedFitParams {
            max_iterations: 12,
            ..DampedFitParams::new(lo, hi)
        };
        // Pairs averaged to fs/2 (gain cos(πf/fs) = 0.98 at 33 Hz): half the cost of the fit.
        let dec: Vec<f64> = x.chunks_exact(2).map(|p| 0.5 * (p[0] + p[1])).collect();
        let fit = fit_damped_sinusoid(&dec, 0.5 * self.fs, params).ok()?;
        let f = fit.natural_freq_hz;
        (f.is_finite()
            && (lo..=hi).contains(&f)
            && fit.amplitude.abs() > 3.0 * fit.rms_residual
            && fit.damping_ratio < 0.3)
            .then_some(f)
    }

    /// Lane `k`'s samples on global samples `[start, end)`, zero levels removed; `None` when
    /// they are gone.
    fn lane_samples(&self, k: usize, start: u64, end: u64) -> Option<LaneSamples> {
        let ls = &self.lanes[k];
        let get = |ci: usize| {
            self.ring
                .extract_offset(ci, start, end, self.zero.baseline(ci))
        };
        let weigh = ls
            .weigh_idx
            .iter()
            .map(|&ci| get(ci))
            .collect::<Option<Vec<_>>>()?;
        let fad = [get(ls.fad_idx[0])?, get(ls.fad_idx[1])?];
        let filtered = [0, 1].map(|j| axles::filtered(&fad[j].0, &self.axle_p));
        Some(LaneSamples {
            weigh,
            fad,
            filtered,
        })
    }

    fn weigh(
        &mut self,
        k: usize,
        start: u64,
        end: u64,
        other_busy: bool,
        samples: LaneSamples,
    ) -> Result<Vec<WimOutput>, (RejectReason, String)> {
        let ls = &self.lanes[k];
        let fs = self.fs;
        let len = (end - start) as usize;
        let mut flags = WarningFlags::default();
        let extract = |ci: usize| -> Result<(Vec<f64>, usize), (RejectReason, String)> {
            self.ring
                .extract_offset(ci, start, end, self.zero.baseline(ci))
                .ok_or((
                    RejectReason::LostSamples,
                    "event no longer in the ring".to_string(),
                ))
        };
        let LaneSamples {
            weigh: weigh_samples,
            fad: [(fad1, b1), (fad2, b2)],
            filtered: [f1, f2],
        } = samples;
        // Weighing channels: drop dead/flat ones, rescale the sum to the full count.
        let mut chans = Vec::new();
        let mut invalid = 0usize;
        for (x, bad) in weigh_samples {
            invalid += bad;
            let range = x.iter().fold(f64::NEG_INFINITY, |m, v| m.max(*v))
                - x.iter().fold(f64::INFINITY, |m, v| m.min(*v));
            chans.push((x, bad, range));
        }
        let max_range = chans.iter().map(|c| c.2).fold(0.0, f64::max);
        let alive: Vec<&(Vec<f64>, usize, f64)> = chans
            .iter()
            .filter(|c| c.1 < len / 2 && c.2 > 0.02 * max_range)
            .collect();
        if alive.is_empty() {
            return Err((
                RejectReason::DeadChannel,
                "every weighing channel of the lane is dead or flat".into(),
            ));
        }
        if alive.len() < chans.len() {
            flags.set(WarningFlags::DEAD_CHANNEL);
        }
        let scale = chans.len() as f64 / alive.len() as f64;
        let sum: Vec<f64> = (0..len)
            .map(|i| scale * alive.iter().map(|c| c.0[i]).sum::<f64>())
            .collect();
        invalid += b1 + b2;
        if b1 > len / 5 || b2 > len / 5 {
            return Err((
                RejectReason::InvalidSamples,
                format!("FAD channels hold {b1}/{b2} invalid samples of {len}"),
            ));
        }
        let fad_range = |x: &[f64]| x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if fad_range(&fad1) < 1e-3 * fad_range(&sum) || fad_range(&fad2) < 1e-3 * fad_range(&sum) {
            return Err((
                RejectReason::DeadChannel,
                "a FAD channel of the lane is dead or flat".into(),
            ));
        }
        if invalid > 0 {
            flags.set(WarningFlags::INVALID_SAMPLES);
        }
        // Axles and speed.
        let [g1, g2] = axles::filtered_pair(&fad1, &fad2, ls.fad_beta, &self.axle_p);
        let times = axles::detect(&f1, &f2, [&g1, &g2], self.trig.pre as usize, &self.axle_p);
        if times.t1.is_empty() {
            return Err((
                RejectReason::NoAxles,
                "no axle found on the FAD sensors".into(),
            ));
        }
        if times.uncertain {
            flags.set(WarningFlags::AXLES_UNCERTAIN);
        }
        let dist = ls.fad_distance_m;
        let d_axle = speed::axle_delay(&times.t1, &times.t2)
            .ok_or((RejectReason::NoAxles, "unmatched axles".to_string()))?;
        let v_axle = speed::from_lag(d_axle, dist, fs)
            .ok_or((RejectReason::BadSpeed, format!("delay {d_axle}")))?;
        let v_xc =
            speed::xcorr_delay(&f1, &f2, times.lag).and_then(|l| speed::from_lag(l, dist, fs));
        // Per-axle positions: mean of both sensors' timings, referred to FAD1; then all axles
        // timed jointly on both sensors (`fadfit`), which also gives the delay.
        let mut t_axle: Vec<f64> = times
            .t1
            .iter()
            .zip(&times.t2)
            .map(|(a, b)| 0.5 * (a + b) - 0.5 * d_axle)
            .collect();
        let mut d_axle = d_axle;
        let z = axles::filtered_difference(&fad1, &fad2, ls.fad_beta, &self.axle_p);
        let sigma0 = self.cfg.fad_kernel_width_m * fs / v_axle;
        if let Some(f) = fadfit::fit(&z, &t_axle, d_axle, sigma0, &self.fadfit) {
            t_axle = f.t1;
            d_axle = f.lag;
        }
        let v = speed::from_lag(d_axle, dist, fs).unwrap_or(v_axle);
        if let Some(vx) = v_xc
            && speed::mismatch(vx, v) > self.cfg.speed_mismatch_ratio
        {
            flags.set(WarningFlags::SPEED_MISMATCH);
        }
        if !(0.5..80.0).contains(&v) {
            return Err((
                RejectReason::BadSpeed,
                format!("speed {v:.2} m/s out of range"),
            ));
        }
        if other_busy {
            flags.set(WarningFlags::MULTIPLE_PRESENCE);
        }
        let l = self.site.bridge.length_m();
        let noise_var = self.lanes[k].noise.variance() * scale * scale;
        // Moses, then drop ghost axles (the deck's vibration can pass for a light axle on the FAD
        // sensors; Moses gives such an axle almost no load) and solve again.
        let (t0, offsets, spacings, groups, s_first, i0, i1, fit) = loop {
            let t0 = t_axle[0] - self.lanes[k].fad_s[0] * fs / v; // first axle at s = 0
            let offsets: Vec<f64> = t_axle.iter().map(|t| (t - t_axle[0]) * v / fs).collect();
            let spacings: Vec<f64> = offsets.windows(2).map(|w| w[1] - w[0]).collect();
            let groups = axles::groups(&spacings, self.cfg.group_spacing_m);
            let s_first: Vec<f64> = (0..len).map(|i| (i as f64 - t0) * v / fs).collect();
            // Weighing window: first axle 0.3 m before the bridge to last axle 0.3 m past it.
            let last = *offsets.last().unwrap();
            let i0 = s_first.iter().position(|s| *s >= -0.3).unwrap_or(0);
            let i1 = s_first
                .iter()
                .rposition(|s| s - last <= l + 0.3)
                .map_or(len, |i| i + 1);
            if i1 <= i0 + offsets.len() + 2 {
                return Err((
                    RejectReason::TooShort,
                    "vehicle not fully inside the event".into(),
                ));
            }
            let ls = &self.lanes[k];
            let phi = weigh::design_matrix(|s| ls.strain_il.at(s), &s_first[i0..i1], &offsets);
            let fit = weigh::solve(&phi, &sum[i0..i1], &groups, noise_var, &self.moses)
                .map_err(|e| (RejectReason::WeighFailed, e.to_string()))?;
            let w = &fit.result.axle_loads_n;
            let heaviest = w.iter().fold(0.0f64, |m, x| m.max(*x));
            let ghost = w
                .iter()
                .enumerate()
                .filter(|(_, x)| **x < self.cfg.min_axle_load_n.max(0.05 * heaviest))
                .min_by(|x, y| x.1.total_cmp(y.1))
                .map(|(j, _)| j);
            match ghost {
                Some(j) if t_axle.len() > 1 => {
                    t_axle.remove(j);
                    flags.set(WarningFlags::AXLES_UNCERTAIN);
                }
                _ => break (t0, offsets, spacings, groups, s_first, i0, i1, fit),
            }
        };
        // Split vehicles at gaps longer than max_axle_spacing.
        let mut cuts = vec![0];
        for j in 1..t_axle.len() {
            if (t_axle[j] - t_axle[j - 1]) * v / fs > self.cfg.max_axle_spacing_m {
                cuts.push(j);
            }
        }
        cuts.push(t_axle.len());
        let free_vibration_hz = self.free_vibration(&sum, &s_first, *offsets.last().unwrap());
        // Acceleration B-WIM.
        let mut acc_signal = Vec::new();
        let mut acc_fit_full = Vec::new();
        let mut acc_result: Option<WeighResult> = None;
        if let (Some((ci, kind)), Some(sg)) = (ls.accel, &self.sg) {
            let (x, _) = extract(ci)?;
            let a = if kind == ChannelKind::Strain {
                accel::derive_with(sg, &x)
            } else {
                x
            };
            let bands: Vec<(f64, &InfluenceLine)> =
                ls.accel_bands.iter().map(|(v, l)| (*v, l)).collect();
            // Only the Moses window's rows (i0..i1) of the design are built.
            let s_win = &s_first[i0..i1];
            let rows = match (&ls.accel_il, &ls.single_il) {
                _ if !bands.is_empty() => accel::banded_design(&bands, s_win, &offsets, v),
                (Some(il), _) => Some(accel::calibrated_design(il, s_win, &offsets, v)),
                (None, Some(sil)) => Some(accel::theoretical_design_rows(
                    sil,
                    &s_first,
                    &offsets,
                    sg,
                    i0..i1,
                )),
                _ => None,
            };
            if let Some(rows) = rows {
                // Idle noise of the derived signal from the pre-trigger margin.
                let m = (self.trig.pre as usize).min(a.len()).max(2);
                let w = self.cfg.accel_sg_window;
                let pre = &a[(w / 2).min(m - 1)..m];
                let nv = if pre.len() > 2 {
                    pre.iter().map(|x| x * x).sum::<f64>() / pre.len() as f64
                } else {
                    f64::NAN
                };
                if let Ok(f) = weigh::solve(&rows, &a[i0..i1], &groups, nv, &self.moses) {
                    acc_fit_full = vec![0.0f32; len];
                    for (i, y) in f.fit.iter().enumerate() {
                        acc_fit_full[i0 + i] = *y as f32;
                    }
                    acc_result = Some(f.result);
                }
            }
            acc_signal = a.iter().map(|x| *x as f32).collect();
        }
        // Flags on the strain result.
        let r = &fit.result;
        if r.regularisation > 0.0 {
            flags.set(WarningFlags::REGULARISED);
        }
        if !self.lanes[k].calibrated {
            flags.set(WarningFlags::UNCALIBRATED);
        }
        if self.temperature.is_none() {
            flags.set(WarningFlags::MISSING_TEMPERATURE);
        }
        let ls = &mut self.lanes[k];
        if r.reduced_chi2.is_finite() {
            if ls.chi2_n >= 5
                && r.reduced_chi2 > self.cfg.poor_fit_ratio * ls.chi2_sum / ls.chi2_n as f64
            {
                flags.set(WarningFlags::POOR_FIT);
            } else {
                ls.chi2_sum += r.reduced_chi2;
                ls.chi2_n += 1;
            }
        }
        let mut weighing_fit = vec![0.0f32; len];
        for (i, y) in fit.fit.iter().enumerate() {
            weighing_fit[i0 + i] = *y as f32;
        }
        let signals = EventSignals {
            start_ns: self.time_ns(start as f64),
            sample_rate_hz: self.site.sample_rate_hz,
            weighing_sum: sum.iter().map(|x| *x as f32).collect(),
            weighing_fit,
            acceleration: acc_signal,
            acceleration_fit: acc_fit_full,
            fad: [
                fad1.iter().map(|x| *x as f32).collect(),
                fad2.iter().map(|x| *x as f32).collect(),
            ],
            axle_samples: t_axle.iter().map(|t| t + 0.5 * d_axle).collect(),
        };
        let vehicles = cuts.len() - 1;
        if vehicles > 1 {
            flags.set(WarningFlags::MULTIPLE_PRESENCE);
            flags.set(WarningFlags::SPLIT);
        }
        let mut records = Vec::new();
        for c in cuts.windows(2) {
            let (a, b) = (c[0], c[1]);
            let sub = |w: &WeighResult| WeighResult {
                axle_loads_n: w.axle_loads_n[a..b].to_vec(),
                gvw_n: w.axle_loads_n[a..b].iter().sum(),
                ..w.clone()
            };
            let strain = sub(r);
            let acceleration = acc_result
                .as_ref()
                .filter(|w| w.axle_loads_n.len() == offsets.len())
                .map(sub);
            let mut f = flags;
            if strain.axle_loads_n.iter().any(|w| *w < 0.0) {
                f.set(WarningFlags::NEGATIVE_LOAD);
            }
            if strain.gvw_n > self.cfg.overload_gvw_n
                || strain
                    .axle_loads_n
                    .iter()
                    .any(|w| *w > self.cfg.overload_axle_n)
            {
                f.set(WarningFlags::OVERLOAD);
            }
            let g = &groups[a..b];
            let record = VehicleRecord {
                time_ns: self.time_ns(start as f64 + t0 + offsets[a] * fs / v),
                lane: self.lanes[k].lane.id,
                speed_mps: v,
                spacings_m: spacings[a..b - 1].to_vec(),
                class: axles::class_code(g),
                temperature_c: self.temperature,
                strain,
                acceleration,
                free_vibration_hz,
                flags: f,
                truth_id: None,
            };
            records.push(record);
        }
        // The event's signals go with every record of it (moved into the last one).
        let n = records.len();
        let mut signals = Some(signals);
        let mut out = Vec::with_capacity(n);
        for (i, record) in records.into_iter().enumerate() {
            let sig = if i + 1 == n {
                signals.take()
            } else {
                signals.clone()
            };
            if let Some(sig) = sig {
                out.push(WimOutput::Vehicle {
                    record: Box::new(record),
                    signals: Box::new(sig),
                });
            }
        }
        Ok(out)
    }
}

/// Pairs of (record index, truth index) matched by lane and time, nearest first within
/// `tolerance_ns`; each record and truth is used at most once.
pub fn match_truth(
    records: &[VehicleRecord],
    truths: &[VehicleTruth],
    tolerance_ns: i64,
) -> Vec<(usize, usize)> {
    let mut cands: Vec<(i64, usize, usize)> = Vec::new();
    for (ri, r) in records.iter().enumerate() {
        for (ti, t) in truths.iter().enumerate() {
            let dt = (r.time_ns - t.arrival_ns).abs();
            if r.lane == t.lane && dt <= tolerance_ns {
                cands.push((dt, ri, ti));
            }
        }
    }
    cands.sort();
    let mut ru = vec![false; records.len()];
    let mut tu = vec![false; truths.len()];
    let mut out = Vec::new();
    for (_, ri, ti) in cands {
        if !ru[ri] && !tu[ti] {
            ru[ri] = true;
            tu[ti] = true;
            out.push((ri, ti));
        }
    }
    out.sort();
    out
}
