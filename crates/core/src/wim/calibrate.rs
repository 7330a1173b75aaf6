//! Influence-line calibration from trucks of known axle loads and spacings.
//!
//! Two methods, for strain and for derived acceleration:
//!
//! * **Matrix method** (OBrien, Quilligan & Karoumi 2006, "Calculating an influence line from
//!   direct measurements"; seed-000 §2.3): with known loads W_j and offsets d_j, the response of
//!   every scan is linear in the line's ordinates, R_i = Σ_j W_j·I(s_i − d_j), I sampled on a grid
//!   with linear interpolation. All trucks' scans are stacked into one least-squares system,
//!   regularised by a second-difference smoothness penalty λ·‖D₂·I‖ (λ = `smoothing` × the RMS
//!   column norm of the system), and solved by Householder QR.
//! * **Per-truck aligned mean** (seed-000 §2.3, field): the same solve for each truck alone; the
//!   lines are shifted (linear interpolation) so that their highest peaks coincide at the mean peak
//!   position, then averaged.
//!
//! The acceleration line is calibrated on derived acceleration ÷ v² (see [`super::accel`]). The
//! result is a versioned JSON document ([`Calibration`], defined with its file format in
//! [`super::calibration`], which the engine reads without depending on this procedure).
//!
//! The room fits lines to trucks it is given ([`speed_calibration`], then [`fit_lines`]); it
//! neither runs the engine for a calibration nor matches records to trucks: that chain is
//! `harness::calibrate`, so this file does not depend on the engine.

use super::WimError;
use super::il::{InfluenceLine, lane_s, theoretical_strain};
use crate::config::Site;
use crate::model::{EventSignals, NS_PER_S, VehicleRecord, VehicleTruth};
use crate::signal::stats::median;
use nalgebra::{DMatrix, DVector};

pub use super::calibration::{
    Calibration, CalibrationMethod, CrossTalk, FORMAT_VERSION, FactorModel, GaugeShare,
    LaneCalibration, SpeedBandLine,
};
use crate::model::Block;

/// Overlapping speed bands of `per_band` consecutive trucks (by speed), each band starting
/// `per_band / 2` trucks after the previous one, the last ending at the fastest truck: index
/// ranges into the speed-sorted trucks. None when there are fewer than 2·`per_band` trucks
/// (one band would be the all-truck line) or `per_band` < 2.
pub fn speed_bands(n: usize, per_band: usize) -> Vec<std::ops::Range<usize>> {
    if per_band < 2 || n < 2 * per_band {
        return Vec::new();
    }
    let stride = (per_band / 2).max(1);
    let mut out = Vec::new();
    let mut a = 0;
    loop {
        if a + per_band >= n {
            out.push(n - per_band..n);
            break;
        }
        out.push(a..a + per_band);
        a += stride;
    }
    out
}

/// One calibration pass: the engine's record and signals of it and the truck's static axle loads
/// and spacings (the simulator's truth, or a campaign's statically weighed truck). Its arrival
/// time, speed and temperature are the record's: what the engine measured.
#[derive(Debug, Clone, Copy)]
pub struct TruckPass<'a> {
    pub record: &'a VehicleRecord,
    pub signals: &'a EventSignals,
    /// Static axle loads, N, front to rear.
    pub axle_loads_n: &'a [f64],
    /// Static spacings, m (one fewer than the loads).
    pub spacings_m: &'a [f64],
}

impl<'a> TruckPass<'a> {
    /// A pass of a truck whose simulator truth is known.
    pub fn of_truth(
        record: &'a VehicleRecord,
        signals: &'a EventSignals,
        truth: &'a VehicleTruth,
    ) -> Self {
        Self {
            record,
            signals,
            axle_loads_n: &truth.axle_loads_n,
            spacings_m: &truth.spacings_m,
        }
    }

    /// Distance from the first axle to each axle, m.
    pub fn axle_offsets_m(&self) -> Vec<f64> {
        let mut d = 0.0;
        std::iter::once(0.0)
            .chain(self.spacings_m.iter().map(|s| {
                d += s;
                d
            }))
            .collect()
    }

    /// The record's axle count is the truck's.
    fn usable(&self, lane: u8) -> bool {
        self.record.lane == lane && self.record.axle_count() == self.axle_loads_n.len()
    }

    /// The lane's weighing sum of the pass.
    fn weighing_sum(&self) -> Vec<f64> {
        self.signals
            .weighing_sum
            .iter()
            .map(|x| f64::from(*x))
            .collect()
    }
}

/// Grid and smoothing of the calibrated lines.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridParams {
    pub x0_m: f64,
    pub dx_m: f64,
    pub n: usize,
    /// λ relative to the RMS column norm.
    pub smoothing: f64,
}

impl GridParams {
    /// The bridge plus 0.5 m either side, every 5 cm.
    pub fn for_site(site: &Site) -> Self {
        let l = site.bridge.length_m();
        Self {
            x0_m: -0.5,
            dx_m: 0.05,
            n: ((l + 1.0) / 0.05).round() as usize + 1,
            smoothing: 0.02,
        }
    }
}

/// Rows of the matrix method for one truck: (row coefficients over the grid, response).
fn truck_rows(
    p: &TruckPass,
    response: &[f64],
    g: &GridParams,
    rows: &mut Vec<(Vec<(usize, f64)>, f64)>,
) {
    let fs = f64::from(p.signals.sample_rate_hz);
    let v = p.record.speed_mps;
    let offsets = p.axle_offsets_m();
    let end = g.x0_m + g.dx_m * (g.n - 1) as f64;
    for (i, r) in response.iter().enumerate() {
        let t = (p.signals.start_ns - p.record.time_ns) as f64 / NS_PER_S as f64 + i as f64 / fs;
        let s = v * t;
        let mut coef = Vec::new();
        for (w, d) in p.axle_loads_n.iter().zip(&offsets) {
            let u = (s - d - g.x0_m) / g.dx_m;
            if u >= 0.0 && s - d <= end {
                let k = (u.floor() as usize).min(g.n - 2);
                let f = u - k as f64;
                coef.push((k, w * (1.0 - f)));
                coef.push((k + 1, w * f));
            }
        }
        if !coef.is_empty() && r.is_finite() {
            rows.push((coef, *r));
        }
    }
}

fn solve_rows(rows: &[(Vec<(usize, f64)>, f64)], g: &GridParams) -> Result<Vec<f64>, WimError> {
    if rows.len() < g.n {
        return Err(WimError::Calibration(format!(
            "{} scans for {} ordinates",
            rows.len(),
            g.n
        )));
    }
    let m = rows.len();
    let mut a = DMatrix::zeros(m + g.n - 2, g.n);
    let mut b = DVector::zeros(m + g.n - 2);
    for (i, (coef, r)) in rows.iter().enumerate() {
        for (k, c) in coef {
            a[(i, *k)] += c;
        }
        b[i] = *r;
    }
    let rms_col = (a.iter().map(|x| x * x).sum::<f64>() / g.n as f64).sqrt();
    let lambda = g.smoothing * rms_col;
    for k in 0..g.n - 2 {
        a[(m + k, k)] = lambda;
        a[(m + k, k + 1)] = -2.0 * lambda;
        a[(m + k, k + 2)] = lambda;
    }
    let qr = a.qr();
    let mut qtb = b;
    qr.q_tr_mul(&mut qtb);
    let r = qr.r();
    let rhs = qtb.rows(0, g.n).into_owned();
    let x = r.solve_upper_triangular(&rhs).ok_or_else(|| {
        WimError::Calibration("singular calibration system (trucks do not cover the line)".into())
    })?;
    if x.iter().any(|v| !v.is_finite()) {
        return Err(WimError::Calibration("non-finite ordinates".into()));
    }
    Ok(x.iter().copied().collect())
}

fn line(g: &GridParams, ordinates: Vec<f64>) -> InfluenceLine {
    InfluenceLine {
        x0_m: g.x0_m,
        dx_m: g.dx_m,
        ordinates,
    }
}

/// A pass's acceleration response per unit v², the quantity the acceleration line is fitted to
/// (the engine resamples it by x = v·t and scales it back by v²).
fn acceleration_per_v2(p: &TruckPass) -> Vec<f64> {
    let v2 = p.record.speed_mps.powi(2);
    p.signals
        .acceleration
        .iter()
        .map(|x| f64::from(*x) / v2)
        .collect()
}

/// Calibrate one line from `passes`; `response(pass)` gives the signal to fit.
pub fn calibrate_line(
    passes: &[TruckPass],
    response: impl Fn(&TruckPass) -> Vec<f64>,
    g: &GridParams,
    method: CalibrationMethod,
) -> Result<InfluenceLine, WimError> {
    if passes.is_empty() {
        return Err(WimError::Calibration("no calibration trucks".into()));
    }
    match method {
        CalibrationMethod::Matrix => {
            let mut rows = Vec::new();
            for p in passes {
                truck_rows(p, &response(p), g, &mut rows);
            }
            Ok(line(g, solve_rows(&rows, g)?))
        }
        CalibrationMethod::PerTruckAligned => {
            let mut lines = Vec::new();
            for p in passes {
                let mut rows = Vec::new();
                truck_rows(p, &response(p), g, &mut rows);
                lines.push(line(g, solve_rows(&rows, g)?));
            }
            let peaks: Vec<f64> = lines.iter().map(|l| l.peak().0).collect();
            let mean_peak = peaks.iter().sum::<f64>() / peaks.len() as f64;
            let ord = (0..g.n)
                .map(|k| {
                    let s = g.x0_m + k as f64 * g.dx_m;
                    lines
                        .iter()
                        .zip(&peaks)
                        .map(|(l, p)| l.at(s + p - mean_peak))
                        .sum::<f64>()
                        / lines.len() as f64
                })
                .collect();
            Ok(line(g, ord))
        }
    }
}

/// Pass 1 of a calibration from known trucks (the harness runs the engine and matches records to
/// trucks: `harness::calibrate`, `harness::calibrate_campaign`): `ratios` holds, for every usable
/// pass of an uncalibrated engine (its detected axle count the truck's), its lane and the ratio
/// of true to measured speed — the simulator's known speed over the measured one, or a campaign
/// truck's static wheelbase over the measured wheelbase (spacings are Δt·v). Fixes each lane's
/// effective FAD distance: the geometric one × the median ratio (it absorbs the small, systematic
/// shift of the FAD peaks that the deck's global response adds); the lines are the theoretical
/// ones. Lanes without a ratio are left out.
pub fn speed_calibration(
    site: &Site,
    ratios: &[(u8, f64)],
    method: CalibrationMethod,
    created: &str,
) -> Result<Calibration, WimError> {
    let l = site.bridge.length_m();
    let mut speed_only = Calibration {
        format_version: FORMAT_VERSION,
        site: site.name.clone(),
        created: created.into(),
        method,
        lanes: Vec::new(),
    };
    for lane in &site.lanes {
        let ratios: Vec<f64> = ratios
            .iter()
            .filter(|(l, x)| *l == lane.id && x.is_finite() && *x > 0.0)
            .map(|(_, x)| *x)
            .collect();
        let geometric = match lane.fad_channels.map(|c| site.channel(c).map(|c| c.x_m)) {
            [Some(a), Some(b)] => {
                (lane_s(lane.direction, l, b) - lane_s(lane.direction, l, a)).abs()
            }
            _ => return Err(WimError::UnknownLane(lane.id)),
        };
        if ratios.is_empty() {
            continue;
        }
        speed_only.lanes.push(LaneCalibration {
            lane: lane.id,
            weighing_channels: lane.weighing_channels.clone(),
            strain: theoretical_strain(site, lane.direction, &lane.weighing_channels, 0.01),
            acceleration_channel: None,
            acceleration: None,
            trucks: ratios.len(),
            temperature_range_c: [f64::NAN; 2],
            speed_range_mps: [f64::NAN; 2],
            fad_distance_m: Some(geometric * median(&ratios)),
            acceleration_bands: Vec::new(),
            factor: None,
            transverse: Vec::new(),
            cross_talk: Vec::new(),
        });
    }
    Ok(speed_only)
}

/// One calibration pass for the transverse factors: its lane and the time span over which the
/// vehicle is on the bridge, ns (the record's arrival to its last axle's exit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PassSpan {
    pub lane: u8,
    pub start_ns: i64,
    pub end_ns: i64,
}

impl PassSpan {
    /// The span of a record of `site`: from its first axle's arrival on the bridge to its last
    /// axle's exit at the measured speed.
    pub(crate) fn of(site: &Site, r: &VehicleRecord) -> Self {
        let length = site.bridge.length_m() + r.spacings_m.iter().sum::<f64>();
        let dur = if r.speed_mps > 0.0 {
            length / r.speed_mps
        } else {
            0.0
        };
        Self {
            lane: r.lane,
            start_ns: r.time_ns,
            end_ns: r.time_ns + (dur * NS_PER_S as f64) as i64,
        }
    }
}

/// The samples of channel index `ci` in `blocks` (time order) from `t0` to `t1` ns, invalid ones
/// as NaN.
fn channel_window(blocks: &[Block], ci: usize, t0: i64, t1: i64) -> Vec<f64> {
    let mut out = Vec::new();
    let first = blocks.partition_point(|b| b.start_ns + b.duration_ns() <= t0);
    for b in &blocks[first..] {
        if b.start_ns > t1 {
            break;
        }
        let Some(c) = b.channels.get(ci) else {
            continue;
        };
        let dt = NS_PER_S as f64 / f64::from(b.sample_rate_hz);
        for (i, (x, ok)) in c.samples.iter().zip(&c.valid).enumerate() {
            let t = b.start_ns + (i as f64 * dt) as i64;
            if t >= t0 && t <= t1 {
                out.push(if *ok { f64::from(*x) } else { f64::NAN });
            }
        }
    }
    out
}

/// Channel `channel`'s samples over a calibration pass `span`, less its zero level there: the
/// median of the 0.25 s before the vehicle arrives (invalid samples NaN); `None` without a valid
/// sample before it or for a channel the site does not have.
fn pass_window(site: &Site, blocks: &[Block], channel: u16, span: &PassSpan) -> Option<Vec<f64>> {
    let lead = NS_PER_S / 4;
    let ci = site.channel_index(channel)?;
    let zero: Vec<f64> = channel_window(blocks, ci, span.start_ns - lead, span.start_ns)
        .into_iter()
        .filter(|x| x.is_finite())
        .collect();
    if zero.is_empty() {
        return None;
    }
    let z = median(&zero);
    let x = channel_window(blocks, ci, span.start_ns, span.end_ns);
    Some(x.into_iter().map(|v| v - z).collect())
}

/// The transverse factors (`wim::transverse`) of every lane that shares weighing gauges with
/// another and has calibration passes in `spans` (its trucks alone on the bridge): over the
/// gauges G of the lane's group, gauge c's factor is the least-squares share of the group's sum
/// X = Σ_{c∈G} x_c taken by x_c over all the lane's passes, S_c = Σ⟨x_c, X⟩ / Σ⟨X, X⟩ (each
/// gauge's zero level the median of the 0.25 s before the vehicle arrives), so that the factors
/// sum to 1. From simulator truth or from a campaign alike: it needs only the passes' spans.
pub(crate) fn transverse_shares(
    site: &Site,
    blocks: &[Block],
    spans: &[PassSpan],
) -> Vec<(u8, Vec<GaugeShare>)> {
    let mut out = Vec::new();
    for (k, lane) in site.lanes.iter().enumerate() {
        let members = super::transverse::group(site, k);
        if members.len() < 2 {
            continue;
        }
        let gauges = super::transverse::group_gauges(site, &members);
        let mut cross = vec![0.0; gauges.len()];
        let mut total = 0.0;
        for span in spans.iter().filter(|s| s.lane == lane.id) {
            let windows: Option<Vec<Vec<f64>>> = gauges
                .iter()
                .map(|c| pass_window(site, blocks, *c, span))
                .collect();
            let Some(w) = windows else { continue };
            let n = w.iter().map(Vec::len).min().unwrap_or(0);
            for i in 0..n {
                let x: Vec<f64> = w.iter().map(|c| c[i]).collect();
                if x.iter().any(|v| !v.is_finite()) {
                    continue;
                }
                let sum: f64 = x.iter().sum();
                for (acc, xc) in cross.iter_mut().zip(&x) {
                    *acc += xc * sum;
                }
                total += sum * sum;
            }
        }
        if total > 0.0 {
            out.push((
                lane.id,
                gauges
                    .iter()
                    .zip(&cross)
                    .map(|(c, x)| GaugeShare {
                        channel: *c,
                        share: x / total,
                    })
                    .collect(),
            ));
        }
    }
    out
}

/// The cross-talk ratios ([`CrossTalk`]) between lanes with disjoint weighing gauges, from the
/// calibration passes in `spans` (each truck alone on the bridge): for lane k and another lane
/// j, c_kj = Σ⟨s_k, s_j⟩ / Σ⟨s_j, s_j⟩ over lane j's passes, s the lanes' plain weighing sums
/// (each gauge's zero level the median of the 0.25 s before the vehicle arrives) — the
/// least-squares response of lane k's sum per unit of lane j's while only lane j is loaded.
/// The model behind it: the gauges of both lanes lie on the same cross-section, so a vehicle's
/// response on the other lane's gauges has the shape of its response on its own lane's,
/// scaled (checked in docs/wim.md on the hazard simulator: the residual of the fit).
pub(crate) fn cross_talk_ratios(
    site: &Site,
    blocks: &[Block],
    spans: &[PassSpan],
) -> Vec<(u8, Vec<CrossTalk>)> {
    // Lane k's plain weighing sum over a span.
    let lane_sum = |k: usize, span: &PassSpan| -> Option<Vec<f64>> {
        let mut sum: Option<Vec<f64>> = None;
        for c in &site.lanes[k].weighing_channels {
            let x = pass_window(site, blocks, *c, span)?;
            match &mut sum {
                None => sum = Some(x),
                Some(s) => {
                    let n = s.len().min(x.len());
                    s.truncate(n);
                    s.iter_mut().zip(&x).for_each(|(a, v)| *a += v);
                }
            }
        }
        sum
    };
    // Lanes that share gauges with any other are separated by their transverse factors, and
    // their sums are not plain sums: no ratio into or from them.
    let alone = |k: usize| super::transverse::group(site, k).len() == 1;
    let disjoint = |k: usize, j: usize| {
        let a = &site.lanes[k].weighing_channels;
        alone(k)
            && alone(j)
            && site.lanes[j]
                .weighing_channels
                .iter()
                .all(|c| !a.contains(c))
    };
    let mut out = Vec::new();
    for k in 0..site.lanes.len() {
        let mut ratios = Vec::new();
        for j in (0..site.lanes.len()).filter(|&j| j != k && disjoint(k, j)) {
            let (mut cross, mut total) = (0.0, 0.0);
            for span in spans.iter().filter(|s| s.lane == site.lanes[j].id) {
                let (Some(sk), Some(sj)) = (lane_sum(k, span), lane_sum(j, span)) else {
                    continue;
                };
                for (a, b) in sk.iter().zip(&sj) {
                    if a.is_finite() && b.is_finite() {
                        cross += a * b;
                        total += b * b;
                    }
                }
            }
            let ratio = cross / total;
            if total > 0.0 && ratio.is_finite() && ratio.abs() < 1.0 {
                ratios.push(CrossTalk {
                    lane: site.lanes[j].id,
                    ratio,
                });
            }
        }
        if !ratios.is_empty() {
            out.push((site.lanes[k].id, ratios));
        }
    }
    out
}

/// [min, max] of values that may all be missing (NaN): then [NaN, NaN].
fn finite_range(r: [f64; 2]) -> [f64; 2] {
    if r[0] <= r[1] { r } else { [f64::NAN; 2] }
}

/// A pass's factor against `line`: the least-squares scale g = ⟨r, p⟩ / ⟨p, p⟩ of its weighing
/// sum r on the line's prediction p = Σ_j W_j·I(s − d_j) with the static loads. NaN when the
/// line predicts nothing for the pass.
pub fn pass_factor(p: &TruckPass, line: &InfluenceLine) -> f64 {
    let fs = f64::from(p.signals.sample_rate_hz);
    let v = p.record.speed_mps;
    let offsets = p.axle_offsets_m();
    let t0 = (p.signals.start_ns - p.record.time_ns) as f64 / NS_PER_S as f64;
    let (mut rp, mut pp) = (0.0, 0.0);
    for (i, r) in p.signals.weighing_sum.iter().enumerate() {
        let s = v * (t0 + i as f64 / fs);
        let pred: f64 = p
            .axle_loads_n
            .iter()
            .zip(&offsets)
            .map(|(w, d)| w * line.at(s - d))
            .sum();
        if r.is_finite() {
            rp += f64::from(*r) * pred;
            pp += pred * pred;
        }
    }
    if pp > 0.0 { rp / pp } else { f64::NAN }
}

/// Smallest span of temperature (°C) and of speed (m/s) over which the factor model fits a term.
pub const FACTOR_MIN_SPAN: (f64, f64) = (3.0, 3.0);

/// The low-order factor model g = c₀ + c_T·(T − T̄) + c_v·(v − v̄) fitted to the passes' factors
/// `(speed m/s, temperature °C, factor)` (docs/calibration.md): a term enters when the passes
/// span [`FACTOR_MIN_SPAN`] of it (temperature: when every pass has one) and there are at least
/// terms + 3 passes (the smaller span relative to its minimum goes first); a term whose
/// coefficient is below twice its standard error is dropped and the rest refitted. Normalised
/// by c₀. `None` when no term is left (the factor is 1: the line alone).
pub fn fit_factor(samples: &[(f64, Option<f64>, f64)]) -> Option<FactorModel> {
    let samples: Vec<(f64, Option<f64>, f64)> = samples
        .iter()
        .copied()
        .filter(|(v, _, g)| v.is_finite() && g.is_finite())
        .collect();
    let n = samples.len();
    if n < 4 {
        return None;
    }
    let span = |xs: &[f64]| {
        let (a, b) = xs
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(*x), b.max(*x))
            });
        ([a, b], b - a)
    };
    let vs: Vec<f64> = samples.iter().map(|s| s.0).collect();
    let ts: Option<Vec<f64>> = samples
        .iter()
        .map(|s| s.1.filter(|t| t.is_finite()))
        .collect();
    let gs: Vec<f64> = samples.iter().map(|s| s.2).collect();
    let (v_range, v_span) = span(&vs);
    let v_ref = vs.iter().sum::<f64>() / n as f64;
    let (t_range, t_ref, t_span) = match &ts {
        Some(ts) => {
            let (r, sp) = span(ts);
            (r, ts.iter().sum::<f64>() / n as f64, sp)
        }
        None => ([f64::NAN; 2], f64::NAN, 0.0),
    };
    // Candidate terms: 0 = temperature, 1 = speed, with their span over the minimum.
    let mut terms: Vec<(usize, f64)> = Vec::new();
    if t_span >= FACTOR_MIN_SPAN.0 {
        terms.push((0, t_span / FACTOR_MIN_SPAN.0));
    }
    if v_span >= FACTOR_MIN_SPAN.1 {
        terms.push((1, v_span / FACTOR_MIN_SPAN.1));
    }
    terms.sort_by(|a, b| b.1.total_cmp(&a.1));
    while !terms.is_empty() && n < terms.len() + 3 {
        terms.pop();
    }
    let x = |k: usize, i: usize| match k {
        0 => ts.as_ref().map_or(0.0, |t| t[i] - t_ref),
        _ => vs[i] - v_ref,
    };
    loop {
        if terms.is_empty() {
            return None;
        }
        let p = terms.len() + 1;
        let a = DMatrix::from_fn(n, p, |i, j| if j == 0 { 1.0 } else { x(terms[j - 1].0, i) });
        let b = DVector::from_column_slice(&gs);
        let ata = a.transpose() * &a;
        let inv = ata.try_inverse()?;
        let c = &inv * a.transpose() * &b;
        let rss = (&a * &c - &b).norm_squared();
        let s2 = rss / (n - p) as f64;
        let se: Vec<f64> = (0..p).map(|j| (s2 * inv[(j, j)]).max(0.0).sqrt()).collect();
        // The least significant term below 2 SE goes, and the rest are refitted.
        let weakest = (1..p)
            .filter(|&j| c[j].abs() < 2.0 * se[j])
            .min_by(|&i, &j| (c[i].abs() / se[i]).total_cmp(&(c[j].abs() / se[j])));
        if let Some(j) = weakest {
            terms.remove(j - 1);
            continue;
        }
        let c0 = c[0];
        if !(c0.is_finite() && c0 > 0.0) {
            return None;
        }
        let coef = |k: usize| {
            terms
                .iter()
                .position(|t| t.0 == k)
                .map(|j| (c[j + 1] / c0, se[j + 1] / c0))
        };
        let (t, v) = (coef(0), coef(1));
        return Some(FactorModel {
            reference_temperature_c: t_ref,
            reference_speed_mps: v_ref,
            per_degree_c: t.map(|x| x.0),
            per_degree_c_se: t.map(|x| x.1),
            per_mps: v.map(|x| x.0),
            per_mps_se: v.map(|x| x.1),
            temperature_range_c: t_range,
            speed_range_mps: v_range,
            passes: n,
            residual_std: s2.sqrt() / c0,
        });
    }
}

/// The lane's strain line and factor model from its usable `passes`: the line fitted to the
/// weighing sums, each pass's factor against it, the factor model, and (with a model) the line
/// refitted to the sums divided by g(v, T), so that it is the line at the model's reference.
pub fn strain_line_and_factor(
    passes: &[TruckPass],
    g: &GridParams,
    method: CalibrationMethod,
) -> Result<(InfluenceLine, Option<FactorModel>), WimError> {
    let line = calibrate_line(passes, |p| p.weighing_sum(), g, method)?;
    let samples: Vec<(f64, Option<f64>, f64)> = passes
        .iter()
        .map(|p| {
            (
                p.record.speed_mps,
                p.record.temperature_c,
                pass_factor(p, &line),
            )
        })
        .collect();
    let Some(model) = fit_factor(&samples) else {
        return Ok((line, None));
    };
    let line = calibrate_line(
        passes,
        |p| {
            let k = model.at(p.record.speed_mps, p.record.temperature_c);
            p.weighing_sum().into_iter().map(|x| x / k).collect()
        },
        g,
        method,
    )?;
    Ok((line, Some(model)))
}

/// Pass 2: the lines of every lane that has trucks, fitted to `passes` (the records and signals
/// of an engine running `speed`, the result of [`speed_calibration`], each with its truck),
/// keeping `speed`'s FAD distances, with each lane's speed/temperature factor
/// ([`strain_line_and_factor`]). Passes whose detected axle count differs from the truck's are
/// left out.
pub fn fit_lines(
    site: &Site,
    passes: &[TruckPass],
    speed: &Calibration,
    method: CalibrationMethod,
    created: &str,
) -> Result<Calibration, WimError> {
    let distances: Vec<(u8, Option<f64>)> = speed
        .lanes
        .iter()
        .map(|c| (c.lane, c.fad_distance_m))
        .collect();
    let all = passes;
    let g = GridParams::for_site(site);
    let mut lanes = Vec::new();
    for lane in &site.lanes {
        let passes: Vec<TruckPass> = all.iter().filter(|p| p.usable(lane.id)).copied().collect();
        if passes.is_empty() {
            continue;
        }
        let (strain, factor) = strain_line_and_factor(&passes, &g, method)?;
        let acc_channel = site
            .wim
            .accel_sources
            .iter()
            .find(|a| a.lane == lane.id)
            .map(|a| a.channel);
        let acceleration =
            if acc_channel.is_some() && passes.iter().all(|p| !p.signals.acceleration.is_empty()) {
                Some(calibrate_line(&passes, acceleration_per_v2, &g, method)?)
            } else {
                None
            };
        // Speed bands: the derived acceleration holds the deck's vibration, whose phase
        // relative to the axles runs with speed, so one line per unit v² fits one speed only.
        let mut acceleration_bands = Vec::new();
        if acceleration.is_some() {
            let mut by_speed = passes.clone();
            by_speed.sort_by(|a, b| a.record.speed_mps.total_cmp(&b.record.speed_mps));
            for band in speed_bands(by_speed.len(), site.wim.accel_band_trucks) {
                let trucks = &by_speed[band];
                let line = calibrate_line(trucks, acceleration_per_v2, &g, method)?;
                let v: Vec<f64> = trucks.iter().map(|p| p.record.speed_mps).collect();
                acceleration_bands.push(SpeedBandLine {
                    speed_mps: v.iter().sum::<f64>() / v.len() as f64,
                    speed_range_mps: [v[0], v[v.len() - 1]],
                    trucks: v.len(),
                    line,
                });
            }
        }
        let range = |f: &dyn Fn(&TruckPass) -> f64| {
            passes
                .iter()
                .map(f)
                .fold([f64::INFINITY, f64::NEG_INFINITY], |[a, b], x| {
                    [a.min(x), b.max(x)]
                })
        };
        lanes.push(LaneCalibration {
            lane: lane.id,
            weighing_channels: lane.weighing_channels.clone(),
            strain,
            acceleration_channel: acc_channel,
            acceleration,
            trucks: passes.len(),
            temperature_range_c: finite_range(range(&|p| {
                p.record.temperature_c.unwrap_or(f64::NAN)
            })),
            speed_range_mps: range(&|p| p.record.speed_mps),
            fad_distance_m: distances
                .iter()
                .find(|(id, _)| *id == lane.id)
                .and_then(|(_, d)| *d),
            acceleration_bands,
            factor,
            transverse: speed
                .lane(lane.id)
                .map_or_else(Vec::new, |c| c.transverse.clone()),
            cross_talk: speed
                .lane(lane.id)
                .map_or_else(Vec::new, |c| c.cross_talk.clone()),
        });
    }
    if lanes.is_empty() {
        return Err(WimError::Calibration(
            "no calibration truck was detected and matched".into(),
        ));
    }
    Ok(Calibration {
        format_version: FORMAT_VERSION,
        site: site.name.clone(),
        created: created.into(),
        method,
        lanes,
    })
}

#[cfg(test)]
mod tests {
    use super::speed_bands;

    #[test]
    fn speed_bands_overlap_by_half_and_end_at_the_fastest_truck() {
        // 11 trucks, 4 per band, stride 2 (by hand): 0..4, 2..6, 4..8, 6..10, then 7..11.
        assert_eq!(speed_bands(11, 4), vec![0..4, 2..6, 4..8, 6..10, 7..11]);
        assert_eq!(speed_bands(8, 4), vec![0..4, 2..6, 4..8]);
        assert!(speed_bands(7, 4).is_empty());
        assert!(speed_bands(20, 0).is_empty());
    }
}
