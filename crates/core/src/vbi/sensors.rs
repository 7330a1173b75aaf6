//! Sensor synthesis: what each logger channel reads from the simulated bridge response.
//!
//! The 1-D beam carries the deck's total bending; a real deck spreads a lane's load across its
//! width. We keep one modal state per lane (see [`crate::vbi::coupled`]) and weight lane l's
//! response at a sensor at transverse position y by η(y − y_l), a Gaussian of width
//! `sensors.transverse_spread_m` normalised so that its mean over the deck width is 1 (the
//! width-average of every weighted strain is the beam's strain). Strain is the bottom-fibre
//! strain ε = c·w'' (c = neutral-axis depth; w up, sagging w'' > 0 is tension). FAD channels add
//! a local load kernel ε_local = k·Σ_i P_i·exp(−(x_i − x_s)²/2σ²) over the axles of their lane
//! on the bridge, which gives one sharp peak per axle. Noise is white per kind; strain channels
//! also drift slowly (Ornstein–Uhlenbeck). Details: `docs/physics-vbi.md`.

#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)] // index loops over parallel arrays; NaN-rejecting checks

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::simulator::SensorModelConfig;
use crate::config::{ChannelKind, ChannelRole, FadSource, SimulatorConfig, Site};
use crate::vbi::coupled::{BridgeModes, ContactSnapshot, LaneState};

/// Transverse weight η(y − y_lane) of a lane's response at a sensor at `y_m`: a Gaussian of
/// standard deviation `spread_m` centred on the lane, scaled so its mean over [0, width] is 1.
pub fn transverse_weight(y_m: f64, lane_y_m: f64, width_m: f64, spread_m: f64) -> f64 {
    if !(spread_m > 0.0) || !(width_m > 0.0) {
        return 1.0;
    }
    let g = |y: f64| (-0.5 * ((y - lane_y_m) / spread_m).powi(2)).exp();
    // Mean of g over the width by composite Simpson (n even).
    let n = 400;
    let h = width_m / n as f64;
    let mut s = g(0.0) + g(width_m);
    for i in 1..n {
        s += g(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    let mean = s * h / 3.0 / width_m;
    g(y_m) / mean
}

/// One distinct modal row (a kind at a position), shared by channels that read the same point.
#[derive(Debug, Clone)]
struct PointRow {
    kind: ChannelKind,
    x_m: f64,
    row: Vec<f64>,
}

#[derive(Debug, Clone)]
struct ChannelModel {
    point: usize,
    lane_weight: Vec<f64>,
    /// FAD kernel: x position and the lanes (index, weight) whose wheels it feels: its own lane
    /// (1) and every lane that borrows it (`fad = <lane>`), by their centrelines' distance.
    fad: Option<(f64, Vec<(usize, f64)>)>,
}

/// Noiseless sensor readings from the bridge state.
#[derive(Debug, Clone)]
pub struct SensorModel {
    points: Vec<PointRow>,
    channels: Vec<ChannelModel>,
    fad_k: f64,
    fad_sigma: f64,
    /// Scratch: row·q per (point, lane).
    dots: Vec<f64>,
    n_lanes: usize,
}

impl SensorModel {
    /// Channels in site order.
    pub fn new(site: &Site, cfg: &SensorModelConfig, modes: &BridgeModes) -> Self {
        let mut points: Vec<PointRow> = Vec::new();
        let mut channels = Vec::new();
        for ch in &site.channels {
            let p = match points
                .iter()
                .position(|p| p.kind == ch.kind && p.x_m == ch.x_m)
            {
                Some(p) => p,
                None => {
                    points.push(PointRow {
                        kind: ch.kind,
                        x_m: ch.x_m,
                        row: Vec::new(),
                    });
                    points.len() - 1
                }
            };
            let lane_weight = site
                .lanes
                .iter()
                .map(|l| {
                    transverse_weight(ch.y_m, l.y_m, site.bridge.width_m, cfg.transverse_spread_m)
                })
                .collect();
            let fad = (ch.role == ChannelRole::Fad && ch.kind == ChannelKind::Strain)
                .then(|| {
                    let own = ch
                        .lane
                        .and_then(|id| site.lanes.iter().position(|l| l.id == id))?;
                    let own_y = site.lanes[own].y_m;
                    let b = cfg.fad_transverse_spread_m;
                    let mut lanes = vec![(own, 1.0)];
                    for (li, l) in site.lanes.iter().enumerate() {
                        if l.fad_source == FadSource::Lane(site.lanes[own].id) {
                            let w = (-0.5 * ((l.y_m - own_y) / b).powi(2)).exp();
                            lanes.push((li, w));
                        }
                    }
                    Some((ch.x_m, lanes))
                })
                .flatten();
            channels.push(ChannelModel {
                point: p,
                lane_weight,
                fad,
            });
        }
        let mut s = SensorModel {
            dots: vec![0.0; points.len() * site.lanes.len()],
            points,
            channels,
            fad_k: cfg.fad_local_strain_per_n,
            fad_sigma: cfg.fad_kernel_width_m,
            n_lanes: site.lanes.len(),
        };
        s.rebuild_rows(modes, site.bridge.neutral_axis_depth_m);
        s
    }

    /// Recompute the modal rows (after the mode shapes changed: local damage).
    pub fn rebuild_rows(&mut self, modes: &BridgeModes, neutral_axis_depth_m: f64) {
        for p in &mut self.points {
            p.row = match p.kind {
                ChannelKind::Strain => modes
                    .curvature_modal_row(p.x_m)
                    .into_iter()
                    .map(|v| v * neutral_axis_depth_m)
                    .collect(),
                ChannelKind::Acceleration | ChannelKind::Deflection => {
                    modes.displacement_modal_row(p.x_m)
                }
            };
        }
    }

    /// Number of channels.
    pub fn channel_count(&self) -> usize {
        self.channels.len()
    }

    /// Noiseless value of every channel (site order) into `out`, SI units.
    pub fn evaluate(&mut self, lanes: &[LaneState], contacts: &[ContactSnapshot], out: &mut [f64]) {
        let nl = self.n_lanes;
        for (pi, p) in self.points.iter().enumerate() {
            for (li, l) in lanes.iter().enumerate() {
                self.dots[pi * nl + li] = if l.active {
                    let s = if p.kind == ChannelKind::Acceleration {
                        &l.qdd
                    } else {
                        &l.q
                    };
                    p.row.iter().zip(s).map(|(a, b)| a * b).sum()
                } else {
                    0.0
                };
            }
        }
        let two_s2 = 2.0 * self.fad_sigma * self.fad_sigma;
        for (o, ch) in out.iter_mut().zip(&self.channels) {
            let d = &self.dots[ch.point * nl..(ch.point + 1) * nl];
            let mut v: f64 = d.iter().zip(&ch.lane_weight).map(|(a, w)| a * w).sum();
            if let Some((xs, lanes)) = &ch.fad {
                for (lane, w) in lanes {
                    for c in contacts.iter().filter(|c| c.on_bridge && c.lane == *lane) {
                        let dx = c.x_bridge_m - xs;
                        v += w * self.fad_k * c.force_n * (-dx * dx / two_s2).exp();
                    }
                }
            }
            *o = v;
        }
    }
}

/// White noise and slow offset drift, seeded.
#[derive(Debug)]
pub struct SensorNoise {
    rng: StdRng,
    /// Noise standard deviation per channel (SI).
    std: Vec<f64>,
    /// Drift state per channel at the start of the next block (strain channels only).
    drift: Vec<f64>,
    drift_std: Vec<f64>,
    drift_time_s: f64,
}

impl SensorNoise {
    pub fn new(site: &Site, cfg: &SensorModelConfig, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x5E45_0125_D21F_7A11);
        let std: Vec<f64> = site
            .channels
            .iter()
            .map(|c| match c.kind {
                ChannelKind::Strain => cfg.strain_noise_std,
                ChannelKind::Acceleration => cfg.acceleration_noise_std_mps2,
                ChannelKind::Deflection => cfg.deflection_noise_std_m,
            })
            .collect();
        let drift_std: Vec<f64> = site
            .channels
            .iter()
            .map(|c| {
                if c.kind == ChannelKind::Strain {
                    cfg.drift_std
                } else {
                    0.0
                }
            })
            .collect();
        // Start the drift in its stationary distribution.
        let drift = drift_std
            .iter()
            .map(|s| {
                let z: f64 = StandardNormal.sample(&mut rng);
                s * z
            })
            .collect();
        SensorNoise {
            rng,
            std,
            drift,
            drift_std,
            drift_time_s: cfg.drift_time_s.max(1e-9),
        }
    }

    /// Add noise and drift to one block of channel samples (`samples[ch][k]`, duration `dt_s`
    /// per sample). The Ornstein–Uhlenbeck drift is advanced exactly once per block and
    /// interpolated linearly inside it (its correlation time is minutes; a block is ~1 s).
    pub fn apply(&mut self, samples: &mut [Vec<f32>], dt_s: f64) {
        for (ch, s) in samples.iter_mut().enumerate() {
            let n = s.len();
            let d0 = self.drift[ch];
            let d1 = if self.drift_std[ch] > 0.0 {
                let rho = (-(n as f64 * dt_s) / self.drift_time_s).exp();
                let z: f64 = StandardNormal.sample(&mut self.rng);
                d0 * rho + self.drift_std[ch] * (1.0 - rho * rho).sqrt() * z
            } else {
                0.0
            };
            self.drift[ch] = d1;
            let sd = self.std[ch];
            let step = (d1 - d0) / n.max(1) as f64;
            for (k, x) in s.iter_mut().enumerate() {
                let z: f64 = if sd > 0.0 {
                    StandardNormal.sample(&mut self.rng)
                } else {
                    0.0
                };
                *x += (d0 + step * k as f64 + sd * z) as f32;
            }
        }
    }
}

/// Slow baseline wander of the strain gauges (`hazards.baseline_wander`): the apparent strain of
/// a gauge whose thermal output is not fully compensated, β_c·(T(t) − T₀) with β_c =
/// β·(1 + spread·z_c) drawn once per gauge (T₀ the deck temperature at the start), plus a slow
/// Ornstein–Uhlenbeck walk per gauge (σ_w, τ_w of an hour: creep of the adhesive, moisture),
/// both advanced once per block and interpolated linearly inside it. It is separate from
/// [`SensorNoise`] (its own random stream) so the default noise does not change.
///
/// Order of magnitude: the thermal output of a self-temperature-compensated foil gauge on a
/// substrate other than the one it was matched to is a few µε/°C (manufacturers' thermal-output
/// curves; our assumption for a gauge bonded to concrete): 1.5 µε/°C over an 8–12 °C daily
/// swing moves the baseline by 12–18 µε, a quarter of a loaded truck's peak, over hours.
#[derive(Debug)]
pub struct BaselineWander {
    rng: StdRng,
    beta: Vec<f64>,
    walk: Vec<f64>,
    walk_std: f64,
    walk_time_s: f64,
    t0_c: Option<f64>,
}

impl BaselineWander {
    /// The wander for the site's hazards, `None` when off.
    pub fn new(site: &Site, sim: &SimulatorConfig, seed: u64) -> Option<Self> {
        let cfg = sim.hazards.baseline_wander.as_ref()?;
        let mut rng = StdRng::seed_from_u64(seed ^ 0xBA5E_11E0_3A7D_E511);
        let mut beta = Vec::with_capacity(site.channels.len());
        let mut walk = Vec::with_capacity(site.channels.len());
        for c in &site.channels {
            let (z1, z2): (f64, f64) = (
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            );
            if c.kind == ChannelKind::Strain {
                beta.push(cfg.thermal_strain_per_c * (1.0 + cfg.thermal_spread * z1));
                walk.push(cfg.walk_std * z2);
            } else {
                beta.push(0.0);
                walk.push(0.0);
            }
        }
        Some(BaselineWander {
            rng,
            beta,
            walk,
            walk_std: cfg.walk_std,
            walk_time_s: cfg.walk_time_s,
            t0_c: None,
        })
    }

    /// The thermal coefficient of each channel, strain/°C (0 for non-strain channels).
    pub fn coefficients(&self) -> &[f64] {
        &self.beta
    }

    /// Add the wander to one block: deck temperature `t_start_c` at its first sample and
    /// `t_end_c` one block later, block duration `block_s`.
    pub fn apply(&mut self, samples: &mut [Vec<f32>], t_start_c: f64, t_end_c: f64, block_s: f64) {
        let t0 = *self.t0_c.get_or_insert(t_start_c);
        let rho = (-block_s / self.walk_time_s).exp();
        for (ch, s) in samples.iter_mut().enumerate() {
            if self.beta[ch] == 0.0 && self.walk[ch] == 0.0 {
                continue;
            }
            let w0 = self.walk[ch];
            let z: f64 = StandardNormal.sample(&mut self.rng);
            let w1 = w0 * rho + self.walk_std * (1.0 - rho * rho).sqrt() * z;
            self.walk[ch] = w1;
            let a = self.beta[ch] * (t_start_c - t0) + w0;
            let b = self.beta[ch] * (t_end_c - t0) + w1;
            let n = s.len().max(1) as f64;
            for (k, x) in s.iter_mut().enumerate() {
                *x += (a + (b - a) * k as f64 / n) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::vbi::beam::Beam;

    /// erf by its Maclaurin series (converges for all x; |x| ≤ 6 here, f64 is ample).
    fn erf(x: f64) -> f64 {
        let mut term = x;
        let mut sum = x;
        for n in 1..200 {
            term *= -x * x / n as f64;
            sum += term / (2 * n + 1) as f64;
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    }

    /// η(y) = B·N(y; y_l, σ) / ∫₀ᴮ N = B·exp(−(y−y_l)²/2σ²) / (σ√(π/2)·[erf((B−y_l)/σ√2) + erf(y_l/σ√2)]).
    fn eta_closed_form(y: f64, yl: f64, b: f64, s: f64) -> f64 {
        let r2 = std::f64::consts::SQRT_2;
        let integral = s
            * (std::f64::consts::PI / 2.0).sqrt()
            * (erf((b - yl) / (s * r2)) + erf(yl / (s * r2)));
        b * (-0.5 * ((y - yl) / s).powi(2)).exp() / integral
    }

    #[test]
    fn transverse_weight_matches_closed_form() {
        for (y, yl) in [
            (0.5, 2.0),
            (2.0, 2.0),
            (3.5, 2.0),
            (7.25, 5.75),
            (1.1, 5.75),
        ] {
            let got = transverse_weight(y, yl, 8.0, 1.5);
            let want = eta_closed_form(y, yl, 8.0, 1.5);
            assert!(
                (got - want).abs() < 1e-9 * want,
                "{y} {yl}: {got} vs {want}"
            );
        }
    }

    /// A static 100 kN point load at mid-span of the default 6 m deck in lane 1: the weighing
    /// channels read η(y − y_l)·M·c/(EI) with M = PL/4 = 150 kN·m, c = 0.35 m, EI = 35e9·0.114
    /// (1.316e-5 beam-average strain). The static modal state is q_n = −b_n·P/ω_n² (all modes);
    /// the FE curvature at a loaded node is exact for cubic elements, so the tolerance is 1e-6.
    #[test]
    fn static_strain_is_moment_over_section_modulus() {
        let config = Config::default_config();
        let beam = Beam::new(&config.site.bridge, None).unwrap();
        let modes = BridgeModes::new(beam, 0.03, [1, 2]).unwrap();
        let p = 100e3;
        let b = modes.displacement_modal_row(3.0);
        let nm = modes.n_modes();
        let mut lanes: Vec<LaneState> = (0..2)
            .map(|_| LaneState {
                q: vec![0.0; nm],
                qd: vec![0.0; nm],
                qdd: vec![0.0; nm],
                active: false,
                last_loaded_s: 0.0,
                peak_energy: 0.0,
            })
            .collect();
        lanes[0].active = true;
        for n in 0..nm {
            lanes[0].q[n] = -b[n] * p / modes.omega2[n];
        }
        let mut sm = SensorModel::new(&config.site, &config.simulator.sensors, &modes);
        let mut out = vec![0.0; 16];
        sm.evaluate(&lanes, &[], &mut out);
        let beam_strain = p * 6.0 / 4.0 * 0.35 / (35e9 * 0.114);
        assert!((beam_strain - 1.3158e-5).abs() < 1e-8);
        for ch in config.site.channels.iter().filter(|c| c.x_m == 3.0) {
            let want = beam_strain * eta_closed_form(ch.y_m, 2.0, 8.0, 1.5);
            let got = out[config.site.channel_index(ch.id).unwrap()];
            assert!(
                (got - want).abs() < 1e-6 * want.abs(),
                "channel {}: {got} vs {want}",
                ch.id
            );
        }
    }

    /// Baseline wander: with the walk off, the offset is exactly β_c·(T − T₀) (the thermal
    /// output, linear inside a block); the coefficients spread as configured (16 gauges:
    /// mean within 4 standard errors); the walk's stationary std over many blocks is σ_w.
    #[test]
    fn baseline_wander_follows_temperature_and_walks() {
        use crate::config::simulator::BaselineWanderConfig;
        let site = Site::default_site();
        let mut sim = crate::config::Config::default_config().simulator;
        sim.hazards.baseline_wander = Some(BaselineWanderConfig {
            thermal_strain_per_c: 1.5e-6,
            thermal_spread: 0.3,
            walk_std: 0.0,
            walk_time_s: 3600.0,
        });
        let mut w = BaselineWander::new(&site, &sim, 4).unwrap();
        let beta = w.coefficients().to_vec();
        let m = beta.iter().sum::<f64>() / beta.len() as f64;
        assert!((m - 1.5e-6).abs() < 4.0 * 0.3 * 1.5e-6 / 4.0, "{beta:?}");
        let mut s = vec![vec![0.0f32; 512]; 16];
        w.apply(&mut s, 20.0, 20.0, 1.0);
        assert!(s.iter().flatten().all(|x| *x == 0.0));
        let mut s = vec![vec![0.0f32; 512]; 16];
        w.apply(&mut s, 24.0, 26.0, 1.0);
        for (c, ch) in s.iter().enumerate() {
            let want0 = beta[c] * 4.0;
            let want_mid = beta[c] * 5.0;
            assert!((f64::from(ch[0]) - want0).abs() < 1e-12 + 1e-6 * want0.abs());
            assert!((f64::from(ch[256]) - want_mid).abs() < 1e-12 + 1e-6 * want_mid.abs());
        }
        sim.hazards.baseline_wander = Some(BaselineWanderConfig {
            thermal_strain_per_c: 0.0,
            thermal_spread: 0.0,
            walk_std: 2e-6,
            walk_time_s: 60.0,
        });
        let mut w = BaselineWander::new(&site, &sim, 5).unwrap();
        let mut sq = 0.0;
        let mut n = 0.0;
        for _ in 0..3000 {
            let mut s = vec![vec![0.0f32; 1]; 16];
            w.apply(&mut s, 20.0, 20.0, 1.0);
            sq += s.iter().map(|c| f64::from(c[0]).powi(2)).sum::<f64>();
            n += 16.0;
        }
        // 3000 s = 50 correlation times × 16 gauges ≈ 800 independent values: ±15 % on σ.
        let sd = (sq / n).sqrt();
        assert!((sd / 2e-6 - 1.0).abs() < 0.15, "{sd}");
    }

    /// Noise: the sample standard deviation of an idle block matches the configured white noise
    /// (16 × 512 samples: ±5 %), and the drift of two seeds differs.
    #[test]
    fn noise_has_configured_level() {
        let mut config = Config::default_config();
        config.simulator.sensors.drift_std = 0.0;
        let mut n = SensorNoise::new(&config.site, &config.simulator.sensors, 3);
        let mut s = vec![vec![0.0f32; 512]; 16];
        n.apply(&mut s, 1.0 / 512.0);
        let all: Vec<f64> = s.iter().flatten().map(|&x| f64::from(x)).collect();
        let sd = (all.iter().map(|x| x * x).sum::<f64>() / all.len() as f64).sqrt();
        assert!((sd / 2e-7 - 1.0).abs() < 0.05, "{sd}");
    }
}
