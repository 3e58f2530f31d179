//! Behaviour: the DC-bus controller design and its analysis reproduce the
//! paper's numbers (sections 3-5: eqs. 12-32, Tables 1-2, Figs 6-10).
//!
//! Reference values were computed independently (scipy) by the lead from the
//! paper's equations; tolerances are the paper's printed precision.

use vsc_control::analysis::{
    self, ClosedLoop, ITAE_HORIZON_S, PowerStep, StepMethod, conventional_max_deviation_closed_form,
};
use vsc_control::design::{
    self, Bandwidth, DcBusDesign, DcBusPlant, DesignError, DesignSpec, Margin, Scheme,
    beta_from_phase_margin, xi_from_phase_margin,
};

/// Table 1.
fn plant(co: f64) -> DcBusPlant {
    DcBusPlant {
        v1_peak: 230.0 * core::f64::consts::SQRT_2,
        vo_ref: 400.0,
        co,
        grid_freq_hz: 50.0,
    }
}

fn make(scheme: Scheme, pm_deg: f64, bandwidth: Bandwidth, co: f64) -> DcBusDesign {
    design::design(&DesignSpec {
        scheme,
        margin: Margin::PhaseMarginDeg(pm_deg),
        bandwidth,
        plant: plant(co),
    })
    .expect("valid paper design")
}

fn at_hz(scheme: Scheme, f_n: f64, co: f64) -> DcBusDesign {
    make(scheme, 45.0, Bandwidth::NaturalFreqHz(f_n), co)
}

fn within(what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, want {want} +- {tol}"
    );
}

fn slope_db_per_decade(cl: &ClosedLoop, w: f64) -> f64 {
    20.0 * (cl.magnitude(10.0 * w) / cl.magnitude(w)).log10()
}

#[test]
fn section5_beta_and_xi_from_phase_margin() {
    within("beta(45)", beta_from_phase_margin(45.0), 5.83, 0.005);
    within("beta(60)", beta_from_phase_margin(60.0), 13.9, 0.05);
    within(
        "beta(60) scipy",
        beta_from_phase_margin(60.0),
        13.928,
        0.005,
    );
    within("xi(45)", xi_from_phase_margin(45.0), 0.42, 0.005);
    within("xi(60)", xi_from_phase_margin(60.0), 0.61, 0.005);
}

#[test]
fn fig6_natural_frequency_for_two_percent_i3() {
    let cases = [
        (Scheme::Conventional, 45.0, 4.74, 4.76),
        (Scheme::Improved, 45.0, 12.91, 12.94),
        (Scheme::Conventional, 60.0, 3.25, 3.28),
        (Scheme::Improved, 60.0, 10.52, 10.55),
    ];
    for (scheme, pm, lo, hi) in cases {
        let d = make(scheme, pm, Bandwidth::TargetI3Percent(2.0), 1.1e-3);
        let f = d.natural_freq_hz();
        assert!((lo..=hi).contains(&f), "{scheme:?} PM {pm}: f_n = {f} Hz");
        let i3 = analysis::i3_percent(&d).unwrap();
        within("I3 at the solved bandwidth", i3, 2.0, 1e-9);
        // The improved scheme reaches a higher bandwidth at the same I3.
    }
    let conv = make(
        Scheme::Conventional,
        45.0,
        Bandwidth::TargetI3Percent(2.0),
        1.1e-3,
    );
    let imp = make(
        Scheme::Improved,
        45.0,
        Bandwidth::TargetI3Percent(2.0),
        1.1e-3,
    );
    assert!(imp.omega_n > 2.5 * conv.omega_n);
}

#[test]
fn table2_design_examples_at_960_w() {
    // (scheme, f_n, Co, deviation [V], tol, I3 [%], tol)
    let rows = [
        (Scheme::Conventional, 4.75, 1.1e-3, 43.167, 0.3, 2.003, 0.02),
        (Scheme::Improved, 12.93, 1.1e-3, 23.129, 0.3, 2.004, 0.02),
        (Scheme::Conventional, 8.85, 1.1e-3, 23.169, 0.3, 3.760, 0.02),
        (Scheme::Improved, 12.93, 0.68e-3, 37.415, 0.3, 2.004, 0.02),
    ];
    let paper_dev = [43.2, 23.1, 23.1, 37.4];
    let paper_i3 = [2.0, 2.0, 3.76, 2.0];
    for (k, (scheme, f_n, co, dev, dev_tol, i3, i3_tol)) in rows.into_iter().enumerate() {
        // As `DesignReport::table2` makes the row of the design in force.
        let d = at_hz(scheme, f_n, co);
        let row = design::Table2Row::of(
            &d,
            analysis::max_deviation(&d, vsc_control::report::TABLE2_STEP_W),
            analysis::i3_percent(&d).unwrap(),
        );
        within(
            &format!("ex{} deviation", k + 1),
            row.delta_vo_max,
            dev,
            dev_tol,
        );
        within(
            &format!("ex{} paper deviation", k + 1),
            row.delta_vo_max,
            paper_dev[k],
            0.3,
        );
        within(&format!("ex{} I3", k + 1), row.i3_percent, i3, i3_tol);
        within(
            &format!("ex{} paper I3", k + 1),
            row.i3_percent,
            paper_i3[k],
            0.02,
        );
        within("omega_n", row.omega_n, core::f64::consts::TAU * f_n, 1e-9);
        assert_eq!(row.co, co);
    }
}

#[test]
fn fig8_deviation_and_fig9_itae_at_1_kw() {
    let conv = at_hz(Scheme::Conventional, 4.75, 1.1e-3);
    let imp = at_hz(Scheme::Improved, 12.93, 1.1e-3);
    let sc = PowerStep::new(&conv, 1000.0).unwrap();
    let si = PowerStep::new(&imp, 1000.0).unwrap();
    within(
        "point A deviation",
        sc.max_deviation().value_v.abs(),
        44.966,
        0.05,
    );
    within(
        "point B deviation",
        si.max_deviation().value_v.abs(),
        24.093,
        0.05,
    );
    within("paper point A", sc.max_deviation().value_v.abs(), 45.0, 0.1);
    within("paper point B", si.max_deviation().value_v.abs(), 24.1, 0.1);
    // A load step pulls the bus down.
    assert!(sc.max_deviation().value_v < 0.0 && si.max_deviation().value_v < 0.0);

    let ia = sc.itae(ITAE_HORIZON_S).unwrap();
    let ib = si.itae(ITAE_HORIZON_S).unwrap();
    within("ITAE point A", ia, 0.3504, 0.01);
    within("ITAE point A, paper", ia, 0.35, 0.01);
    within("ITAE point B", ib, 0.02302, 0.0005);
    assert!(ia / ib >= 14.0, "ratio {}", ia / ib);
    within("ITAE ratio (paper: about 15)", ia / ib, 15.2, 0.3);
}

#[test]
fn conventional_deviation_matches_closed_form() {
    for f_n in [1.0, 4.75, 8.85, 30.0] {
        for pm in [30.0, 45.0, 60.0] {
            let d = make(
                Scheme::Conventional,
                pm,
                Bandwidth::NaturalFreqHz(f_n),
                1.1e-3,
            );
            let numeric = PowerStep::new(&d, 960.0)
                .unwrap()
                .max_deviation()
                .value_v
                .abs();
            let closed = conventional_max_deviation_closed_form(960.0, &d.plant, d.omega_n, d.xi);
            within(
                &format!("f_n {f_n}, PM {pm}"),
                numeric,
                closed,
                1e-9 * closed,
            );
        }
    }
}

#[test]
fn step_response_starts_at_zero_and_returns_to_reference() {
    for d in [
        at_hz(Scheme::Conventional, 4.75, 1.1e-3),
        at_hz(Scheme::Improved, 12.93, 1.1e-3),
    ] {
        let s = PowerStep::new(&d, 960.0).unwrap();
        assert_eq!(s.eval(0.0), 0.0);
        let peak = s.max_deviation();
        assert!(s.eval(1e-6).abs() < 1e-3 * peak.value_v.abs());
        // Integral action: the error dies out (eq. 29: zero at s = 0).
        assert!(
            s.eval(3.0).abs() < 1e-6 * peak.value_v.abs(),
            "{:?}",
            d.scheme
        );
        assert!(s.eval(ITAE_HORIZON_S).abs() < 1e-9);
        // Residues and the matrix exponential agree.
        for t in [0.005, 0.02, peak.time_s, 0.1, 0.4] {
            let a = s.eval_residues(t);
            let b = s.eval_state_space(t);
            within("residues vs expm", a, b, 1e-9 * peak.value_v.abs());
        }
    }
}

#[test]
fn triple_pole_design_is_evaluated_exactly() {
    // beta = 9 puts all three closed-loop poles at -omega_n: residues are
    // undefined there, the response must stay continuous in beta.
    let mk = |beta: f64| {
        design::design(&DesignSpec {
            scheme: Scheme::Improved,
            margin: Margin::Beta(beta),
            bandwidth: Bandwidth::NaturalFreqHz(12.0),
            plant: plant(1.1e-3),
        })
        .unwrap()
    };
    let s9 = PowerStep::new(&mk(9.0), 1000.0).unwrap();
    assert_eq!(s9.method(), StepMethod::StateSpace);
    let s_near = PowerStep::new(&mk(9.3), 1000.0).unwrap();
    assert_eq!(s_near.method(), StepMethod::Residues);
    let d9 = s9.max_deviation().value_v.abs();
    let dn = s_near.max_deviation().value_v.abs();
    assert!(
        d9.is_finite() && (d9 - dn).abs() < 0.02 * d9,
        "{d9} vs {dn}"
    );
    // Exact triple-pole response: G_dp P/s = -(P/VoCo) (s + 3 wn)/(s + wn)^3
    // => e_v = -(P/VoCo) e^{-wn t} (t + wn t^2).
    let wn = core::f64::consts::TAU * 12.0;
    let k = 1000.0 / (400.0 * 1.1e-3);
    for t in [0.001, 0.01, 0.03, 0.1] {
        let want = -k * (-wn * t).exp() * (t + wn * t * t);
        within("triple pole", s9.eval(t), want, 1e-9 * k / wn);
    }
}

#[test]
fn fig7_closed_loop_bode_properties() {
    let conv = make(
        Scheme::Conventional,
        45.0,
        Bandwidth::TargetG2ws(0.04),
        1.1e-3,
    );
    let imp = make(Scheme::Improved, 45.0, Bandwidth::TargetG2ws(0.04), 1.1e-3);
    let ws = core::f64::consts::TAU * 50.0;
    for d in [&conv, &imp] {
        let cl = ClosedLoop::new(d, 1.0).unwrap();
        assert!(cl.is_stable());
        within("|G_vl(0)|", cl.magnitude(1e-6), 1.0, 1e-9);
        within("|G_vl(j2ws)|", cl.magnitude(2.0 * ws), 0.04, 1e-12);
    }
    let cc = ClosedLoop::new(&conv, 1.0).unwrap();
    let ci = ClosedLoop::new(&imp, 1.0).unwrap();
    within(
        "conventional slope",
        slope_db_per_decade(&cc, 1e3 * conv.omega_n),
        -20.0,
        0.1,
    );
    within(
        "improved slope",
        slope_db_per_decade(&ci, 1e3 * imp.omega_n),
        -40.0,
        0.1,
    );
    // Above 2 ws the improved loop lets less line-voltage harmonic through.
    assert!(ci.magnitude(6.0 * ws) < cc.magnitude(6.0 * ws));
    // Unwrapped phase tends to -90 and -180 deg.
    within(
        "conventional phase at high w",
        cc.phase_deg(1e6 * conv.omega_n),
        -90.0,
        0.1,
    );
    within(
        "improved phase at high w",
        ci.phase_deg(1e6 * imp.omega_n),
        -180.0,
        0.1,
    );

    // Phase of G_vl(j2ws) in design examples 1 and 2 (section 6: about -90
    // and about -170 deg).
    let ex1 = ClosedLoop::new(&at_hz(Scheme::Conventional, 4.75, 1.1e-3), 1.0).unwrap();
    let ex2 = ClosedLoop::new(&at_hz(Scheme::Improved, 12.93, 1.1e-3), 1.0).unwrap();
    within("ex1 phase at 2ws", ex1.phase_deg(2.0 * ws), -91.0, 1.5);
    within("ex2 phase at 2ws", ex2.phase_deg(2.0 * ws), -165.0, 3.0);
    // The unwrapped phase agrees with the principal argument modulo 360.
    for w in [1.0, 30.0, 2.0 * ws, 5e3] {
        let a = ex2.phase_deg(w);
        let b = ex2.response(w).arg().to_degrees();
        let d = (a - b).rem_euclid(360.0);
        assert!(d < 1e-9 || 360.0 - d < 1e-9, "{w}: {a} vs {b}");
    }
}

#[test]
fn fig10_phase_margin_under_line_voltage_variation() {
    let conv = make(
        Scheme::Conventional,
        45.0,
        Bandwidth::TargetI3Percent(2.0),
        1.1e-3,
    );
    let imp = make(
        Scheme::Improved,
        45.0,
        Bandwidth::TargetI3Percent(2.0),
        1.1e-3,
    );
    let pm = |d: &DcBusDesign, k: f64| analysis::margins(d, k).unwrap().phase_margin_deg;
    within("conventional nominal", pm(&conv, 1.0), 45.0, 1e-6);
    within("improved nominal", pm(&imp, 1.0), 45.0, 1e-6);
    within(
        "improved crossover = omega_n (eq. 27)",
        analysis::margins(&imp, 1.0).unwrap().crossover_rad_s,
        imp.omega_n,
        1e-6 * imp.omega_n,
    );
    let imp_hi = pm(&imp, 1.3);
    let imp_lo = pm(&imp, 0.7);
    assert!(imp_hi >= 44.0, "{imp_hi}");
    within("improved V1 x 1.3 (paper 44.4)", imp_hi, 44.42, 0.05);
    assert!(imp_lo >= 43.5, "{imp_lo}");
    within("improved V1 x 0.7", imp_lo, 43.94, 0.05);
    within("conventional V1 x 0.7", pm(&conv, 0.7), 38.5, 0.5);
    within("conventional V1 x 1.3", pm(&conv, 1.3), 50.1, 0.1);
    // The extended SO is the more robust to a line-voltage drop.
    assert!(45.0 - imp_lo < 45.0 - pm(&conv, 0.7));
}

fn spec_with(
    scheme: Scheme,
    margin: Margin,
    bandwidth: Bandwidth,
    p: DcBusPlant,
) -> Result<DcBusDesign, DesignError> {
    design::design(&DesignSpec {
        scheme,
        margin,
        bandwidth,
        plant: p,
    })
}

fn expect_out_of_range(r: Result<DcBusDesign, DesignError>, key: &str, val: f64) {
    match r {
        Err(DesignError::OutOfRange { name, value, range }) => {
            assert_eq!(name, key);
            assert!(
                value == val || (value.is_nan() && val.is_nan()),
                "{value} vs {val}"
            );
            assert!(!range.is_empty());
        }
        other => panic!("expected OutOfRange for {key}, got {other:?}"),
    }
}

#[test]
fn bad_inputs_are_reported_with_key_value_and_range() {
    let pm45 = Margin::PhaseMarginDeg(45.0);
    let f10 = Bandwidth::NaturalFreqHz(10.0);
    let imp = Scheme::Improved;
    let conv = Scheme::Conventional;
    let ok = plant(1.1e-3);

    expect_out_of_range(
        spec_with(imp, pm45, f10, DcBusPlant { co: 0.0, ..ok }),
        "plant.co_f",
        0.0,
    );
    expect_out_of_range(
        spec_with(
            imp,
            pm45,
            f10,
            DcBusPlant {
                v1_peak: -10.0,
                ..ok
            },
        ),
        "plant.grid_rms_v",
        -10.0 / core::f64::consts::SQRT_2,
    );
    expect_out_of_range(
        spec_with(
            imp,
            pm45,
            f10,
            DcBusPlant {
                grid_freq_hz: 0.0,
                ..ok
            },
        ),
        "plant.grid_freq_hz",
        0.0,
    );
    match spec_with(
        imp,
        pm45,
        f10,
        DcBusPlant {
            vo_ref: 300.0,
            ..ok
        },
    ) {
        Err(DesignError::OutOfRange { name, value, range }) => {
            assert_eq!((name, value), ("control.vo_ref_v", 300.0));
            assert!(
                range.contains("vo_ref must be above the grid peak"),
                "{range}"
            );
        }
        other => panic!("{other:?}"),
    }
    expect_out_of_range(
        spec_with(imp, Margin::Beta(1.0), f10, ok),
        "control.beta",
        1.0,
    );
    expect_out_of_range(spec_with(conv, Margin::Xi(0.0), f10, ok), "control.xi", 0.0);
    expect_out_of_range(
        spec_with(conv, Margin::Xi(10.5), f10, ok),
        "control.xi",
        10.5,
    );
    assert!(spec_with(conv, Margin::Xi(10.0), f10, ok).is_ok());
    for pm in [0.0, 90.0, -5.0, f64::NAN] {
        expect_out_of_range(
            spec_with(imp, Margin::PhaseMarginDeg(pm), f10, ok),
            "control.phase_margin_deg",
            pm,
        );
    }
    // xi would exceed 10 for the conventional scheme.
    expect_out_of_range(
        spec_with(conv, Margin::PhaseMarginDeg(89.9), f10, ok),
        "control.phase_margin_deg",
        89.9,
    );
    assert!(spec_with(imp, Margin::PhaseMarginDeg(89.9), f10, ok).is_ok());
    for f in [0.0, 100.0, 150.0] {
        expect_out_of_range(
            spec_with(imp, pm45, Bandwidth::NaturalFreqHz(f), ok),
            "control.natural_freq_hz",
            f,
        );
    }
    assert_eq!(
        spec_with(conv, Margin::Beta(5.0), f10, ok),
        Err(DesignError::MarginScheme {
            margin: "control.beta",
            scheme: "conventional"
        })
    );
    assert_eq!(
        spec_with(imp, Margin::Xi(0.5), f10, ok),
        Err(DesignError::MarginScheme {
            margin: "control.xi",
            scheme: "improved"
        })
    );
}

#[test]
fn unreachable_targets_report_the_reachable_range() {
    let ok = plant(1.1e-3);
    let pm45 = Margin::PhaseMarginDeg(45.0);
    for (scheme, bw, key) in [
        (
            Scheme::Conventional,
            Bandwidth::TargetI3Percent(200.0),
            "control.target_i3_percent",
        ),
        (
            Scheme::Improved,
            Bandwidth::TargetI3Percent(0.0),
            "control.target_i3_percent",
        ),
        (
            Scheme::Improved,
            Bandwidth::TargetG2ws(5.0),
            "control.target_g2ws",
        ),
        (
            Scheme::Conventional,
            Bandwidth::TargetG2ws(-0.1),
            "control.target_g2ws",
        ),
    ] {
        match spec_with(scheme, pm45, bw, ok) {
            Err(DesignError::Unreachable { name, range, .. }) => {
                assert_eq!(name, key);
                assert!(range.starts_with("(0, "), "{range}");
            }
            other => panic!("{scheme:?} {bw:?}: {other:?}"),
        }
    }
    // The sup is the value at the highest accepted bandwidth (monotonic
    // here): conventional, PM 45, omega_n = 2 ws gives
    // |G| = sqrt(1 + 4 xi^2)/(2 xi) at x = 1.
    let xi = xi_from_phase_margin(45.0);
    let sup = (1.0 + 4.0 * xi * xi).sqrt() / (2.0 * xi);
    let shape = design::LoopShape::Conventional { xi };
    within(
        "reachable sup",
        shape.reachable_g2ws(core::f64::consts::TAU * 50.0),
        sup,
        1e-9,
    );
    assert!(
        spec_with(
            Scheme::Conventional,
            pm45,
            Bandwidth::TargetG2ws(0.99 * sup),
            ok
        )
        .is_ok()
    );
}
