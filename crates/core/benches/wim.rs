//! Criterion benchmarks of the `wim` room: the whole per-event path for a 5-axle truck.
//!
//! The engine first sees one idle 1 s block (its zero levels start there, once per stream, not
//! per event); one iteration then feeds a clone of that engine the two 1 s blocks holding one
//! articulated 5-axle truck: zero tracking and triggers on all 16 channels × 1024 samples, then
//! for the event the cross-talk check, FAD axle detection, speed, strain Moses (with the
//! ghost-axle pass), the free-vibration fit and acceleration Moses. Events per second = 1 / time
//! per iteration. Target (issue 3): ≥ 2,000 events/s on one core. `event_5_axle_truck_equalised`
//! is the same with the site declaring its logger's 35 Hz low-pass (`[wim] logger_lowpass`) and
//! the blocks written through that low-pass (`vbi::logger`, as such a logger writes them): each
//! event's FAD pair is then equalised (`signal::equalise`) before the detector.

use bridgewatch_core::config::{LoggerLowpass, LowpassKind, Site};
use bridgewatch_core::model::NS_PER_S;
use bridgewatch_core::wim::testkit::{self, SynthParams};
use bridgewatch_core::wim::{WimEngine, WimOutput};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;

fn per_event(c: &mut Criterion) {
    let mut g = c.benchmark_group("wim");
    g.throughput(Throughput::Elements(1));
    let mut declared = Site::default_site();
    declared.wim.logger_lowpass = Some(LoggerLowpass {
        kind: LowpassKind::Butterworth,
        order: 4,
        cutoff_hz: 35.0,
    });
    for (name, site, low_passed) in [
        ("event_5_axle_truck", Site::default_site(), false),
        ("event_5_axle_truck_equalised", declared, true),
    ] {
        bench_site(&mut g, name, &site, low_passed);
    }
    g.finish();
}

fn bench_site(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    site: &Site,
    low_passed: bool,
) {
    let t0 = 1_400_000_000 * NS_PER_S;
    let truth = testkit::artic5(0, 1, t0 + 1_200_000_000, 22.0);
    let mut blocks = testkit::render(site, &SynthParams::default(), &[truth], t0, 0, 3);
    if low_passed {
        // The logger's 4th-order 35 Hz Butterworth, the filter the site declares.
        let mut sim = bridgewatch_core::config::Config::default_config().simulator;
        sim.hazards.antialias = Some(bridgewatch_core::config::simulator::AntiAliasConfig {
            cutoff_hz: 35.0,
            order: 4,
        });
        let mut stage = bridgewatch_core::vbi::logger::LoggerStage::new(site, &sim)
            .expect("logger stage")
            .expect("a filter");
        for b in &mut blocks {
            let mut s: Vec<Vec<f32>> = b.channels.iter().map(|c| c.samples.clone()).collect();
            stage.apply(&mut s);
            for (c, x) in b.channels.iter_mut().zip(s) {
                c.samples = x;
            }
        }
    }
    let mut engine = WimEngine::new(site, None).expect("engine");
    assert!(
        engine.push_block(&blocks[0]).is_empty(),
        "the first block is idle"
    );
    g.bench_function(name, |b| {
        b.iter(|| {
            let mut e = engine.clone();
            let mut n = 0;
            for blk in &blocks[1..] {
                n += e
                    .push_block(black_box(blk))
                    .iter()
                    .filter(|o| matches!(o, WimOutput::Vehicle { .. }))
                    .count();
            }
            n += e.flush().len();
            assert_eq!(n, 1);
            n
        })
    });
}

criterion_group!(group, per_event);
criterion_main!(group);
