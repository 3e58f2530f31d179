//! Integrator convergence: halving the maximum substep changes the state
//! negligibly, and the two fidelities agree on the averaged behaviour.

mod common;

use common::{params, run_open_loop};
use vsc_plant::{Event, Fidelity, GridParams, Load, Schedule};

/// Table 7 grid and a load step inside the run so events are covered too.
fn schedule() -> Schedule {
    Schedule::new(vec![
        (0.03001, Event::SetLoad(Load::ConstantPower { w: 700.0 })),
        (0.06, Event::GridScale(0.9)),
    ])
    .expect("valid")
}

fn final_state(fidelity: Fidelity, h: f64) -> (f64, f64) {
    let mut p = params(fidelity, h);
    p.grid = GridParams::table7();
    let plant = run_open_loop(&p, 2000, schedule()); // 0.1 s
    let s = plant.sample();
    (s.i_s, s.v_o)
}

#[test]
fn halving_the_substep_changes_the_state_negligibly() {
    for fidelity in [Fidelity::Switched, Fidelity::Averaged] {
        let hs = [50e-6, 25e-6, 12.5e-6, 6.25e-6];
        let states: Vec<(f64, f64)> = hs.iter().map(|&h| final_state(fidelity, h)).collect();
        for w in 0..hs.len() - 1 {
            let (a, b) = (states[w], states[w + 1]);
            println!(
                "{fidelity:?}: h {:.2e} -> {:.2e}: |di| = {:.2e} A, |dv| = {:.2e} V",
                hs[w],
                hs[w + 1],
                (a.0 - b.0).abs(),
                (a.1 - b.1).abs()
            );
        }
        // From the default (12.5 us) to 6.25 us.
        let (a, b) = (states[2], states[3]);
        assert!((a.0 - b.0).abs() < 1e-6, "{fidelity:?} i: {a:?} {b:?}");
        assert!((a.1 - b.1).abs() < 1e-6, "{fidelity:?} v: {a:?} {b:?}");
        // Even one RK4 substep per sampling period is accurate to 1e-4.
        let (a, b) = (states[0], states[3]);
        assert!((a.0 - b.0).abs() < 1e-4 && (a.1 - b.1).abs() < 1e-4);
    }
}

#[test]
fn switched_and_averaged_models_agree_on_the_averages() {
    let s = final_state(Fidelity::Switched, 12.5e-6);
    let a = final_state(Fidelity::Averaged, 12.5e-6);
    println!("after 0.1 s: switched {s:?}, averaged {a:?}");
    // The samples of the switched model are ripple-free, so they track the
    // averaged model; the bus sits lower by the extra Rs loss of the ripple:
    // ripple ~0.3 A peak about the mean, ~0.15 A rms, 0.68 ohm -> ~15 mW,
    // over 0.1 s ~1.5 mJ = Co v dv -> dv ~ 3.4 mV.
    let dv = a.1 - s.1;
    assert!(dv > 1e-3 && dv < 1e-2, "v: {s:?} vs {a:?}");
    assert!((s.0 - a.0).abs() < 1e-3, "i: {s:?} vs {a:?}");
}
