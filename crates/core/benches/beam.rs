//! Criterion benchmarks of the FE bridge (`vbi::beam`) and the integrators (`vbi::integrate`).
//!
//! They show the costs the coupled simulator pays: building a beam when local damage changes
//! (target < 5 ms for 60 DOFs), a modal basis for a new global stiffness factor, the O(1)
//! interpolation rows, and one integration step of the full FE system.

use std::hint::black_box;

use bridgewatch_core::config::Site;
use bridgewatch_core::vbi::beam::Beam;
use bridgewatch_core::vbi::integrate::{
    IntegrationParameters, LinearIntegrator, ModalIntegrator, Scheme, State,
};
use criterion::{Criterion, criterion_group, criterion_main};

fn benches(c: &mut Criterion) {
    let bridge = Site::default_site().bridge;
    let mut factors = vec![1.0; 30];
    factors[14] = 0.7;
    c.bench_function("beam_new_60dof_damaged", |b| {
        b.iter(|| Beam::new(black_box(&bridge), Some(black_box(&factors))).unwrap())
    });
    let beam = Beam::new(&bridge, None).unwrap();
    c.bench_function("beam_modal_new_factor", |b| {
        b.iter(|| beam.modal(black_box(0.97), 0.03, [1, 2]).unwrap())
    });
    let u: Vec<f64> = (0..beam.dof_count()).map(|i| (i as f64).sin()).collect();
    c.bench_function("beam_curvature_row_dot", |b| {
        let mut x = 0.0;
        b.iter(|| {
            x = (x + 0.0137) % 6.0;
            beam.curvature_row(black_box(x)).dot(&u)
        })
    });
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
    let f0 = beam.point_load(1e5, 2.0);
    let f1 = beam.point_load(1e5, 2.01);
    c.bench_function("linear_integrator_step_60dof", |b| {
        let mut s = State::at_rest(beam.dof_count());
        b.iter(|| full.step(&mut s, black_box(&f0), black_box(&f1)))
    });
    let modal = ModalIntegrator::from_basis(&basis, p).unwrap();
    let (q0, q1) = (
        basis.shapes.transpose() * &f0,
        basis.shapes.transpose() * &f1,
    );
    c.bench_function("modal_integrator_step_60modes", |b| {
        let mut s = State::at_rest(basis.mode_count());
        b.iter(|| modal.step(&mut s, black_box(&q0), black_box(&q1)))
    });
}

criterion_group!(group, benches);
criterion_main!(group);
