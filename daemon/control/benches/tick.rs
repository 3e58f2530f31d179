//! Benchmarks of the control core: one full control tick (PLL + current
//! loop + DC-bus loop at its rate), a 200-point design sweep, and the
//! redesign a remote set of Vo_ref makes (`DesignReport::retuned`: the
//! design, its feasibility check with the sampled-loop simulation against
//! the trips, and its report), which the params queryable answers with.
//!
//! Targets (README): tick <= 200 ns; 200-point sweep < 1 s; a redesign
//! well inside a queryable's answer (tens of ms).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use vsc_control::controller::{CurrentLoopParams, PllParams};
use vsc_control::design::{self, Bandwidth, DcBusPlant, DesignSpec, Margin, Scheme};
use vsc_control::feasibility::{self, LoopContext};
use vsc_control::report::DesignReport;
use vsc_control::{Controller, ControllerParams, Samples, analysis};

fn plant() -> DcBusPlant {
    DcBusPlant {
        v1_peak: 230.0 * core::f64::consts::SQRT_2,
        vo_ref: 400.0,
        co: 1.1e-3,
        grid_freq_hz: 50.0,
    }
}

fn params() -> ControllerParams {
    let d = design::design(&DesignSpec {
        scheme: Scheme::Improved,
        margin: Margin::PhaseMarginDeg(45.0),
        bandwidth: Bandwidth::NaturalFreqHz(12.93),
        plant: plant(),
    })
    .expect("design example 2");
    ControllerParams {
        f_sample_hz: 20_000.0,
        voltage_divider: 5,
        dc_bus: d,
        vo_ref_v: 400.0,
        q_ref_var: 0.0,
        ip_limit_a: 12.0,
        current: CurrentLoopParams {
            ls_h: 8.2e-3,
            rs_ohm: 0.68,
            bandwidth_hz: 1000.0,
            grid_freq_hz: 50.0,
            harmonics: [false; 3],
            feedforward: true,
        },
        pll: PllParams {
            grid_freq_hz: 50.0,
            v1_nominal: 230.0 * core::f64::consts::SQRT_2,
        },
    }
}

fn tick(c: &mut Criterion) {
    // A periodic grid, 400 samples per cycle, precomputed so the bench
    // measures the controller only. 5 consecutive ticks = one voltage-loop
    // period; the figure quoted is per tick.
    let samples: Vec<Samples> = (0..400)
        .map(|k| {
            let th = core::f64::consts::TAU * k as f64 / 400.0;
            Samples {
                v_s: 325.27 * th.cos(),
                i_s: 5.9 * th.cos(),
                v_o: 400.0 + 3.5 * (2.0 * th).sin(),
            }
        })
        .collect();
    for (name, harmonics) in [
        ("control_tick", [false; 3]),
        ("control_tick_h357", [true; 3]),
    ] {
        let mut p = params();
        p.current.harmonics = harmonics;
        let mut ctl = Controller::new(&p).expect("valid params");
        ctl.set_enabled(true);
        // Lock the PLL first.
        for s in samples.iter().cycle().take(20 * 400) {
            ctl.step(s);
        }
        let mut k = 0usize;
        c.bench_function(name, |b| {
            b.iter(|| {
                let s = &samples[k % 400];
                k += 1;
                black_box(ctl.step(black_box(s)))
            })
        });
    }
}

fn sweep(c: &mut Criterion) {
    // Fig. 8/9 style: 200 bandwidths, each designed and analysed (%I3, max
    // deviation, ITAE over 5 s).
    c.bench_function("design_sweep_200", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for i in 0..200 {
                let f = 1.0 + 24.0 * i as f64 / 199.0;
                let d = design::design(&DesignSpec {
                    scheme: if i % 2 == 0 {
                        Scheme::Improved
                    } else {
                        Scheme::Conventional
                    },
                    margin: Margin::PhaseMarginDeg(45.0),
                    bandwidth: Bandwidth::NaturalFreqHz(f),
                    plant: plant(),
                })
                .expect("valid");
                acc += analysis::i3_percent(&d).unwrap_or(0.0);
                acc += analysis::max_deviation(&d, 1000.0);
                acc += analysis::itae(&d, 1000.0);
            }
            black_box(acc)
        })
    });
}

fn retune(c: &mut Criterion) {
    // Example 2's design in the daemon's default loop context (20 kHz, a
    // DC-bus tick every 5th sample, full topology, the 960 W full load).
    let d = params().dc_bus;
    let ctx = LoopContext {
        ts_s: 5.0 / 20_000.0,
        delay_periods: 0,
        ip_limit_a: 12.0,
        current_bandwidth_hz: 1000.0,
        load_ohm: 166.67,
        vo_max_v: 480.0,
        vo_min_v: 260.215,
    };
    let report = feasibility::check(&d, &ctx)
        .map(|f| DesignReport::new(d, f).expect("analysable"))
        .expect("example 2 is feasible");
    let mut v = 380.0;
    c.bench_function("retune_vo_ref_with_trip_check", |b| {
        b.iter(|| {
            v = if v >= 440.0 { 380.0 } else { v + 1.0 };
            black_box(report.retuned(&report.retune_at(black_box(v)), &ctx))
                .expect("a feasible setpoint")
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = tick, sweep, retune
}
criterion_main!(benches);
