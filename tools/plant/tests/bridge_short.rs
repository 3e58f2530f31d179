//! The AC-side bridge short ([`Event::BridgeShort`]) in both fidelities:
//! the grid drives the line current through `Ls`, `Rs` alone (a real
//! overcurrent within a fraction of a millisecond), whatever the PWM does;
//! and a grid swell (`GridScale` > 1) raises the grid voltage.

use vsc_control::Duty;
use vsc_plant::{Event, Fidelity, Load, Plant, PlantParams, Schedule};

const TS: f64 = 50e-6;

fn params(fidelity: Fidelity) -> PlantParams {
    PlantParams {
        fidelity,
        ..PlantParams::table1()
    }
}

/// `Ls di/dt = Vp cos(w t) - Rs i`, `i(0) = 0`, in closed form.
fn short_current(p: &PlantParams, t: f64) -> f64 {
    let vp = p.grid.peak_v();
    let w = core::f64::consts::TAU * p.grid.f_hz;
    let (ls, rs) = (p.ls_h, p.rs_ohm);
    let z = (rs * rs + (w * ls) * (w * ls)).sqrt();
    let phi = (w * ls).atan2(rs);
    vp / z * ((w * t - phi).cos() - (-t * rs / ls).exp() * phi.cos())
}

#[test]
fn shorted_bridge_current_follows_the_grid_through_the_reactor() {
    for fidelity in [Fidelity::Switched, Fidelity::Averaged] {
        for duty in [
            Duty {
                m: 0.0,
                enable: false,
            },
            Duty {
                m: 0.7,
                enable: true,
            },
        ] {
            let p = params(fidelity);
            // v_o above the grid peak: without the short no diode conducts.
            let mut plant = Plant::new(&p, 400.0, Load::Open, Schedule::empty()).expect("valid");
            plant.apply(Event::BridgeShort(true)).expect("valid");
            assert!(plant.state().bridge_short);
            let vs0 = plant.sample().v_s;
            assert!((vs0 - p.grid.peak_v()).abs() < 1e-9, "starts at the peak");
            plant.step(duty, TS);
            // di/dt at the start = v_s / Ls (Rs i is still ~0).
            let didt = plant.sample().i_s / TS;
            let want = vs0 / p.ls_h;
            assert!(
                (didt - want).abs() < 0.005 * want,
                "{fidelity:?} {duty:?}: di/dt {didt:.1} A/s, v_s/Ls {want:.1} A/s"
            );
            let mut crossed_30a = None;
            for k in 1..=20 {
                if k > 1 {
                    plant.step(duty, TS);
                }
                let t = k as f64 * TS;
                let i = plant.sample().i_s;
                let exact = short_current(&p, t);
                assert!(
                    (i - exact).abs() < 1e-6 * exact.abs().max(1.0),
                    "{fidelity:?} {duty:?} t = {t}: i_s {i} A, exact {exact} A"
                );
                if i > 30.0 && crossed_30a.is_none() {
                    crossed_30a = Some(t);
                }
                // No current reaches the open DC bus.
                assert_eq!(plant.sample().v_o, 400.0);
            }
            let i_1ms = plant.sample().i_s;
            println!(
                "{fidelity:?} {duty:?}: i_s {i_1ms:.2} A after 1 ms of short, > 30 A from {:?} s",
                crossed_30a
            );
            assert!(i_1ms > 35.0 && i_1ms < 40.0, "{i_1ms} A after 1 ms");
            assert!(crossed_30a.is_some_and(|t| t < 0.85e-3));
            // Removing the short: the PWM acts again (here m = 0.7 pushes
            // the current down, diodes return it through the bus).
            plant.apply(Event::BridgeShort(false)).expect("valid");
            assert!(!plant.state().bridge_short);
            plant.step(duty, TS);
            assert!(plant.sample().v_o > 400.0, "current reaches the bus again");
        }
    }
}

#[test]
fn energy_balance_holds_through_a_short() {
    let p = params(Fidelity::Switched);
    let mut plant =
        Plant::new(&p, 400.0, Load::Resistor { ohm: 166.67 }, Schedule::empty()).expect("valid");
    let duty = Duty {
        m: 0.5,
        enable: true,
    };
    for k in 0..400 {
        if k == 100 {
            plant.apply(Event::BridgeShort(true)).expect("valid");
        }
        if k == 140 {
            plant.apply(Event::BridgeShort(false)).expect("valid");
        }
        plant.step(duty, TS);
    }
    let e = plant.state().energy;
    assert!(e.residual_j().abs() < 1e-6, "residual {} J", e.residual_j());
}

#[test]
fn grid_swell_raises_the_grid_voltage() {
    for fidelity in [Fidelity::Switched, Fidelity::Averaged] {
        let p = params(fidelity);
        let mut plant = Plant::new(&p, 600.0, Load::Open, Schedule::empty()).expect("valid");
        plant.apply(Event::GridScale(1.3)).expect("swell in range");
        assert_eq!(plant.state().grid_scale, 1.3);
        let mut peak = 0.0f64;
        for _ in 0..400 {
            plant.step(Duty::default(), TS);
            peak = peak.max(plant.sample().v_s.abs());
        }
        let want = 1.3 * p.grid.peak_v();
        assert!(
            (peak - want).abs() < 0.001 * want,
            "peak {peak} V, want {want} V"
        );
        assert!(
            plant.apply(Event::GridScale(2.5)).is_err(),
            "above 2 refused"
        );
    }
}
