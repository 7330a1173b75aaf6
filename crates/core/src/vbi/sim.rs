//! The simulator's output stream: what a SiWIM-style logger would record, with ground truth.
//!
//! [`Simulator`] turns a traffic source (an iterator of [`VehicleTruth`] in arrival order) into
//! [`SourceItem`]s in time order: each vehicle's `Truth` (temperature and stiffness filled in)
//! before the block in which it starts its approach, `Temperature` readings every 60 s, and
//! `Block`s of every site channel. It holds only the vehicles on the road and one modal state per
//! lane, so memory is constant however long it runs. [`simulate_crossing`] is the fast path for
//! studies and benchmarks: one vehicle's noiseless response arrays, no blocks.

#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)] // index loops over parallel arrays; NaN-rejecting checks

use std::collections::VecDeque;

use crate::config::{SimulatorConfig, Site};
use crate::model::{Block, ChannelSamples, NS_PER_S, SourceItem, TemperatureReading, VehicleTruth};
use crate::vbi::VbiError;
use crate::vbi::beam::Beam;
use crate::vbi::coupled::{BridgeModes, ContactSnapshot, CoupledParameters, CoupledSystem};
use crate::vbi::damage::DamageSchedule;
use crate::vbi::environment::Environment;
use crate::vbi::integrate;
use crate::vbi::logger::LoggerStage;
use crate::vbi::road::RoadProfile;
use crate::vbi::sensors::{BaselineWander, SensorModel, SensorNoise};
use crate::vbi::vehicle::VehicleModel;

/// Interval of the temperature readings, s.
pub const TEMPERATURE_INTERVAL_S: i64 = 60;

/// Global stiffness factor of the bridge at deck temperature `t_c` and damage factor `d`.
pub fn stiffness_factor(site: &Site, temperature_c: f64, damage_factor: f64) -> f64 {
    site.bridge.modulus_at(temperature_c) / site.bridge.youngs_modulus_pa * damage_factor
}

/// Everything a crossing needs that does not change from one vehicle to the next.
#[derive(Debug, Clone)]
pub struct CrossingSetup {
    pub modes: BridgeModes,
    /// One profile per lane (site lane order), lane coordinates, tyre-smoothed.
    pub roads: Vec<RoadProfile>,
    pub params: CoupledParameters,
}

impl CrossingSetup {
    /// Healthy bridge, the given lane profiles, the simulator's integration settings.
    pub fn new(
        site: &Site,
        sim: &SimulatorConfig,
        roads: Vec<RoadProfile>,
    ) -> Result<Self, VbiError> {
        let beam = Beam::new(&site.bridge, None)?;
        let modes = BridgeModes::new(beam, site.bridge.damping_ratio, site.bridge.damping_modes)?;
        Ok(CrossingSetup {
            modes,
            roads,
            params: CoupledParameters::from_config(&sim.integration, site.sample_rate_hz),
        })
    }
}

/// How faithfully the time integration reproduces one integrated bridge mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeAccuracy {
    /// Mode number, 1-based.
    pub mode: usize,
    /// The FE model's frequency of the mode (healthy bridge, reference temperature), Hz.
    pub frequency_hz: f64,
    /// Internal steps per period of the mode, T/Δt.
    pub steps_per_period: f64,
    /// Period elongation T̄/T − 1 of the scheme at that step ([`integrate::period_elongation`]):
    /// the integrated mode rings at f/(1 + elongation).
    pub period_elongation: f64,
}

impl CrossingSetup {
    /// The accuracy of every mode that is integrated dynamically (below the quasi-static cutoff)
    /// at the loaded step (`substeps` per output sample): docs/physics-vbi.md §5 tabulates it
    /// for the shipped sites.
    pub fn mode_accuracy(&self) -> Vec<ModeAccuracy> {
        let p = &self.params;
        let dt = p.dt_out_s / f64::from(p.substeps.max(1));
        let scheme = match p.scheme {
            crate::config::simulator::IntegrationScheme::WilsonTheta => {
                integrate::Scheme::WilsonTheta { theta: p.theta }
            }
            crate::config::simulator::IntegrationScheme::NewmarkAverage => {
                integrate::Scheme::NewmarkAverage
            }
        };
        self.modes
            .omega2
            .iter()
            .map(|w2| w2.sqrt() / std::f64::consts::TAU)
            .enumerate()
            .filter(|(_, f)| *f < p.dynamic_cutoff_hz)
            .map(|(k, f)| ModeAccuracy {
                mode: k + 1,
                frequency_hz: f,
                steps_per_period: 1.0 / (f * dt),
                period_elongation: integrate::period_elongation(scheme, f * dt),
            })
            .collect()
    }
}

/// One vehicle's noiseless response.
#[derive(Debug, Clone, PartialEq)]
pub struct CrossingResponse {
    pub sample_rate_hz: u32,
    /// Time of the first sample relative to the first axle reaching the bridge, s.
    pub t0_s: f64,
    /// Every site channel, site order, SI units, noiseless.
    pub channels: Vec<Vec<f64>>,
    /// Mid-span (x = L/2) beam-average response: bottom-fibre strain, deflection (m, up),
    /// vertical acceleration (m/s²).
    pub midspan_strain: Vec<f64>,
    pub midspan_deflection_m: Vec<f64>,
    pub midspan_acceleration_mps2: Vec<f64>,
    /// Contact force of each axle at each sample, N (`[axle][sample]`).
    pub axle_forces_n: Vec<Vec<f64>>,
}

/// Simulate one vehicle crossing an initially idle bridge: from its approach start (the road's
/// approach length before the bridge) to `free_vibration_s` after its last axle leaves. Samples
/// are recorded from `pre_s` before the first axle reaches the bridge.
pub fn simulate_crossing(
    site: &Site,
    sim: &SimulatorConfig,
    setup: &CrossingSetup,
    truth: &VehicleTruth,
    pre_s: f64,
) -> Result<CrossingResponse, VbiError> {
    let model = VehicleModel::from_truth(truth)?;
    let lane = site
        .lanes
        .iter()
        .position(|l| l.id == truth.lane)
        .ok_or_else(|| VbiError::Setup(format!("vehicle {}: no lane {}", truth.id, truth.lane)))?;
    let mut sys = CoupledSystem::new(
        setup.modes.clone(),
        &site.lanes,
        setup.roads.clone(),
        setup.params,
    )?;
    sys.set_stiffness_factor(truth.stiffness_factor);
    let mut sensors = SensorModel::new(site, &sim.sensors, &setup.modes);
    let fs = f64::from(site.sample_rate_hz);
    let dt = 1.0 / fs;
    let approach = sim.road.approach_m;
    let v = truth.speed_mps;
    // Start the approach on a sample: t = 0 at approach start, arrival at n_arr samples.
    let n_arr = (approach / v * fs).ceil() as usize;
    let t_arr = n_arr as f64 * dt;
    let wheelbase = truth.wheelbase_m();
    sys.add_vehicle(truth.id, model, lane, v, -v * t_arr)?;
    let t_end = t_arr + (sys.length_m() + wheelbase) / v + sim.integration.free_vibration_s;
    let n_end = (t_end * fs).ceil() as usize;
    let n_pre = ((pre_s * fs).round() as usize).min(n_arr);
    let n_rec = n_end - (n_arr - n_pre) + 1;
    let nm = setup.modes.n_modes();
    let l2 = sys.length_m() / 2.0;
    let c = site.bridge.neutral_axis_depth_m;
    let rows = [
        setup.modes.curvature_modal_row(l2),
        setup.modes.displacement_modal_row(l2),
    ];
    let na = truth.axle_loads_n.len();
    let nch = site.channels.len();
    let mut out = CrossingResponse {
        sample_rate_hz: site.sample_rate_hz,
        t0_s: -(n_pre as f64) * dt,
        channels: vec![Vec::with_capacity(n_rec); nch],
        midspan_strain: Vec::with_capacity(n_rec),
        midspan_deflection_m: Vec::with_capacity(n_rec),
        midspan_acceleration_mps2: Vec::with_capacity(n_rec),
        axle_forces_n: vec![Vec::with_capacity(n_rec); na],
    };
    let mut values = vec![0.0; nch];
    let mut contacts: Vec<ContactSnapshot> = Vec::new();
    let mut q = vec![0.0; nm];
    let mut qdd = vec![0.0; nm];
    for k in 0..=n_end {
        if k + n_pre >= n_arr {
            sys.contacts_now(&mut contacts);
            sensors.evaluate(sys.lanes(), &contacts, &mut values);
            for (ch, v) in out.channels.iter_mut().zip(&values) {
                ch.push(*v);
            }
            sys.total_q(&mut q);
            qdd.iter_mut().for_each(|x| *x = 0.0);
            for l in sys.lanes().iter().filter(|l| l.active) {
                for (o, a) in qdd.iter_mut().zip(&l.qdd) {
                    *o += a;
                }
            }
            let dot = |r: &[f64], s: &[f64]| r.iter().zip(s).map(|(a, b)| a * b).sum::<f64>();
            out.midspan_strain.push(c * dot(&rows[0], &q));
            out.midspan_deflection_m.push(dot(&rows[1], &q));
            out.midspan_acceleration_mps2.push(dot(&rows[1], &qdd));
            for (a, f) in out.axle_forces_n.iter_mut().zip(&contacts) {
                a.push(f.force_n);
            }
        }
        if k < n_end {
            sys.advance_sample();
        }
    }
    Ok(out)
}

/// A vehicle pulled from the traffic, waiting for its approach to start.
#[derive(Debug, Clone)]
struct Pending {
    truth: VehicleTruth,
    model: VehicleModel,
    lane: usize,
    /// Approach start, s since the simulation start.
    admit_s: f64,
    /// Arrival at the bridge, s since the simulation start.
    arrival_s: f64,
}

/// The run seed [`Simulator::new`] gives [`crate::vbi::road::lane_profiles`]: fixed, so the road
/// is a property of the site (`road.profile.seed`), not of the run.
pub const ROAD_RUN_SEED: u64 = 0;

/// The simulator as a stream of [`SourceItem`]s.
pub struct Simulator<I: Iterator<Item = VehicleTruth>> {
    site: Site,
    /// The simulator's settings (road approach, sensor noise) it keeps reading while it runs.
    simulator: SimulatorConfig,
    traffic: std::iter::Peekable<I>,
    damage: DamageSchedule,
    env: Environment,
    system: CoupledSystem,
    sensors: SensorModel,
    noise: SensorNoise,
    start_ns: i64,
    /// Index of the next sample to produce.
    next_sample: u64,
    seq: u64,
    queue: VecDeque<SourceItem>,
    next_temp_ns: i64,
    last_temp: Option<TemperatureReading>,
    pending: Vec<Pending>,
    /// Stiffness factors to apply when a vehicle reaches the bridge: (time s, factor).
    stiffness_changes: VecDeque<(f64, f64)>,
    element_factors: Vec<f64>,
    end_ns: Option<i64>,
    contacts: Vec<ContactSnapshot>,
    values: Vec<f64>,
    /// Idle skipping ([`Simulator::skip_idle`]): idle time kept before each approach, s.
    skip_margin_s: Option<f64>,
    /// Simulator time minus the coupled system's clock, s (grows with every idle jump).
    clock_offset_s: f64,
    /// Blocks not produced because of idle jumps.
    skipped_blocks: u64,
    /// Hazards (all `None` by default): the logger's filter and units, the gauges' baseline
    /// wander, and the temperature-dependent end restraint (α last built into the bridge).
    logger: Option<LoggerStage>,
    wander: Option<BaselineWander>,
    restraint_alpha: Option<f64>,
}

impl<I: Iterator<Item = VehicleTruth>> Simulator<I> {
    /// A simulator on the site's configured road (`road.profile`: one profile per lane from the
    /// road's own `seed`, by [`crate::vbi::road::lane_profiles`]; a CSV road needs
    /// [`Simulator::with_roads`] with profiles from `lane_profiles_with_csv`).
    ///
    /// The road does not depend on the run's `seed`: as on a real bridge it is the same for a
    /// calibration run, for traffic, and after a daemon restart (which varies the run seed).
    pub fn new(
        site: &Site,
        sim: &SimulatorConfig,
        seed: u64,
        traffic: I,
        damage: DamageSchedule,
    ) -> Result<Self, VbiError> {
        let roads = crate::vbi::road::lane_profiles(site, sim, ROAD_RUN_SEED)?;
        Self::with_roads(site, sim, seed, traffic, damage, roads)
    }

    /// A simulator with the given lane road profiles (lane coordinates, tyre-smoothed; one per
    /// site lane, generated once for the whole run).
    pub fn with_roads(
        site: &Site,
        sim: &SimulatorConfig,
        seed: u64,
        traffic: I,
        damage: DamageSchedule,
        roads: Vec<RoadProfile>,
    ) -> Result<Self, VbiError> {
        let mut hazard_problems = Vec::new();
        sim.hazards
            .validate(Some(site.sample_rate_hz), &mut hazard_problems);
        if !hazard_problems.is_empty() {
            return Err(VbiError::Setup(hazard_problems.join("; ")));
        }
        // With a temperature-dependent end restraint the bridge starts with the springs of the
        // deck temperature at the start.
        let start_ns = sim.environment.start_unix_s * NS_PER_S;
        let env = Environment::new(&sim.environment, seed);
        let restraint_alpha = sim
            .hazards
            .end_restraint
            .as_ref()
            .map(|r| crate::vbi::restraint::alpha_at(r, env.temperature_c(start_ns)));
        let setup = match restraint_alpha {
            Some(a) => {
                let mut s = site.clone();
                s.bridge.end_rotational_stiffness_nm_per_rad =
                    crate::vbi::restraint::springs_for_alpha(&site.bridge, a);
                CrossingSetup::new(&s, sim, roads)?
            }
            None => CrossingSetup::new(site, sim, roads)?,
        };
        let element_factors = vec![1.0; setup.modes.beam.element_count()];
        let system =
            CoupledSystem::new(setup.modes.clone(), &site.lanes, setup.roads, setup.params)?;
        Ok(Simulator {
            sensors: SensorModel::new(site, &sim.sensors, &setup.modes),
            noise: SensorNoise::new(site, &sim.sensors, seed),
            env,
            logger: LoggerStage::new(site, sim)?,
            wander: BaselineWander::new(site, sim, seed),
            restraint_alpha,
            site: site.clone(),
            simulator: sim.clone(),
            traffic: traffic.peekable(),
            damage,
            system,
            start_ns,
            next_sample: 0,
            seq: 0,
            queue: VecDeque::new(),
            next_temp_ns: start_ns,
            last_temp: None,
            pending: Vec::new(),
            stiffness_changes: VecDeque::new(),
            element_factors,
            end_ns: None,
            contacts: Vec::new(),
            values: vec![0.0; site.channels.len()],
            skip_margin_s: None,
            clock_offset_s: 0.0,
            skipped_blocks: 0,
        })
    }

    /// Skip idle time: whenever the bridge is empty and at rest and no vehicle is on the
    /// approach, jump the clock (in whole blocks) to `margin_s` before the next vehicle's approach
    /// starts (or to `until_ns`), instead of simulating every idle second. The blocks stay
    /// contiguous in `seq` (a consumer sees one stream whose block times jump while the bridge
    /// is idle), the temperature reading due at the jump is emitted, the intermediate ones are
    /// not. What is not reproduced: the sensor noise of the skipped blocks (the noise stream is
    /// not advanced over a jump, so the noise after it differs from a non-skipping run of the
    /// same seed) and the offset drift's evolution over the skipped time (it continues from where
    /// it was). Vehicles, their dynamics and the bridge response are the same.
    pub fn skip_idle(mut self, margin_s: f64) -> Self {
        self.skip_margin_s = Some(if margin_s.is_finite() {
            margin_s.max(0.0)
        } else {
            0.0
        });
        self
    }

    /// Use a separate seed for the sensor noise (white noise and drift) only; the environment
    /// and everything else keep the constructor's seed. Lets runs that split one simulation into
    /// pieces give each piece its own noise over the same weather.
    pub fn with_noise_seed(mut self, seed: u64) -> Self {
        self.noise = SensorNoise::new(&self.site, &self.simulator.sensors, seed);
        self
    }

    /// Blocks skipped by idle jumps so far.
    pub fn skipped_blocks(&self) -> u64 {
        self.skipped_blocks
    }

    /// With idle skipping on and the bridge idle and empty, move the clock forward.
    fn jump_idle(&mut self) {
        let Some(margin) = self.skip_margin_s else {
            return;
        };
        if !self.system.bridge_idle()
            || !self.system.vehicles.is_empty()
            || !self.pending.is_empty()
        {
            return;
        }
        let fs = f64::from(self.site.sample_rate_hz);
        let n = self.site.block_samples as u64;
        let end_s = self
            .end_ns
            .map(|e| (e - self.start_ns) as f64 / NS_PER_S as f64);
        let next_admit_s = self.traffic.peek().map(|t| {
            (t.arrival_ns - self.start_ns) as f64 / NS_PER_S as f64
                - self.simulator.road.approach_m / t.speed_mps.max(1e-3)
        });
        let target_s = match (next_admit_s, end_s) {
            (Some(a), Some(e)) => (a - margin).min(e),
            (Some(a), None) => a - margin,
            (None, Some(e)) => e,
            (None, None) => return,
        };
        let block = self.next_sample / n;
        let target_block = (target_s * fs / n as f64).floor();
        if !(target_block > block as f64) {
            return;
        }
        let target_block = target_block as u64;
        let jump = (target_block - block) * n;
        self.clock_offset_s += jump as f64 / fs;
        self.next_sample += jump;
        self.skipped_blocks += target_block - block;
        // The temperature reading due at or before the new block start (if not yet emitted).
        let new_start_ns = self.start_ns
            + (self.next_sample as i128 * NS_PER_S as i128 / i128::from(self.site.sample_rate_hz))
                as i64;
        let step = TEMPERATURE_INTERVAL_S * NS_PER_S;
        let due = self.start_ns + (new_start_ns - self.start_ns).div_euclid(step) * step;
        if due > self.next_temp_ns {
            self.next_temp_ns = due;
        }
    }

    /// Stop after the block that reaches `end_ns` (ns since epoch). Without it the stream is
    /// endless (traffic that runs out leaves an idle bridge with noise).
    pub fn until_ns(mut self, end_ns: i64) -> Self {
        self.end_ns = Some(end_ns);
        self
    }

    fn sample_time_s(&self, k: u64) -> f64 {
        k as f64 / f64::from(self.site.sample_rate_hz)
    }

    /// Pull every vehicle whose approach starts before `t_end_s`, fill in its truth, queue it.
    fn pull_traffic(&mut self, t_end_s: f64) {
        let approach = self.simulator.road.approach_m;
        let start_ns = self.start_ns;
        while let Some(t) = self.traffic.peek() {
            let arrival_s = (t.arrival_ns - start_ns) as f64 / NS_PER_S as f64;
            let admit_s = arrival_s - approach / t.speed_mps.max(1e-3);
            if admit_s >= t_end_s {
                break;
            }
            let mut t = self.traffic.next().expect("peeked");
            let Some(lane) = self.site.lanes.iter().position(|l| l.id == t.lane) else {
                tracing::warn!(
                    vehicle = t.id,
                    lane = t.lane,
                    "vehicle in an unknown lane skipped"
                );
                continue;
            };
            let model = match VehicleModel::from_truth(&t) {
                Ok(m) => m,
                Err(e) => {
                    tracing::warn!(vehicle = t.id, error = %e, "vehicle cannot be modelled; skipped");
                    continue;
                }
            };
            t.temperature_c = self.env.temperature_c(t.arrival_ns);
            t.stiffness_factor = stiffness_factor(
                &self.site,
                t.temperature_c,
                self.damage.global_factor(arrival_s),
            );
            self.stiffness_changes
                .push_back((arrival_s, t.stiffness_factor));
            self.queue.push_back(SourceItem::Truth(t.clone()));
            self.pending.push(Pending {
                truth: t,
                model,
                lane,
                admit_s,
                arrival_s,
            });
        }
    }

    /// Rebuild the bridge when the element factors of local damage changed, or (hazard) the
    /// end restraint of the deck temperature has moved by more than its `update_fraction`
    /// (idle bridge only).
    fn update_local_damage(&mut self, t_s: f64, block_start_ns: i64) -> Result<(), VbiError> {
        if !self.system.bridge_idle() {
            return Ok(());
        }
        let centres = self.system.modes().beam.element_centres_m();
        let f = self.damage.element_factors(t_s, &centres);
        let changed = f
            .iter()
            .zip(&self.element_factors)
            .any(|(a, b)| (a - b).abs() > 1e-4);
        let new_alpha = match (&self.simulator.hazards.end_restraint, self.restraint_alpha) {
            (Some(r), Some(last)) => {
                let a = crate::vbi::restraint::alpha_at(r, self.env.temperature_c(block_start_ns));
                ((a - last).abs() > r.update_fraction * last.max(1e-9)).then_some(a)
            }
            _ => None,
        };
        if changed || new_alpha.is_some() {
            if let Some(a) = new_alpha {
                self.restraint_alpha = Some(a);
            }
            let mut bridge = self.site.bridge.clone();
            if let Some(a) = self.restraint_alpha {
                bridge.end_rotational_stiffness_nm_per_rad =
                    crate::vbi::restraint::springs_for_alpha(&self.site.bridge, a);
            }
            let beam = Beam::new(&bridge, Some(&f))?;
            let modes = BridgeModes::new(
                beam,
                self.site.bridge.damping_ratio,
                self.site.bridge.damping_modes,
            )?;
            self.sensors
                .rebuild_rows(&modes, self.site.bridge.neutral_axis_depth_m);
            self.system.replace_modes(modes)?;
            self.element_factors = f;
        }
        Ok(())
    }

    fn make_block(&mut self) -> Result<Block, VbiError> {
        self.jump_idle();
        let n = self.site.block_samples;
        let fs = self.site.sample_rate_hz;
        let k0 = self.next_sample;
        let block_start_ns =
            self.start_ns + (k0 as i128 * NS_PER_S as i128 / i128::from(fs)) as i64;
        let t0 = self.sample_time_s(k0);
        let t1 = self.sample_time_s(k0 + n as u64);
        // Temperature readings up to the block start.
        while self.next_temp_ns <= block_start_ns {
            let r = TemperatureReading {
                time_ns: self.next_temp_ns,
                sensor: self.site.temperature.id,
                celsius: self.env.temperature_c(self.next_temp_ns),
            };
            self.queue.push_back(SourceItem::Temperature(r));
            self.last_temp = Some(r);
            self.next_temp_ns += TEMPERATURE_INTERVAL_S * NS_PER_S;
        }
        self.update_local_damage(t0, block_start_ns)?;
        self.pull_traffic(t1);
        let mut samples: Vec<Vec<f32>> = vec![Vec::with_capacity(n); self.site.channels.len()];
        for k in k0..k0 + n as u64 {
            let t = self.sample_time_s(k);
            // Admit vehicles whose approach has started.
            let mut i = 0;
            while i < self.pending.len() {
                if self.pending[i].admit_s <= t {
                    let p = self.pending.swap_remove(i);
                    let x_front = p.truth.speed_mps * (t - p.arrival_s);
                    self.system.add_vehicle(
                        p.truth.id,
                        p.model,
                        p.lane,
                        p.truth.speed_mps,
                        x_front,
                    )?;
                } else {
                    i += 1;
                }
            }
            while self
                .stiffness_changes
                .front()
                .is_some_and(|(ta, _)| *ta <= t)
            {
                let (_, s) = self.stiffness_changes.pop_front().expect("front");
                self.system.set_stiffness_factor(s);
            }
            let t_sys = t - self.clock_offset_s;
            if self.system.bridge_idle()
                && self
                    .system
                    .vehicles
                    .iter()
                    .all(|v| v.x_front_m(t_sys) < 0.0)
            {
                self.values.iter_mut().for_each(|v| *v = 0.0);
            } else {
                self.system.contacts_now(&mut self.contacts);
                self.sensors
                    .evaluate(self.system.lanes(), &self.contacts, &mut self.values);
            }
            for (s, v) in samples.iter_mut().zip(&self.values) {
                s.push(*v as f32);
            }
            self.system.advance_sample();
        }
        self.system.remove_departed(1.0);
        self.noise.apply(&mut samples, 1.0 / f64::from(fs));
        if let Some(w) = &mut self.wander {
            let block_s = n as f64 / f64::from(fs);
            let t_end_ns = block_start_ns + (block_s * NS_PER_S as f64) as i64;
            let (a, b) = (
                self.env.temperature_c(block_start_ns),
                self.env.temperature_c(t_end_ns),
            );
            w.apply(&mut samples, a, b, block_s);
        }
        if let Some(l) = &mut self.logger {
            l.apply(&mut samples);
        }
        self.next_sample += n as u64;
        let (temperature_c, temperature_age_s) = match self.last_temp {
            Some(r) => {
                let age = (block_start_ns - r.time_ns) as f64 / NS_PER_S as f64;
                if age <= self.site.temperature.max_age_s {
                    (Some(r.celsius), Some(age))
                } else {
                    (None, None)
                }
            }
            None => (None, None),
        };
        let block = Block {
            seq: self.seq,
            start_ns: block_start_ns,
            sample_rate_hz: fs,
            channels: self
                .site
                .channels
                .iter()
                .zip(samples)
                .map(|(c, s)| ChannelSamples::all_valid(c.id, s))
                .collect(),
            temperature_c,
            temperature_age_s,
        };
        self.seq += 1;
        Ok(block)
    }
}

impl<I: Iterator<Item = VehicleTruth>> Iterator for Simulator<I> {
    type Item = SourceItem;

    fn next(&mut self) -> Option<SourceItem> {
        loop {
            if let Some(item) = self.queue.pop_front() {
                return Some(item);
            }
            if let Some(end) = self.end_ns {
                let k = self.next_sample;
                let t_ns = self.start_ns
                    + (k as i128 * NS_PER_S as i128 / i128::from(self.site.sample_rate_hz)) as i64;
                if t_ns >= end {
                    return None;
                }
            }
            match self.make_block() {
                Ok(b) => self.queue.push_back(SourceItem::Block(b)),
                Err(e) => {
                    tracing::error!(error = %e, "simulator stopped");
                    return None;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::config::simulator::IntegrationScheme as Scheme;
    use crate::model::{G, VehicleKind};

    /// A class-A-like road: ISO 8608 synthesis (G_d(n0) = 16e-6 m³, w = 2, 0.05–5 cycle/m),
    /// fixed phases from a seeded RNG; elevation in lane coordinates from −110 m to +40 m.
    fn rough_road(seed: u64) -> RoadProfile {
        use rand::RngExt;
        use rand::SeedableRng;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let dn = 0.01;
        let comps: Vec<(f64, f64, f64)> = (5..500)
            .map(|k| {
                let n = k as f64 * dn;
                let a = (2.0 * 16e-6 * (n / 0.1f64).powi(-2) * dn).sqrt();
                (n, a, rng.random_range(0.0..std::f64::consts::TAU))
            })
            .collect();
        let (x0, dx) = (-110.0, 0.02);
        let raw: Vec<f64> = (0..7500)
            .map(|i| {
                let x = x0 + i as f64 * dx;
                comps
                    .iter()
                    .map(|(n, a, p)| a * (std::f64::consts::TAU * n * x + p).cos())
                    .sum()
            })
            .collect();
        // Tyre patch 0.24 m: moving average over 12 samples.
        let m = 12;
        let sm = (0..raw.len())
            .map(|i| {
                raw[i.saturating_sub(m / 2)..(i + m / 2).min(raw.len())]
                    .iter()
                    .sum::<f64>()
                    / m as f64
            })
            .collect();
        RoadProfile {
            x0_m: x0,
            dx_m: dx,
            elevation_m: sm,
        }
    }

    fn truth(
        kind: VehicleKind,
        loads_kn: &[f64],
        spacings: &[f64],
        v: f64,
        lane: u8,
    ) -> VehicleTruth {
        let axle_loads_n: Vec<f64> = loads_kn.iter().map(|w| w * 1e3).collect();
        VehicleTruth {
            id: 1,
            arrival_ns: 0,
            lane,
            speed_mps: v,
            kind,
            class: kind.class_code().into(),
            gvw_n: axle_loads_n.iter().sum(),
            axle_loads_n,
            spacings_m: spacings.to_vec(),
            temperature_c: 20.0,
            stiffness_factor: 1.0,
        }
    }

    fn artic() -> VehicleTruth {
        truth(
            VehicleKind::Artic5,
            &[62.0, 105.0, 75.0, 75.0, 75.0],
            &[3.6, 6.0, 1.31, 1.31],
            24.0,
            1,
        )
    }

    fn setup(config: &Config, rough: bool) -> CrossingSetup {
        let road = |s| {
            if rough {
                rough_road(s)
            } else {
                RoadProfile::smooth(-120.0, 200.0)
            }
        };
        CrossingSetup::new(&config.site, &config.simulator, vec![road(3), road(4)]).unwrap()
    }

    fn peak(x: &[f64]) -> f64 {
        x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    /// Convergence of the 512 Hz output in the internal step: the artic on the rough road at
    /// substeps 1, 2, 4, 8 against 16. Errors of mid-span strain and acceleration shrink
    /// monotonically (2nd-order schemes: about ×4 per halving once resolved) and the default
    /// (4) is within 1 % of peak strain and 5 % of peak acceleration.
    #[test]
    fn output_converges_with_substeps() {
        let mut config = Config::default_config();
        for scheme in [Scheme::WilsonTheta, Scheme::NewmarkAverage] {
            config.simulator.integration.scheme = scheme;
            let mut runs = Vec::new();
            for sub in [1u32, 2, 4, 8, 16] {
                let mut s = setup(&config, true);
                s.params.substeps = sub;
                s.params.idle_substeps = sub;
                runs.push(
                    simulate_crossing(&config.site, &config.simulator, &s, &artic(), 0.1).unwrap(),
                );
            }
            let fine = runs.last().unwrap();
            let (ps, pa) = (
                peak(&fine.midspan_strain),
                peak(&fine.midspan_acceleration_mps2),
            );
            let err = |r: &CrossingResponse| {
                let es = r
                    .midspan_strain
                    .iter()
                    .zip(&fine.midspan_strain)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let ea = r
                    .midspan_acceleration_mps2
                    .iter()
                    .zip(&fine.midspan_acceleration_mps2)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                (es / ps, ea / pa)
            };
            let e: Vec<(f64, f64)> = runs[..4].iter().map(err).collect();
            for w in e.windows(2) {
                assert!(
                    w[1].0 < w[0].0 && w[1].1 < w[0].1,
                    "{scheme:?}: not converging {e:?}"
                );
            }
            assert!(
                e[2].0 < 0.01 && e[2].1 < 0.05,
                "{scheme:?}: default substeps 4: {e:?}"
            );
            assert!(
                e[2].0 / e[3].0 > 2.5 && e[2].1 / e[3].1 > 2.5,
                "{scheme:?}: order below ~2: {e:?}"
            );
        }
    }

    /// The approach at one step per output sample (`idle_substeps` = 1, the default) changes the
    /// crossing by far less than the convergence tolerance: compared with the approach at the
    /// fine step, within 0.2 % of peak strain and 1 % of peak acceleration (the vehicle modes
    /// are < 15 Hz, Δt/T ≤ 0.03 at 512 Hz).
    #[test]
    fn coarse_approach_does_not_matter() {
        let config = Config::default_config();
        let coarse = setup(&config, true);
        let mut fine = coarse.clone();
        fine.params.idle_substeps = fine.params.substeps;
        let a = simulate_crossing(&config.site, &config.simulator, &coarse, &artic(), 0.1).unwrap();
        let b = simulate_crossing(&config.site, &config.simulator, &fine, &artic(), 0.1).unwrap();
        let d = |x: &[f64], y: &[f64]| {
            x.iter()
                .zip(y)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f64::max)
        };
        let es = d(&a.midspan_strain, &b.midspan_strain) / peak(&b.midspan_strain);
        let ea = d(&a.midspan_acceleration_mps2, &b.midspan_acceleration_mps2)
            / peak(&b.midspan_acceleration_mps2);
        assert!(es < 0.002 && ea < 0.01, "strain {es}, acceleration {ea}");
    }

    /// Quasi-static limit: a 10 t quarter-car at 1 m/s on a smooth road; the mid-span strain
    /// follows the static influence line ε = c·M(x)/(EI), M = W·x/2 for x ≤ L/2 (and symmetric),
    /// within 1 % of the peak (dynamic amplification at speed parameter v/(2f₁L) = 0.0025).
    #[test]
    fn slow_crossing_is_quasi_static() {
        let mut config = Config::default_config();
        config.simulator.road.approach_m = 0.5;
        let w = 10.0 * G;
        let t = truth(VehicleKind::QuarterCar, &[w], &[], 1.0, 1);
        let r = simulate_crossing(
            &config.site,
            &config.simulator,
            &setup(&config, false),
            &t,
            0.0,
        )
        .unwrap();
        let b = &config.site.bridge;
        let (l, c, ei) = (
            6.0,
            b.neutral_axis_depth_m,
            b.youngs_modulus_pa * b.second_moment_m4,
        );
        let peak_ref = w * 1e3 * l / 4.0 * c / ei;
        // The FE static solution of the same beam (Beam::static_displacement, curvature row).
        let beam = Beam::new(b, None).unwrap();
        let kappa = beam.curvature_row(3.0);
        let (mut worst_cf, mut worst_fe) = (0.0f64, 0.0f64);
        for (k, e) in r.midspan_strain.iter().enumerate() {
            let x = r.t0_s + k as f64 / 512.0; // v = 1 m/s: x = t
            if !(0.0..=l).contains(&x) {
                continue;
            }
            // The closed form, except within one element (0.2 m) of the sensor, where the
            // cubic element's linear curvature cannot follow the moment's kink under the load
            // (error up to P·l_e/8·c/EI = 1.7 % of the peak).
            if (x - 3.0).abs() > 0.2 {
                let m = w * 1e3 * x.min(l - x) / 2.0;
                worst_cf = worst_cf.max((e - m * c / ei).abs());
            }
            let u = beam.static_displacement(1.0, w * 1e3, x);
            worst_fe = worst_fe.max((e - c * kappa.dot(u.as_slice())).abs());
        }
        assert!(
            worst_cf < 0.01 * peak_ref,
            "closed form: worst {worst_cf} vs peak {peak_ref}"
        );
        assert!(
            worst_fe < 0.01 * peak_ref,
            "FE static: worst {worst_fe} vs peak {peak_ref}"
        );
    }

    /// seed-000 Fig. 3: the first-peak mid-span acceleration of a quarter-car (Table 2) at
    /// 80 km/h on one fixed class-A profile grows linearly with its mass, 5–30 t: R² > 0.99.
    #[test]
    fn first_peak_acceleration_scales_with_mass() {
        let config = Config::default_config();
        let s = setup(&config, true);
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
        for m_t in [5.0, 10.0, 15.0, 20.0, 25.0, 30.0] {
            let t = truth(VehicleKind::QuarterCar, &[m_t * G], &[], 22.22, 1);
            let r = simulate_crossing(&config.site, &config.simulator, &s, &t, 0.0).unwrap();
            let a = &r.midspan_acceleration_mps2;
            // First positive local maximum above 20 % of the largest value.
            let amax = a.iter().cloned().fold(0.0, f64::max);
            let first = (1..a.len() - 1)
                .find(|&k| a[k] > 0.2 * amax && a[k] >= a[k - 1] && a[k] >= a[k + 1])
                .unwrap();
            xs.push(m_t);
            ys.push(a[first]);
        }
        let n = xs.len() as f64;
        let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
        let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
        let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
        let syy: f64 = ys.iter().map(|y| (y - my).powi(2)).sum();
        let r2 = sxy * sxy / (sxx * syy);
        assert!(r2 > 0.99 && sxy > 0.0, "R² = {r2}, peaks {ys:?}");
    }

    /// seed-000 Fig. 4: two 5 t quarter-cars 4 m apart at 80 km/h on class A respond (nearly)
    /// as the sum of each alone. Not exact: each axle's contact force also depends on the
    /// bridge motion the other one causes (and the rear car's approach history differs by 4 m).
    /// Tolerance: 5 % of the peak mid-span acceleration, 1 % of the peak strain.
    #[test]
    fn two_quarter_cars_superpose() {
        let config = Config::default_config();
        let s = setup(&config, true);
        let v = 2048.0 / 92.0; // 4 m = exactly 92 samples at 512 Hz
        let w = 5.0 * G;
        let both = simulate_crossing(
            &config.site,
            &config.simulator,
            &s,
            &truth(VehicleKind::TwoQuarterCars, &[w, w], &[4.0], v, 1),
            0.0,
        )
        .unwrap();
        let front = simulate_crossing(
            &config.site,
            &config.simulator,
            &s,
            &truth(VehicleKind::QuarterCar, &[w], &[], v, 1),
            0.0,
        )
        .unwrap();
        let mut rear_t = truth(VehicleKind::QuarterCar, &[w], &[], v, 1);
        rear_t.id = 2;
        // The rear car alone: same road, 4 m behind: its record starts 92 samples later.
        let rear = simulate_crossing(&config.site, &config.simulator, &s, &rear_t, 0.0).unwrap();
        let n = both.midspan_acceleration_mps2.len();
        let (mut ea, mut es) = (0.0f64, 0.0f64);
        for k in 0..n {
            let f = |x: &Vec<f64>, k: usize| x.get(k).copied().unwrap_or(0.0);
            let sa = f(&front.midspan_acceleration_mps2, k)
                + if k >= 92 {
                    f(&rear.midspan_acceleration_mps2, k - 92)
                } else {
                    0.0
                };
            let ss = f(&front.midspan_strain, k)
                + if k >= 92 {
                    f(&rear.midspan_strain, k - 92)
                } else {
                    0.0
                };
            ea = ea.max((both.midspan_acceleration_mps2[k] - sa).abs());
            es = es.max((both.midspan_strain[k] - ss).abs());
        }
        let (pa, ps) = (
            peak(&both.midspan_acceleration_mps2),
            peak(&both.midspan_strain),
        );
        assert!(
            ea < 0.05 * pa && es < 0.01 * ps,
            "accel {ea} of {pa}, strain {es} of {ps}"
        );
    }

    /// FAD channels: one sharp peak per axle (2-axle light truck and the 5-axle artic with its
    /// 1.31 m tridem), each well above the strain noise.
    #[test]
    fn fad_peaks_count_axles() {
        let config = Config::default_config();
        let s = setup(&config, true);
        let noise = config.simulator.sensors.strain_noise_std;
        for t in [
            truth(VehicleKind::Rigid2, &[25.0, 40.0], &[3.5], 24.0, 1),
            artic(),
        ] {
            let r = simulate_crossing(&config.site, &config.simulator, &s, &t, 0.1).unwrap();
            for ch in [7u16, 8] {
                let x = &r.channels[config.site.channel_index(ch).unwrap()];
                let mx = peak(x);
                // A peak: the largest sample within ±0.55 m of travel, standing out of that
                // window's minimum by a quarter of the record's peak (a simple axle detector).
                let w = (0.55 / t.speed_mps * 512.0) as usize;
                let peaks = (w..x.len() - w)
                    .filter(|&k| {
                        let win = &x[k - w..=k + w];
                        let lo = win.iter().cloned().fold(f64::INFINITY, f64::min);
                        win.iter().all(|&v| v <= x[k]) && x[k] - lo > 0.25 * mx
                    })
                    .count();
                assert_eq!(peaks, t.axle_loads_n.len(), "channel {ch}, {:?}", t.kind);
                assert!(mx > 20.0 * noise, "{mx}");
            }
            // Lane 2's FAD sees no local peaks from a lane-1 vehicle: far smaller signal.
            let x15 = &r.channels[config.site.channel_index(15).unwrap()];
            assert!(peak(x15) < 0.5 * peak(&r.channels[config.site.channel_index(7).unwrap()]));
        }
    }

    /// The accuracy of each integrated mode at the default 4 substeps (docs/physics-vbi.md §5):
    /// the 6 m deck's mode 2 (131.8 Hz, 15.5 steps per period at 2048 Hz) rings 2.9 % low under
    /// Wilson-θ (the figure measured by a stepped free vibration in issue 13), mode 1 0.2 %;
    /// eight substeps bring mode 2 to 0.76 % (second order: about ×4 per halving of Δt).
    #[test]
    fn mode_accuracy_of_the_default_step() {
        let config = Config::default_config();
        let s = setup(&config, false);
        let acc = s.mode_accuracy();
        assert_eq!(acc.len(), 2, "{acc:?}");
        assert!((acc[0].frequency_hz - 32.9).abs() < 0.1, "{acc:?}");
        assert!((acc[1].frequency_hz - 131.8).abs() < 0.2, "{acc:?}");
        assert!((acc[1].steps_per_period - 2048.0 / 131.8).abs() < 0.05);
        assert!(acc[0].period_elongation > 0.0015 && acc[0].period_elongation < 0.0025);
        assert!((acc[1].period_elongation - 0.029).abs() < 0.001, "{acc:?}");
        let mut s8 = s.clone();
        s8.params.substeps = 8;
        let pe8 = s8.mode_accuracy()[1].period_elongation;
        let ratio = acc[1].period_elongation / pe8;
        // Second order tends to ×4; at 15 steps per period the higher terms still show.
        assert!(ratio > 3.5 && ratio < 4.2, "{pe8} ratio {ratio}");
        for a in &acc {
            eprintln!(
                "default site mode {}: {:.2} Hz, {:.1} steps/period, elongation {:.3} %",
                a.mode,
                a.frequency_hz,
                a.steps_per_period,
                100.0 * a.period_elongation
            );
        }
        let lab = Config::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/lab-beam.toml"
        ))
        .unwrap();
        let roads = crate::vbi::road::lane_profiles(&lab.site, &lab.simulator, 1).unwrap();
        for a in CrossingSetup::new(&lab.site, &lab.simulator, roads)
            .unwrap()
            .mode_accuracy()
        {
            eprintln!(
                "lab beam mode {}: {:.2} Hz, {:.1} steps/period, elongation {:.3} %",
                a.mode,
                a.frequency_hz,
                a.steps_per_period,
                100.0 * a.period_elongation
            );
        }
    }

    /// The lab beam's traffic is seed-004's model vehicle, not trucks: every generated vehicle
    /// weighs 21.35 kg on a 0.4 m wheelbase (Table 2), and its crossing keeps the mid-span
    /// accelerometer inside its ±1 g range (Kyowa AS-1GB) and the mid-span deflection near
    /// the closed form P·L³/(48·E·I) = 209.4 N × 5.4³ m³ / (48 × 226 GPa × 5.77e-7 m⁴) = 5.27 mm
    /// of the whole weight at mid-span (the deflection of the moving pair can only be smaller,
    /// the dynamic amplification at 0.93 m/s being a few per cent). A 6–16 t truck gave metres.
    #[test]
    fn lab_beam_plays_the_model_vehicle() {
        let config = Config::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/lab-beam.toml"
        ))
        .unwrap();
        let mut traffic =
            crate::vbi::traffic::TrafficGenerator::new(&config.site, &config.simulator, 3).unwrap();
        let t = traffic.next().unwrap();
        assert_eq!(t.kind, VehicleKind::LabModel);
        let w: f64 = t.axle_loads_n.iter().sum();
        assert!((w - 21.35 * crate::model::G).abs() < 1e-9, "{w} N");
        assert_eq!(t.spacings_m, vec![0.4]);
        let roads = crate::vbi::road::lane_profiles(&config.site, &config.simulator, 1).unwrap();
        let setup = CrossingSetup::new(&config.site, &config.simulator, roads).unwrap();
        let r = simulate_crossing(&config.site, &config.simulator, &setup, &t, 0.5).unwrap();
        let acc = &r.channels[config.site.channel_index(1).unwrap()];
        let a_max = peak(acc);
        assert!(a_max > 0.0 && a_max < crate::model::G, "{a_max} m/s²");
        let closed = 21.35 * crate::model::G * 5.4f64.powi(3) / (48.0 * 226e9 * 5.77e-7);
        assert!((closed - 5.27e-3).abs() < 0.01e-3, "{closed}");
        let d_max = peak(&r.midspan_deflection_m);
        // Two loads 0.4 m apart straddling mid-span: static 0.987 of the single-load figure
        // (hand calculation with the Table 2 load split); ±10 % covers the dynamics.
        assert!(d_max > 0.85 * closed && d_max < 1.1 * closed, "{d_max} m");
    }

    /// Every vehicle the traffic generator makes (Šentvid mix: 11, 12, 22, 113; loaded and
    /// empty) can be modelled, with positive frequencies on rigid ground; and the stream built
    /// on the generator and the configured road runs.
    #[test]
    fn generated_traffic_is_playable() {
        let config = Config::default_config();
        let traffic =
            crate::vbi::traffic::TrafficGenerator::new(&config.site, &config.simulator, 11)
                .unwrap();
        for t in traffic.take(400) {
            let m = VehicleModel::from_truth(&t).unwrap_or_else(|e| panic!("{t:?}: {e}"));
            let f = m.natural_frequencies_hz().unwrap();
            assert!(f[0] > 0.3 && f[f.len() - 1] < 40.0, "{:?}: {f:?}", t.kind);
        }
        let traffic =
            crate::vbi::traffic::TrafficGenerator::new(&config.site, &config.simulator, 11)
                .unwrap();
        let items: Vec<SourceItem> = Simulator::new(
            &config.site,
            &config.simulator,
            11,
            traffic,
            DamageSchedule::default(),
        )
        .unwrap()
        .take(20)
        .collect();
        assert!(
            items
                .iter()
                .filter(|i| matches!(i, SourceItem::Block(_)))
                .count()
                >= 10
        );
    }

    fn run(seed: u64, n_items: usize) -> Vec<SourceItem> {
        let mut config = Config::default_config();
        config.simulator.road.approach_m = 20.0;
        let start = config.simulator.environment.start_unix_s * NS_PER_S;
        let mut v1 = artic();
        v1.arrival_ns = start + 2 * NS_PER_S;
        let mut v2 = truth(VehicleKind::Rigid2, &[40.0, 70.0], &[4.2], 22.0, 2);
        v2.id = 2;
        v2.arrival_ns = start + 2 * NS_PER_S + 300_000_000;
        let roads = vec![rough_road(1), rough_road(2)];
        Simulator::with_roads(
            &config.site,
            &config.simulator,
            seed,
            vec![v1, v2].into_iter(),
            DamageSchedule::default(),
            roads,
        )
        .unwrap()
        .take(n_items)
        .collect()
    }

    /// The stream: time order, truths before their blocks, temperatures, every channel, and the
    /// same seed gives the same output (a different seed different noise).
    #[test]
    fn stream_is_ordered_and_deterministic() {
        let a = run(7, 12);
        assert_eq!(a, run(7, 12));
        assert_ne!(a, run(8, 12));
        let config = Config::default_config();
        let mut last_block_start = i64::MIN;
        let mut truths = 0;
        let mut max_w1 = 0.0f32;
        for item in &a {
            match item {
                SourceItem::Block(b) => {
                    assert!(b.start_ns > last_block_start);
                    last_block_start = b.start_ns;
                    assert_eq!(b.channels.len(), 16);
                    assert!(
                        b.channels
                            .iter()
                            .all(|c| c.samples.len() == config.site.block_samples)
                    );
                    assert!(b.temperature_c.is_some());
                    max_w1 = max_w1.max(b.channels[0].samples.iter().cloned().fold(0.0, f32::max));
                }
                SourceItem::Truth(t) => {
                    truths += 1;
                    assert!(
                        t.arrival_ns > last_block_start,
                        "truth after its arrival block"
                    );
                    assert!(t.stiffness_factor > 0.9 && t.stiffness_factor < 1.1);
                }
                SourceItem::Temperature(r) => assert_eq!(r.sensor, config.site.temperature.id),
            }
        }
        assert_eq!(truths, 2);
        // The artic's ~60 µε mid-span strain shows on W1 (noise is 0.2 µε).
        assert!(max_w1 > 5e-6, "{max_w1}");
    }

    fn hazard_site() -> Config {
        Config::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/hazards.toml"
        ))
        .unwrap()
    }

    /// The end restraint of the hazard preset makes the quasi-static mid-span strain of a slow
    /// single axle follow the closed form (2 + α)/(2(1 + α))·P·L/4·c/EI at each temperature
    /// (α = 1.009 at 19 °C, 0.357 at 31 °C): the peak ratio 31 °C/19 °C is
    /// 0.8684/0.7489 = 1.160 (a 16 % drift over the preset's ±6 °C day), within 1 %.
    #[test]
    fn end_restraint_drifts_strain_per_tonne_with_temperature() {
        let hz = hazard_site();
        let r = hz.simulator.hazards.end_restraint.clone().unwrap();
        let mut config = Config::default_config();
        config.simulator.road.approach_m = 0.5;
        let site = config.site.clone();
        let w = 10.0 * G;
        let t = truth(VehicleKind::QuarterCar, &[w], &[], 1.0, 1);
        let b = &site.bridge;
        let (l, c, ei) = (
            6.0,
            b.neutral_axis_depth_m,
            b.youngs_modulus_pa * b.second_moment_m4,
        );
        let mut peaks = Vec::new();
        for temp in [19.0, 31.0] {
            let alpha = crate::vbi::restraint::alpha_at(&r, temp);
            let mut cf = config.clone();
            cf.site.bridge = crate::vbi::restraint::bridge_at(&site.bridge, &r, temp);
            let resp =
                simulate_crossing(&cf.site, &cf.simulator, &setup(&cf, false), &t, 0.0).unwrap();
            let p = peak(&resp.midspan_strain);
            let want =
                crate::vbi::restraint::midspan_moment_ratio(alpha) * w * 1e3 * l / 4.0 * c / ei;
            // Within one element of the load the cubic element's curvature is linear (1.7 %
            // of the peak, slow_crossing_is_quasi_static); the peak sits at a node.
            assert!((p / want - 1.0).abs() < 0.01, "{temp} °C: {p} vs {want}");
            peaks.push(p);
        }
        let ratio = peaks[1] / peaks[0];
        let want =
            crate::vbi::restraint::midspan_moment_ratio(crate::vbi::restraint::alpha_at(&r, 31.0))
                / crate::vbi::restraint::midspan_moment_ratio(crate::vbi::restraint::alpha_at(
                    &r, 19.0,
                ));
        assert!((want - 1.160).abs() < 0.002, "{want}");
        assert!((ratio / want - 1.0).abs() < 0.01, "{ratio} vs {want}");
    }

    /// The hazard preset's stream: a loaded artic in lane 1 reads 0.1–1.0 logger units on the
    /// weighing channels (its ~40–60 µε peak over 1e-4 strain per unit), the idle baseline sits
    /// at the gauges' thermal output β·(T − T₀) of a few µε (in logger units: a few hundredths),
    /// and the stream is deterministic. A default-site stream is unaffected by the hazard code
    /// (the hazards section off serialises and plays as before: compared with an explicit
    /// all-off section).
    #[test]
    fn hazard_stream_is_in_logger_units() {
        let mut config = hazard_site();
        config.simulator.road.approach_m = 20.0;
        let start = config.simulator.environment.start_unix_s * NS_PER_S;
        let mut v1 = artic();
        v1.arrival_ns = start + 2 * NS_PER_S;
        let play = |config: &Config| -> Vec<SourceItem> {
            let mut v = v1.clone();
            v.arrival_ns = start + 2 * NS_PER_S;
            Simulator::new(
                &config.site,
                &config.simulator,
                3,
                vec![v].into_iter(),
                DamageSchedule::default(),
            )
            .unwrap()
            .take(8)
            .collect()
        };
        let items = play(&config);
        assert_eq!(items, play(&config));
        let w1 = config.site.channel_index(1).unwrap();
        let mut max_w = 0.0f32;
        for i in &items {
            if let SourceItem::Block(b) = i {
                let c = &b.channels[w1].samples;
                max_w = max_w.max(c.iter().cloned().fold(0.0, f32::max));
            }
        }
        assert!(max_w > 0.1 && max_w < 1.0, "W1 peak {max_w} logger units");
        let mut plain = Config::default_config();
        plain.simulator.road.approach_m = 20.0;
        let a = play(&plain);
        plain.simulator.hazards = crate::config::simulator::HazardsConfig::default();
        assert_eq!(a, play(&plain));
        let json = serde_json::to_value(&plain.simulator).unwrap();
        assert!(json.get("hazards").is_none());
    }
}
