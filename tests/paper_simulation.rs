//! The switched and averaged simulations of design examples 1-4 against the
//! paper's Tables 2 and 3 and section 6 (Fig. 11): the controller code the
//! daemon runs, stepped at 20 kHz / 4 kHz against the plant model.

use std::sync::OnceLock;

use vsc_config::{ModelKind, SimConfig};
use vsc_plant::Fidelity;
use vsc_sim::SimReport;
use vsc_tests::config_path;

/// Paper Table 2: max bus-voltage deviation for the 960 W step [V].
const TABLE2_DEV: [f64; 4] = [43.2, 23.1, 23.1, 37.4];
/// Paper Table 3: simulated %I3 at 960 W.
const TABLE3_I3: [f64; 4] = [2.07, 1.96, 3.85, 1.94];

fn example(ex: usize, model: ModelKind) -> SimConfig {
    let mut cfg = vsc_config::load_file(&config_path(&format!("example{ex}.toml")))
        .expect("example configs are valid");
    cfg.scenario.as_mut().expect("has a scenario").model = model;
    cfg.plant.fidelity = match model {
        ModelKind::Switched => Fidelity::Switched,
        ModelKind::Averaged => Fidelity::Averaged,
    };
    cfg
}

/// Each example runs once per model; the tests share the reports.
fn report(ex: usize, model: ModelKind) -> &'static SimReport {
    static CELLS: [[OnceLock<SimReport>; 2]; 4] = [
        [OnceLock::new(), OnceLock::new()],
        [OnceLock::new(), OnceLock::new()],
        [OnceLock::new(), OnceLock::new()],
        [OnceLock::new(), OnceLock::new()],
    ];
    let m = match model {
        ModelKind::Switched => 0,
        ModelKind::Averaged => 1,
    };
    CELLS[ex - 1][m].get_or_init(|| vsc_sim::run(&example(ex, model)).expect("runs").0)
}

fn check_harmonics(model: ModelKind) {
    for ex in 1..=4 {
        let h = &report(ex, model).harmonics;
        let want = TABLE3_I3[ex - 1];
        assert!(
            (h.i3_percent - want).abs() <= 0.3,
            "example {ex} {model:?}: %I3 = {:.3}, paper Table 3 {want} +- 0.3",
            h.i3_percent
        );
        for (order, v) in [(5, h.i5_percent), (7, h.i7_percent), (9, h.i9_percent)] {
            assert!(v < 0.3, "example {ex} {model:?}: %I{order} = {v:.3} >= 0.3");
        }
    }
}

fn check_deviation(model: ModelKind) {
    for ex in 1..=4 {
        let r = report(ex, model);
        let d = r.disconnect.expect("disconnect measured").deviation_v;
        let want = TABLE2_DEV[ex - 1];
        assert!(
            (d - want).abs() <= 0.08 * want,
            "example {ex} {model:?}: deviation at disconnect {d:.2} V, Table 2 {want} V +- 8 %"
        );
        // Connecting a resistor is a softer step (its power falls with v_o).
        let c = r.connect.expect("connect measured").deviation_v;
        assert!(
            c > 0.5 * d && c <= d * 1.02,
            "example {ex}: connect {c:.2} V vs disconnect {d:.2} V"
        );
    }
}

fn check_settling(model: ModelKind) {
    let s = |ex| {
        report(ex, model)
            .disconnect
            .and_then(|m| m.settling_s)
            .unwrap_or_else(|| panic!("example {ex} {model:?} did not settle"))
    };
    let (s1, s2) = (s(1), s(2));
    assert!(
        s2 < 0.1,
        "{model:?}: example 2 settles in {s2:.3} s, paper about 0.07 s, want < 0.1 s"
    );
    assert!(
        s1 > 0.25,
        "{model:?}: example 1 settles in {s1:.3} s, paper > 0.3 s, want > 0.25 s"
    );
    assert!(
        s1 >= 3.0 * s2,
        "{model:?}: example 1 {s1:.3} s is not 3x example 2 {s2:.3} s"
    );
}

fn check_mean_ip_ref(model: ModelKind) {
    let i1 = report(1, model).mean_ip_ref_a;
    let i2 = report(2, model).mean_ip_ref_a;
    assert!(
        (i1 - 5.97).abs() <= 0.05,
        "{model:?}: example 1 mean i_p,ref {i1:.3} A, paper 5.971 A +- 0.05"
    );
    assert!(
        i1 > i2,
        "{model:?}: example 1 mean i_p,ref {i1:.3} A not above example 2's {i2:.3} A"
    );
}

#[test]
fn switched_harmonics_match_table3() {
    check_harmonics(ModelKind::Switched);
}

#[test]
fn averaged_harmonics_match_table3() {
    check_harmonics(ModelKind::Averaged);
}

#[test]
fn switched_disconnect_deviation_matches_table2() {
    check_deviation(ModelKind::Switched);
}

#[test]
fn averaged_disconnect_deviation_matches_table2() {
    check_deviation(ModelKind::Averaged);
}

#[test]
fn switched_settling_improved_is_fast_conventional_slow() {
    check_settling(ModelKind::Switched);
}

#[test]
fn averaged_settling_improved_is_fast_conventional_slow() {
    check_settling(ModelKind::Averaged);
}

#[test]
fn switched_mean_ip_ref_shows_the_extra_reactive_loss() {
    check_mean_ip_ref(ModelKind::Switched);
}

#[test]
fn averaged_mean_ip_ref_shows_the_extra_reactive_loss() {
    check_mean_ip_ref(ModelKind::Averaged);
}

#[test]
fn bus_is_regulated_in_steady_state() {
    for ex in 1..=4 {
        for model in [ModelKind::Switched, ModelKind::Averaged] {
            let r = report(ex, model);
            assert!(
                (r.vo_mean_v - 400.0).abs() < 0.5,
                "example {ex} {model:?}: mean v_o {:.2}",
                r.vo_mean_v
            );
            // Ripple from eq. 9: V1 I1 / (4 ws Co Vo) amplitude, about 7 V p-p at 1.1 mF.
            let i1 = r.harmonics.i1_peak_a;
            let expect_pp =
                2.0 * 325.27 * i1 / (4.0 * 100.0 * std::f64::consts::PI * r.co_f * 400.0);
            assert!(
                (r.vo_ripple_pp_v - expect_pp).abs() < 0.15 * expect_pp,
                "example {ex} {model:?}: ripple {:.2} V p-p, eq. 9 gives {expect_pp:.2}",
                r.vo_ripple_pp_v
            );
            // Power balance: grid power = load + copper loss (0.68 ohm).
            let loss = 0.5 * i1 * i1 * 0.68;
            assert!(
                (r.grid_p_w - 960.0 - loss).abs() < 3.0,
                "example {ex} {model:?}: P = {:.1} W, expected {:.1}",
                r.grid_p_w,
                960.0 + loss
            );
        }
    }
}

#[test]
fn halving_the_switched_substep_changes_i3_by_less_than_0_02_pp() {
    let base = example(2, ModelKind::Switched);
    let h = base.plant.max_substep_s;
    let mut fine = base.clone();
    fine.plant.max_substep_s = h / 2.0;
    let a = vsc_sim::run(&base).expect("runs").0.harmonics.i3_percent;
    let b = vsc_sim::run(&fine).expect("runs").0.harmonics.i3_percent;
    assert!(
        (a - b).abs() < 0.02,
        "%I3 {a:.4} at {h:e} s vs {b:.4} at half the step"
    );
}

#[test]
fn reactive_power_does_not_change_i3() {
    // Eqs. 19-20 and Table 6: the third harmonic depends on G_vl only.
    for ex in [1, 2] {
        let cfg = example(ex, ModelKind::Averaged);
        let run = |p, q| {
            vsc_sim::run(&vsc_sim::scenarios::table6_variant(&cfg, p, q, false))
                .expect("runs")
                .0
        };
        for p in [0.0, 960.0] {
            let q0 = run(960.0, 0.0).harmonics.i3_percent;
            let r = run(p, 1000.0);
            assert!(
                (r.harmonics.i3_percent - q0).abs() <= 0.2,
                "example {ex} P={p}: %I3 {:.3} with Q=1000 var vs {q0:.3} with Q=0",
                r.harmonics.i3_percent
            );
            assert!(
                (r.grid_q_var - 1000.0).abs() < 50.0,
                "example {ex} P={p}: Q delivered {:.0} var, set 1000",
                r.grid_q_var
            );
        }
    }
}
