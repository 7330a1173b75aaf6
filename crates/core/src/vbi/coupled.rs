//! The coupled vehicle–bridge time integration: the core of the simulator.
//!
//! The bridge and every vehicle on the road are coupled at each tyre contact (seed-000 §1.3):
//! the contact force on the bridge is P_i = W_i + k_t,i·(w_i + r_i − g_iᵀy), with w_i the bridge
//! deflection under axle i, r_i the road elevation and g_iᵀy the vehicle's contact-point
//! displacement. The bridge is integrated in its modal coordinates (M = I, K = diag ω², C =
//! diag c_n, exact for Rayleigh damping with all modes kept), one modal state per lane (the
//! bridge is linear; every axle feels the SUM of the lane states, sensors weight them
//! transversely). Each step of Wilson-θ or Newmark average acceleration is one linear system in
//! all bridge modes and vehicle DOFs; the time-varying coupling is low rank (one modal row
//! b_i = Φᵀ N_i per axle on the bridge), so we eliminate the bridge (diagonal effective matrix)
//! and the vehicles (effective matrix factorised once per vehicle) and solve only a small dense
//! system in the deflections under the axles on the bridge. Cost per step
//! O(n_modes·k + k³) for k axles on the bridge. Derivation: `docs/physics-vbi.md`.

#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)] // index loops over parallel arrays; NaN-rejecting checks

use nalgebra::{DMatrix, DVector};

use crate::config::simulator::{IntegrationConfig, IntegrationScheme};
use crate::config::{Lane, TravelDirection};
use crate::vbi::VbiError;
use crate::vbi::beam::{Beam, SparseRow};
use crate::vbi::road::RoadProfile;
use crate::vbi::vehicle::VehicleModel;

/// One step of an implicit scheme written in a common form.
///
/// The equilibrium is imposed at t* = t + τ (τ = θΔt for Wilson-θ, Δt for Newmark):
/// K̂ u* = R(t*) + M(m0 u + m1 u̇ + m2 ü) + C(c0 u + c1 u̇ + c2 ü), K̂ = K + m0 M + c0 C, and the
/// new state follows from u* (Bathe, *Finite Element Procedures*, Tables 9.2 and 9.3; seed-000
/// §1.4 writes out Wilson-θ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRule {
    pub dt: f64,
    /// Time of the equilibrium point after t, s.
    pub tau: f64,
    pub m: [f64; 3],
    pub c: [f64; 3],
    scheme: RuleKind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum RuleKind {
    Wilson {
        a4: f64,
        a5: f64,
        a6: f64,
        a7: f64,
        a8: f64,
    },
    Newmark {
        a0: f64,
        a2: f64,
    },
}

impl StepRule {
    /// Rule for one step `dt` of the configured scheme.
    pub fn new(scheme: IntegrationScheme, theta: f64, dt: f64) -> Self {
        match scheme {
            IntegrationScheme::WilsonTheta => {
                let tau = theta * dt;
                let a0 = 6.0 / (tau * tau);
                let a1 = 3.0 / tau;
                let a2 = 2.0 * a1;
                let a3 = tau / 2.0;
                StepRule {
                    dt,
                    tau,
                    m: [a0, a2, 2.0],
                    c: [a1, 2.0, a3],
                    scheme: RuleKind::Wilson {
                        a4: a0 / theta,
                        a5: -a2 / theta,
                        a6: 1.0 - 3.0 / theta,
                        a7: dt / 2.0,
                        a8: dt * dt / 6.0,
                    },
                }
            }
            IntegrationScheme::NewmarkAverage => {
                let a0 = 4.0 / (dt * dt);
                let a2 = 4.0 / dt;
                StepRule {
                    dt,
                    tau: dt,
                    m: [a0, a2, 1.0],
                    c: [2.0 / dt, 1.0, 0.0],
                    scheme: RuleKind::Newmark { a0, a2 },
                }
            }
        }
    }

    /// New (u, u̇, ü) from the old state and the solved u*.
    #[inline(always)]
    pub fn update(&self, u: &mut f64, v: &mut f64, a: &mut f64, ustar: f64) {
        match self.scheme {
            RuleKind::Wilson { a4, a5, a6, a7, a8 } => {
                let an = a4 * (ustar - *u) + a5 * *v + a6 * *a;
                let vn = *v + a7 * (an + *a);
                *u += self.dt * *v + a8 * (an + 2.0 * *a);
                *v = vn;
                *a = an;
            }
            RuleKind::Newmark { a0, a2 } => {
                let an = a0 * (ustar - *u) - a2 * *v - *a;
                *v += 0.5 * self.dt * (*a + an);
                *u = ustar;
                *a = an;
            }
        }
    }

    /// m0 u + m1 v + m2 a and c0 u + c1 v + c2 a.
    #[inline(always)]
    fn history(&self, u: f64, v: f64, a: f64) -> (f64, f64) {
        (
            self.m[0] * u + self.m[1] * v + self.m[2] * a,
            self.c[0] * u + self.c[1] * v + self.c[2] * a,
        )
    }
}

/// The bridge in modal coordinates, at the reference global stiffness (factor 1).
#[derive(Debug, Clone)]
pub struct BridgeModes {
    pub beam: Beam,
    /// ω_n² at stiffness factor 1, rad²/s².
    pub omega2: Vec<f64>,
    /// c_n = α + β ω_n² at stiffness factor 1, 1/s.
    pub damping: Vec<f64>,
    /// Φ row-major: `phi[dof * n_modes + n]`.
    phi: Vec<f64>,
    n_modes: usize,
}

impl BridgeModes {
    /// All modes of `beam`, Rayleigh damping `damping_ratio` on `damping_modes`.
    pub fn new(
        beam: Beam,
        damping_ratio: f64,
        damping_modes: [usize; 2],
    ) -> Result<Self, VbiError> {
        let mb = beam.modal(1.0, damping_ratio, damping_modes)?;
        let n_modes = mb.omega_rad_s.len();
        let nd = beam.dof_count();
        let mut phi = vec![0.0; nd * n_modes];
        for d in 0..nd {
            for n in 0..n_modes {
                phi[d * n_modes + n] = mb.shapes[(d, n)];
            }
        }
        Ok(BridgeModes {
            omega2: mb.omega_rad_s.iter().map(|w| w * w).collect(),
            damping: mb.modal_damping.iter().copied().collect(),
            beam,
            phi,
            n_modes,
        })
    }

    pub fn n_modes(&self) -> usize {
        self.n_modes
    }

    /// out = Φᵀ·rowᵀ (a row over free DOFs mapped to modal coordinates); zero for an empty row.
    pub fn modal_row(&self, row: &SparseRow, out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        let n = self.n_modes;
        for (d, v) in row.iter() {
            let p = &self.phi[d * n..(d + 1) * n];
            for (o, f) in out.iter_mut().zip(p) {
                *o += v * f;
            }
        }
    }

    /// Modal row of the vertical displacement at `x_m` (bridge coordinates).
    pub fn displacement_modal_row(&self, x_m: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.n_modes];
        self.modal_row(&self.beam.displacement_row(x_m), &mut out);
        out
    }

    /// Modal row of the curvature w'' at `x_m`.
    pub fn curvature_modal_row(&self, x_m: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.n_modes];
        self.modal_row(&self.beam.curvature_row(x_m), &mut out);
        out
    }
}

/// Modal state of the bridge response driven by one lane's axles.
#[derive(Debug, Clone)]
pub struct LaneState {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub qdd: Vec<f64>,
    /// False while the lane's response is exactly zero (nothing integrated).
    pub active: bool,
    /// Time of the last step with an axle of this lane on the bridge, s.
    pub last_loaded_s: f64,
    /// Largest modal energy since the lane became active.
    pub peak_energy: f64,
}

/// Settings of the coupled integration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoupledParameters {
    pub scheme: IntegrationScheme,
    pub theta: f64,
    /// Output sample interval, s.
    pub dt_out_s: f64,
    /// Internal steps per output sample while something is on (or vibrating) the bridge.
    pub substeps: u32,
    /// Internal steps per output sample while the bridge is idle (vehicles on the approach).
    pub idle_substeps: u32,
    /// Minimum free vibration integrated after a lane's last axle leaves, s.
    pub free_vibration_s: f64,
    /// A lane at rest for longer than `free_vibration_s` is switched off when its modal energy
    /// is below this fraction of its peak energy.
    pub rest_energy_ratio: f64,
    /// Modes above this frequency (at stiffness factor 1) respond quasi-statically: q_n follows
    /// the load with ω_n² q_n = f_n (static correction), no inertia or damping. Their dynamics
    /// lie above what the logger can sample and above what the FE model resolves.
    pub dynamic_cutoff_hz: f64,
}

impl CoupledParameters {
    /// From the site's integration settings and sampling rate.
    pub fn from_config(cfg: &IntegrationConfig, sample_rate_hz: u32) -> Self {
        CoupledParameters {
            scheme: cfg.scheme,
            theta: cfg.wilson_theta,
            dt_out_s: 1.0 / f64::from(sample_rate_hz),
            substeps: cfg.substeps.max(1),
            idle_substeps: 1,
            free_vibration_s: cfg.free_vibration_s,
            rest_energy_ratio: 1e-8,
            dynamic_cutoff_hz: 0.5 * f64::from(sample_rate_hz),
        }
    }
}

/// Effective vehicle matrices for one step size.
#[derive(Debug, Clone)]
struct VehicleRule {
    /// K̂⁻¹ = (K_ground + m0 M + c0 C)⁻¹.
    khat_inv: DMatrix<f64>,
    /// Column i: K̂⁻¹ g_i.
    kinv_g: DMatrix<f64>,
    /// H_ij = g_iᵀ K̂⁻¹ g_j.
    h: DMatrix<f64>,
}

impl VehicleRule {
    fn new(model: &VehicleModel, rule: StepRule) -> Result<Self, VbiError> {
        let khat = model.stiffness_on_rigid_ground()
            + &model.mass * rule.m[0]
            + &model.damping * rule.c[0];
        let khat_inv = khat
            .try_inverse()
            .ok_or_else(|| VbiError::Vehicle("singular effective vehicle matrix".into()))?;
        let na = model.axles.len();
        let g = DMatrix::from_columns(
            &model
                .axles
                .iter()
                .map(|a| a.contact.clone())
                .collect::<Vec<_>>(),
        );
        let kinv_g = &khat_inv * &g;
        let h = g.transpose() * &kinv_g;
        debug_assert_eq!(h.nrows(), na);
        Ok(VehicleRule {
            khat_inv,
            kinv_g,
            h,
        })
    }
}

/// A vehicle on the road (approach, bridge, or just past it).
#[derive(Debug, Clone)]
pub struct RoadVehicle {
    pub id: u64,
    pub model: VehicleModel,
    /// Index of its lane in the site's lane order.
    pub lane: usize,
    pub speed_mps: f64,
    /// Front-axle position (lane coordinates, bridge entry at 0) at system time 0, m.
    pub x_front_at_t0_m: f64,
    pub y: DVector<f64>,
    pub yd: DVector<f64>,
    pub ydd: DVector<f64>,
    fine: VehicleRule,
    coarse: VehicleRule,
    /// Scratch: free response y_free and the history vectors.
    y_free: DVector<f64>,
    hm: DVector<f64>,
    hc: DVector<f64>,
    rv: DVector<f64>,
}

impl RoadVehicle {
    /// Front-axle position at time t, m (lane coordinates).
    pub fn x_front_m(&self, t_s: f64) -> f64 {
        self.x_front_at_t0_m + self.speed_mps * t_s
    }
}

/// One axle contact at an instant, for sensors and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSnapshot {
    pub vehicle_id: u64,
    pub lane: usize,
    /// Position along the bridge axis (bridge coordinates), m; may be off the bridge.
    pub x_bridge_m: f64,
    pub on_bridge: bool,
    /// Contact force, N, positive down (static + dynamic).
    pub force_n: f64,
}

/// An axle on the bridge during one step.
#[derive(Debug, Clone, Copy)]
struct Contact {
    vehicle: usize,
    axle: usize,
    lane: usize,
    kt: f64,
    p0: f64,
}

/// Bridge + vehicles.
#[derive(Debug, Clone)]
pub struct CoupledSystem {
    modes: BridgeModes,
    /// Global stiffness factor currently applied to the modes.
    stiffness_factor: f64,
    params: CoupledParameters,
    fine: StepRule,
    coarse: StepRule,
    /// 1/D_n for the fine and coarse rules.
    dinv_fine: Vec<f64>,
    dinv_coarse: Vec<f64>,
    omega2_s: Vec<f64>,
    damping_s: Vec<f64>,
    /// Modes 0..n_dyn are integrated; the rest are quasi-static.
    n_dyn: usize,
    lanes: Vec<LaneState>,
    directions: Vec<TravelDirection>,
    roads: Vec<RoadProfile>,
    length_m: f64,
    pub vehicles: Vec<RoadVehicle>,
    t_s: f64,
    // scratch
    contacts: Vec<Contact>,
    brows: Vec<f64>,
    rhat: Vec<f64>,
    q0: Vec<f64>,
    a_mat: Vec<f64>,
    rhs: Vec<f64>,
    s_mat: Vec<f64>,
    forces: Vec<f64>,
    scratch_q: Vec<f64>,
    scratch_b: Vec<f64>,
    /// Velocity of each lane's quasi-static modes at the start of the output interval.
    qd_static_start: Vec<f64>,
}

impl CoupledSystem {
    /// An empty bridge at rest. `roads[l]` is lane l's profile (lane coordinates), already
    /// smoothed over the tyre patch.
    pub fn new(
        modes: BridgeModes,
        lanes: &[Lane],
        roads: Vec<RoadProfile>,
        params: CoupledParameters,
    ) -> Result<Self, VbiError> {
        if roads.len() != lanes.len() {
            return Err(VbiError::Setup(format!(
                "{} road profiles for {} lanes",
                roads.len(),
                lanes.len()
            )));
        }
        let n = modes.n_modes();
        let dt_fine = params.dt_out_s / f64::from(params.substeps.max(1));
        let dt_coarse = params.dt_out_s / f64::from(params.idle_substeps.max(1));
        let fine = StepRule::new(params.scheme, params.theta, dt_fine);
        let coarse = StepRule::new(params.scheme, params.theta, dt_coarse);
        let length_m = modes.beam.length_m();
        let w_cut = (std::f64::consts::TAU * params.dynamic_cutoff_hz).powi(2);
        let n_dyn = modes.omega2.iter().take_while(|&&w2| w2 <= w_cut).count();
        let mut s = CoupledSystem {
            n_dyn,
            stiffness_factor: 0.0,
            params,
            fine,
            coarse,
            dinv_fine: vec![0.0; n],
            dinv_coarse: vec![0.0; n],
            omega2_s: vec![0.0; n],
            damping_s: vec![0.0; n],
            lanes: lanes
                .iter()
                .map(|_| LaneState {
                    q: vec![0.0; n],
                    qd: vec![0.0; n],
                    qdd: vec![0.0; n],
                    active: false,
                    last_loaded_s: f64::NEG_INFINITY,
                    peak_energy: 0.0,
                })
                .collect(),
            directions: lanes.iter().map(|l| l.direction).collect(),
            roads,
            length_m,
            modes,
            vehicles: Vec::new(),
            t_s: 0.0,
            contacts: Vec::new(),
            brows: Vec::new(),
            rhat: vec![0.0; n * lanes.len()],
            q0: vec![0.0; n],
            a_mat: Vec::new(),
            rhs: Vec::new(),
            s_mat: Vec::new(),
            forces: Vec::new(),
            scratch_q: Vec::new(),
            scratch_b: Vec::new(),
            qd_static_start: Vec::new(),
        };
        s.set_stiffness_factor(1.0);
        Ok(s)
    }

    /// Apply a global stiffness factor s (temperature × damage): ω_n → √s·ω_n, and the Rayleigh
    /// coefficients re-chosen for the same ξ give c_n → √s·c_n (α ∝ √s, β ∝ 1/√s).
    pub fn set_stiffness_factor(&mut self, s: f64) {
        if s == self.stiffness_factor {
            return;
        }
        self.stiffness_factor = s;
        let rs = s.sqrt();
        for n in 0..self.modes.n_modes() {
            self.omega2_s[n] = s * self.modes.omega2[n];
            self.damping_s[n] = rs * self.modes.damping[n];
            let dynamic = n < self.n_dyn;
            let d = |r: &StepRule| {
                if dynamic {
                    1.0 / (self.omega2_s[n] + r.m[0] + r.c[0] * self.damping_s[n])
                } else {
                    1.0 / self.omega2_s[n]
                }
            };
            self.dinv_fine[n] = d(&self.fine);
            self.dinv_coarse[n] = d(&self.coarse);
        }
    }

    pub fn stiffness_factor(&self) -> f64 {
        self.stiffness_factor
    }

    pub fn modes(&self) -> &BridgeModes {
        &self.modes
    }

    /// Replace the bridge's modes (local damage). Only while the bridge is idle.
    pub fn replace_modes(&mut self, modes: BridgeModes) -> Result<(), VbiError> {
        if !self.bridge_idle() || modes.n_modes() != self.modes.n_modes() {
            return Err(VbiError::Setup(
                "modes can only be replaced on an idle bridge of the same size".into(),
            ));
        }
        self.modes = modes;
        let s = self.stiffness_factor;
        self.stiffness_factor = 0.0;
        self.set_stiffness_factor(s);
        Ok(())
    }

    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    pub fn lanes(&self) -> &[LaneState] {
        &self.lanes
    }

    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// Bridge coordinate of lane position `x_lane`.
    fn to_bridge(&self, lane: usize, x_lane: f64) -> f64 {
        match self.directions[lane] {
            TravelDirection::Increasing => x_lane,
            TravelDirection::Decreasing => self.length_m - x_lane,
        }
    }

    /// Put a vehicle on the road of lane `lane` with its front axle at `x_front_m` now (lane
    /// coordinates; negative on the approach), at rest in static equilibrium relative to the road.
    pub fn add_vehicle(
        &mut self,
        id: u64,
        model: VehicleModel,
        lane: usize,
        speed_mps: f64,
        x_front_m: f64,
    ) -> Result<(), VbiError> {
        if lane >= self.lanes.len() || !(speed_mps > 0.0) {
            return Err(VbiError::Setup(format!(
                "vehicle {id}: lane index {lane}, speed {speed_mps} m/s"
            )));
        }
        let fine = VehicleRule::new(&model, self.fine)?;
        let coarse = VehicleRule::new(&model, self.coarse)?;
        let n = model.dof_count();
        // Start on the road surface: y = g-consistent? Simplest consistent start: y = 0 with the
        // initial acceleration from equilibrium, M ÿ = Σ g_i k_t,i r_i.
        let mut f = DVector::zeros(n);
        for a in &model.axles {
            let r = self.roads[lane].elevation(x_front_m - a.offset_m);
            f += &a.contact * (a.tyre_stiffness_n_per_m * r);
        }
        let ydd = model
            .mass
            .clone()
            .lu()
            .solve(&f)
            .unwrap_or_else(|| DVector::zeros(n));
        self.vehicles.push(RoadVehicle {
            id,
            lane,
            speed_mps,
            x_front_at_t0_m: x_front_m - speed_mps * self.t_s,
            y: DVector::zeros(n),
            yd: DVector::zeros(n),
            ydd,
            fine,
            coarse,
            y_free: DVector::zeros(n),
            hm: DVector::zeros(n),
            hc: DVector::zeros(n),
            rv: DVector::zeros(n),
            model,
        });
        Ok(())
    }

    /// Remove vehicles whose last axle is more than `margin_m` past the bridge; returns their ids.
    pub fn remove_departed(&mut self, margin_m: f64) -> Vec<u64> {
        let (t, l) = (self.t_s, self.length_m);
        let mut gone = Vec::new();
        self.vehicles.retain(|v| {
            let last = v.model.axles.last().map_or(0.0, |a| a.offset_m);
            let keep = v.x_front_m(t) - last <= l + margin_m;
            if !keep {
                gone.push(v.id);
            }
            keep
        });
        gone
    }

    /// True when no lane is vibrating and no axle is on the bridge.
    pub fn bridge_idle(&self) -> bool {
        self.lanes.iter().all(|l| !l.active)
    }

    /// Will any axle be on the bridge at some time in [t0, t1]?
    fn loaded_between(&self, t0: f64, t1: f64) -> bool {
        self.vehicles.iter().any(|v| {
            let last = v.model.axles.last().map_or(0.0, |a| a.offset_m);
            // front reaches 0 before t1 and last axle not past L at t0
            v.x_front_m(t1) >= 0.0 && v.x_front_m(t0) - last <= self.length_m
        })
    }

    /// Advance by one output interval: `substeps` fine steps while the bridge is (or becomes)
    /// loaded or vibrating, `idle_substeps` coarse steps otherwise.
    pub fn advance_sample(&mut self) {
        let t0 = self.t_s;
        let t1 = t0 + self.params.dt_out_s;
        // Look one interval ahead: the fine step must already run when the first axle enters.
        let busy = !self.bridge_idle() || self.loaded_between(t0, t1 + self.params.dt_out_s);
        let (k, fine) = if busy {
            (self.params.substeps, true)
        } else {
            (self.params.idle_substeps, false)
        };
        let (nm, nd) = (self.modes.n_modes(), self.n_dyn);
        let mut qd0 = std::mem::take(&mut self.qd_static_start);
        qd0.clear();
        for l in &self.lanes {
            qd0.extend_from_slice(&l.qd[nd..nm]);
        }
        for _ in 0..k {
            self.step(fine);
        }
        // The quasi-static modes' acceleration is the mean of q̈ over the output interval,
        // (q̇(t1) − q̇(t0)) / Δt: what an ideal anti-alias filter of one sample's width passes
        // (the kink of an axle entering the span is a step in q̇, spread over one sample
        // instead of landing, or not, on a sample instant).
        let dt = self.params.dt_out_s;
        for (li, l) in self.lanes.iter_mut().enumerate() {
            let start = &qd0[li * (nm - nd)..(li + 1) * (nm - nd)];
            for (n, qd_start) in (nd..nm).zip(start) {
                l.qdd[n] = (l.qd[n] - qd_start) / dt;
            }
        }
        self.qd_static_start = qd0;
        // Snap the clock to the output grid (no drift from summing dt).
        self.t_s = t1;
        self.update_rest_flags();
    }

    fn update_rest_flags(&mut self) {
        let t = self.t_s;
        let p = self.params;
        for l in &mut self.lanes {
            if !l.active {
                continue;
            }
            let e: f64 = (0..l.q.len())
                .map(|n| 0.5 * (l.qd[n] * l.qd[n] + self.omega2_s[n] * l.q[n] * l.q[n]))
                .sum();
            l.peak_energy = l.peak_energy.max(e);
            if t - l.last_loaded_s >= p.free_vibration_s && e <= p.rest_energy_ratio * l.peak_energy
            {
                l.q.iter_mut()
                    .chain(l.qd.iter_mut())
                    .chain(l.qdd.iter_mut())
                    .for_each(|x| *x = 0.0);
                l.active = false;
                l.peak_energy = 0.0;
            }
        }
    }

    /// One time step (fine or coarse rule).
    fn step(&mut self, fine: bool) {
        let rule = if fine { self.fine } else { self.coarse };
        let nm = self.modes.n_modes();
        let nl = self.lanes.len();
        let ts = self.t_s + rule.tau;
        let l_br = self.length_m;

        // 1. Axles on the bridge at t*, their modal rows, and the vehicles' free responses.
        self.contacts.clear();
        self.brows.clear();
        for (vi, v) in self.vehicles.iter_mut().enumerate() {
            let vr = if fine { &v.fine } else { &v.coarse };
            let xf = v.x_front_at_t0_m + v.speed_mps * ts;
            // History terms: R̂ = M hm + C hc + Σ g k_t r.
            for j in 0..v.y.len() {
                let (a, b) = rule.history(v.y[j], v.yd[j], v.ydd[j]);
                v.hm[j] = a;
                v.hc[j] = b;
            }
            v.rv.gemv(1.0, &v.model.mass, &v.hm, 0.0);
            v.rv.gemv(1.0, &v.model.damping, &v.hc, 1.0);
            for (ai, a) in v.model.axles.iter().enumerate() {
                let x = xf - a.offset_m;
                let r = self.roads[v.lane].elevation(x);
                v.rv.axpy(a.tyre_stiffness_n_per_m * r, &a.contact, 1.0);
                if (0.0..=l_br).contains(&x) {
                    self.contacts.push(Contact {
                        vehicle: vi,
                        axle: ai,
                        lane: v.lane,
                        kt: a.tyre_stiffness_n_per_m,
                        p0: a.static_load_n + a.tyre_stiffness_n_per_m * r,
                    });
                    let xb = match self.directions[v.lane] {
                        TravelDirection::Increasing => x,
                        TravelDirection::Decreasing => l_br - x,
                    };
                    let row = self.modes.beam.displacement_row(xb);
                    let start = self.brows.len();
                    self.brows.resize(start + nm, 0.0);
                    self.modes.modal_row(&row, &mut self.brows[start..]);
                }
            }
            v.y_free.gemv(1.0, &vr.khat_inv, &v.rv, 0.0);
        }
        for c in &mut self.contacts {
            let v = &self.vehicles[c.vehicle];
            c.p0 -= c.kt * v.model.axles[c.axle].contact.dot(&v.y_free);
        }
        let k = self.contacts.len();
        for c in &self.contacts {
            let l = &mut self.lanes[c.lane];
            l.active = true;
            l.last_loaded_s = self.t_s + rule.dt;
        }
        if k == 0 && self.lanes.iter().all(|l| !l.active) {
            for v in &mut self.vehicles {
                for j in 0..v.y.len() {
                    rule.update(&mut v.y[j], &mut v.yd[j], &mut v.ydd[j], v.y_free[j]);
                }
            }
            self.t_s += rule.dt;
            return;
        }
        let dinv = if fine {
            &self.dinv_fine
        } else {
            &self.dinv_coarse
        };

        // 2. Bridge history terms per lane and the free bridge response Q0 = D⁻¹ Σ_l r̂_l.
        self.q0.iter_mut().for_each(|x| *x = 0.0);
        for (li, l) in self.lanes.iter().enumerate() {
            if !l.active {
                continue;
            }
            let r = &mut self.rhat[li * nm..(li + 1) * nm];
            for n in 0..self.n_dyn {
                let (a, b) = rule.history(l.q[n], l.qd[n], l.qdd[n]);
                r[n] = a + self.damping_s[n] * b;
                self.q0[n] += r[n];
            }
            r[self.n_dyn..].iter_mut().for_each(|x| *x = 0.0);
        }
        for n in 0..nm {
            self.q0[n] *= dinv[n];
        }

        // 3. The small system (I + S K_t (I − H K_t)) w = w0 − S p0 for the deflections w.
        self.forces.clear();
        if k > 0 {
            self.s_mat.resize(k * k, 0.0);
            self.a_mat.resize(k * k, 0.0);
            self.rhs.resize(k, 0.0);
            for i in 0..k {
                let bi = &self.brows[i * nm..(i + 1) * nm];
                for j in i..k {
                    let bj = &self.brows[j * nm..(j + 1) * nm];
                    let mut s = 0.0;
                    for n in 0..nm {
                        s += bi[n] * dinv[n] * bj[n];
                    }
                    self.s_mat[i * k + j] = s;
                    self.s_mat[j * k + i] = s;
                }
                self.rhs[i] = bi.iter().zip(&self.q0).map(|(b, q)| b * q).sum();
            }
            // E = K_t (I − H K_t): E_ij = kt_i (δ_ij − H_ij kt_j) (H only within one vehicle).
            let e = |i: usize, j: usize, cs: &[Contact], vs: &[RoadVehicle]| {
                let (ci, cj) = (&cs[i], &cs[j]);
                let mut x = if i == j { ci.kt } else { 0.0 };
                if ci.vehicle == cj.vehicle {
                    let h = if fine {
                        &vs[ci.vehicle].fine.h
                    } else {
                        &vs[ci.vehicle].coarse.h
                    };
                    x -= ci.kt * h[(ci.axle, cj.axle)] * cj.kt;
                }
                x
            };
            for i in 0..k {
                let mut sp = 0.0;
                for j in 0..k {
                    sp += self.s_mat[i * k + j] * self.contacts[j].p0;
                    let mut a = if i == j { 1.0 } else { 0.0 };
                    for m in 0..k {
                        let s = self.s_mat[i * k + m];
                        if s != 0.0 {
                            a += s * e(m, j, &self.contacts, &self.vehicles);
                        }
                    }
                    self.a_mat[i * k + j] = a;
                }
                self.rhs[i] -= sp;
            }
            solve_dense(&mut self.a_mat, &mut self.rhs, k);
            // Contact forces P = p0 + E w.
            for i in 0..k {
                let mut p = self.contacts[i].p0;
                for j in 0..k {
                    p += e(i, j, &self.contacts, &self.vehicles) * self.rhs[j];
                }
                self.forces.push(p);
            }
            // Vehicles: y* = y_free + Σ_j K̂⁻¹ g_j k_t,j w_j.
            for (j, c) in self.contacts.iter().enumerate() {
                let v = &mut self.vehicles[c.vehicle];
                let vr = if fine { &v.fine } else { &v.coarse };
                v.y_free
                    .axpy(c.kt * self.rhs[j], &vr.kinv_g.column(c.axle), 1.0);
            }
            // Lanes: r̂_l −= Σ_{i∈l} b_i P_i.
            for (i, c) in self.contacts.iter().enumerate() {
                let bi = &self.brows[i * nm..(i + 1) * nm];
                let r = &mut self.rhat[c.lane * nm..(c.lane + 1) * nm];
                for n in 0..nm {
                    r[n] -= bi[n] * self.forces[i];
                }
            }
        }

        // 4. Update every state from u*.
        for (li, l) in self.lanes.iter_mut().enumerate().take(nl) {
            if !l.active {
                continue;
            }
            let r = &self.rhat[li * nm..(li + 1) * nm];
            for n in 0..self.n_dyn {
                rule.update(&mut l.q[n], &mut l.qd[n], &mut l.qdd[n], r[n] * dinv[n]);
            }
            // Quasi-static modes: no inertia in the balance, but the sensors see their motion.
            // The velocity is the backward difference over the step; `advance_sample` turns it
            // into the interval-mean acceleration.
            for n in self.n_dyn..nm {
                let q = r[n] * dinv[n];
                l.qd[n] = (q - l.q[n]) / rule.dt;
                l.q[n] = q;
            }
        }
        for v in &mut self.vehicles {
            for j in 0..v.y.len() {
                rule.update(&mut v.y[j], &mut v.yd[j], &mut v.ydd[j], v.y_free[j]);
            }
        }
        self.t_s += rule.dt;
    }

    /// Total modal displacement Σ_l q_l into `out`.
    pub fn total_q(&self, out: &mut [f64]) {
        out.iter_mut().for_each(|x| *x = 0.0);
        for l in self.lanes.iter().filter(|l| l.active) {
            for (o, q) in out.iter_mut().zip(&l.q) {
                *o += q;
            }
        }
    }

    /// Contact forces of every axle of every vehicle now, from the current state.
    pub fn contacts_now(&mut self, out: &mut Vec<ContactSnapshot>) {
        out.clear();
        let nm = self.modes.n_modes();
        let mut q = std::mem::take(&mut self.scratch_q);
        let mut b = std::mem::take(&mut self.scratch_b);
        q.resize(nm, 0.0);
        b.resize(nm, 0.0);
        self.total_q(&mut q);
        for v in &self.vehicles {
            let xf = v.x_front_m(self.t_s);
            for a in &v.model.axles {
                let x = xf - a.offset_m;
                let xb = self.to_bridge(v.lane, x);
                let on = (0.0..=self.length_m).contains(&x);
                let w = if on {
                    self.modes
                        .modal_row(&self.modes.beam.displacement_row(xb), &mut b);
                    b.iter().zip(&q).map(|(b, q)| b * q).sum()
                } else {
                    0.0
                };
                let r = self.roads[v.lane].elevation(x);
                let force =
                    a.static_load_n + a.tyre_stiffness_n_per_m * (w + r - a.contact.dot(&v.y));
                out.push(ContactSnapshot {
                    vehicle_id: v.id,
                    lane: v.lane,
                    x_bridge_m: xb,
                    on_bridge: on,
                    force_n: force,
                });
            }
        }
        self.scratch_q = q;
        self.scratch_b = b;
    }
}

/// Solve the k×k row-major system in place (Gaussian elimination, partial pivoting); the
/// solution replaces `b`. The matrix is I + (flexibility × stiffness), well conditioned.
fn solve_dense(a: &mut [f64], b: &mut [f64], k: usize) {
    for c in 0..k {
        let mut p = c;
        for r in c + 1..k {
            if a[r * k + c].abs() > a[p * k + c].abs() {
                p = r;
            }
        }
        if p != c {
            for j in 0..k {
                a.swap(c * k + j, p * k + j);
            }
            b.swap(c, p);
        }
        let piv = a[c * k + c];
        for r in c + 1..k {
            let f = a[r * k + c] / piv;
            if f != 0.0 {
                for j in c..k {
                    a[r * k + j] -= f * a[c * k + j];
                }
                b[r] -= f * b[c];
            }
        }
    }
    for c in (0..k).rev() {
        let mut s = b[c];
        for j in c + 1..k {
            s -= a[c * k + j] * b[j];
        }
        b[c] = s / a[c * k + c];
    }
}

/// Coupled mass and stiffness of the bridge (free FE DOFs) with a vehicle parked with its front
/// axle at `x_front_m` (bridge coordinates, travelling towards +x): seed-000 §1.3's K_g.
/// DOFs: [bridge free DOFs; vehicle DOFs]. Global stiffness factor `s` on the bridge.
pub fn parked_coupled_matrices(
    beam: &Beam,
    s: f64,
    vehicle: &VehicleModel,
    x_front_m: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let nb = beam.dof_count();
    let nv = vehicle.dof_count();
    let n = nb + nv;
    let mut m = DMatrix::zeros(n, n);
    let mut k = DMatrix::zeros(n, n);
    m.view_mut((0, 0), (nb, nb)).copy_from(beam.mass_matrix());
    k.view_mut((0, 0), (nb, nb))
        .copy_from(&(beam.stiffness_matrix() * s));
    m.view_mut((nb, nb), (nv, nv)).copy_from(&vehicle.mass);
    k.view_mut((nb, nb), (nv, nv)).copy_from(&vehicle.stiffness);
    for a in &vehicle.axles {
        // Tyre stroke: bridge deflection − contact displacement = hᵀu.
        let mut h = DVector::<f64>::zeros(n);
        for (d, v) in beam.displacement_row(x_front_m - a.offset_m).iter() {
            h[d] += v;
        }
        for j in 0..nv {
            h[nb + j] -= a.contact[j];
        }
        k += &h * h.transpose() * a.tyre_stiffness_n_per_m;
    }
    (m, k)
}

/// Generalised eigenvalues of (K, M) as frequencies, Hz, ascending, with each mode's share of
/// kinetic energy in the first `nb` DOFs.
pub fn frequencies_with_share(m: &DMatrix<f64>, k: &DMatrix<f64>, nb: usize) -> Vec<(f64, f64)> {
    let l = m
        .clone()
        .cholesky()
        .expect("mass matrix positive definite")
        .l();
    let li = l.try_inverse().expect("invertible");
    let a = &li * k * li.transpose();
    let a = (&a + a.transpose()) * 0.5;
    let e = a.symmetric_eigen();
    let mut out: Vec<(f64, f64)> = (0..e.eigenvalues.len())
        .map(|j| {
            let phi = li.transpose() * e.eigenvectors.column(j);
            let tot = (phi.transpose() * m * &phi)[0];
            let pb = phi.rows(0, nb).into_owned();
            let be = (pb.transpose() * m.view((0, 0), (nb, nb)) * &pb)[0];
            (
                e.eigenvalues[j].max(0.0).sqrt() / std::f64::consts::TAU,
                be / tot,
            )
        })
        .collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Bridge;

    /// seed-004 Table 1 laboratory beam: 5.4 m steel, EI = 2.26e11·5.77e-7, μ = 7800·6.7e-3.
    fn lab_bridge(elements: usize) -> Bridge {
        Bridge {
            spans_m: vec![5.4],
            width_m: 0.3,
            elements_per_span: elements,
            youngs_modulus_pa: 2.26e11,
            reference_temperature_c: 20.0,
            modulus_temperature_coefficient_per_c: 0.0,
            second_moment_m4: 5.77e-7,
            mass_per_length_kg_per_m: 7800.0 * 6.7e-3,
            neutral_axis_depth_m: 0.05,
            damping_ratio: 0.01,
            damping_modes: [1, 2],
            end_rotational_stiffness_nm_per_rad: [0.0, 0.0],
        }
    }

    /// seed-004 Table 2 vehicle ([`crate::vbi::vehicle::seed004_lab_vehicle`]).
    fn lab_vehicle(k1: f64, k2: f64) -> VehicleModel {
        crate::vbi::vehicle::seed004_lab_vehicle(k1, k2).unwrap().0
    }

    /// Parked at mid-span (CG at L/2), V1 and V2 lower the bridge's first frequency, V1 more
    /// (its frequency ratio 1.067 is nearer 1 than V2's 1.342). Reference: an independent
    /// eigen-analysis (scipy `eigh`, /work/shared/reference/scripts/vbi_eig.py, 40 elements):
    /// 2.270 Hz (V1, −15.6 %) and 2.392 Hz (V2, −11.1 %) against f_B = 2.691 Hz; tolerance
    /// 0.3 %. The paper measured −9.7 % / −7.8 % (CWT of test records, damping, the vehicle
    /// never exactly static, real springs); same ordering, smaller shifts (docs/physics-vbi.md).
    #[test]
    fn parked_lab_vehicles_lower_the_bridge_frequency() {
        let beam = Beam::new(&lab_bridge(40), None).unwrap();
        let nb = beam.dof_count();
        let f_b = beam.modal(1.0, 0.01, [1, 2]).unwrap().frequencies_hz()[0];
        assert!((f_b - 2.691).abs() < 0.005, "{f_b}");
        let mut shifts = Vec::new();
        for (k1, k2, expect) in [(2546.0, 4341.5, 2.270), (4075.5, 6944.5, 2.392)] {
            let v = lab_vehicle(k1, k2);
            let a1 = k2 * 0.4 / (k1 + k2);
            let (m, k) = parked_coupled_matrices(&beam, 1.0, &v, 2.7 + a1);
            let f = frequencies_with_share(&m, &k, nb);
            assert!(
                (f[0].0 - expect).abs() / expect < 3e-3,
                "{:?} vs {expect}",
                &f[..3]
            );
            // The vehicle alone off the bridge: bounce √((k1+k2)/m)/2π (seed-004 §4.3).
            let (m0, k0) = parked_coupled_matrices(&beam, 1.0, &v, -10.0);
            let f0 = frequencies_with_share(&m0, &k0, nb);
            let bounce = ((k1 + k2) / 21.35f64).sqrt() / std::f64::consts::TAU;
            assert!(
                f0.iter().any(|(x, _)| (x - bounce).abs() < 1e-6 * bounce),
                "{bounce} {:?}",
                &f0[..3]
            );
            shifts.push(1.0 - f[0].0 / f_b);
        }
        assert!(shifts[0] > shifts[1] && shifts[1] > 0.0, "{shifts:?}");
    }

    /// A global factor s scales ω by √s and (Rayleigh re-chosen for the same ξ) c_n by √s:
    /// compare with the beam's own modal basis at s.
    #[test]
    fn stiffness_factor_scales_modes() {
        let beam = Beam::new(&lab_bridge(20), None).unwrap();
        let modes = BridgeModes::new(beam.clone(), 0.01, [1, 2]).unwrap();
        let lane = crate::config::Lane {
            id: 1,
            name: "l".into(),
            y_m: 0.15,
            direction: TravelDirection::Increasing,
            weighing_channels: vec![],
            fad_channels: [0, 0],
            fad_source: Default::default(),
        };
        let p = CoupledParameters {
            scheme: IntegrationScheme::WilsonTheta,
            theta: 1.420815,
            dt_out_s: 1.0 / 512.0,
            substeps: 2,
            idle_substeps: 1,
            free_vibration_s: 1.0,
            rest_energy_ratio: 1e-8,
            dynamic_cutoff_hz: 1e9,
        };
        let mut sys =
            CoupledSystem::new(modes, &[lane], vec![RoadProfile::smooth(-1.0, 10.0)], p).unwrap();
        sys.set_stiffness_factor(0.9);
        let mb = beam.modal(0.9, 0.01, [1, 2]).unwrap();
        for n in 0..5 {
            assert!((sys.omega2_s[n] - mb.omega_rad_s[n].powi(2)).abs() < 1e-9 * sys.omega2_s[n]);
            assert!((sys.damping_s[n] - mb.modal_damping[n]).abs() < 1e-9 * mb.modal_damping[n]);
        }
    }

    #[test]
    fn dense_solver_solves() {
        // [[4, 1, 0], [1, 3, 1], [0, 1, 2]] x = [1, 2, 3], by hand: x = (1 − y)/4, z = (3 − y)/2,
        // then 9y = 1 → x = [2/9, 1/9, 13/9].
        let mut a = vec![4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0];
        let mut b = vec![1.0, 2.0, 3.0];
        solve_dense(&mut a, &mut b, 3);
        for (x, e) in b.iter().zip([2.0 / 9.0, 1.0 / 9.0, 13.0 / 9.0]) {
            assert!((x - e).abs() < 1e-14, "{b:?}");
        }
    }
}
