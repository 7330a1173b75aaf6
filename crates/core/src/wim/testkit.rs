//! A small synthetic B-WIM source for tests and benchmarks, independent of the VBI simulator.
//!
//! Quasi-static strain at a sensor is Σ_axles W_i·M(x_k; x_i(t))·c/(E·I)·τ(y_k − y_lane): the
//! closed-form static line of a simply supported beam times a transverse factor τ. A FAD sensor
//! adds a sharp local kernel per axle (a Gaussian of σ ≈ 0.15 m along the bridge, as the strain
//! concentration of a wheel passing right over a FAD gauge). White noise and per-channel offsets
//! complete the picture. No dynamics: this is what the engine must get exactly right; the VBI
//! simulator adds the dynamics.

use super::il::{bridge_x, ss_moment};
use crate::config::Site;
use crate::model::{Block, ChannelSamples, G, NS_PER_S, VehicleKind, VehicleTruth};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use rand_distr::{Distribution, Normal};

/// How the synthetic signals are made.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthParams {
    /// White-noise σ per channel, strain.
    pub noise_strain: f64,
    /// Constant offset of channel k is `offset_strain · (k − 8)`.
    pub offset_strain: f64,
    /// σ of the FAD kernel along the bridge, m.
    pub fad_sigma_m: f64,
    /// FAD kernel peak relative to the sensor's own quasi-static peak for the same load.
    pub fad_gain: f64,
    /// Transverse factor τ(dy) = gain·exp(−dy²/(2·width²)).
    pub transverse_gain: f64,
    pub transverse_width_m: f64,
    pub seed: u64,
}

impl Default for SynthParams {
    fn default() -> Self {
        Self {
            noise_strain: 0.2e-6,
            offset_strain: 1e-6,
            fad_sigma_m: 0.15,
            fad_gain: 1.5,
            transverse_gain: 1.24,
            transverse_width_m: 1.5,
            seed: 1,
        }
    }
}

/// Transverse factor of the synthetic deck.
pub fn transverse(p: &SynthParams, dy: f64) -> f64 {
    p.transverse_gain * (-dy * dy / (2.0 * p.transverse_width_m * p.transverse_width_m)).exp()
}

/// Noise-free strain at channel index `ci` of `site` at time `t_ns` from `truths`.
pub fn strain_at(
    site: &Site,
    p: &SynthParams,
    ci: usize,
    t_ns: i64,
    truths: &[VehicleTruth],
) -> f64 {
    let ch = &site.channels[ci];
    let b = &site.bridge;
    let l = b.length_m();
    let k = b.neutral_axis_depth_m / (b.youngs_modulus_pa * b.second_moment_m4);
    let is_fad = ch.role == crate::config::ChannelRole::Fad;
    let mut eps = 0.0;
    for v in truths {
        let Some(lane) = site.lane(v.lane) else {
            continue;
        };
        let t = (t_ns - v.arrival_ns) as f64 / NS_PER_S as f64;
        let s1 = v.speed_mps * t;
        if s1 < -1.0 || s1 - v.wheelbase_m() > l + 1.0 {
            continue;
        }
        let dy = ch.y_m - lane.y_m;
        let tau = transverse(p, dy);
        for (w, d) in v.axle_loads_n.iter().zip(v.axle_offsets_m()) {
            let x = bridge_x(lane.direction, l, s1 - d);
            eps += w * ss_moment(ch.x_m, x, l) * k * tau;
            if is_fad {
                let peak = ss_moment(ch.x_m, ch.x_m, l) * k;
                let u = (x - ch.x_m) / p.fad_sigma_m;
                let lateral = (-dy * dy / (2.0 * 0.8 * 0.8)).exp();
                eps += w * p.fad_gain * peak * lateral * (-0.5 * u * u).exp();
            }
        }
    }
    eps
}

/// Render `n_blocks` blocks starting at `start_ns` (block `seq` from `first_seq`).
pub fn render(
    site: &Site,
    p: &SynthParams,
    truths: &[VehicleTruth],
    start_ns: i64,
    first_seq: u64,
    n_blocks: usize,
) -> Vec<Block> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(p.seed);
    let noise = Normal::new(0.0, p.noise_strain.max(0.0)).expect("σ ≥ 0");
    let fs = site.sample_rate_hz;
    let n = site.block_samples;
    let dt_ns = NS_PER_S / i64::from(fs);
    (0..n_blocks)
        .map(|b| {
            let t0 = start_ns + b as i64 * n as i64 * dt_ns;
            let near: Vec<VehicleTruth> = truths
                .iter()
                .filter(|v| v.arrival_ns < t0 + 2 * NS_PER_S && v.arrival_ns > t0 - 20 * NS_PER_S)
                .cloned()
                .collect();
            let channels = (0..site.channels.len())
                .map(|ci| {
                    let off = p.offset_strain * (ci as f64 - 8.0);
                    let samples = (0..n)
                        .map(|i| {
                            let t = t0 + i as i64 * dt_ns;
                            (strain_at(site, p, ci, t, &near) + off + noise.sample(&mut rng)) as f32
                        })
                        .collect();
                    ChannelSamples::all_valid(site.channels[ci].id, samples)
                })
                .collect();
            Block {
                seq: first_seq + b as u64,
                start_ns: t0,
                sample_rate_hz: fs,
                channels,
                temperature_c: Some(20.0),
                temperature_age_s: Some(10.0),
            }
        })
        .collect()
}

/// A truck of `kind` with loads in tonnes (per axle) and spacings in m.
pub fn truck(
    id: u64,
    kind: VehicleKind,
    lane: u8,
    arrival_ns: i64,
    speed_mps: f64,
    loads_t: &[f64],
    spacings_m: &[f64],
) -> VehicleTruth {
    let axle_loads_n: Vec<f64> = loads_t.iter().map(|t| t * 1e3 * G).collect();
    VehicleTruth {
        id,
        arrival_ns,
        lane,
        speed_mps,
        kind,
        class: kind.class_code().into(),
        gvw_n: axle_loads_n.iter().sum(),
        axle_loads_n,
        spacings_m: spacings_m.to_vec(),
        temperature_c: 20.0,
        stiffness_factor: 1.0,
    }
}

/// The standard 5-axle articulated truck (class `113`) used by tests and the benchmark.
pub fn artic5(id: u64, lane: u8, arrival_ns: i64, speed_mps: f64) -> VehicleTruth {
    truck(
        id,
        VehicleKind::Artic5,
        lane,
        arrival_ns,
        speed_mps,
        &[6.5, 10.5, 7.5, 7.5, 7.5],
        &[3.6, 5.8, 1.31, 1.31],
    )
}

/// A deterministic mix of 2- to 5-axle trucks, one every `headway_s`, lane 1, speeds 18–26 m/s,
/// loads and spacings varied by a seeded generator.
pub fn traffic(n: usize, start_ns: i64, headway_s: f64, seed: u64) -> Vec<VehicleTruth> {
    use rand::RngExt;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let arrival = start_ns + ((i as f64 + 0.5) * headway_s * 1e9) as i64;
            let v = rng.random_range(18.0..26.0);
            let f: f64 = rng.random_range(0.6..1.1);
            let sp: f64 = rng.random_range(0.9..1.1);
            let (kind, loads, spacings): (VehicleKind, Vec<f64>, Vec<f64>) = match i % 4 {
                0 => (VehicleKind::Rigid2, vec![5.5, 10.0], vec![4.5]),
                1 => (VehicleKind::Rigid3, vec![6.5, 8.5, 8.5], vec![4.2, 1.35]),
                2 => (
                    VehicleKind::Rigid4,
                    vec![6.5, 6.5, 8.5, 8.5],
                    vec![1.9, 3.4, 1.35],
                ),
                _ => (
                    VehicleKind::Artic5,
                    vec![6.5, 10.5, 7.5, 7.5, 7.5],
                    vec![3.6, 5.8, 1.31, 1.31],
                ),
            };
            let loads: Vec<f64> = loads
                .iter()
                .map(|w| w * f * rng.random_range(0.9..1.1))
                .collect();
            // Keep group spacings (< 2 m) inside the group band while varying the rest.
            let spacings: Vec<f64> = spacings
                .iter()
                .map(|s| {
                    if *s < 2.0 {
                        s * sp.clamp(0.95, 1.05)
                    } else {
                        s * sp
                    }
                })
                .collect();
            truck(i as u64, kind, 1, arrival, v, &loads, &spacings)
        })
        .collect()
}
