//! Implicit time integration of linear structural dynamics: M ü + C u̇ + K u = f(t).
//!
//! The bridge, and the coupled vehicle–bridge system built on it, are integrated with one of two
//! unconditionally stable implicit schemes: Wilson-θ (seed-000 uses θ = 1.420815; Bathe,
//! *Finite Element Procedures*, §9.2.3 and Table 9.3, written out in seed-000 §1.4) and Newmark's
//! average acceleration (trapezoidal) rule, γ = 1/2, β = 1/4 (Bathe §9.2.4, Table 9.4).
//!
//! Both schemes are written in ONE form, so that a caller with a time-varying system (the
//! coupled solver) can assemble its own effective matrix with the same coefficients
//! ([`StepCoefficients`]):
//!
//! ```text
//! K̂ = K + a_m·M + a_c·C
//! R̂ = f_t + w_f·(f_{t+Δt} − f_t) + M·(m_u·u + m_v·u̇ + m_a·ü) + C·(c_u·u + c_v·u̇ + c_a·ü)
//! solve K̂·x = R̂            (x = u at t+θΔt for Wilson-θ, u at t+Δt for Newmark)
//! ü⁺ = d_x·(x − u) + d_v·u̇ + d_a·ü
//! u̇⁺ = u̇ + v_a·ü + v_an·ü⁺
//! u⁺ = u + Δt·u̇ + u_a·ü + u_an·ü⁺
//! ```
//!
//! [`LinearIntegrator`] factorises K̂ once for constant matrices; [`ModalIntegrator`] advances
//! independent modal SDOFs (m = 1, c = c_n, k = ω_n²) with scalar divisions.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn, LU};

/// The time-integration scheme.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scheme {
    /// Wilson-θ; unconditionally stable for θ ≥ 1.37 (seed-000: θ = 1.420815).
    WilsonTheta { theta: f64 },
    /// Newmark average acceleration (trapezoidal rule): γ = 1/2, β = 1/4.
    NewmarkAverage,
}

impl Scheme {
    /// Seed-000's Wilson-θ, θ = 1.420815.
    pub const SEED000_WILSON: Scheme = Scheme::WilsonTheta { theta: 1.420815 };

    /// From the site file's `[simulator.integration]` section.
    pub fn from_config(c: &crate::config::simulator::IntegrationConfig) -> Scheme {
        match c.scheme {
            crate::config::simulator::IntegrationScheme::WilsonTheta => Scheme::WilsonTheta {
                theta: c.wilson_theta,
            },
            crate::config::simulator::IntegrationScheme::NewmarkAverage => Scheme::NewmarkAverage,
        }
    }
}

/// Relative period elongation T̄/T − 1 of `scheme` on an undamped mode stepped at
/// Δt/T = `dt_over_t`: how much lower than the model's own frequency the integrated mode rings
/// (f̄ = f/(1 + elongation)). Newmark average acceleration: the closed form
/// (πΔt/T)/atan(πΔt/T) − 1 (the trapezoidal rule maps ωΔt to 2·atan(ωΔt/2)). Wilson-θ: the phase
/// of the amplification matrix for ü + ω²u = 0, derived by hand from the linear-acceleration
/// assumption over τ = θΔt (Bathe §9.4): with a_τ = ü + θ(ü⁺ − ü),
/// u_τ = u + τu̇ + τ²(a_τ + 2ü)/6 and a_τ + ω²u_τ = 0; then ü⁺ = ü + (a_τ − ü)/θ,
/// u̇⁺ = u̇ + Δt(ü + ü⁺)/2, u⁺ = u + Δt u̇ + Δt²(ü⁺ + 2ü)/6. Tested against the measured period
/// of a stepped free vibration.
pub fn period_elongation(scheme: Scheme, dt_over_t: f64) -> f64 {
    use std::f64::consts::PI;
    match scheme {
        Scheme::NewmarkAverage => (PI * dt_over_t) / (PI * dt_over_t).atan() - 1.0,
        Scheme::WilsonTheta { theta } => {
            let ev = wilson_amplification(theta, dt_over_t).complex_eigenvalues();
            let lam = ev
                .iter()
                .max_by(|x, y| x.im.abs().total_cmp(&y.im.abs()))
                .copied()
                .unwrap_or_default();
            2.0 * PI * dt_over_t / lam.im.atan2(lam.re).abs() - 1.0
        }
    }
}

/// Wilson-θ's amplification matrix for ü + ω²u = 0 with T = 1 s at Δt = `dt` (the derivation
/// in [`period_elongation`]'s doc), acting on (u, u̇, ü).
fn wilson_amplification(theta: f64, dt: f64) -> nalgebra::Matrix3<f64> {
    let w = 2.0 * std::f64::consts::PI;
    let tau = theta * dt;
    let mut a = nalgebra::Matrix3::zeros();
    for j in 0..3 {
        let mut e = [0.0; 3];
        e[j] = 1.0;
        let [u, v, acc] = e;
        let a_tau =
            -w * w * (u + tau * v + tau * tau * acc / 3.0) / (1.0 + w * w * tau * tau / 6.0);
        let a1 = acc + (a_tau - acc) / theta;
        let v1 = v + dt / 2.0 * (acc + a1);
        let u1 = u + dt * v + dt * dt / 6.0 * (a1 + 2.0 * acc);
        a.set_column(j, &nalgebra::Vector3::new(u1, v1, a1));
    }
    a
}

/// Time step and scheme.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegrationParameters {
    /// Time step Δt, s.
    pub dt: f64,
    pub scheme: Scheme,
}

impl IntegrationParameters {
    /// Check Δt > 0 (finite) and, for Wilson-θ, θ ≥ 1 (finite).
    pub fn validate(&self) -> Result<(), IntegrateError> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(IntegrateError::BadTimeStep(self.dt));
        }
        if let Scheme::WilsonTheta { theta } = self.scheme
            && !(theta.is_finite() && theta >= 1.0)
        {
            return Err(IntegrateError::BadTheta(theta));
        }
        Ok(())
    }
}

/// What can go wrong setting up an integrator.
#[derive(Debug, thiserror::Error)]
pub enum IntegrateError {
    #[error("time step {0} s must be finite and > 0")]
    BadTimeStep(f64),
    #[error("Wilson θ = {0} must be finite and ≥ 1 (≥ 1.37 for unconditional stability)")]
    BadTheta(f64),
    #[error("matrix {name} is {rows}×{cols}, expected {n}×{n}")]
    Dimensions {
        name: &'static str,
        rows: usize,
        cols: usize,
        n: usize,
    },
    #[error("the effective stiffness K̂ is singular")]
    Singular,
}

/// The coefficients of one step of a scheme in the common form of the module doc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCoefficients {
    /// Δt, s.
    pub dt: f64,
    /// K̂ = K + a_m·M + a_c·C.
    pub a_m: f64,
    pub a_c: f64,
    /// Weight of the load increment: f_eff = f_t + w_f·(f_{t+Δt} − f_t) (θ for Wilson, 1 for Newmark).
    pub w_f: f64,
    /// R̂ mass terms: M·(m_u·u + m_v·u̇ + m_a·ü).
    pub m_u: f64,
    pub m_v: f64,
    pub m_a: f64,
    /// R̂ damping terms: C·(c_u·u + c_v·u̇ + c_a·ü).
    pub c_u: f64,
    pub c_v: f64,
    pub c_a: f64,
    /// ü⁺ = d_x·(x − u) + d_v·u̇ + d_a·ü.
    pub d_x: f64,
    pub d_v: f64,
    pub d_a: f64,
    /// u̇⁺ = u̇ + v_a·ü + v_an·ü⁺.
    pub v_a: f64,
    pub v_an: f64,
    /// u⁺ = u + Δt·u̇ + u_a·ü + u_an·ü⁺.
    pub u_a: f64,
    pub u_an: f64,
}

impl StepCoefficients {
    /// Coefficients of `p.scheme` at `p.dt` (call [`IntegrationParameters::validate`] first).
    ///
    /// Wilson-θ (Bathe Table 9.3, seed-000 §1.4), τ = θΔt: a0 = 6/τ², a1 = 3/τ, a2 = 2a1,
    /// a3 = τ/2, a4 = a0/θ, a5 = −a2/θ, a6 = 1 − 3/θ, a7 = Δt/2, a8 = Δt²/6;
    /// K̂ = K + a0 M + a1 C, R̂ = R_t + θ(R_{t+Δt} − R_t) + M(a0 u + a2 u̇ + 2ü) + C(a1 u + 2u̇ + a3 ü),
    /// ü⁺ = a4(u_τ − u) + a5 u̇ + a6 ü, u̇⁺ = u̇ + a7(ü⁺ + ü), u⁺ = u + Δt u̇ + a8(ü⁺ + 2ü).
    ///
    /// Newmark (Bathe Table 9.4) with γ = 1/2, β = 1/4: a0 = 4/Δt², a1 = 2/Δt, a2 = 4/Δt, a3 = 1,
    /// a4 = 1, a5 = 0, a6 = a7 = Δt/2; K̂ = K + a0 M + a1 C,
    /// R̂ = R_{t+Δt} + M(a0 u + a2 u̇ + a3 ü) + C(a1 u + a4 u̇ + a5 ü),
    /// ü⁺ = a0(u⁺ − u) − a2 u̇ − a3 ü, u̇⁺ = u̇ + a6 ü + a7 ü⁺, and u⁺ (= x) = u + Δt u̇ + Δt²/4 (ü + ü⁺).
    pub fn new(p: &IntegrationParameters) -> Self {
        let dt = p.dt;
        match p.scheme {
            Scheme::WilsonTheta { theta } => {
                let tau = theta * dt;
                let a0 = 6.0 / (tau * tau);
                let a1 = 3.0 / tau;
                let a2 = 2.0 * a1;
                let a3 = tau / 2.0;
                StepCoefficients {
                    dt,
                    a_m: a0,
                    a_c: a1,
                    w_f: theta,
                    m_u: a0,
                    m_v: a2,
                    m_a: 2.0,
                    c_u: a1,
                    c_v: 2.0,
                    c_a: a3,
                    d_x: a0 / theta,
                    d_v: -a2 / theta,
                    d_a: 1.0 - 3.0 / theta,
                    v_a: dt / 2.0,
                    v_an: dt / 2.0,
                    u_a: dt * dt / 3.0,
                    u_an: dt * dt / 6.0,
                }
            }
            Scheme::NewmarkAverage => {
                let a0 = 4.0 / (dt * dt);
                let a1 = 2.0 / dt;
                let a2 = 4.0 / dt;
                StepCoefficients {
                    dt,
                    a_m: a0,
                    a_c: a1,
                    w_f: 1.0,
                    m_u: a0,
                    m_v: a2,
                    m_a: 1.0,
                    c_u: a1,
                    c_v: 1.0,
                    c_a: 0.0,
                    d_x: a0,
                    d_v: -a2,
                    d_a: -1.0,
                    v_a: dt / 2.0,
                    v_an: dt / 2.0,
                    u_a: dt * dt / 4.0,
                    u_an: dt * dt / 4.0,
                }
            }
        }
    }

    /// K̂ = K + a_m·M + a_c·C.
    pub fn effective_stiffness(
        &self,
        m: &DMatrix<f64>,
        c: &DMatrix<f64>,
        k: &DMatrix<f64>,
    ) -> DMatrix<f64> {
        k + m * self.a_m + c * self.a_c
    }

    /// R̂ for `state` (see the module doc).
    pub fn effective_load(
        &self,
        m: &DMatrix<f64>,
        c: &DMatrix<f64>,
        state: &State,
        f_t: &DVector<f64>,
        f_t_dt: &DVector<f64>,
    ) -> DVector<f64> {
        let mut r = f_t + (f_t_dt - f_t) * self.w_f;
        let mv = &state.u * self.m_u + &state.v * self.m_v + &state.a * self.m_a;
        r.gemv(1.0, m, &mv, 1.0);
        let cv = &state.u * self.c_u + &state.v * self.c_v + &state.a * self.c_a;
        r.gemv(1.0, c, &cv, 1.0);
        r
    }

    /// Update `state` in place from the solution x of K̂·x = R̂.
    pub fn update(&self, state: &mut State, x: &DVector<f64>) {
        for i in 0..state.u.len() {
            let (u, v, a) = (state.u[i], state.v[i], state.a[i]);
            let a_new = self.d_x * (x[i] - u) + self.d_v * v + self.d_a * a;
            state.v[i] = v + self.v_a * a + self.v_an * a_new;
            state.u[i] = u + self.dt * v + self.u_a * a + self.u_an * a_new;
            state.a[i] = a_new;
        }
    }

    /// One step of a scalar system m ü + c u̇ + k u = f (returns the new (u, u̇, ü)).
    #[inline]
    pub fn step_scalar(
        &self,
        m: f64,
        c: f64,
        k: f64,
        (u, v, a): (f64, f64, f64),
        f_t: f64,
        f_t_dt: f64,
    ) -> (f64, f64, f64) {
        let k_hat = k + self.a_m * m + self.a_c * c;
        let r = f_t
            + self.w_f * (f_t_dt - f_t)
            + m * (self.m_u * u + self.m_v * v + self.m_a * a)
            + c * (self.c_u * u + self.c_v * v + self.c_a * a);
        let x = r / k_hat;
        let a_new = self.d_x * (x - u) + self.d_v * v + self.d_a * a;
        (
            u + self.dt * v + self.u_a * a + self.u_an * a_new,
            v + self.v_a * a + self.v_an * a_new,
            a_new,
        )
    }
}

/// Displacement, velocity and acceleration of every DOF.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub u: DVector<f64>,
    pub v: DVector<f64>,
    pub a: DVector<f64>,
}

impl State {
    /// Everything zero (at rest, unloaded).
    pub fn at_rest(n: usize) -> State {
        State {
            u: DVector::zeros(n),
            v: DVector::zeros(n),
            a: DVector::zeros(n),
        }
    }
}

#[derive(Debug, Clone)]
enum Factor {
    Cholesky(Cholesky<f64, Dyn>),
    Lu(LU<f64, Dyn, Dyn>),
}

/// Integrator for constant M, C, K: factorises K̂ once.
#[derive(Debug, Clone)]
pub struct LinearIntegrator {
    m: DMatrix<f64>,
    c: DMatrix<f64>,
    k: DMatrix<f64>,
    coeffs: StepCoefficients,
    factor: Factor,
}

impl LinearIntegrator {
    /// Set up for M ü + C u̇ + K u = f with square matrices of one size.
    pub fn new(
        m: DMatrix<f64>,
        c: DMatrix<f64>,
        k: DMatrix<f64>,
        p: IntegrationParameters,
    ) -> Result<Self, IntegrateError> {
        p.validate()?;
        let n = m.nrows();
        for (name, x) in [("M", &m), ("C", &c), ("K", &k)] {
            if x.nrows() != n || x.ncols() != n {
                return Err(IntegrateError::Dimensions {
                    name,
                    rows: x.nrows(),
                    cols: x.ncols(),
                    n,
                });
            }
        }
        let coeffs = StepCoefficients::new(&p);
        let k_hat = coeffs.effective_stiffness(&m, &c, &k);
        let factor = match Cholesky::new(k_hat.clone()) {
            Some(ch) => Factor::Cholesky(ch),
            None => {
                let lu = LU::new(k_hat);
                if !lu.is_invertible() {
                    return Err(IntegrateError::Singular);
                }
                Factor::Lu(lu)
            }
        };
        Ok(LinearIntegrator {
            m,
            c,
            k,
            coeffs,
            factor,
        })
    }

    /// The step coefficients in use.
    pub fn coefficients(&self) -> &StepCoefficients {
        &self.coeffs
    }

    /// Number of DOFs.
    pub fn dof_count(&self) -> usize {
        self.m.nrows()
    }

    /// A state at rest under the load `f0` is not equilibrium unless f0 = 0; this gives the
    /// consistent initial acceleration ü₀ = M⁻¹(f₀ − C u̇₀ − K u₀) for given u₀, u̇₀.
    pub fn initial_state(
        &self,
        u0: DVector<f64>,
        v0: DVector<f64>,
        f0: &DVector<f64>,
    ) -> Result<State, IntegrateError> {
        let rhs = f0 - &self.c * &v0 - &self.k * &u0;
        let a0 = Cholesky::new(self.m.clone())
            .map(|ch| ch.solve(&rhs))
            .or_else(|| LU::new(self.m.clone()).solve(&rhs))
            .ok_or(IntegrateError::Singular)?;
        Ok(State {
            u: u0,
            v: v0,
            a: a0,
        })
    }

    /// Advance from t to t+dt, given the load at t and at t+dt.
    pub fn step(&self, state: &mut State, f_t: &DVector<f64>, f_t_dt: &DVector<f64>) {
        let r = self
            .coeffs
            .effective_load(&self.m, &self.c, state, f_t, f_t_dt);
        let x = match &self.factor {
            Factor::Cholesky(ch) => ch.solve(&r),
            // Invertibility was checked in `new`.
            Factor::Lu(lu) => lu
                .solve(&r)
                .unwrap_or_else(|| DVector::from_element(r.len(), f64::NAN)),
        };
        self.coeffs.update(state, &x);
    }
}

/// Independent modal SDOFs q̈_n + c_n q̇_n + ω_n² q_n = p_n(t) (mass-normalised modes).
#[derive(Debug, Clone)]
pub struct ModalIntegrator {
    coeffs: StepCoefficients,
    omega_sq: DVector<f64>,
    damping: DVector<f64>,
    inv_k_hat: DVector<f64>,
}

impl ModalIntegrator {
    /// From ω_n (rad/s) and c_n = 2ξ_nω_n (1/s).
    pub fn new(
        omega_rad_s: &DVector<f64>,
        modal_damping: &DVector<f64>,
        p: IntegrationParameters,
    ) -> Result<Self, IntegrateError> {
        p.validate()?;
        let n = omega_rad_s.len();
        if modal_damping.len() != n {
            return Err(IntegrateError::Dimensions {
                name: "modal_damping",
                rows: modal_damping.len(),
                cols: 1,
                n,
            });
        }
        let coeffs = StepCoefficients::new(&p);
        let omega_sq = omega_rad_s.map(|w| w * w);
        let inv_k_hat = DVector::from_iterator(
            n,
            (0..n).map(|i| 1.0 / (omega_sq[i] + coeffs.a_m + coeffs.a_c * modal_damping[i])),
        );
        if inv_k_hat.iter().any(|x| !x.is_finite()) {
            return Err(IntegrateError::Singular);
        }
        Ok(ModalIntegrator {
            coeffs,
            omega_sq,
            damping: modal_damping.clone(),
            inv_k_hat,
        })
    }

    /// From a beam's modal basis.
    pub fn from_basis(
        basis: &crate::vbi::beam::ModalBasis,
        p: IntegrationParameters,
    ) -> Result<Self, IntegrateError> {
        Self::new(&basis.omega_rad_s, &basis.modal_damping, p)
    }

    /// The step coefficients in use.
    pub fn coefficients(&self) -> &StepCoefficients {
        &self.coeffs
    }

    /// Advance the modal state (q, q̇, q̈) from t to t+dt under modal forces p_t, p_{t+dt}.
    pub fn step(&self, state: &mut State, p_t: &DVector<f64>, p_t_dt: &DVector<f64>) {
        let c = &self.coeffs;
        for i in 0..self.omega_sq.len() {
            let (u, v, a) = (state.u[i], state.v[i], state.a[i]);
            let ci = self.damping[i];
            let r = p_t[i]
                + c.w_f * (p_t_dt[i] - p_t[i])
                + (c.m_u * u + c.m_v * v + c.m_a * a)
                + ci * (c.c_u * u + c.c_v * v + c.c_a * a);
            let x = r * self.inv_k_hat[i];
            let a_new = c.d_x * (x - u) + c.d_v * v + c.d_a * a;
            state.v[i] = v + c.v_a * a + c.v_an * a_new;
            state.u[i] = u + c.dt * v + c.u_a * a + c.u_an * a_new;
            state.a[i] = a_new;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn newmark_solution_is_the_solved_displacement() {
        // For Newmark, x from K̂x = R̂ IS u⁺; the common-form update must reproduce it exactly
        // (Bathe Table 9.4: u⁺ = u + Δt u̇ + Δt²/4 (ü + ü⁺) is implied by the a0 relation).
        let p = IntegrationParameters {
            dt: 0.01,
            scheme: Scheme::NewmarkAverage,
        };
        let c = StepCoefficients::new(&p);
        let mut s = State {
            u: DVector::from_vec(vec![0.3]),
            v: DVector::from_vec(vec![-1.2]),
            a: DVector::from_vec(vec![5.0]),
        };
        let x = DVector::from_vec(vec![0.29]);
        c.update(&mut s, &x);
        assert!((s.u[0] - 0.29).abs() < 1e-15);
    }

    #[test]
    fn sdof_static_load_converges_to_f_over_k() {
        // A suddenly applied load on a damped SDOF settles at u = f/k.
        for scheme in [Scheme::SEED000_WILSON, Scheme::NewmarkAverage] {
            let (m, k) = (1.0, (2.0 * PI).powi(2));
            let c = 2.0 * 0.05 * 2.0 * PI;
            let p = IntegrationParameters { dt: 0.01, scheme };
            let integ = LinearIntegrator::new(
                DMatrix::from_element(1, 1, m),
                DMatrix::from_element(1, 1, c),
                DMatrix::from_element(1, 1, k),
                p,
            )
            .unwrap();
            let f = DVector::from_element(1, 3.0);
            let mut s = integ
                .initial_state(DVector::zeros(1), DVector::zeros(1), &f)
                .unwrap();
            for _ in 0..20_000 {
                integ.step(&mut s, &f, &f);
            }
            assert!((s.u[0] - 3.0 / k).abs() < 1e-9, "{scheme:?}: {}", s.u[0]);
        }
    }
    /// Free vibration of an undamped SDOF (ω = 2π, T = 1 s) from u = 1: the measured period from
    /// upward zero crossings (linear interpolation) over `cycles` periods.
    fn measured_period(scheme: Scheme, dt_over_t: f64, cycles: usize) -> f64 {
        let w = 2.0 * PI;
        let c = StepCoefficients::new(&IntegrationParameters {
            dt: dt_over_t,
            scheme,
        });
        let mut s = (1.0, 0.0, -w * w);
        let mut crossings = Vec::new();
        let mut t = 0.0;
        while crossings.len() < cycles + 1 {
            let n = c.step_scalar(1.0, 0.0, w * w, s, 0.0, 0.0);
            if s.0 < 0.0 && n.0 >= 0.0 {
                crossings.push(t + dt_over_t * s.0 / (s.0 - n.0));
            }
            s = n;
            t += dt_over_t;
        }
        (crossings[cycles] - crossings[0]) / cycles as f64
    }

    /// Wilson-θ's elongation ([`period_elongation`]) and the spectral radius |λ| of its
    /// amplification matrix.
    fn wilson_spectral(theta: f64, dt: f64) -> (f64, f64) {
        let rho = wilson_amplification(theta, dt)
            .complex_eigenvalues()
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max);
        (period_elongation(Scheme::WilsonTheta { theta }, dt), rho)
    }

    #[test]
    fn period_elongation_matches_theory() {
        // Newmark average acceleration: ω̄Δt = 2·atan(ωΔt/2) exactly (trapezoidal rule), so
        // T̄/T − 1 = (πΔt/T)/atan(πΔt/T) − 1 = 0.817 % at Δt/T = 0.05.
        let nm_theory = |r: f64| (PI * r) / (PI * r).atan() - 1.0;
        assert!(
            (nm_theory(0.05) - 0.00817).abs() < 1e-5,
            "{}",
            nm_theory(0.05)
        );
        let wilson = Scheme::WilsonTheta { theta: 1.4 };
        let mut last = (0.0, 0.0);
        for r in [0.01, 0.05, 0.1] {
            let pe_nm = measured_period(Scheme::NewmarkAverage, r, 40) - 1.0;
            assert!((period_elongation(Scheme::NewmarkAverage, r) - nm_theory(r)).abs() < 1e-12);
            assert!(
                (pe_nm - nm_theory(r)).abs() < 2e-4,
                "Newmark Δt/T={r}: {pe_nm} vs {}",
                nm_theory(r)
            );
            let pe_w = measured_period(wilson, r, 40) - 1.0;
            let (pe_w_ref, rho) = wilson_spectral(1.4, r);
            assert!(
                (pe_w - pe_w_ref).abs() < 2e-4,
                "Wilson Δt/T={r}: {pe_w} vs {pe_w_ref}"
            );
            assert!(rho < 1.0, "Wilson θ=1.4 damps: |λ| = {rho}");
            // Trend (the shape of Bathe Fig. 9.3): elongation grows with Δt/T; Wilson-θ elongates more.
            assert!(pe_nm > last.0 && pe_w > last.1 && pe_w > pe_nm);
            last = (pe_nm, pe_w);
        }
        // Wilson θ = 1.4 at Δt/T = 0.05 from the hand-derived amplification matrix.
        let (pe05, _) = wilson_spectral(1.4, 0.05);
        // Hand-derived: 1.71 % for θ = 1.4, 1.80 % for θ = 1.420815.
        assert!((pe05 - 0.0171).abs() < 1e-4, "Wilson PE at 0.05 = {pe05}");
        let pe05m = measured_period(wilson, 0.05, 40) - 1.0;
        assert!(
            (pe05m - 0.0171).abs() < 2e-4,
            "measured Wilson PE at 0.05 = {pe05m}"
        );
    }

    #[test]
    fn unconditionally_stable_at_ten_periods_per_step() {
        let w = 2.0 * PI;
        let big = 10.0 * 2.0 * PI; // ωΔt at Δt/T = 10
        for scheme in [
            Scheme::NewmarkAverage,
            Scheme::SEED000_WILSON,
            Scheme::WilsonTheta { theta: 1.37 },
        ] {
            let c = StepCoefficients::new(&IntegrationParameters { dt: 10.0, scheme });
            let mut s = (1.0, 0.0, -w * w);
            let mut first = None;
            let mut max_u: f64 = 0.0;
            for _ in 0..1000 {
                s = c.step_scalar(1.0, 0.0, w * w, s, 0.0, 0.0);
                first.get_or_insert(s.0);
                max_u = max_u.max(s.0.abs());
            }
            match scheme {
                Scheme::NewmarkAverage => {
                    // No amplitude decay and no growth: energy ½u̇² + ½ω²u² stays ½ω², |u| ≤ 1.
                    let e = 0.5 * s.1 * s.1 + 0.5 * w * w * s.0 * s.0;
                    assert!(
                        (e / (0.5 * w * w) - 1.0).abs() < 1e-9,
                        "Newmark energy ratio {}",
                        e / (0.5 * w * w)
                    );
                    assert!(max_u <= 1.0 + 1e-9);
                }
                Scheme::WilsonTheta { theta } => {
                    // Spectral radius < 1 (hand-derived amplification matrix): the motion dies out…
                    let (_, rho) = wilson_spectral(theta, 10.0);
                    assert!(rho < 1.0, "θ = {theta}: spectral radius {rho}");
                    assert!(
                        s.0.abs() < 1e-6 * max_u,
                        "θ = {theta}: |u| after 1000 steps = {}",
                        s.0.abs()
                    );
                    // …after Wilson-θ's known first-step overshoot (Hilber & Hughes 1978): from the
                    // linear-acceleration relations, for ωΔt ≫ 1, u₁ → 1 − (ωΔt)²/2·(1 − 1/θ).
                    let u1 = first.unwrap();
                    let u1_ref = 1.0 - big * big / 2.0 * (1.0 - 1.0 / theta);
                    assert!(
                        (u1 / u1_ref - 1.0).abs() < 0.01,
                        "θ = {theta}: u₁ = {u1} vs {u1_ref}"
                    );
                }
            }
        }
    }

    #[test]
    fn newmark_conserves_energy_of_the_undamped_beam() {
        use crate::vbi::beam::Beam;
        let bridge = crate::config::Site::default_site().bridge;
        let beam = Beam::new(&bridge, None).unwrap();
        let n = beam.dof_count();
        let (m, k) = (beam.mass_matrix().clone(), beam.stiffness_matrix().clone());
        let integ = LinearIntegrator::new(
            m.clone(),
            DMatrix::zeros(n, n),
            k.clone(),
            IntegrationParameters {
                dt: 1.0 / 2048.0,
                scheme: Scheme::NewmarkAverage,
            },
        )
        .unwrap();
        // Release from the static shape of a mid-span point load plus a velocity kick.
        let u0 = beam.static_displacement(1.0, 1e5, 2.3);
        let v0 = DVector::from_fn(n, |i, _| 1e-3 * ((i as f64) * 0.7).sin());
        let zero = DVector::zeros(n);
        let mut s = integ.initial_state(u0, v0, &zero).unwrap();
        let energy = |s: &State| 0.5 * s.v.dot(&(&m * &s.v)) + 0.5 * s.u.dot(&(&k * &s.u));
        let e0 = energy(&s);
        for _ in 0..2000 {
            integ.step(&mut s, &zero, &zero);
        }
        assert!(
            (energy(&s) / e0 - 1.0).abs() < 1e-9,
            "energy ratio {}",
            energy(&s) / e0
        );
    }

    #[test]
    fn modal_integration_equals_full_fe_with_rayleigh_damping() {
        use crate::vbi::beam::Beam;
        // With C = αM + βK the FE equations decouple exactly in the modes, so the modal and the
        // full integration of the same scheme must agree to round-off.
        let bridge = crate::config::Site::default_site().bridge;
        let beam = Beam::new(&bridge, None).unwrap();
        let basis = beam.modal(1.0, 0.03, [1, 2]).unwrap();
        let p = IntegrationParameters {
            dt: 1.0 / 2048.0,
            scheme: Scheme::SEED000_WILSON,
        };
        let full = LinearIntegrator::new(
            beam.mass_matrix().clone(),
            beam.damping_matrix(1.0, &basis),
            beam.stiffness_matrix().clone(),
            p,
        )
        .unwrap();
        let modal = ModalIntegrator::from_basis(&basis, p).unwrap();
        let n = beam.dof_count();
        let mut sf = State::at_rest(n);
        let mut sm = State::at_rest(basis.mode_count());
        let row = beam.displacement_row(3.0);
        let phi_t = basis.shapes.transpose();
        let mut max_w: f64 = 0.0;
        for step in 0..400 {
            let x0 = 20.0 * step as f64 * p.dt;
            let x1 = 20.0 * (step + 1) as f64 * p.dt;
            let (f0, f1) = (beam.point_load(1e5, x0), beam.point_load(1e5, x1));
            full.step(&mut sf, &f0, &f1);
            modal.step(&mut sm, &(&phi_t * &f0), &(&phi_t * &f1));
            let wf = row.dot(sf.u.as_slice());
            let wm = row.dot((&basis.shapes * &sm.u).as_slice());
            max_w = max_w.max(wf.abs());
            assert!(
                (wf - wm).abs() < 1e-9 * max_w.max(1e-6),
                "step {step}: {wf} vs {wm}"
            );
        }
    }

    #[test]
    fn bad_parameters_are_errors() {
        let one = DMatrix::from_element(1, 1, 1.0);
        let bad_dt = IntegrationParameters {
            dt: 0.0,
            scheme: Scheme::NewmarkAverage,
        };
        assert!(matches!(
            LinearIntegrator::new(one.clone(), one.clone(), one.clone(), bad_dt),
            Err(IntegrateError::BadTimeStep(_))
        ));
        let bad_theta = IntegrationParameters {
            dt: 0.01,
            scheme: Scheme::WilsonTheta { theta: 0.5 },
        };
        assert!(matches!(
            LinearIntegrator::new(one.clone(), one.clone(), one.clone(), bad_theta),
            Err(IntegrateError::BadTheta(_))
        ));
        let ok = IntegrationParameters {
            dt: 0.01,
            scheme: Scheme::NewmarkAverage,
        };
        assert!(matches!(
            LinearIntegrator::new(DMatrix::zeros(2, 2), one.clone(), one, ok),
            Err(IntegrateError::Dimensions { .. })
        ));
    }
}
