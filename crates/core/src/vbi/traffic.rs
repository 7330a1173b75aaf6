//! Synthetic traffic: the vehicles the simulator plays, with their ground truth.
//!
//! Weighing, indicators and studies need a realistic, repeatable stream of heavy vehicles with
//! known static axle loads. [`TrafficGenerator`] is a streaming iterator of
//! [`VehicleTruth`] in arrival order (`arrival_ns` = the first axle at the bridge entry): a
//! non-homogeneous Poisson process per lane with a daily profile (time rescaling of unit-rate
//! exponential gaps through the piecewise-constant cumulative intensity), a minimum headway per
//! lane, a class mix, bimodal (empty/loaded) gross weights, axle-load shares, axle spacings and
//! truncated-normal speeds. Multiple presence follows from the arrivals. It holds O(lanes)
//! state, so a year of Šentvid traffic (≈ 400,000 vehicles) streams without being held.
//!
//! Also: a calibration run of known trucks ([`calibration_run`]) and seed-000's half-car
//! population ([`half_car_population`]). Every distribution and its source is tabulated in
//! `docs/road-and-traffic.md`. `temperature_c` and `stiffness_factor` are left at 0.0 and 1.0:
//! the simulator fills them at crossing time.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Exp1, StandardNormal};

use crate::config::simulator::TrafficConfig;
use crate::config::{SimulatorConfig, Site};
use crate::model::{G, NS_PER_S, VehicleKind, VehicleTruth};
use crate::signal::special::normal_cdf;
use crate::vbi::road::mix_seed;

/// Errors of the traffic generator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrafficError {
    #[error("traffic configuration is invalid: {}", .0.join("; "))]
    Invalid(Vec<String>),
    #[error("unknown vehicle class '{0}' (expected 11, 12, 22, 113, 123, 1113 or lab)")]
    UnknownClass(String),
    #[error("the site has no lanes")]
    NoLanes,
}

/// The vehicle model behind a class code of the traffic mix.
pub fn kind_for_class(class: &str) -> Result<VehicleKind, TrafficError> {
    match class.trim() {
        "11" => Ok(VehicleKind::Rigid2),
        "12" => Ok(VehicleKind::Rigid3),
        "22" => Ok(VehicleKind::Rigid4),
        "113" => Ok(VehicleKind::Artic5),
        "123" => Ok(VehicleKind::Artic6),
        "1113" => Ok(VehicleKind::Artic6Lift),
        "lab" => Ok(VehicleKind::LabModel),
        other => Err(TrafficError::UnknownClass(other.to_string())),
    }
}

/// A normal distribution truncated to `[min, max]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruncNormal {
    pub mean: f64,
    pub sd: f64,
    pub min: f64,
    pub max: f64,
}

impl TruncNormal {
    pub const fn new(mean: f64, sd: f64, min: f64, max: f64) -> Self {
        Self { mean, sd, min, max }
    }

    /// The mean of the truncated distribution (closed form: μ + σ·(φ(a) − φ(b))/(Φ(b) − Φ(a))
    /// with a, b the standardised bounds).
    pub fn mean_truncated(&self) -> f64 {
        if !(self.sd > 0.0) {
            return self.mean.clamp(self.min, self.max);
        }
        let a = (self.min - self.mean) / self.sd;
        let b = (self.max - self.mean) / self.sd;
        let pdf = |x: f64| (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let z = normal_cdf(b) - normal_cdf(a);
        self.mean + self.sd * (pdf(a) - pdf(b)) / z
    }

    /// One draw by rejection (falls back to clamping after 64 misses, which only a window far in
    /// a tail can cause).
    pub fn sample<R: RngExt + ?Sized>(&self, rng: &mut R) -> f64 {
        for _ in 0..64 {
            let z: f64 = StandardNormal.sample(rng);
            let v = self.mean + self.sd * z;
            if v >= self.min && v <= self.max {
                return v;
            }
        }
        self.mean.clamp(self.min, self.max)
    }
}

/// Weight and geometry model of one class (weights in tonnes for readability).
#[derive(Debug, Clone, PartialEq)]
pub struct ClassModel {
    pub kind: VehicleKind,
    /// GVW of the empty and loaded populations, t (means and standard deviations).
    pub empty_gvw_t: (f64, f64),
    pub loaded_gvw_t: (f64, f64),
    /// Probability that a vehicle is loaded.
    pub loaded_share: f64,
    /// Truncation of GVW, t: [lower plausibility bound, 1.1 × the EU legal limit].
    pub gvw_range_t: [f64; 2],
    /// Steer-axle load at the empty and the loaded mean GVW (linear in between), and its
    /// scatter, t.
    pub steer_t: (f64, f64, f64),
    /// Shares of the remaining load (GVW − steer) over the other axles, empty and loaded
    /// (interpolated by the load fraction φ).
    pub rest_shares_empty: Vec<f64>,
    pub rest_shares_loaded: Vec<f64>,
    /// Coefficient of variation applied to each share before renormalising.
    pub share_cov: f64,
    /// Axle spacings, m, front to rear.
    pub spacings_m: Vec<TruncNormal>,
}

impl ClassModel {
    /// The built-in model of `kind` (typical European WIM populations; our choices are
    /// documented in `docs/road-and-traffic.md`).
    pub fn default_for(kind: VehicleKind) -> Self {
        match kind {
            VehicleKind::Artic5 => Self {
                kind,
                empty_gvw_t: (15.8, 1.2),
                loaded_gvw_t: (38.5, 3.0),
                loaded_share: 0.6,
                gvw_range_t: [11.0, 44.0],
                steer_t: (6.2, 7.2, 0.35),
                rest_shares_empty: vec![0.54, 0.46 / 3.0, 0.46 / 3.0, 0.46 / 3.0],
                rest_shares_loaded: vec![0.35, 0.65 / 3.0, 0.65 / 3.0, 0.65 / 3.0],
                share_cov: 0.04,
                spacings_m: vec![
                    TruncNormal::new(3.6, 0.15, 3.1, 4.2),
                    TruncNormal::new(6.2, 0.5, 4.8, 7.8),
                    TruncNormal::new(1.31, 0.03, 1.2, 1.42),
                    TruncNormal::new(1.31, 0.03, 1.2, 1.42),
                ],
            },
            // Six-axle artics in the GVW-share model (used when a mix lists them without
            // `hazards.loading_states`): tare ≈ 16.5 t, loaded ≈ 40 t, 44 t limit × 1.1 (ours).
            VehicleKind::Artic6 => Self {
                kind,
                empty_gvw_t: (16.5, 1.3),
                loaded_gvw_t: (40.5, 3.0),
                loaded_share: 0.6,
                gvw_range_t: [12.0, 48.4],
                steer_t: (6.5, 7.2, 0.35),
                rest_shares_empty: vec![0.33, 0.33, 0.34 / 3.0, 0.34 / 3.0, 0.34 / 3.0],
                rest_shares_loaded: vec![0.231, 0.231, 0.538 / 3.0, 0.538 / 3.0, 0.538 / 3.0],
                share_cov: 0.04,
                spacings_m: artic6_spacings(),
            },
            VehicleKind::Artic6Lift => Self {
                kind,
                empty_gvw_t: (16.0, 1.2),
                loaded_gvw_t: (40.0, 3.0),
                loaded_share: 0.6,
                gvw_range_t: [12.0, 48.4],
                steer_t: (6.2, 7.0, 0.35),
                rest_shares_empty: vec![0.56, 0.10, 0.34 / 3.0, 0.34 / 3.0, 0.34 / 3.0],
                // Load shares, not π: 0.318 is the drive axle's share of the rest.
                #[allow(clippy::approx_constant)]
                rest_shares_loaded: vec![0.318, 0.136, 0.546 / 3.0, 0.546 / 3.0, 0.546 / 3.0],
                share_cov: 0.04,
                spacings_m: artic6_lift_spacings(),
            },
            VehicleKind::Rigid4 => Self {
                kind,
                empty_gvw_t: (14.0, 1.5),
                loaded_gvw_t: (29.0, 3.0),
                loaded_share: 0.65,
                gvw_range_t: [9.0, 35.2],
                steer_t: (5.0, 7.5, 0.45),
                rest_shares_empty: vec![0.38, 0.31, 0.31],
                rest_shares_loaded: vec![0.27, 0.365, 0.365],
                share_cov: 0.05,
                spacings_m: vec![
                    TruncNormal::new(1.95, 0.1, 1.7, 2.2),
                    TruncNormal::new(3.3, 0.4, 2.5, 4.2),
                    TruncNormal::new(1.35, 0.04, 1.25, 1.45),
                ],
            },
            VehicleKind::Rigid3 => Self {
                kind,
                empty_gvw_t: (11.0, 1.3),
                loaded_gvw_t: (22.5, 2.8),
                loaded_share: 0.6,
                gvw_range_t: [7.0, 28.6],
                steer_t: (5.3, 7.0, 0.45),
                rest_shares_empty: vec![0.5, 0.5],
                rest_shares_loaded: vec![0.5, 0.5],
                share_cov: 0.04,
                spacings_m: vec![
                    TruncNormal::new(4.3, 0.5, 3.2, 5.6),
                    TruncNormal::new(1.35, 0.04, 1.25, 1.45),
                ],
            },
            // seed-004 Table 2: 21.35 kg on a 0.4 m wheelbase, every vehicle the same; the axle
            // loads split as the springs do (k₂/(k₁+k₂) of the weight on the front axle when
            // the CG sits where bounce and pitch decouple, `vehicle::seed004_lab_vehicle`).
            VehicleKind::LabModel => {
                let gvw_t = crate::vbi::vehicle::SEED004_MASS_KG / 1e3;
                let (k1, k2) = crate::vbi::vehicle::SEED004_V1_SPRINGS_N_PER_M;
                let steer_t = gvw_t * k1 / (k1 + k2);
                let d = crate::vbi::vehicle::SEED004_WHEELBASE_M;
                Self {
                    kind,
                    empty_gvw_t: (gvw_t, 0.0),
                    loaded_gvw_t: (gvw_t, 0.0),
                    loaded_share: 1.0,
                    gvw_range_t: [gvw_t, gvw_t],
                    steer_t: (steer_t, steer_t, 0.0),
                    rest_shares_empty: vec![1.0],
                    rest_shares_loaded: vec![1.0],
                    share_cov: 0.0,
                    spacings_m: vec![TruncNormal::new(d, 0.0, d, d)],
                }
            }
            VehicleKind::Rigid2
            | VehicleKind::HalfCar
            | VehicleKind::TwoQuarterCars
            | VehicleKind::QuarterCar => Self {
                kind: VehicleKind::Rigid2,
                empty_gvw_t: (7.0, 1.0),
                loaded_gvw_t: (13.5, 2.2),
                loaded_share: 0.55,
                gvw_range_t: [3.5, 19.8],
                steer_t: (3.4, 5.6, 0.4),
                rest_shares_empty: vec![1.0],
                rest_shares_loaded: vec![1.0],
                share_cov: 0.0,
                spacings_m: vec![TruncNormal::new(4.5, 0.6, 3.0, 6.2)],
            },
        }
    }

    /// Draw static axle loads (N) and spacings (m). `loaded` forces the mixture component.
    pub fn sample<R: RngExt + ?Sized>(
        &self,
        rng: &mut R,
        loaded: Option<bool>,
    ) -> (Vec<f64>, Vec<f64>) {
        let is_loaded = loaded.unwrap_or_else(|| rng.random::<f64>() < self.loaded_share);
        let (m, s) = if is_loaded {
            self.loaded_gvw_t
        } else {
            self.empty_gvw_t
        };
        let gvw = TruncNormal::new(m, s, self.gvw_range_t[0], self.gvw_range_t[1]).sample(rng);
        // The load fraction φ; a class whose empty and loaded means coincide (the lab vehicle)
        // is always "loaded".
        let span_t = self.loaded_gvw_t.0 - self.empty_gvw_t.0;
        let phi = if span_t > 0.0 {
            ((gvw - self.empty_gvw_t.0) / span_t).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let (se, sl, ss) = self.steer_t;
        let steer = TruncNormal::new(se + phi * (sl - se), ss, 0.15 * gvw, 0.6 * gvw).sample(rng);
        let rest = gvw - steer;
        let mut shares: Vec<f64> = self
            .rest_shares_empty
            .iter()
            .zip(&self.rest_shares_loaded)
            .map(|(e, l)| {
                let z: f64 = StandardNormal.sample(rng);
                ((e + phi * (l - e)) * (1.0 + self.share_cov * z)).max(0.01)
            })
            .collect();
        let total: f64 = shares.iter().sum();
        shares.iter_mut().for_each(|v| *v /= total);
        let mut loads = Vec::with_capacity(shares.len() + 1);
        loads.push(steer * 1000.0 * G);
        loads.extend(shares.iter().map(|f| f * rest * 1000.0 * G));
        let spacings = self.spacings_m.iter().map(|d| d.sample(rng)).collect();
        (loads, spacings)
    }
}

/// Spacings of the "3+3" six-axle artic `123`, m: steer to drive tandem, the tandem (1.35 m),
/// tandem to trailer tridem, the tridem (1.31 m) (ours: EU tractor units and tri-axle
/// semi-trailers).
fn artic6_spacings() -> Vec<TruncNormal> {
    vec![
        TruncNormal::new(3.5, 0.15, 3.0, 4.0),
        TruncNormal::new(1.35, 0.04, 1.25, 1.45),
        TruncNormal::new(5.9, 0.5, 4.6, 7.2),
        TruncNormal::new(1.31, 0.03, 1.2, 1.42),
        TruncNormal::new(1.31, 0.03, 1.2, 1.42),
    ]
}

/// Spacings of the "2+1+3" six-axle artic `1113`, m: the trailer's forward single axle stands
/// 2.05 ± 0.2 m (1.7–2.4 m) ahead of the tridem, straddling the 2.0 m group boundary, so about
/// 40 % of these trucks have it inside the boundary (ours: the issue's "spacings near the group
/// boundary").
fn artic6_lift_spacings() -> Vec<TruncNormal> {
    vec![
        TruncNormal::new(3.6, 0.15, 3.1, 4.1),
        TruncNormal::new(4.6, 0.4, 3.6, 5.6),
        TruncNormal::new(2.05, 0.2, 1.7, 2.4),
        TruncNormal::new(1.31, 0.03, 1.2, 1.42),
        TruncNormal::new(1.31, 0.03, 1.2, 1.42),
    ]
}

/// One axle group of a loading state: `axles` axles that share one load (a tandem or tridem's
/// load-equalising suspension), each axle's load in tonnes drawn as `per_axle_t`.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupLoad {
    pub axles: usize,
    pub per_axle_t: TruncNormal,
}

/// One loading state of a class (empty, part-loaded, loaded) and its share of the class.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadingState {
    pub name: &'static str,
    pub share: f64,
    /// Axle groups front to rear.
    pub groups: Vec<GroupLoad>,
}

/// Axle loads as a mixture of loading states, drawn group by group (`hazards.loading_states`).
///
/// A vehicle draws its state with the states' shares; each group draws one mean axle load m
/// from its truncated normal; the axles of a group get m·(1 + cov·z_i), rescaled so the group
/// carries n·m (equalised suspensions share a group's load to a few per cent). Unlike the
/// GVW-share model, a light trailer can stand behind a heavy drive axle: the part-loaded state
/// of a semi-trailer puts 2–4 t on each tridem axle behind an 8–11 t drive axle, the case
/// issue 14 reports from a real site. Values and their sources: docs/road-and-traffic.md §5.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadingStateModel {
    pub kind: VehicleKind,
    pub states: Vec<LoadingState>,
    /// Scatter of the axles of one group around the group's mean axle load.
    pub within_group_cov: f64,
    pub spacings_m: Vec<TruncNormal>,
}

impl LoadingStateModel {
    /// The built-in mixture of an articulated kind (`None` for the others: they keep the
    /// GVW-share model).
    pub fn default_for(kind: VehicleKind) -> Option<Self> {
        let tn = TruncNormal::new;
        let single = |per_axle_t| GroupLoad {
            axles: 1,
            per_axle_t,
        };
        let group = |axles, per_axle_t| GroupLoad { axles, per_axle_t };
        let state = |name, share, groups| LoadingState {
            name,
            share,
            groups,
        };
        let (states, spacings_m) = match kind {
            VehicleKind::Artic5 => (
                vec![
                    state(
                        "empty",
                        0.25,
                        vec![
                            single(tn(6.2, 0.3, 5.3, 7.2)),
                            single(tn(6.0, 0.7, 4.5, 8.0)),
                            group(3, tn(2.2, 0.3, 1.6, 3.0)),
                        ],
                    ),
                    state(
                        "part-loaded",
                        0.20,
                        vec![
                            single(tn(6.6, 0.3, 5.8, 7.5)),
                            single(tn(9.5, 0.7, 8.0, 11.0)),
                            group(3, tn(3.0, 0.45, 2.0, 4.0)),
                        ],
                    ),
                    state(
                        "loaded",
                        0.55,
                        vec![
                            single(tn(6.9, 0.3, 6.0, 7.8)),
                            single(tn(10.2, 0.6, 8.5, 11.5)),
                            group(3, tn(7.6, 0.6, 6.5, 9.0)),
                        ],
                    ),
                ],
                ClassModel::default_for(kind).spacings_m,
            ),
            VehicleKind::Artic6 => (
                vec![
                    state(
                        "empty",
                        0.30,
                        vec![
                            single(tn(6.5, 0.3, 5.6, 7.4)),
                            group(2, tn(3.8, 0.5, 2.8, 5.0)),
                            group(3, tn(2.1, 0.3, 1.5, 3.0)),
                        ],
                    ),
                    state(
                        "part-loaded",
                        0.15,
                        vec![
                            single(tn(6.9, 0.3, 6.0, 7.8)),
                            group(2, tn(7.0, 0.6, 5.5, 8.5)),
                            group(3, tn(3.0, 0.45, 2.0, 4.0)),
                        ],
                    ),
                    state(
                        "loaded",
                        0.55,
                        vec![
                            single(tn(7.2, 0.3, 6.3, 8.1)),
                            group(2, tn(8.0, 0.5, 7.0, 9.5)),
                            group(3, tn(6.9, 0.5, 6.0, 8.5)),
                        ],
                    ),
                ],
                artic6_spacings(),
            ),
            VehicleKind::Artic6Lift => (
                vec![
                    state(
                        "empty",
                        0.30,
                        vec![
                            single(tn(6.3, 0.3, 5.4, 7.2)),
                            single(tn(6.0, 0.7, 4.5, 8.0)),
                            single(tn(2.0, 0.3, 1.4, 2.8)),
                            group(3, tn(2.0, 0.3, 1.4, 2.8)),
                        ],
                    ),
                    state(
                        "part-loaded",
                        0.20,
                        vec![
                            single(tn(6.7, 0.3, 5.8, 7.6)),
                            single(tn(9.8, 0.7, 8.0, 11.0)),
                            single(tn(3.0, 0.5, 2.0, 4.0)),
                            group(3, tn(3.0, 0.45, 2.0, 4.0)),
                        ],
                    ),
                    state(
                        "loaded",
                        0.50,
                        vec![
                            single(tn(7.0, 0.3, 6.1, 7.9)),
                            single(tn(10.5, 0.6, 8.5, 11.5)),
                            single(tn(5.0, 0.6, 3.5, 6.5)),
                            group(3, tn(6.5, 0.5, 5.5, 8.0)),
                        ],
                    ),
                ],
                artic6_lift_spacings(),
            ),
            _ => return None,
        };
        Some(Self {
            kind,
            states,
            within_group_cov: 0.03,
            spacings_m,
        })
    }

    /// Draw static axle loads (N) and spacings (m); `state` forces a state by index.
    pub fn sample<R: RngExt + ?Sized>(
        &self,
        rng: &mut R,
        state: Option<usize>,
    ) -> (Vec<f64>, Vec<f64>) {
        let k = state.unwrap_or_else(|| {
            let total: f64 = self.states.iter().map(|s| s.share).sum();
            let u: f64 = rng.random::<f64>() * total;
            let mut acc = 0.0;
            self.states
                .iter()
                .position(|s| {
                    acc += s.share;
                    u < acc
                })
                .unwrap_or(self.states.len() - 1)
        });
        let mut loads = Vec::new();
        for g in &self.states[k].groups {
            let m = g.per_axle_t.sample(rng);
            let raw: Vec<f64> = (0..g.axles)
                .map(|_| {
                    let z: f64 = StandardNormal.sample(rng);
                    (1.0 + self.within_group_cov * z).max(0.5)
                })
                .collect();
            let mean = raw.iter().sum::<f64>() / g.axles as f64;
            loads.extend(raw.iter().map(|r| m * r / mean * 1000.0 * G));
        }
        let spacings = self.spacings_m.iter().map(|d| d.sample(rng)).collect();
        (loads, spacings)
    }

    /// The mean gross weight of the mixture, t, from the states' truncated normals (closed
    /// form of each truncated mean).
    pub fn mean_gvw_t(&self) -> f64 {
        let total: f64 = self.states.iter().map(|s| s.share).sum();
        self.states
            .iter()
            .map(|s| {
                s.share / total
                    * s.groups
                        .iter()
                        .map(|g| g.axles as f64 * g.per_axle_t.mean_truncated())
                        .sum::<f64>()
            })
            .sum()
    }
}

/// How a class draws its axle loads.
#[derive(Debug, Clone, PartialEq)]
pub enum AxleLoadModel {
    /// GVW mixture and load shares (the default).
    Shares(ClassModel),
    /// Loading states, group by group (`hazards.loading_states`).
    States(LoadingStateModel),
}

impl AxleLoadModel {
    /// The model of `kind`: loading states when asked for and defined for the kind.
    pub fn for_kind(kind: VehicleKind, loading_states: bool) -> Self {
        match loading_states
            .then(|| LoadingStateModel::default_for(kind))
            .flatten()
        {
            Some(m) => AxleLoadModel::States(m),
            None => AxleLoadModel::Shares(ClassModel::default_for(kind)),
        }
    }

    pub fn kind(&self) -> VehicleKind {
        match self {
            AxleLoadModel::Shares(m) => m.kind,
            AxleLoadModel::States(m) => m.kind,
        }
    }

    pub fn sample<R: RngExt + ?Sized>(&self, rng: &mut R) -> (Vec<f64>, Vec<f64>) {
        match self {
            AxleLoadModel::Shares(m) => m.sample(rng, None),
            AxleLoadModel::States(m) => m.sample(rng, None),
        }
    }
}

/// Piecewise-constant daily intensity λ(t) (vehicles/s by hour of day) and its inverse
/// cumulative, for time rescaling.
#[derive(Debug, Clone)]
struct DailyIntensity {
    /// Vehicles per second in each hour of the day.
    rate_per_s: [f64; 24],
}

impl DailyIntensity {
    fn new(vehicles_per_day: f64, profile: &[f64], share: f64) -> Self {
        let mean = profile.iter().sum::<f64>() / 24.0;
        let mut rate_per_s = [0.0; 24];
        for (r, p) in rate_per_s.iter_mut().zip(profile) {
            *r = vehicles_per_day * share / 86400.0 * p / mean;
        }
        Self { rate_per_s }
    }

    /// The time t' ≥ `t_s` with ∫_t^t' λ = `e` (t in seconds since the Unix epoch).
    fn advance(&self, mut t_s: f64, mut e: f64) -> f64 {
        // λ > 0 somewhere (validated), so at most ~24·(e / daily integral + 1) iterations.
        loop {
            let sod = t_s.rem_euclid(86400.0);
            let hour = ((sod / 3600.0) as usize).min(23);
            let hour_end = t_s - sod + (hour as f64 + 1.0) * 3600.0;
            let r = self.rate_per_s[hour];
            let avail = r * (hour_end - t_s);
            if r > 0.0 && e <= avail {
                return t_s + e / r;
            }
            e -= avail;
            t_s = hour_end;
        }
    }
}

/// One arrival stream: a lane, or (single-presence mode) the whole bridge.
#[derive(Debug, Clone)]
struct Stream {
    rng: Xoshiro256PlusPlus,
    intensity: DailyIntensity,
    /// Lane ids and cumulative shares to draw the lane from (one entry for a lane stream).
    lanes: Vec<(u8, f64)>,
    /// Last arrival, s since the epoch, and the time the bridge is clear of that vehicle.
    last_s: f64,
    clear_s: f64,
    pending: Option<VehicleTruth>,
}

/// Settings resolved from the site for the generator.
#[derive(Debug, Clone)]
struct Resolved {
    classes: Vec<(AxleLoadModel, f64)>,
    speed: TruncNormal,
    min_headway_s: f64,
    single_presence: bool,
    single_presence_gap_s: f64,
    bridge_length_m: f64,
}

impl Resolved {
    fn draw_vehicle(&self, rng: &mut Xoshiro256PlusPlus, lane: u8, arrival_s: f64) -> VehicleTruth {
        let u: f64 = rng.random();
        let model = &self
            .classes
            .iter()
            .find(|(_, c)| u < *c)
            .unwrap_or_else(|| self.classes.last().expect("at least one class"))
            .0;
        let (axle_loads_n, spacings_m) = model.sample(rng);
        truth(
            model.kind(),
            lane,
            self.speed.sample(rng),
            axle_loads_n,
            spacings_m,
            secs_to_ns(arrival_s),
        )
    }
}

fn secs_to_ns(t_s: f64) -> i64 {
    let whole = t_s.floor();
    whole as i64 * NS_PER_S + ((t_s - whole) * NS_PER_S as f64).round() as i64
}

fn truth(
    kind: VehicleKind,
    lane: u8,
    speed_mps: f64,
    axle_loads_n: Vec<f64>,
    spacings_m: Vec<f64>,
    arrival_ns: i64,
) -> VehicleTruth {
    VehicleTruth {
        id: 0,
        arrival_ns,
        lane,
        speed_mps,
        kind,
        class: kind.class_code().to_string(),
        gvw_n: axle_loads_n.iter().sum(),
        axle_loads_n,
        spacings_m,
        temperature_c: 0.0,
        stiffness_factor: 1.0,
    }
}

/// Streaming generator of traffic in arrival order; deterministic for a seed.
///
/// Arrivals start at the simulation start (`environment.start_unix_s`) plus the lead time
/// `approach_m / speed_min`, so every vehicle can be placed on the approach at or after the
/// start. Each lane is an independent non-homogeneous Poisson process of rate
/// share·λ(hour); a candidate closer than `min_headway_s` behind the previous vehicle of its
/// lane is delayed to that headway. With `single_presence`, one stream serves all lanes and a
/// vehicle arrives no earlier than `single_presence_gap_s` after the previous one has left
/// the bridge.
#[derive(Debug, Clone)]
pub struct TrafficGenerator {
    cfg: Resolved,
    streams: Vec<Stream>,
    next_id: u64,
    start_ns: i64,
}

impl TrafficGenerator {
    /// A generator for `site` with the simulator's traffic section, seeded with `seed`.
    pub fn new(site: &Site, sim: &SimulatorConfig, seed: u64) -> Result<Self, TrafficError> {
        let t: &TrafficConfig = &sim.traffic;
        if site.lanes.is_empty() {
            return Err(TrafficError::NoLanes);
        }
        let mut problems = Vec::new();
        t.validate(site.lanes.len(), &mut problems);
        if !problems.is_empty() {
            return Err(TrafficError::Invalid(problems));
        }
        let mut classes = Vec::new();
        let only = t.only_class.as_deref().map(kind_for_class).transpose()?;
        let states = sim.hazards.loading_states;
        for c in &t.class_mix {
            let kind = kind_for_class(&c.class)?;
            if only.is_none_or(|k| k == kind) {
                classes.push((AxleLoadModel::for_kind(kind, states), c.share));
            }
        }
        if classes.is_empty()
            && let Some(k) = only
        {
            classes.push((AxleLoadModel::for_kind(k, states), 1.0));
        }
        let total: f64 = classes.iter().map(|c| c.1).sum();
        let mut acc = 0.0;
        for c in &mut classes {
            acc += c.1 / total;
            c.1 = acc;
        }
        let cfg = Resolved {
            classes,
            speed: TruncNormal::new(
                t.speed_mean_mps,
                t.speed_std_mps,
                t.speed_range_mps[0],
                t.speed_range_mps[1],
            ),
            min_headway_s: t.min_headway_s,
            single_presence: t.single_presence,
            single_presence_gap_s: t.single_presence_gap_s,
            bridge_length_m: site.bridge.length_m(),
        };
        let lead_s = sim.road.approach_m / t.speed_range_mps[0];
        let start_s = sim.environment.start_unix_s as f64 + lead_s;
        let shares = if t.lane_shares.is_empty() {
            crate::config::simulator::default_lane_shares(site.lanes.len())
        } else {
            t.lane_shares.clone()
        };
        let share_total: f64 = shares.iter().sum();
        let make = |salt: u64, lanes: Vec<(u8, f64)>, share: f64| Stream {
            rng: Xoshiro256PlusPlus::seed_from_u64(mix_seed(seed, salt)),
            intensity: DailyIntensity::new(t.vehicles_per_day, &t.hourly_profile, share),
            lanes,
            last_s: start_s,
            clear_s: f64::NEG_INFINITY,
            pending: None,
        };
        let streams = if t.single_presence {
            let mut acc = 0.0;
            let lanes = site
                .lanes
                .iter()
                .zip(&shares)
                .map(|(l, s)| {
                    acc += s / share_total;
                    (l.id, acc)
                })
                .collect();
            vec![make(0x5151, lanes, 1.0)]
        } else {
            site.lanes
                .iter()
                .zip(&shares)
                .map(|(l, s)| make(u64::from(l.id), vec![(l.id, 1.0)], s / share_total))
                .collect()
        };
        let mut g = Self {
            cfg,
            streams,
            next_id: 0,
            start_ns: secs_to_ns(start_s),
        };
        for i in 0..g.streams.len() {
            g.refill(i);
        }
        Ok(g)
    }

    /// Time of the earliest possible arrival, ns since the epoch.
    pub fn start_ns(&self) -> i64 {
        self.start_ns
    }

    fn refill(&mut self, i: usize) {
        let cfg = &self.cfg;
        let s = &mut self.streams[i];
        if s.lanes.iter().all(|(_, c)| *c <= 0.0)
            || s.intensity.rate_per_s.iter().all(|r| *r <= 0.0)
        {
            s.pending = None; // a lane with zero share never gets traffic
            return;
        }
        let e: f64 = Exp1.sample(&mut s.rng);
        let candidate = s.intensity.advance(s.last_s, e);
        let mut arrival = candidate.max(s.last_s + cfg.min_headway_s);
        if cfg.single_presence {
            arrival = arrival.max(s.clear_s + cfg.single_presence_gap_s);
        }
        let u: f64 = s.rng.random();
        let lane = s
            .lanes
            .iter()
            .find(|(_, c)| u < *c)
            .unwrap_or(&s.lanes[s.lanes.len() - 1])
            .0;
        let v = cfg.draw_vehicle(&mut s.rng, lane, arrival);
        s.last_s = arrival;
        s.clear_s = arrival + (cfg.bridge_length_m + v.wheelbase_m()) / v.speed_mps;
        s.pending = Some(v);
    }
}

impl Iterator for TrafficGenerator {
    type Item = VehicleTruth;

    fn next(&mut self) -> Option<VehicleTruth> {
        let i = self
            .streams
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.pending.as_ref().map(|v| (i, v.arrival_ns, v.lane)))
            .min_by_key(|&(_, t, lane)| (t, lane))?
            .0;
        let mut v = self.streams[i].pending.take()?;
        self.refill(i);
        v.id = self.next_id;
        self.next_id += 1;
        Some(v)
    }
}

/// A calibration run: in every lane of the site in turn (first lane first), `n_trucks` loaded
/// 5-axle `113` trucks followed by one loaded 2-axle `11`, speeds spread evenly over the traffic's mean ± 2σ (within the
/// speed range), each arriving when the previous one has left the bridge and
/// `free_vibration_s` + 5 s have passed, so each crosses alone. Loads and spacings are drawn
/// from the class models (loaded component) and are known exactly through the truth.
pub fn calibration_run(
    site: &Site,
    sim: &SimulatorConfig,
    n_trucks: usize,
    seed: u64,
) -> Vec<VehicleTruth> {
    let t = &sim.traffic;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(mix_seed(seed, 0xCA1B));
    let lanes: Vec<u8> = if site.lanes.is_empty() {
        vec![1]
    } else {
        site.lanes.iter().map(|l| l.id).collect()
    };
    let n = n_trucks + 1;
    let lo = (t.speed_mean_mps - 2.0 * t.speed_std_mps).max(t.speed_range_mps[0]);
    let hi = (t.speed_mean_mps + 2.0 * t.speed_std_mps).min(t.speed_range_mps[1]);
    let lead_s = sim.road.approach_m / t.speed_range_mps[0].max(0.1);
    let mut arrival_s = sim.environment.start_unix_s as f64 + lead_s;
    let artic = ClassModel::default_for(VehicleKind::Artic5);
    let rigid = ClassModel::default_for(VehicleKind::Rigid2);
    let mut out = Vec::with_capacity(n * lanes.len());
    for (k, lane) in (0..n * lanes.len()).map(|i| (i % n, lanes[i / n])) {
        let frac = if n_trucks > 1 {
            (k % n_trucks.max(1)) as f64 / (n_trucks - 1) as f64
        } else {
            0.5
        };
        let (model, speed) = if k < n_trucks {
            (&artic, lo + frac * (hi - lo))
        } else {
            (&rigid, 0.5 * (lo + hi))
        };
        let (loads, spacings) = model.sample(&mut rng, Some(true));
        let mut v = truth(
            model.kind,
            lane,
            speed,
            loads,
            spacings,
            secs_to_ns(arrival_s),
        );
        v.id = out.len() as u64;
        arrival_s += (site.bridge.length_m() + v.wheelbase_m()) / speed
            + sim.integration.free_vibration_s
            + 5.0;
        out.push(v);
    }
    out
}

/// Coefficients of variation of [`half_car_population`] (seed-000 §3.4 leaves them open).
pub const HALF_CAR_COV: HalfCarCov = HalfCarCov {
    axle_load: 0.10,
    spacing: 0.05,
    speed: 0.05,
};

/// Coefficients of variation of a half-car population.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfCarCov {
    pub axle_load: f64,
    pub spacing: f64,
    pub speed: f64,
}

/// seed-000's half-car population (§3.3–3.4): front/rear axle loads 9 t / 11 t, spacing 4 m,
/// speed 80 km/h as means, each normal with the CoVs of [`HALF_CAR_COV`], truncated at ±3σ;
/// lane 1, arrivals 10 s apart from t = 0 (each a separate crossing).
pub fn half_car_population(n: usize, seed: u64) -> Vec<VehicleTruth> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(mix_seed(seed, 0x4A1F));
    let c = HALF_CAR_COV;
    let tn = |m: f64, cov: f64| {
        TruncNormal::new(m, m * cov, m * (1.0 - 3.0 * cov), m * (1.0 + 3.0 * cov))
    };
    let (front, rear, spacing, speed) = (
        tn(9.0, c.axle_load),
        tn(11.0, c.axle_load),
        tn(4.0, c.spacing),
        tn(80.0 / 3.6, c.speed),
    );
    (0..n)
        .map(|k| {
            let loads = vec![
                front.sample(&mut rng) * 1000.0 * G,
                rear.sample(&mut rng) * 1000.0 * G,
            ];
            let s = spacing.sample(&mut rng);
            let v = speed.sample(&mut rng);
            let mut t = truth(
                VehicleKind::HalfCar,
                1,
                v,
                loads,
                vec![s],
                k as i64 * 10 * NS_PER_S,
            );
            t.id = k as u64;
            t
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::config::simulator::ClassShare;

    fn config() -> Config {
        Config::default_config()
    }

    /// Standard normal CDF (Abramowitz & Stegun 7.1.26 erf, |error| < 1.5e-7).
    fn phi(x: f64) -> f64 {
        let z = x.abs() / std::f64::consts::SQRT_2;
        let t = 1.0 / (1.0 + 0.3275911 * z);
        let y = 1.0
            - (((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t
                + 0.254829592)
                * t
                * (-z * z).exp();
        if x >= 0.0 {
            0.5 * (1.0 + y)
        } else {
            0.5 * (1.0 - y)
        }
    }

    fn days(config: &Config, seed: u64, n_days: f64) -> Vec<VehicleTruth> {
        let g = TrafficGenerator::new(&config.site, &config.simulator, seed).unwrap();
        let end = g.start_ns() + (n_days * 86400.0) as i64 * NS_PER_S;
        g.take_while(|v| v.arrival_ns < end).collect()
    }

    #[test]
    fn hourly_rate_follows_the_profile() {
        // 60 days of default traffic. Expected count in hour h: N_days·vpd·p_h/Σp.
        // χ² over the 24 hours (23 dof) must stay below 49.7 (p = 0.001).
        let s = config();
        let t = &s.simulator.traffic;
        let n_days = 60.0;
        let v = days(&s, 5, n_days);
        let mut counts = [0.0f64; 24];
        for x in &v {
            let sod = (x.arrival_ns / NS_PER_S).rem_euclid(86400);
            counts[(sod / 3600) as usize] += 1.0;
        }
        let psum: f64 = t.hourly_profile.iter().sum();
        let chi2: f64 = counts
            .iter()
            .zip(&t.hourly_profile)
            .map(|(c, p)| {
                let e = n_days * t.vehicles_per_day * p / psum;
                (c - e).powi(2) / e
            })
            .sum();
        assert!(chi2 < 49.7, "chi2 {chi2} counts {counts:?}");
        // Total within 4 Poisson standard deviations of 60 × 1090.
        let e = n_days * t.vehicles_per_day;
        assert!(
            (v.len() as f64 - e).abs() < 4.0 * e.sqrt(),
            "{} vs {e}",
            v.len()
        );
    }

    #[test]
    fn class_and_lane_shares_and_headways() {
        let s = config();
        let t = &s.simulator.traffic;
        let v = days(&s, 9, 40.0);
        let n = v.len() as f64;
        for ClassShare { class, share } in &t.class_mix {
            let k = v.iter().filter(|x| &x.class == class).count() as f64;
            let sd = (share * (1.0 - share) / n).sqrt();
            assert!(
                (k / n - share).abs() < 4.0 * sd,
                "class {class}: {} vs {share}",
                k / n
            );
        }
        let k1 = v.iter().filter(|x| x.lane == 1).count() as f64;
        assert!(
            (k1 / n - 0.8).abs() < 4.0 * (0.16 / n).sqrt(),
            "lane 1 share {}",
            k1 / n
        );
        // Arrival order, headways per lane ≥ min_headway_s, ids sequential, truth consistent.
        let mut last = [i64::MIN; 3];
        for (i, x) in v.iter().enumerate() {
            assert_eq!(x.id, i as u64);
            if i > 0 {
                assert!(x.arrival_ns >= v[i - 1].arrival_ns);
            }
            let l = x.lane as usize;
            if last[l] != i64::MIN {
                // f64 seconds since the epoch carry ~0.24 µs resolution: allow 1 µs.
                assert!(x.arrival_ns - last[l] >= (t.min_headway_s * 1e9) as i64 - 1000);
            }
            last[l] = x.arrival_ns;
            assert_eq!(x.axle_loads_n.len(), x.kind.axle_count());
            assert_eq!(x.spacings_m.len() + 1, x.axle_loads_n.len());
            assert!((x.gvw_n - x.axle_loads_n.iter().sum::<f64>()).abs() < 1e-6);
            assert_eq!((x.temperature_c, x.stiffness_factor), (0.0, 1.0));
        }
        // Multiple presence follows: with ~1090 vehicles a day some pairs overlap on the 6 m deck.
        let overlaps = v
            .windows(2)
            .filter(|w| {
                let clear =
                    w[0].arrival_ns + ((6.0 + w[0].wheelbase_m()) / w[0].speed_mps * 1e9) as i64;
                w[1].arrival_ns < clear
            })
            .count();
        assert!(overlaps > 0);
    }

    #[test]
    fn artic_gvw_is_bimodal_and_steer_axle_is_stable() {
        let m = ClassModel::default_for(VehicleKind::Artic5);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let n = 20000;
        let mut hist = [0usize; 50];
        let (mut steer, mut gvw) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let (l, s) = m.sample(&mut rng, None);
            assert_eq!(s.len(), 4);
            // tridem spacings near 1.31 m
            assert!((s[2] - 1.31).abs() < 0.12 && (s[3] - 1.31).abs() < 0.12);
            let g_t = l.iter().sum::<f64>() / (1000.0 * G);
            hist[(g_t as usize).min(49)] += 1;
            steer.push(l[0] / (1000.0 * G));
            gvw.push(g_t);
        }
        // Two modes: the 15–17 t and 37–40 t bins each hold far more than the 26–28 t trough.
        let empty: usize = hist[15..17].iter().sum();
        let loaded: usize = hist[37..40].iter().sum();
        let trough: usize = hist[26..28].iter().sum();
        assert!(empty > 8 * trough && loaded > 4 * trough, "{hist:?}");
        // Mixture mean 0.4·15.8 + 0.6·38.5 = 29.42 t; truncating the loaded normal at 44 t lowers
        // it by 0.6·3·φ(1.83)/Φ(1.83) = 0.14 t (closed form) → 29.28 t; tolerance 0.35 t.
        let mean = gvw.iter().sum::<f64>() / n as f64;
        assert!((mean - 29.42).abs() < 0.35, "mean GVW {mean}");
        // seed-000 picked the steer axle because it varies little: CoV < 10 % vs GVW's > 30 %.
        let cov = |x: &[f64]| {
            let m = x.iter().sum::<f64>() / x.len() as f64;
            (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64).sqrt() / m
        };
        assert!(
            cov(&steer) < 0.10 && cov(&gvw) > 0.30,
            "{} {}",
            cov(&steer),
            cov(&gvw)
        );
    }

    #[test]
    fn speed_window_holds_seventy_percent() {
        // seed-000: 23.5–25.5 m/s holds 70 % of speeds. With N(24.5, 0.97):
        // 2Φ(1/0.97) − 1 = 0.6973 (closed form); empirical within ±0.01 (4σ at N = 40k).
        let s = config();
        let v = days(&s, 3, 40.0);
        let inside = v
            .iter()
            .filter(|x| (23.5..=25.5).contains(&x.speed_mps))
            .count() as f64
            / v.len() as f64;
        let t = &s.simulator.traffic;
        let want = phi((25.5 - t.speed_mean_mps) / t.speed_std_mps)
            - phi((23.5 - t.speed_mean_mps) / t.speed_std_mps);
        assert!((want - 0.6973).abs() < 0.002, "{want}");
        assert!((inside - want).abs() < 0.01, "{inside} vs {want}");
        assert!((inside - 0.70).abs() < 0.02);
    }

    #[test]
    fn deterministic_for_a_seed() {
        let s = config();
        let a: Vec<_> = TrafficGenerator::new(&s.site, &s.simulator, 11)
            .unwrap()
            .take(500)
            .collect();
        let b: Vec<_> = TrafficGenerator::new(&s.site, &s.simulator, 11)
            .unwrap()
            .take(500)
            .collect();
        let c: Vec<_> = TrafficGenerator::new(&s.site, &s.simulator, 12)
            .unwrap()
            .take(500)
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn single_presence_and_fixed_class() {
        let mut s = config();
        s.simulator.traffic.single_presence = true;
        s.simulator.traffic.only_class = Some("113".into());
        let v = days(&s, 4, 5.0);
        assert!(v.len() > 1000);
        for w in v.windows(2) {
            let clear =
                w[0].arrival_ns + ((6.0 + w[0].wheelbase_m()) / w[0].speed_mps * 1e9) as i64;
            assert!(w[1].arrival_ns >= clear + 2 * NS_PER_S - 1000, "overlap");
            assert_eq!(w[1].class, "113");
        }
        assert!(v.iter().any(|x| x.lane == 2));
    }

    #[test]
    fn calibration_and_half_car_populations() {
        let s = config();
        let all = calibration_run(&s.site, &s.simulator, 10, 1);
        // Eleven trucks per lane, lane 1 first, each crossing alone.
        assert_eq!(all.len(), 22);
        assert!(all[..11].iter().all(|v| v.lane == 1) && all[11..].iter().all(|v| v.lane == 2));
        assert!(all.iter().enumerate().all(|(i, v)| v.id == i as u64));
        for w in all.windows(2) {
            assert!(w[1].arrival_ns > w[0].arrival_ns);
        }
        let c = &all[..11];
        assert_eq!(c.iter().filter(|v| v.class == "113").count(), 10);
        assert_eq!(c[10].class, "11");
        assert_eq!(all[21].class, "11");
        let speeds: Vec<f64> = c[..10].iter().map(|v| v.speed_mps).collect();
        // mean ± 2σ = 24.5 ± 1.94 m/s
        assert!(
            (speeds[0] - 22.56).abs() < 1e-9 && (speeds[9] - 26.44).abs() < 1e-9,
            "{speeds:?}"
        );
        for w in c.windows(2) {
            let clear =
                w[0].arrival_ns + ((6.0 + w[0].wheelbase_m()) / w[0].speed_mps * 1e9) as i64;
            assert!(w[1].arrival_ns > clear + 5 * NS_PER_S);
        }
        assert!(c.iter().all(|v| v.gvw_n / (1000.0 * G) > 10.0));
        // Half-cars: sample means within 4 standard errors of 9 t, 11 t, 4 m, 22.22 m/s.
        let h = half_car_population(2000, 5);
        let n = h.len() as f64;
        let mean = |f: &dyn Fn(&VehicleTruth) -> f64| h.iter().map(f).sum::<f64>() / n;
        let se = |m: f64, cov: f64| 4.0 * m * cov / n.sqrt();
        assert!((mean(&|v| v.axle_loads_n[0] / (1000.0 * G)) - 9.0).abs() < se(9.0, 0.1));
        assert!((mean(&|v| v.axle_loads_n[1] / (1000.0 * G)) - 11.0).abs() < se(11.0, 0.1));
        assert!((mean(&|v| v.spacings_m[0]) - 4.0).abs() < se(4.0, 0.05));
        assert!((mean(&|v| v.speed_mps) - 22.222).abs() < se(22.222, 0.05));
        let sd = (h
            .iter()
            .map(|v| (v.axle_loads_n[1] / (1000.0 * G) - 11.0).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        assert!((sd / 1.1 - 1.0).abs() < 0.1, "rear sd {sd}");
        assert_eq!(h[0].kind, VehicleKind::HalfCar);
    }

    /// The loading-state mixture of the 5-axle artic (hazards.loading_states): the states
    /// separate exactly by construction (tridem mean ≥ 6.5 t only when loaded; drive ≥ 8 t only
    /// when part-loaded among the others), so their shares 0.25/0.20/0.55 are counted and
    /// compared within 4 binomial σ (20,000 draws, three seeds); the mean GVW is the closed form
    /// Σ share·Σ n·E[TN] (truncated-normal means) within 4 standard errors; a group's axles stay
    /// within a few per cent of each other (3 % CoV); and light trailer axles next to a heavy
    /// drive axle (lightest trailer axle 0.2–0.45 of the heaviest) occur in ≥ 35 % of trucks.
    #[test]
    fn artic_loading_states_mix_light_trailers() {
        let m = LoadingStateModel::default_for(VehicleKind::Artic5).unwrap();
        let t = |x: f64| x / (1000.0 * G);
        for seed in [1u64, 2, 3] {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            let n = 20000;
            let (mut empty, mut part, mut loaded, mut light) = (0usize, 0usize, 0usize, 0usize);
            let mut gvw = Vec::with_capacity(n);
            for _ in 0..n {
                let (l, s) = m.sample(&mut rng, None);
                assert_eq!((l.len(), s.len()), (5, 4));
                let tri: Vec<f64> = l[2..].iter().map(|x| t(*x)).collect();
                let tri_mean = tri.iter().sum::<f64>() / 3.0;
                for a in &tri {
                    assert!((a / tri_mean - 1.0).abs() < 0.15, "{tri:?}");
                }
                if tri_mean >= 6.5 {
                    loaded += 1;
                } else if t(l[1]) >= 8.0 {
                    part += 1;
                } else {
                    empty += 1;
                }
                let heaviest = l.iter().cloned().fold(0.0, f64::max);
                let lightest_trailer = l[2..].iter().cloned().fold(f64::INFINITY, f64::min);
                let r = lightest_trailer / heaviest;
                if (0.2..=0.45).contains(&r) {
                    light += 1;
                }
                gvw.push(t(l.iter().sum()));
            }
            let nf = n as f64;
            for (k, p) in [(empty, 0.25), (part, 0.20), (loaded, 0.55)] {
                let sd = (p * (1.0 - p) / nf).sqrt();
                assert!(
                    (k as f64 / nf - p).abs() < 4.0 * sd,
                    "seed {seed}: {k} vs {p}"
                );
            }
            let mean = gvw.iter().sum::<f64>() / nf;
            let sd = (gvw.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / nf).sqrt();
            let want = m.mean_gvw_t();
            assert!(
                (mean - want).abs() < 4.0 * sd / nf.sqrt(),
                "seed {seed}: {mean} vs {want}"
            );
            assert!(
                light as f64 / nf > 0.35,
                "seed {seed}: {light} light trailers"
            );
        }
        // The closed-form mean computed independently (Python, math.erf, the same truncated-
        // normal formula per axle group): empty 18.8641 t, part-loaded 25.1021 t, loaded
        // 39.9716 t; mixture 0.25·18.8641 + 0.2·25.1021 + 0.55·39.9716 = 31.7208 t.
        assert!(
            (m.mean_gvw_t() - 31.7208).abs() < 1e-3,
            "{}",
            m.mean_gvw_t()
        );
    }

    /// The truncated-normal mean against hand values: the symmetric window leaves the mean;
    /// TN(0, 1, [0, ∞)) has mean φ(0)/0.5 = 0.79788; Φ at a few points (tables: Φ(1) = 0.841345,
    /// Φ(−1.96) = 0.024998).
    #[test]
    fn truncated_normal_mean_and_cdf() {
        assert!((normal_cdf(1.0) - 0.841345).abs() < 1e-6);
        assert!((normal_cdf(-1.96) - 0.024998).abs() < 1e-6);
        assert!((TruncNormal::new(5.0, 1.0, 3.0, 7.0).mean_truncated() - 5.0).abs() < 1e-9);
        let m = TruncNormal::new(0.0, 1.0, 0.0, 1e9).mean_truncated();
        assert!((m - 0.797885).abs() < 1e-5, "{m}");
    }

    /// The six-axle trucks: right axle counts and class codes, tandem and tridem spacings, and
    /// the 2+1+3's forward trailer axle inside the 2.0 m group boundary with the closed-form
    /// probability P(TN(2.05, 0.2, [1.7, 2.4]) < 2.0) = (Φ(−0.25) − Φ(−1.75))/(Φ(1.75) − Φ(−1.75))
    /// = 0.3927, within 4 binomial σ on 20,000 draws, for both load models.
    #[test]
    fn six_axle_trucks_straddle_the_group_boundary() {
        let want = (normal_cdf(-0.25) - normal_cdf(-1.75)) / (normal_cdf(1.75) - normal_cdf(-1.75));
        // A probability from the normal table, not π/8.
        #[allow(clippy::approx_constant)]
        let table = 0.3927;
        assert!((want - table).abs() < 5e-4, "{want}");
        for states in [false, true] {
            let lift = AxleLoadModel::for_kind(VehicleKind::Artic6Lift, states);
            let tandem = AxleLoadModel::for_kind(VehicleKind::Artic6, states);
            assert_eq!(lift.kind().class_code(), "1113");
            assert_eq!(tandem.kind().class_code(), "123");
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
            let n = 20000;
            let mut inside = 0;
            for _ in 0..n {
                let (l, s) = lift.sample(&mut rng);
                assert_eq!((l.len(), s.len()), (6, 5));
                if s[2] < 2.0 {
                    inside += 1;
                }
                let (l, s) = tandem.sample(&mut rng);
                assert_eq!((l.len(), s.len()), (6, 5));
                assert!(
                    s[1] < 1.5 && s[3] < 1.5 && s[4] < 1.5 && s[2] > 4.0,
                    "{s:?}"
                );
                assert!(l.iter().all(|w| *w > 0.0));
            }
            let p = inside as f64 / n as f64;
            let sd = (want * (1.0 - want) / n as f64).sqrt();
            assert!((p - want).abs() < 4.0 * sd, "{p} vs {want}");
        }
    }

    /// A mix that lists the 6-axle classes plays them, and with the hazard off the artic keeps
    /// the GVW-share model (the default stream is the one the other tests pin).
    #[test]
    fn mix_with_six_axle_classes() {
        let mut s = config();
        s.simulator.traffic.class_mix.push(ClassShare {
            class: "123".into(),
            share: 0.1,
        });
        s.simulator.traffic.class_mix.push(ClassShare {
            class: "1113".into(),
            share: 0.1,
        });
        s.simulator.hazards.loading_states = true;
        let v = days(&s, 2, 2.0);
        assert!(
            v.iter()
                .any(|x| x.class == "123" && x.axle_loads_n.len() == 6)
        );
        assert!(
            v.iter()
                .any(|x| x.class == "1113" && x.axle_loads_n.len() == 6)
        );
        for x in &v {
            crate::vbi::vehicle::VehicleModel::from_truth(x).unwrap();
        }
        let plain = config();
        let a: Vec<_> = TrafficGenerator::new(&plain.site, &plain.simulator, 5)
            .unwrap()
            .take(300)
            .collect();
        let mut off = config();
        off.simulator.hazards = Default::default();
        let b: Vec<_> = TrafficGenerator::new(&off.site, &off.simulator, 5)
            .unwrap()
            .take(300)
            .collect();
        assert_eq!(a, b);
    }

    #[test]
    fn invalid_traffic_is_an_error() {
        let mut s = config();
        s.simulator.traffic.lane_shares = vec![1.0];
        assert!(matches!(
            TrafficGenerator::new(&s.site, &s.simulator, 0),
            Err(TrafficError::Invalid(_))
        ));
        let mut s = config();
        s.simulator.traffic.only_class = Some("7".into());
        assert!(matches!(
            TrafficGenerator::new(&s.site, &s.simulator, 0),
            Err(TrafficError::Invalid(_))
        ));
    }
}
