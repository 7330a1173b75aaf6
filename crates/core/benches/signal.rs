//! Criterion benchmarks of the `signal` room on a 4 s event at 512 Hz (2048 samples), the size
//! of one vehicle crossing of the default site: EMD and CWT (issue 6 target: each well under
//! 10 ms), the Savitzky–Golay second derivative and the FAD-pair cross-correlation.
//!
//! Run: `cargo bench --bench signal -- --warm-up-time 1 --measurement-time 3`.

use std::f64::consts::PI;
use std::hint::black_box;

use bridgewatch_core::signal::cwt::{CwtParams, Wavelet, cwt};
use bridgewatch_core::signal::emd::{EmdParams, emd};
use bridgewatch_core::signal::savgol::{SavGolParams, SavitzkyGolay};
use bridgewatch_core::signal::xcorr::{XcorrParams, xcorr_peak};
use criterion::{Criterion, criterion_group, criterion_main};

const FS: f64 = 512.0;
const N: usize = 2048;

/// A crossing-like acceleration: a 32.9 Hz mode with a slow beat, a 5 Hz quasi-static swell and
/// deterministic pseudo-noise.
fn event() -> Vec<f64> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    (0..N)
        .map(|i| {
            let t = i as f64 / FS;
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let noise = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            (2.0 * PI * 32.9 * t).sin() * (1.0 + 0.3 * (2.0 * PI * 0.7 * t).cos())
                + 0.8 * (2.0 * PI * 5.0 * t).sin()
                + 0.1 * noise
        })
        .collect()
}

/// A FAD-like strain pulse train and the same delayed by 17.4 samples.
fn fad_pair() -> (Vec<f64>, Vec<f64>) {
    let pulse = |c: f64| -> Vec<f64> {
        (0..N)
            .map(|i| {
                let u = (i as f64 - c) / 9.0;
                (-0.5 * u * u).exp() + 0.6 * (-0.5 * ((i as f64 - c - 180.0) / 9.0).powi(2)).exp()
            })
            .collect()
    };
    (pulse(800.0), pulse(817.4))
}

fn benches(c: &mut Criterion) {
    let x = event();
    c.bench_function("emd 4 s @ 512 Hz (default params)", |b| {
        b.iter(|| emd(black_box(&x), EmdParams::default()).unwrap())
    });
    let mlp = CwtParams::log_spaced(Wavelet::littlewood_paley(), 2.0, 100.0, 64).with_padding(256);
    c.bench_function("cwt MLP 64 scales 4 s @ 512 Hz", |b| {
        b.iter(|| cwt(black_box(&x), FS, &mlp).unwrap())
    });
    let morlet = CwtParams::log_spaced(Wavelet::morlet(), 2.0, 100.0, 64).with_padding(256);
    c.bench_function("cwt Morlet 64 scales 4 s @ 512 Hz", |b| {
        b.iter(|| cwt(black_box(&x), FS, &morlet).unwrap())
    });
    c.bench_function("cwt MLP 64 scales + normalise + ridge", |b| {
        b.iter(|| {
            cwt(black_box(&x), FS, &mlp)
                .unwrap()
                .normalised()
                .ridge(1.0)
        })
    });
    let sg = SavitzkyGolay::new(SavGolParams::default(), 2, FS).unwrap();
    c.bench_function("savgol 2nd derivative (15, 6) 4 s @ 512 Hz", |b| {
        b.iter(|| sg.apply(black_box(&x)).unwrap())
    });
    let (a, d) = fad_pair();
    let p = XcorrParams::new(-256, 256);
    c.bench_function("xcorr peak ±256 lags 4 s @ 512 Hz", |b| {
        b.iter(|| xcorr_peak(black_box(&a), black_box(&d), p).unwrap())
    });
}

criterion_group!(group, benches);
criterion_main!(group);
