//! Benchmarks of the control core: one full control tick (PLL + current
//! loop + DC-bus loop at its rate) and a 200-point design sweep.
//!
//! Targets (README): tick <= 200 ns; 200-point sweep < 1 s.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use vsc_control::controller::{CurrentLoopParams, PllParams};
use vsc_control::design::{self, Bandwidth, DcBusPlant, DesignSpec, Margin, Scheme};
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

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = tick, sweep
}
criterion_main!(benches);
