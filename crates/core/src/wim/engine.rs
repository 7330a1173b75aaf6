//! The streaming B-WIM engine: blocks in, vehicle records and rejected events out.
//!
//! [`WimEngine::push_block`] runs SiWIM's chain over every sample: zero-level tracking
//! ([`super::offset`]) → the sample ring and the per-lane triggers ([`super::split`]) → events
//! (released on the release level, or on a flat window of every lane's sum when the zero levels
//! drifted while frozen, the lanes then re-levelled there).
//! When a lane's event closes, [`WimEngine::weigh`] runs the stages on its [`Event`]: the channel
//! checks ([`event::weighing_sum`]) → axle detection on the FAD pair ([`super::axles`]) → speed
//! and the joint axle timing ([`super::speed`]) → strain Moses dropping ghost axles
//! ([`super::weigh`]) → the free vibration's first frequency ([`super::freevib`]) → acceleration
//! Moses ([`super::accel`]) → the judging flags ([`super::flags`]); then it emits one
//! [`WimOutput::Vehicle`] per vehicle (an event holding two vehicles separated by a long gap is
//! split) or a [`WimOutput::Rejected`] with its reason. An event that is only another lane's
//! cross-talk (the deck spreads a heavy truck's load across its width) is dropped. Each stage is
//! a function of plain values in its own module; this one holds the state between blocks.
//! Deterministic; bad data gives flags or rejections, never a panic.

use super::accel::{self, AccelLines, AccelSetup, AccelWeighing};
use super::axles::{self, AxleParams};
use super::calibration::{Calibration, FactorModel, LaneCalibration};
use super::event::{self, ChannelHistory, Clock, Event, LaneSamples, ResponsePeaks, WeighingSum};
use super::fadfit::FadFitParams;
use super::flags::{self, FitContext, FitHistory};
use super::freevib::{self, FreeVibrationParams};
use super::il::{InfluenceLine, lane_s, theoretical_strain};
use super::offset::{NoiseTracker, ZeroState, ZeroTracker};
use super::speed::{self, Speed, SpeedParams};
use super::split::{FlatWindow, LaneTrigger, SampleRing, TriggerEvent, TriggerParams};
use super::transverse::{self, LaneWeights};
use super::weigh::{self, GhostRule, LayoutParams, MosesParams, StrainSetup, StrainWeighing};
use super::{Reject, WimError};
use crate::config::wim::LowpassKind;
use crate::config::{ChannelKind, Lane, Site, WimConfig};
use crate::model::RejectReason;
use crate::model::{
    Block, EventSignals, RejectedEvent, SourceItem, TemperatureReading, VehicleRecord,
    WarningFlags, WeighResult,
};
use crate::signal::butter::ButterworthLowpass;
use crate::signal::equalise::Equaliser;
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
    /// Short means of the lane's trigger sum: the release that does not need the zero level
    /// (`super::split::FlatWindow`).
    flat: FlatWindow,
    noise: NoiseTracker,
    /// The channels of the lane's response and their weights (`super::transverse`: 1 each for
    /// a plain sum, a row of the separation for gauges shared with other lanes).
    weigh_idx: Vec<usize>,
    weigh_w: Vec<f64>,
    /// Lanes of its group it cannot be separated from, and the share matrix's condition.
    inseparable: Option<(Vec<u8>, f64)>,
    fad_idx: [usize; 2],
    /// Lane coordinate of the two FAD sensors, m.
    fad_s: [f64; 2],
    /// Distance between the FAD sensors used for speed, m (geometric, or calibrated).
    fad_distance_m: f64,
    /// First-mode curvature at FAD1 over that at FAD2 (simply supported span: sin(πx/L)).
    fad_beta: f64,
    accel: Option<(usize, ChannelKind)>,
    strain_il: InfluenceLine,
    /// The calibration's speed/temperature factor g(v, T): strain loads are divided by it.
    factor: Option<FactorModel>,
    /// Theoretical strain line of the acceleration source channel (uncalibrated accel path).
    single_il: Option<InfluenceLine>,
    /// Calibrated acceleration line per unit v².
    accel_il: Option<InfluenceLine>,
    /// Calibrated acceleration lines per speed band, (band speed, line), increasing speed.
    accel_bands: Vec<(f64, InfluenceLine)>,
    calibrated: bool,
    fits: FitHistory,
    /// f32 resolution of the lane's weighing sum at its channels' zero levels (the trigger's
    /// floor on noise-free data), set when the levels start.
    resolution: f64,
    /// Each weighing and FAD channel's share of the lane's response, for the dead-channel test.
    channels: ChannelHistory,
    /// Last closed event range, for multiple presence across lanes.
    last_event: Option<(u64, u64)>,
    /// Too-long events in a row (reset by an event that closes).
    too_long_run: u32,
    /// The calibration's cross-talk into this lane's sum: (other lane's index, response of this
    /// lane's sum per unit of that lane's own sum).
    cross: Vec<(usize, f64)>,
}

/// The other lanes an event overlaps, once it is known not to be their echo.
struct Overlap {
    /// A lane that had a vehicle at the same time (not this event's echo) shares this lane's weighing gauges and the two cannot be separated
    /// (`super::transverse`): (its id, the share matrix's condition number).
    inseparable: Option<(u8, f64)>,
    /// (lane, its weighing-sum peak ÷ this event's), for the reject detail.
    ratios: Vec<(u8, f64)>,
    /// The lanes that had a vehicle at the same time (not this event's echo): index, and the
    /// sum of its weighing channels over this event's samples (`None` when they are gone), what
    /// the multiple-presence correction reads ([`WimEngine::remove_cross_talk`]).
    busy: Vec<(usize, Option<Vec<f64>>)>,
}

/// What the stages made of one event, before it is cut into vehicles.
struct Weighed {
    sum: WeighingSum,
    speed: Speed,
    strain: StrainWeighing,
    acceleration: AccelWeighing,
    free_vibration_hz: Option<f64>,
    flags: WarningFlags,
}

/// Whether a sample can be used: flagged valid by the logger, finite, and (strain, when the
/// logger's full scale is configured) below it.
fn sample_ok(x: f32, valid: bool, kind: ChannelKind, saturation: Option<f64>) -> bool {
    valid
        && x.is_finite()
        && (kind != ChannelKind::Strain || saturation.is_none_or(|s| f64::from(x).abs() < s))
}

/// A rejected block: it spans the block's time and no lane.
fn block_reject(block: &Block, reason: RejectReason, detail: String) -> WimOutput {
    WimOutput::Rejected(RejectedEvent {
        start_ns: block.start_ns,
        end_ns: block.start_ns + block.duration_ns(),
        lane: None,
        reason,
        detail,
    })
}

impl LaneState {
    /// Lane `lane`'s channels, geometry and lines (calibrated where `cal` has them).
    fn new(
        site: &Site,
        lane: &Lane,
        cal: Option<&LaneCalibration>,
        weights: LaneWeights,
        fs: f64,
    ) -> Result<Self, WimError> {
        let cfg = &site.wim;
        let l = site.bridge.length_m();
        let idx = |c: u16| site.channel_index(c).ok_or(WimError::UnknownChannel(c));
        let weigh_idx = weights
            .channels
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
        let fad_distance_m = cal
            .and_then(|c| c.fad_distance_m)
            .filter(|d| d.is_finite() && *d > 0.0)
            .unwrap_or((fad_s[1] - fad_s[0]).abs());
        let strain_il = match cal {
            Some(c) => c.strain.clone(),
            // The lane's response reads its group's gauges summed (`super::transverse`).
            None => theoretical_strain(site, lane.direction, &weights.channels, 0.01),
        };
        let single_il = accel
            .filter(|(_, k)| *k == ChannelKind::Strain)
            .map(|(ci, _)| theoretical_strain(site, lane.direction, &[site.channels[ci].id], 0.01));
        Ok(Self {
            lane: lane.clone(),
            trigger: LaneTrigger::default(),
            flat: FlatWindow::new(1),
            noise: NoiseTracker::new(cfg.offset_time_constant_s, fs),
            weigh_idx,
            weigh_w: weights.weights,
            inseparable: weights.inseparable,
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
            factor: cal.and_then(|c| c.factor),
            single_il,
            accel_il: cal.and_then(|c| c.acceleration.clone()),
            accel_bands: cal.map_or_else(Vec::new, |c| {
                c.acceleration_bands
                    .iter()
                    .map(|b| (b.speed_mps, b.line.clone()))
                    .collect()
            }),
            calibrated: cal.is_some(),
            fits: FitHistory::default(),
            channels: ChannelHistory::default(),
            resolution: f64::MIN_POSITIVE,
            last_event: None,
            too_long_run: 0,
            cross: cal.map_or_else(Vec::new, |c| {
                c.cross_talk
                    .iter()
                    .filter_map(|x| {
                        let j = site.lanes.iter().position(|l| l.id == x.lane)?;
                        Some((j, x.ratio))
                    })
                    .collect()
            }),
        })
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
    /// The latest block start's global index and time.
    clock: Clock,
    temperature: Option<f64>,
    /// The latest reading of the site's sensor from the temperature topic.
    reading: Option<TemperatureReading>,
    /// End of the latest block, ns.
    last_end_ns: Option<i64>,
    trig: TriggerParams,
    axle_p: AxleParams,
    /// The equaliser of the logger's declared low-pass (`[wim] logger_lowpass`), applied to each
    /// event's FAD pair before the detector; `None` when the site declares no filter.
    equaliser: Option<Equaliser>,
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
        if let Some(cal) = &calibration {
            cal.check_site(site)?;
        }
        let weights = transverse::lane_weights(site, calibration.as_ref());
        let lanes = site
            .lanes
            .iter()
            .zip(weights)
            .map(|(lane, w)| {
                let cal = calibration.as_ref().and_then(|c| c.lane(lane.id));
                LaneState::new(site, lane, cal, w, fs)
            })
            .collect::<Result<Vec<_>, _>>()?;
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
            ringing_rule: cfg.logger_lowpass.is_none(),
        };
        let cap = (trig.max_len + trig.pre + trig.post) as usize + 2 * site.block_samples + 16;
        let equaliser = match &cfg.logger_lowpass {
            None => None,
            Some(lp) => {
                let bad = |e: crate::signal::SignalError| WimError::LoggerLowpass(e.to_string());
                let filter = match lp.kind {
                    LowpassKind::Butterworth => {
                        ButterworthLowpass::new(lp.order, lp.cutoff_hz, fs).map_err(bad)?
                    }
                };
                let longest = (trig.max_len + trig.pre + trig.post) as usize;
                Some(Equaliser::new(&filter, longest).map_err(bad)?)
            }
        };
        let mut lanes = lanes;
        for ls in &mut lanes {
            ls.flat = FlatWindow::new(trig.min_idle);
        }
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
            clock: Clock {
                index: 0,
                ns: 0,
                fs,
            },
            temperature: None,
            reading: None,
            last_end_ns: None,
            trig,
            fadfit: FadFitParams::new(axle_p.short_window, axle_p.long_window),
            axle_p,
            equaliser,
            sg: accel::differentiator(site.wim.accel_sg_window, fs),
            scratch: Vec::new(),
            block_vals: Vec::new(),
        })
    }

    fn reject(&self, lane: Option<u8>, start: u64, end: u64, r: Reject) -> WimOutput {
        tracing::debug!(?lane, reason = %r.reason, detail = %r.detail, "event rejected");
        WimOutput::Rejected(RejectedEvent {
            start_ns: self.clock.time_ns(start as f64),
            end_ns: self.clock.time_ns(end as f64),
            lane,
            reason: r.reason,
            detail: r.detail,
        })
    }

    /// Feed one block; returns every vehicle and rejected event that closed within it.
    ///
    /// The chain: the block's checks → the sequence (a gap rejects the running events) → the
    /// zero levels' start (first block) → the block's samples checked once → the walk over its
    /// samples (ring, triggers, zero tracking while idle, events as they close).
    pub fn push_block(&mut self, block: &Block) -> Vec<WimOutput> {
        if let Err(bad) = self.check_block(block) {
            return vec![bad];
        }
        let n = block.len();
        if n == 0 {
            return Vec::new();
        }
        // After a gap longer than the zero levels' time constant their old values are stale
        // (a logger's event files are minutes apart, gauges drift): the run's leading samples,
        // the pre-trigger margin before any vehicle, give them again.
        let stale = self.gap_is_stale(block);
        let mut out = self.follow_sequence(block.seq);
        self.clock = Clock {
            index: self.ring.next_index(),
            ns: block.start_ns,
            fs: self.fs,
        };
        self.temperature = self.fresh_temperature(block);
        if !self.zero.started() {
            self.start_levels(block);
        } else if stale {
            let lead = (self.trig.pre as usize).max(8).min(n);
            self.restart_levels(block, lead);
        }
        self.last_end_ns = Some(block.start_ns + block.duration_ns());
        self.condition(block);
        self.walk(n, &mut out);
        out
    }

    /// Feed one item of a source: a block is weighed ([`Self::push_block`]), a reading of the
    /// site's temperature sensor is kept for the blocks that follow
    /// ([`Self::push_temperature`]), a truth is not the engine's business. The one place where
    /// a stream's items meet the engine (the daemon's stage, replay, calibrate, evaluate).
    pub fn push_item(&mut self, item: &SourceItem) -> Vec<WimOutput> {
        match item {
            SourceItem::Block(b) => self.push_block(b),
            SourceItem::Temperature(r) => {
                self.push_temperature(r);
                Vec::new()
            }
            SourceItem::Truth(_) => Vec::new(),
        }
    }

    /// Keep a reading of the temperature topic (`/bridgewatch/temperature`): the deck
    /// temperature of the following blocks while it is younger than `temperature.max_age_s`
    /// and no fresher one comes with the block itself. Readings of other sensors, or not
    /// finite, are ignored.
    pub fn push_temperature(&mut self, r: &TemperatureReading) {
        if r.sensor == self.site.temperature.id && r.celsius.is_finite() {
            self.reading = Some(*r);
        }
    }

    /// A seq gap lasting longer than the zero levels' time constant since the previous block.
    fn gap_is_stale(&self, block: &Block) -> bool {
        let tau_ns = self.cfg.offset_time_constant_s * 1e9;
        let seq_gap = self.expected_seq.is_some_and(|e| e != block.seq);
        seq_gap
            && self
                .last_end_ns
                .is_some_and(|end| (block.start_ns - end) as f64 > tau_ns)
    }

    /// The block must fit the site: sample rate, channels in the site's order, equal lengths.
    fn check_block(&self, block: &Block) -> Result<(), WimOutput> {
        let nch = self.site.channels.len();
        if block.sample_rate_hz != self.site.sample_rate_hz {
            let e = WimError::SampleRate {
                expected: self.site.sample_rate_hz,
                got: block.sample_rate_hz,
            };
            return Err(block_reject(block, RejectReason::BadBlock, e.to_string()));
        }
        if block.channels.len() != nch {
            let e = WimError::ChannelCount {
                expected: nch,
                got: block.channels.len(),
            };
            return Err(block_reject(block, RejectReason::BadBlock, e.to_string()));
        }
        if let Some((k, c)) = block
            .channels
            .iter()
            .enumerate()
            .find(|(k, c)| c.channel != self.site.channels[*k].id)
        {
            let detail = format!(
                "block channel {} at position {k} is not site channel {}",
                c.channel, self.site.channels[k].id
            );
            return Err(block_reject(block, RejectReason::UnknownChannel, detail));
        }
        let n = block.len();
        if block
            .channels
            .iter()
            .any(|c| c.samples.len() != n || c.valid.len() != n)
        {
            let detail = "channels of unequal length".to_string();
            return Err(block_reject(block, RejectReason::BadBlock, detail));
        }
        Ok(())
    }

    /// A gap in `seq` rejects the running events and restarts the triggers (baselines survive).
    fn follow_sequence(&mut self, seq: u64) -> Vec<WimOutput> {
        let mut out = Vec::new();
        if let Some(exp) = self.expected_seq
            && seq != exp
        {
            let next = self.ring.next_index();
            for k in 0..self.lanes.len() {
                if let Some(s) = self.lanes[k].trigger.active_start(&self.trig) {
                    let id = self.lanes[k].lane.id;
                    let detail = format!("blocks lost: expected seq {exp}, got {seq}");
                    out.push(self.reject(
                        Some(id),
                        s,
                        next,
                        Reject::new(RejectReason::Gap, detail),
                    ));
                }
                self.lanes[k].trigger.reset();
            }
            self.ring.reset(next + 1);
        }
        self.expected_seq = Some(seq.wrapping_add(1));
        out
    }

    /// The deck temperature of a block: the block's own `temperature_c` or the latest reading
    /// of the temperature topic, whichever is younger at the block start, when it is finite
    /// and no older than `temperature.max_age_s`.
    fn fresh_temperature(&self, block: &Block) -> Option<f64> {
        let max_age = self.site.temperature.max_age_s;
        let own = match (block.temperature_c, block.temperature_age_s) {
            (Some(t), Some(a)) if t.is_finite() && a <= max_age => Some((t, a)),
            (Some(t), None) if t.is_finite() => Some((t, 0.0)),
            _ => None,
        };
        let topic = self.reading.and_then(|r| {
            let age = (block.start_ns - r.time_ns) as f64 / 1e9;
            (age <= max_age).then_some((r.celsius, age.max(0.0)))
        });
        match (own, topic) {
            (Some(a), Some(b)) => Some(if b.1 < a.1 { b.0 } else { a.0 }),
            (a, b) => a.or(b).map(|x| x.0),
        }
    }

    /// offset after a stale gap: every zero level again from the median of the first `lead`
    /// samples of the block (the idle noise is the sensors' and carries over).
    fn restart_levels(&mut self, block: &Block, lead: usize) {
        let sat = self.cfg.saturation_level;
        let per: Vec<Vec<f64>> = block
            .channels
            .iter()
            .enumerate()
            .map(|(ci, c)| {
                let kind = self.site.channels[ci].kind;
                c.samples[..lead]
                    .iter()
                    .zip(&c.valid[..lead])
                    .filter(|(x, v)| sample_ok(**x, **v, kind, sat))
                    .map(|(x, _)| f64::from(*x))
                    .collect()
            })
            .collect();
        self.zero.start(&per);
    }

    /// offset: the zero levels start from the first block's median, the lanes' idle noise from
    /// their weighing sums less those levels.
    fn start_levels(&mut self, block: &Block) {
        let sat = self.cfg.saturation_level;
        let per: Vec<Vec<f64>> = block
            .channels
            .iter()
            .enumerate()
            .map(|(ci, c)| {
                let kind = self.site.channels[ci].kind;
                c.samples
                    .iter()
                    .zip(&c.valid)
                    .filter(|(x, v)| sample_ok(**x, **v, kind, sat))
                    .map(|(x, _)| f64::from(*x))
                    .collect()
            })
            .collect();
        self.zero.start(&per);
        for ls in &mut self.lanes {
            let sums: Vec<f64> = (0..block.len())
                .map(|i| {
                    ls.weigh_idx
                        .iter()
                        .zip(&ls.weigh_w)
                        .map(|(&ci, w)| {
                            w * (f64::from(block.channels[ci].samples[i]) - self.zero.baseline(ci))
                        })
                        .sum()
                })
                .collect();
            ls.noise.start(&sums);
            ls.resolution = ls
                .weigh_idx
                .iter()
                .zip(&ls.weigh_w)
                .map(|(&ci, w)| w.abs() * f64::from(f32::EPSILON) * self.zero.baseline(ci).abs())
                .sum::<f64>()
                .max(f64::MIN_POSITIVE);
        }
    }

    /// The block channel by channel into `block_vals`: each sample checked once (an invalid one
    /// becomes NaN).
    fn condition(&mut self, block: &Block) {
        let sat = self.cfg.saturation_level;
        let vals = &mut self.block_vals;
        vals.clear();
        vals.reserve(block.channels.len() * block.len());
        for (ci, c) in block.channels.iter().enumerate() {
            let kind = self.site.channels[ci].kind;
            vals.extend(c.samples.iter().zip(&c.valid).map(|(&x, &v)| {
                if sample_ok(x, v, kind, sat) {
                    x
                } else {
                    f32::NAN
                }
            }));
        }
    }

    /// Sample by sample over the conditioned block (`n` samples per channel): the ring, the
    /// lanes' trigger sums, triggers and flat windows, (while no lane is active) the zero levels
    /// and the idle noise, and the events that close (on a flat window: released together and
    /// the lanes re-levelled, [`Self::close_flat`]). The ring is written ahead of the walk, at
    /// most one nominal block at a time (its capacity holds two blocks beyond the longest event,
    /// so no sample an event can still need is lost).
    fn walk(&mut self, n: usize, out: &mut Vec<WimOutput>) {
        let mut vals = std::mem::take(&mut self.block_vals);
        let mut sums = std::mem::take(&mut self.scratch);
        let base = self.ring.next_index();
        let chunk = self.site.block_samples.max(1);
        let mut written = 0;
        for i in 0..n {
            if i == written {
                written = (i + chunk).min(n);
                for ci in 0..self.site.channels.len() {
                    self.ring
                        .write_ahead(ci, &vals[ci * n + i..ci * n + written]);
                }
            }
            self.ring.advance();
            let idx = base + i as u64;
            let (any_active, closed, flat) = self.step_triggers(&vals, n, i, idx, &mut sums);
            if !any_active && flat.is_none() {
                // (A flat release's sample is not tracked: its sums are against the old levels.)
                self.track_idle(&vals[i..], n, &sums);
            }
            match flat {
                Some(window) => self.close_flat(window, idx + 1, closed, out),
                None => {
                    for (k, e) in closed {
                        out.extend(self.close(k, e));
                    }
                }
            }
        }
        // Kept empty between blocks (an engine clone copies no stale samples).
        vals.clear();
        sums.clear();
        self.block_vals = vals;
        self.scratch = sums;
    }

    /// split: every lane's trigger sum at sample `i` of the block (global index `idx`) into
    /// `sums`, its trigger stepped and its flat window fed; whether any lane is active, the
    /// lanes whose trigger closed or overflowed an event, and the flat window `[start, idx]`
    /// when every lane's sum was flat over it with an event open (each released at its start:
    /// [`Self::release_on_flat`]).
    fn step_triggers(
        &mut self,
        vals: &[f32],
        n: usize,
        i: usize,
        idx: u64,
        sums: &mut Vec<f64>,
    ) -> (bool, Vec<(usize, TriggerEvent)>, Option<u64>) {
        let mut any_active = false;
        let mut closed = Vec::new();
        // The flat test runs when the lanes' chunks complete (together: they are aligned on
        // the global index); `all_flat` holds while every lane so far is flat.
        let mut chunk_done = false;
        let mut all_flat = true;
        let mut window = 0;
        sums.clear();
        for (k, ls) in self.lanes.iter_mut().enumerate() {
            let mut sum = 0.0;
            for (&ci, w) in ls.weigh_idx.iter().zip(&ls.weigh_w) {
                let x = vals[ci * n + i];
                if x.is_finite() {
                    sum += w * (f64::from(x) - self.zero.baseline(ci));
                }
            }
            // The lane sum's idle σ; on noise-free data, the f32 resolution of its channels.
            let sigma = ls.noise.variance().sqrt();
            let on = self.cfg.trigger_k_sigma
                * if sigma.is_finite() {
                    sigma.max(ls.resolution)
                } else {
                    ls.resolution
                };
            match ls.trigger.step(idx, sum, on, &self.trig) {
                TriggerEvent::None => {}
                e => closed.push((k, e)),
            }
            any_active |= ls.trigger.is_active();
            if ls.flat.push(idx, sum) {
                chunk_done = true;
                if all_flat {
                    match ls.flat.flat(self.trig.release_ratio * on, on) {
                        Some((start, _)) => window = start,
                        None => all_flat = false,
                    }
                }
            }
            sums.push(sum);
        }
        let flat = (any_active && chunk_done && all_flat)
            .then(|| self.release_on_flat(window, idx + 1, &mut closed))
            .flatten();
        (any_active && flat.is_none(), closed, flat)
    }

    /// split, the release that does not need the zero levels: every lane's sum has been flat
    /// (chunk means within the release band) and below its trigger level over `[window, now)`.
    /// A moving vehicle changes a lane's sum by far more than the band over `min_idle`, on its
    /// own lane and (cross-talk) on the neighbouring one; a vehicle standing on the bridge
    /// holds its lane's sum above the trigger level — so the bridge is empty, whatever the
    /// levels say. Every open event is released at `window` (`closed` gets them) and the
    /// window's start is returned; `None`, and nothing released, when an event triggered
    /// inside the window (a vehicle may be arriving).
    fn release_on_flat(
        &mut self,
        window: u64,
        now: u64,
        closed: &mut Vec<(usize, TriggerEvent)>,
    ) -> Option<u64> {
        if self
            .lanes
            .iter()
            .any(|l| l.trigger.triggered_at().is_some_and(|t| t >= window))
        {
            return None;
        }
        for (k, ls) in self.lanes.iter_mut().enumerate() {
            if let Some(e) = ls.trigger.release_at(window, now, &self.trig) {
                closed.push((k, e));
            }
        }
        Some(window)
    }

    /// offset: an idle sample (`column[ci·n]` of each channel) updates the zero levels, the
    /// lanes' trigger `sums` their idle noise.
    fn track_idle(&mut self, column: &[f32], n: usize, sums: &[f64]) {
        for (ci, x) in column.iter().step_by(n).enumerate() {
            if x.is_finite() {
                self.zero.update(ci, f64::from(*x));
            }
        }
        for (ls, sum) in self.lanes.iter_mut().zip(sums) {
            ls.noise.update(*sum);
        }
    }

    /// What a trigger's event becomes: weighed, or rejected as too long.
    fn close(&mut self, k: usize, e: TriggerEvent) -> Vec<WimOutput> {
        match e {
            TriggerEvent::Closed { start, end } => {
                self.lanes[k].too_long_run = 0;
                self.process_event(k, start, end)
            }
            TriggerEvent::TooLong { start, end } => {
                let id = self.lanes[k].lane.id;
                let detail = format!("event longer than {} s", self.cfg.max_event_s);
                let r = Reject::new(RejectReason::TooLong, detail);
                let out = vec![self.reject(Some(id), start, end, r)];
                // A second too-long event in a row, with no idle moment between: the lane is
                // stuck above its release level, not merely carrying a long platoon.
                self.lanes[k].too_long_run += 1;
                if self.lanes[k].too_long_run >= 2 {
                    self.relevel(k, start, end);
                }
                out
            }
            TriggerEvent::None => Vec::new(),
        }
    }

    /// offset at a flat release over `[window, now)` (`release_on_flat`): the events released
    /// there (and any other that closed on this sample) are cut and weighed with the levels the
    /// trigger saw, as every event is; then each lane's weighing and FAD channels are re-levelled
    /// to their means over the window, the empty bridge's level now. (Taking the levels' change
    /// over the frozen stretch off the events as a linear ramp was tried: on the hazard test,
    /// seeds 71/72 and 91/92, it moved the gross-weight std by < 0.03 points and the axle count
    /// by one truck the wrong way — not kept.)
    fn close_flat(
        &mut self,
        window: u64,
        now: u64,
        closed: Vec<(usize, TriggerEvent)>,
        out: &mut Vec<WimOutput>,
    ) {
        // The lanes are released together: each event's cross-talk check must see the others
        // (an echo of the other lane's truck is dropped, not weighed), as it sees an event that
        // closed earlier or is still open.
        let oldest = self.ring.oldest();
        for (k, e) in &closed {
            if let TriggerEvent::Closed { start, end } = *e {
                self.lanes[*k].last_event = Some((start.max(oldest), end));
            }
        }
        tracing::debug!(
            window,
            events = closed.len(),
            "events released on a flat window, lanes re-levelled"
        );
        for (k, e) in closed {
            out.extend(self.close(k, e));
        }
        let mut chans: Vec<usize> = self
            .lanes
            .iter()
            .flat_map(|l| l.weigh_idx.iter().chain(&l.fad_idx).copied())
            .collect();
        chans.sort_unstable();
        chans.dedup();
        let mut buf = Vec::new();
        for ci in chans {
            if !self.ring.extract_into(ci, window, now, &mut buf) {
                continue;
            }
            let (sum, count) = buf
                .iter()
                .filter(|x| x.is_finite())
                .fold((0.0, 0usize), |(s, c), x| (s + x, c + 1));
            if count > 0 {
                self.zero.relevel(ci, sum / count as f64);
            }
        }
    }

    /// offset after a too-long event of lane `k` on `[start, end)`: the zero levels follow the
    /// gauges only while no lane is active, so in dense traffic with baseline wander a lane's
    /// sum can stay above the release level for good — every event too long, the levels never
    /// tracked again (24 h of the hazard simulator: 13,224 `too_long` rejects, 72 % of the trucks
    /// lost). Each of the lane's channels is re-levelled to the lowest 11-sample mean of the
    /// event: traffic loads a weighing or FAD gauge one way (sagging), and the bridge empties
    /// for a moment between two vehicles, so the lowest short mean is the empty bridge's level
    /// (biased low by about 2.5 σ/√11 of the channel's noise).
    fn relevel(&mut self, k: usize, start: u64, end: u64) {
        let chans: Vec<usize> = self.lanes[k]
            .weigh_idx
            .iter()
            .chain(&self.lanes[k].fad_idx)
            .copied()
            .collect();
        for ci in chans {
            let Some(x) = self.ring.extract(ci, start.max(self.ring.oldest()), end) else {
                continue;
            };
            let x: Vec<f64> = x.into_iter().filter(|v| v.is_finite()).collect();
            let lowest = crate::signal::filter::moving_average(&x, 11)
                .ok()
                .and_then(|m| m.into_iter().reduce(f64::min));
            if let Some(level) = lowest {
                self.zero.relevel(ci, level);
            }
        }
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

    /// One closed event of lane `k` on global samples `[start, end)`: cut to the ring, compared
    /// with the other lanes (an echo is dropped), made an [`Event`] and weighed.
    fn process_event(&mut self, k: usize, start: u64, end: u64) -> Vec<WimOutput> {
        let id = self.lanes[k].lane.id;
        let start = start.max(self.ring.oldest());
        if end <= start + 8 {
            let r = Reject::new(RejectReason::TooShort, "event shorter than 8 samples");
            return vec![self.reject(Some(id), start, end, r)];
        }
        let samples = self.lane_samples(k, start, end);
        let own = samples
            .as_ref()
            .map_or_else(ResponsePeaks::default, LaneSamples::response_peaks);
        let Some(overlap) = self.cross_talk(k, (start, end), own) else {
            return Vec::new();
        };
        self.lanes[k].last_event = Some((start, end));
        let lost = || Reject::new(RejectReason::LostSamples, "event no longer in the ring");
        if let Some((other, cond)) = overlap.inseparable {
            let detail = format!(
                "multiple presence on lanes {id} and {other}, which share weighing gauges whose \
                 transverse factors cannot separate them (condition {cond:.1} > \
                 wim.transverse_condition_max)"
            );
            let r = Reject::new(RejectReason::WeighFailed, detail);
            return vec![self.reject(Some(id), start, end, r)];
        }
        let weighed = samples
            .ok_or_else(lost)
            .and_then(|s| self.event(k, (start, end), s).ok_or_else(lost))
            .and_then(|ev| self.weigh(k, ev, &overlap.busy));
        weighed.unwrap_or_else(|r| {
            let detail = format!(
                "{} (overlapping lanes with their weighing-sum ratio: {:.3?})",
                r.detail, overlap.ratios
            );
            vec![self.reject(Some(id), start, end, Reject { detail, ..r })]
        })
    }

    /// split's cross-talk check. A heavy vehicle in one lane loads the other lane's weighing
    /// sensors too (the deck spreads the load across its width) and triggers that lane. Two
    /// signs tell the echo from a vehicle: its weighing sum is a small fraction of the
    /// overlapping lane's, and its FAD peaks are weaker relative to that sum (FAD peaks are
    /// local). `None` when lane `k`'s event over `range` (response `own`) is such an echo of an
    /// overlapping lane's event (dropped, not a reject).
    fn cross_talk(
        &self,
        k: usize,
        (start, end): (u64, u64),
        own: ResponsePeaks,
    ) -> Option<Overlap> {
        let ratio = self.cfg.cross_talk_ratio;
        let mut overlap = Overlap {
            inseparable: None,
            ratios: Vec::new(),
            busy: Vec::new(),
        };
        for j in 0..self.lanes.len() {
            let o = &self.lanes[j];
            let overlaps = j != k
                && (o.trigger.active_start(&self.trig).is_some_and(|s| s < end)
                    || o.last_event.is_some_and(|(s, e)| s < end && e > start));
            if !overlaps {
                continue;
            }
            let their_samples = self.lane_samples(j, start, end);
            let theirs = their_samples
                .as_ref()
                .map_or_else(ResponsePeaks::default, LaneSamples::response_peaks);
            overlap
                .ratios
                .push((o.lane.id, theirs.sum / own.sum.max(1e-300)));
            // Which sign tells an echo: lanes that share one FAD pair see the same FAD peaks
            // (the weighing-sum ratio alone); lanes that weigh the same plain sum of shared
            // gauges see the same sum (the FAD peaks alone: an echo's are below `ratio` of the
            // other lane's); otherwise both.
            let me = &self.lanes[k];
            let shared_fad = me.fad_idx[0] == o.fad_idx[0] || me.fad_idx[0] == o.fad_idx[1];
            let same_sum = me
                .inseparable
                .as_ref()
                .is_some_and(|(ids, _)| ids.contains(&o.lane.id));
            let echo = |a: ResponsePeaks, b: ResponsePeaks| {
                if shared_fad {
                    a.sum < ratio * b.sum
                } else if same_sum {
                    a.fad < ratio * b.fad
                } else {
                    a.is_echo_of(b, ratio)
                }
            };
            if echo(own, theirs) {
                tracing::debug!(
                    lane = self.lanes[k].lane.id,
                    other = o.lane.id,
                    "event dropped as cross-talk of another lane"
                );
                return None;
            }
            if !echo(theirs, own) {
                overlap
                    .busy
                    .push((j, their_samples.as_ref().map(LaneSamples::channel_sum)));
                if same_sum {
                    overlap.inseparable =
                        me.inseparable.as_ref().map(|(_, cond)| (o.lane.id, *cond));
                }
            }
        }
        Some(overlap)
    }

    /// Lane `k`'s samples on global samples `[start, end)`, zero levels removed; `None` when
    /// they are gone.
    fn lane_samples(&self, k: usize, start: u64, end: u64) -> Option<LaneSamples> {
        let ls = &self.lanes[k];
        let mut s = LaneSamples::extract(
            &self.ring,
            &self.zero,
            &ls.weigh_idx,
            ls.fad_idx,
            (start, end),
            &self.axle_p,
            self.equaliser.as_ref(),
        )?;
        // The lane's weights (1 for a plain sum): each channel as it enters the lane's response,
        // its idle σ with it.
        for (c, w) in ls.weigh_w.iter().enumerate() {
            if *w != 1.0 {
                s.weigh[c].0.iter_mut().for_each(|x| *x *= w);
                s.sigma[c] *= w.abs();
            }
        }
        Some(s)
    }

    /// Lane `k`'s [`Event`] on `[start, end)` with its `samples`: the acceleration source's
    /// samples (when acceleration B-WIM can run), the temperature, the clock; `None` when the
    /// samples are gone.
    fn event(&self, k: usize, (start, end): (u64, u64), samples: LaneSamples) -> Option<Event> {
        let ls = &self.lanes[k];
        let acceleration = match (ls.accel, &self.sg) {
            (Some((ci, _)), Some(_)) => Some(
                self.ring
                    .extract_offset(ci, start, end, self.zero.baseline(ci))?
                    .0,
            ),
            _ => None,
        };
        Some(Event {
            lane: ls.lane.id,
            start,
            end,
            samples,
            acceleration,
            temperature_c: self.temperature,
            clock: self.clock,
        })
    }

    /// Weigh one event of lane `k`: the chain of stages, then the records.
    fn weigh(
        &mut self,
        k: usize,
        mut ev: Event,
        busy: &[(usize, Option<Vec<f64>>)],
    ) -> Result<Vec<WimOutput>, Reject> {
        let other_busy = !busy.is_empty();
        // split's channel checks (each channel against its own noise and history): the sum.
        let k_dead = self.cfg.dead_channel_k_sigma;
        let sum = event::weighing_sum(&ev.samples, &self.lanes[k].channels, k_dead);
        if let Ok(w) = &sum {
            self.lanes[k].channels.learn(w);
        }
        let mut sum = sum?;
        self.remove_cross_talk(k, busy, &mut sum.sum);
        let ls = &self.lanes[k];
        let mut flags = sum.flags;
        // axles on the FAD pair, then speed (all axles timed jointly on both sensors).
        // The FADs with the logger's declared low-pass equalised out (the raw pair without one).
        let [fad1, fad2] = ev.samples.detector_fad();
        let [f1, f2] = &ev.samples.filtered;
        let pre = self.trig.pre as usize;
        let peaks = axles::detect_event([fad1, fad2], [f1, f2], ls.fad_beta, pre, &self.axle_p)?;
        let z = axles::filtered_difference(fad1, fad2, ls.fad_beta, &self.axle_p);
        let speed = speed::measure(&peaks, [f1, f2], &z, &self.speed_params(k), &self.fadfit)?;
        // weigh: strain Moses (ghost axles dropped), the free vibration, acceleration Moses.
        let noise_var = ls.noise.variance() * sum.scale * sum.scale;
        let strain = weigh::strain(&speed.t_axle, speed.v, &sum.sum, noise_var, &self.strain(k))?;
        let layout = &strain.layout;
        let last_offset_m = *layout.offsets_m.last().unwrap();
        let fv =
            freevib::first_frequency(&sum.sum, &layout.first_axle_s, last_offset_m, &self.fv());
        let acceleration = match (ev.acceleration.take(), ls.accel, &self.sg) {
            (Some(x), Some((_, kind)), Some(sg)) => {
                let setup = self.accel(k, sg, kind == ChannelKind::Strain);
                accel::weigh_event(x, layout, speed.v, &setup)
            }
            _ => AccelWeighing::default(),
        };
        // flags: what the stages saw, then the strain result judged.
        // The axle count is in doubt when an axle kept is marginal against the ghost rule: the
        // weighing gauges, a second set of sensors independent of the FADs, do not clearly
        // confirm it. An axle the FADs found on one sensor's evidence (`lone_kept`), or with the
        // FAD delay from the cross-correlation, that Moses then gives a clear load is confirmed
        // by them; a peak Moses gives no load is dropped as a ghost and leaves no doubt either.
        // (The FAD-side rule `delay_from_xcorr && lone_kept` flagged 1.9 % of the hazard test's
        // clean trucks once the logger's filter was equalised, to catch one more of its ten
        // wrong axle counts than this rule alone: docs/wim.md.)
        if strain.marginal {
            flags.set(WarningFlags::AXLES_UNCERTAIN);
        }
        if speed.mismatch {
            flags.set(WarningFlags::SPEED_MISMATCH);
        }
        if other_busy {
            flags.set(WarningFlags::MULTIPLE_PRESENCE);
        }
        let ctx = FitContext {
            calibrated: ls.calibrated,
            has_temperature: ev.temperature_c.is_some(),
            poor_fit_ratio: self.cfg.poor_fit_ratio,
        };
        flags.set(flags::strain_flags(&strain.fit.result, ctx, &mut self.lanes[k].fits).0);
        let weighed = Weighed {
            sum,
            speed,
            strain,
            acceleration,
            free_vibration_hz: fv,
            flags,
        };
        Ok(self.records(&ev, weighed))
    }

    /// The lane state of lane id `id`.
    /// Multiple presence: lane `k`'s weighing `sum` over its event less the response of the
    /// vehicles of the `busy` lanes (with their sums over the same samples), with the
    /// calibration's cross-talk ratios. Over the lanes M = {k} ∪ busy (those with a ratio), each
    /// lane's plain sum is s_a = r_a + Σ_b c_ab·r_b (r_b lane b's vehicles' response on its own
    /// sum, c_ab the ratio into lane a from lane b); lane k's own response is row k of C⁻¹
    /// applied to the sums at every sample. Exact in that linear model whatever the vehicles
    /// do, so a lane with no vehicle (r_b = 0) leaves r_k unchanged. Nothing changes without
    /// ratios (no calibration, one lane, shared gauges — lanes with ratios weigh plain sums of
    /// their own gauges, so a busy lane's channel sum is its plain sum).
    fn remove_cross_talk(&self, k: usize, busy: &[(usize, Option<Vec<f64>>)], sum: &mut [f64]) {
        let ls = &self.lanes[k];
        let with_ratio: Vec<&(usize, Option<Vec<f64>>)> = busy
            .iter()
            .filter(|(j, _)| ls.cross.iter().any(|(b, _)| b == j))
            .collect();
        if with_ratio.is_empty() {
            return;
        }
        let m: Vec<usize> = std::iter::once(k)
            .chain(with_ratio.iter().map(|(j, _)| *j))
            .collect();
        let ratio = |a: usize, b: usize| {
            self.lanes[a]
                .cross
                .iter()
                .find(|(j, _)| *j == b)
                .map_or(0.0, |(_, c)| *c)
        };
        let c = nalgebra::DMatrix::from_fn(m.len(), m.len(), |i, j| {
            if i == j { 1.0 } else { ratio(m[i], m[j]) }
        });
        let Some(inv) = c.try_inverse() else {
            return;
        };
        // Row 0 (lane k): its own sum's weight, then each busy lane's plain sum's.
        let Some(others) = with_ratio
            .iter()
            .enumerate()
            .map(|(i, (_, s))| Some((inv[(0, i + 1)], s.as_ref()?)))
            .collect::<Option<Vec<(f64, &Vec<f64>)>>>()
        else {
            return;
        };
        let own = inv[(0, 0)];
        for (t, x) in sum.iter_mut().enumerate() {
            *x = own * *x + others.iter().map(|(w, s)| w * s[t]).sum::<f64>();
        }
    }

    fn lanes_by_id(&self, id: u8) -> Option<&LaneState> {
        self.lanes.iter().find(|l| l.lane.id == id)
    }

    /// Lane `k`'s inputs of [`speed::measure`].
    fn speed_params(&self, k: usize) -> SpeedParams {
        SpeedParams {
            distance_m: self.lanes[k].fad_distance_m,
            fs: self.fs,
            fad_kernel_width_m: self.cfg.fad_kernel_width_m,
            mismatch_ratio: self.cfg.speed_mismatch_ratio,
        }
    }

    /// Lane `k`'s inputs of [`weigh::strain`].
    fn strain(&self, k: usize) -> StrainSetup<'_> {
        StrainSetup {
            line: &self.lanes[k].strain_il,
            layout: LayoutParams {
                fs: self.fs,
                fad1_s_m: self.lanes[k].fad_s[0],
                bridge_m: self.site.bridge.length_m(),
                group_spacing_m: self.cfg.group_spacing_m,
            },
            moses: self.moses,
            ghost: GhostRule {
                ratio: self.cfg.ghost_axle_ratio,
                k_se: self.cfg.ghost_axle_k_se,
            },
        }
    }

    /// The inputs of [`freevib::first_frequency`].
    fn fv(&self) -> FreeVibrationParams {
        FreeVibrationParams {
            bridge_m: self.site.bridge.length_m(),
            fs: self.fs,
            min_s: self.cfg.free_vibration_min_s,
            band_hz: self.cfg.free_vibration_band_hz,
        }
    }

    /// Lane `k`'s inputs of [`accel::weigh_event`].
    fn accel<'a>(&'a self, k: usize, sg: &'a SavitzkyGolay, derive: bool) -> AccelSetup<'a> {
        let ls = &self.lanes[k];
        AccelSetup {
            sg,
            derive,
            lines: AccelLines {
                bands: &ls.accel_bands,
                calibrated: ls.accel_il.as_ref(),
                theoretical: ls.single_il.as_ref(),
            },
            pre_margin: self.trig.pre as usize,
            sg_window: self.cfg.accel_sg_window,
            moses: self.moses,
        }
    }

    /// The event's signals and one record per vehicle (cut at gaps longer than
    /// `max_axle_spacing_m`); the signals go with every record of it (moved into the last one).
    fn records(&self, ev: &Event, w: Weighed) -> Vec<WimOutput> {
        let fs = self.fs;
        let v = w.speed.v;
        let StrainWeighing {
            layout,
            fit,
            t_axle,
            ..
        } = &w.strain;
        let cuts = axles::vehicle_cuts(t_axle, v, fs, self.cfg.max_axle_spacing_m);
        let mut flags = w.flags;
        if cuts.len() > 2 {
            flags.set(WarningFlags::MULTIPLE_PRESENCE);
            flags.set(WarningFlags::SPLIT);
        }
        // The calibration's speed/temperature factor (docs/calibration.md) scales the strain
        // loads; the fit's χ² and condition are the line's and stay as they are.
        let g = self
            .lanes
            .iter()
            .find(|l| l.lane.id == ev.lane)
            .and_then(|l| l.factor)
            .map_or(1.0, |f| f.at(v, ev.temperature_c));
        let mut r = fit.result.clone();
        if g.is_finite() && g > 0.0 && g != 1.0 {
            r.axle_loads_n.iter_mut().for_each(|x| *x /= g);
            r.gvw_n /= g;
        }
        let r = &r;
        let acc_result = w.acceleration.result.as_ref();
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
                .filter(|w| w.axle_loads_n.len() == layout.offsets_m.len())
                .map(sub);
            let mut f = flags;
            let limits = self
                .lanes_by_id(ev.lane)
                .is_some_and(|l| l.calibrated)
                .then_some(flags::LegalLimits {
                    gvw_n: self.cfg.overload_gvw_n,
                    axle_n: self.cfg.overload_axle_n,
                });
            f.set(flags::vehicle_flags(&strain, limits).0);
            let g = &layout.groups[a..b];
            records.push(VehicleRecord {
                time_ns: ev
                    .clock
                    .time_ns(ev.start as f64 + layout.t0 + layout.offsets_m[a] * fs / v),
                lane: ev.lane,
                speed_mps: v,
                spacings_m: layout.spacings_m[a..b - 1].to_vec(),
                class: axles::class_code(g),
                temperature_c: ev.temperature_c,
                strain,
                acceleration,
                free_vibration_hz: w.free_vibration_hz,
                flags: f,
                truth_id: None,
            });
        }
        let signals = self.signals(ev, w);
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
        out
    }

    /// The event's signals: the weighing sum and its Moses fit, the acceleration and its fit,
    /// the FAD pair, the axles' passage between the FAD sensors.
    fn signals(&self, ev: &Event, w: Weighed) -> EventSignals {
        let layout = &w.strain.layout;
        let mut weighing_fit = vec![0.0f32; ev.len()];
        for (i, y) in w.strain.fit.fit.iter().enumerate() {
            weighing_fit[layout.window.start + i] = *y as f32;
        }
        let [(fad1, _), (fad2, _)] = &ev.samples.fad;
        EventSignals {
            start_ns: ev.time_ns(0.0),
            sample_rate_hz: self.site.sample_rate_hz,
            weighing_sum: w.sum.sum.iter().map(|x| *x as f32).collect(),
            weighing_fit,
            acceleration: w.acceleration.signal,
            acceleration_fit: w.acceleration.fit,
            fad: [
                fad1.iter().map(|x| *x as f32).collect(),
                fad2.iter().map(|x| *x as f32).collect(),
            ],
            axle_samples: w
                .strain
                .t_axle
                .iter()
                .map(|t| t + 0.5 * w.speed.lag)
                .collect(),
        }
    }
}

/// Restart support (issue 15): the engine's continuous state at a block boundary, so a restarted
/// daemon continues with the same zero levels and noise instead of re-estimating them.
impl WimEngine {
    /// The state to save at a block boundary. Only meaningful as a resume point when
    /// [`Self::is_idle`]: open events, the sample ring and the triggers are not part of it.
    pub fn zero_state(&self) -> ZeroState {
        ZeroState {
            zero: self.zero.clone(),
            noise: self.lanes.iter().map(|l| l.noise).collect(),
            chi2: self.lanes.iter().map(|l| l.fits.state()).collect(),
            next_index: self.ring.next_index(),
            expected_seq: self.expected_seq,
            temperature: self.reading,
            last_end_ns: self.last_end_ns,
        }
    }

    /// Continue from a saved [`ZeroState`] (on a fresh engine, before the first block): the next
    /// block is weighed exactly as the engine that saved it would have weighed it, if it was idle.
    pub fn restore_zero_state(&mut self, s: &ZeroState) -> Result<(), WimError> {
        if s.noise.len() != self.lanes.len() || s.chi2.len() != self.lanes.len() {
            return Err(WimError::ResumeState(format!(
                "{} lanes saved, the site has {}",
                s.noise.len(),
                self.lanes.len()
            )));
        }
        if !self.zero.continue_from(&s.zero) {
            return Err(WimError::ResumeState(
                "the saved zero levels are for another channel count".into(),
            ));
        }
        for ((ls, n), (sum, count)) in self.lanes.iter_mut().zip(&s.noise).zip(&s.chi2) {
            ls.noise.continue_from(n);
            ls.resolution = ls
                .weigh_idx
                .iter()
                .zip(&ls.weigh_w)
                .map(|(&ci, w)| w.abs() * f64::from(f32::EPSILON) * self.zero.baseline(ci).abs())
                .sum::<f64>()
                .max(f64::MIN_POSITIVE);
            ls.fits = FitHistory::from_state((*sum, *count));
            ls.trigger.reset();
            ls.flat = FlatWindow::new(self.trig.min_idle);
            ls.last_event = None;
        }
        self.ring.reset(s.next_index);
        self.expected_seq = s.expected_seq;
        self.reading = s.temperature;
        self.last_end_ns = s.last_end_ns;
        Ok(())
    }

    /// No lane has an event open.
    pub fn is_idle(&self) -> bool {
        self.lanes.iter().all(|l| !l.trigger.is_active())
    }

    /// Start (with its pre-trigger margin), ns, of the earliest event still open.
    pub fn open_event_start_ns(&self) -> Option<i64> {
        self.lanes
            .iter()
            .filter_map(|l| l.trigger.active_start(&self.trig))
            .min()
            .map(|s| self.clock.time_ns(s as f64))
    }
}
