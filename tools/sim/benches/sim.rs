//! Benchmarks of the simulation: design example 2 (`config/example2.toml`,
//! 2.4 s simulated, and the same scenario run on to 20 s) with the switched
//! and the averaged plant model, and the plant's step and the PLL alone.
//!
//! Targets (README): >= 20x real time switched, >= 1000x averaged, on one
//! core. Each simulation bench prints its realtime factor, simulated seconds
//! over the median wall time of one whole run (construction, stepping and
//! the report's metrics), next to criterion's own figures. The 20 s runs
//! amortise the per-run fixed costs (controller design, the diode start-up
//! before PWM, the report's FFTs), as a long simulation does.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use vsc_config::{ModelKind, SimConfig};
use vsc_control::Duty;
use vsc_plant::{Fidelity, Load, Plant, Schedule};
use vsc_sim::runner::{RunOptions, run_with};

fn example2(model: ModelKind) -> SimConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/example2.toml");
    let mut cfg = vsc_config::load_file(&path).expect("config/example2.toml loads");
    cfg.plant.fidelity = match model {
        ModelKind::Switched => Fidelity::Switched,
        ModelKind::Averaged => Fidelity::Averaged,
    };
    if let Some(sc) = cfg.scenario.as_mut() {
        sc.model = model;
    }
    cfg
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        xs[n / 2]
    } else {
        0.5 * (xs[n / 2 - 1] + xs[n / 2])
    }
}

fn simulation(c: &mut Criterion) {
    let cases = [
        ("sim_switched_example2", ModelKind::Switched, false, None),
        ("sim_averaged_example2", ModelKind::Averaged, false, None),
        (
            "sim_averaged_example2_recorded",
            ModelKind::Averaged,
            true,
            None,
        ),
        (
            "sim_switched_example2_20s",
            ModelKind::Switched,
            false,
            Some(20.0),
        ),
        (
            "sim_averaged_example2_20s",
            ModelKind::Averaged,
            false,
            Some(20.0),
        ),
    ];
    for (name, model, record, duration) in cases {
        let mut cfg = example2(model);
        if let (Some(d), Some(sc)) = (duration, cfg.scenario.as_mut()) {
            sc.duration_s = d;
        }
        let opts = RunOptions {
            record_waveforms: record,
        };
        let simulated = run_with(&cfg, &opts).expect("runs").0.simulated_s;
        let periods = simulated * cfg.controller.f_sample_hz;
        let mut per_run = Vec::new();
        let mut loop_only = Vec::new();
        c.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let start = Instant::now();
                for _ in 0..iters {
                    let (r, _) = run_with(black_box(&cfg), &opts).expect("runs");
                    loop_only.push(r.wall_s);
                    black_box(r);
                }
                let d = start.elapsed();
                per_run.push(d.as_secs_f64() / iters.max(1) as f64);
                d
            })
        });
        if per_run.is_empty() {
            continue; // filtered out
        }
        // The fastest stepping loop too: on a shared machine the median
        // carries the other load, the minimum is the code's own cost.
        let best_loop = loop_only.iter().copied().fold(f64::INFINITY, f64::min);
        let med = median(per_run);
        let med_loop = median(loop_only);
        println!(
            "{name}: {simulated} s simulated, median {:.3} ms per run: {:.0}x real time \
             ({:.1} ns per period); stepping loop alone {:.0}x ({:.1} ns per period), \
             fastest {:.0}x ({:.1} ns per period)",
            med * 1e3,
            simulated / med,
            med / periods * 1e9,
            simulated / med_loop,
            med_loop / periods * 1e9,
            simulated / best_loop,
            best_loop / periods * 1e9
        );
    }
}

fn plant_step(c: &mut Criterion) {
    // The plant alone, PWM at a steady operating point (m follows the grid
    // as it does at 960 W), one sampling period per iteration.
    for (name, fidelity) in [
        ("plant_step_switched", Fidelity::Switched),
        ("plant_step_averaged", Fidelity::Averaged),
    ] {
        let cfg = example2(ModelKind::Averaged);
        let mut p = cfg.plant;
        p.fidelity = fidelity;
        let mut plant = Plant::new(&p, 400.0, Load::Resistor { ohm: 166.67 }, Schedule::empty())
            .expect("valid plant");
        // As the simulation runs it (the averaged model's fast path is the
        // one without the energy integrals).
        plant.set_energy_accounting(false);
        let dt = p.sampling_period_s();
        let duties: Vec<Duty> = (0..400)
            .map(|k| Duty {
                m: 0.8 * (core::f64::consts::TAU * k as f64 / 400.0).cos(),
                enable: true,
            })
            .collect();
        let mut k = 0usize;
        c.bench_function(name, |b| {
            b.iter(|| {
                let d = duties[k % 400];
                k += 1;
                plant.step(black_box(d), dt);
                black_box(plant.sample())
            })
        });
    }
}

fn components(c: &mut Criterion) {
    // Parts of the control tick in isolation, for attributing its cost.
    let v: Vec<f64> = (0..400)
        .map(|k| 325.27 * (core::f64::consts::TAU * k as f64 / 400.0).cos())
        .collect();
    let mut pll = vsc_control::pll::Pll::new(
        &vsc_control::controller::PllParams {
            grid_freq_hz: 50.0,
            v1_nominal: 325.27,
        },
        50e-6,
    )
    .expect("valid");
    for x in v.iter().cycle().take(8000) {
        pll.step(*x);
    }
    let mut k = 0usize;
    c.bench_function("pll_step", |b| {
        b.iter(|| {
            pll.step(black_box(v[k % 400]));
            k += 1;
            black_box(pll.sin_cos())
        })
    });
}

criterion_group! {
    name = sims;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = simulation
}
criterion_group! {
    name = plant;
    config = Criterion::default().sample_size(30);
    targets = plant_step, components
}
criterion_main!(sims, plant);
