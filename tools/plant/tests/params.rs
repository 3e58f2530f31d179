//! Parameter defaults (paper Tables 1 and 7) and validation.

use vsc_plant::{
    Event, Fidelity, GridParams, Harmonic, Harmonics, Load, MAX_HARMONICS, PAPER_LOAD_OHM, Plant,
    PlantError, PlantParams, Schedule,
};

fn name_of(e: PlantError) -> &'static str {
    match e {
        PlantError::OutOfRange { name, .. } => name,
        PlantError::Schedule { name, .. } => name,
        PlantError::Harmonic { field, .. } => field,
        other => panic!("unexpected error kind {other:?}"),
    }
}

#[test]
fn table1_defaults_are_the_papers() {
    let p = PlantParams::table1();
    assert_eq!(p.ls_h, 8.2e-3);
    assert_eq!(p.rs_ohm, 0.68);
    assert_eq!(p.co_f, 1.1e-3);
    assert_eq!(p.f_sw_hz, 10e3);
    assert_eq!(p.grid.v_rms, 230.0);
    assert_eq!(p.grid.f_hz, 50.0);
    assert_eq!(p.fidelity, Fidelity::Switched);
    assert!((p.sampling_period_s() - 50e-6).abs() < 1e-18);
    assert!((p.grid.peak_v() - 325.269).abs() < 1e-3);
    // 960 W at 400 V (section 6).
    assert!((PAPER_LOAD_OHM - 166.6667).abs() < 1e-4);
    assert!(p.validate().is_ok());
}

#[test]
fn table7_harmonics() {
    let g = GridParams::table7();
    assert_eq!(g.v_rms, 229.1);
    let h: Vec<(u32, f64)> = g
        .harmonics
        .as_slice()
        .iter()
        .map(|h| (h.order, h.percent))
        .collect();
    assert_eq!(h, vec![(3, 0.3), (5, 1.6), (7, 0.1), (9, 0.3)]);
    // sqrt(0.09 + 2.56 + 0.01 + 0.09)
    assert!((g.harmonics.thd_percent() - 2.75f64.sqrt()).abs() < 1e-12);
    assert!(g.validate().is_ok());
}

#[test]
fn each_bad_parameter_is_named() {
    let base = PlantParams::table1();
    let cases: Vec<(PlantParams, &str)> = vec![
        (PlantParams { co_f: 0.0, ..base }, "co_f"),
        (
            PlantParams {
                co_f: f64::NAN,
                ..base
            },
            "co_f",
        ),
        (PlantParams { ls_h: 0.0, ..base }, "ls_h"),
        (
            PlantParams {
                rs_ohm: -0.1,
                ..base
            },
            "rs_ohm",
        ),
        (
            PlantParams {
                f_sw_hz: 999.0,
                ..base
            },
            "f_sw_hz",
        ),
        (
            PlantParams {
                f_sw_hz: 1.1e5,
                ..base
            },
            "f_sw_hz",
        ),
        (
            PlantParams {
                max_substep_s: 0.0,
                ..base
            },
            "max_substep_s",
        ),
        (
            PlantParams {
                grid: GridParams {
                    f_hz: 5.0,
                    ..base.grid
                },
                ..base
            },
            "grid.f_hz",
        ),
        (
            PlantParams {
                grid: GridParams {
                    v_rms: -1.0,
                    ..base.grid
                },
                ..base
            },
            "grid.v_rms",
        ),
    ];
    for (p, name) in cases {
        let e = p.validate().expect_err(name);
        assert_eq!(name_of(e), name);
        assert!(e.to_string().contains(name), "{e}");
        let e2 = Plant::new(&p, 0.0, Load::Open, Schedule::empty()).expect_err(name);
        assert_eq!(name_of(e2), name);
    }
    // rs = 0 is a lossless reactor, accepted.
    assert!(
        PlantParams {
            rs_ohm: 0.0,
            ..base
        }
        .validate()
        .is_ok()
    );
}

#[test]
fn harmonic_list_checks_entries() {
    let h = |order, percent| Harmonic {
        order,
        percent,
        phase_rad: 0.0,
    };
    for (bad, field) in [
        (h(1, 1.0), "order"),
        (h(51, 1.0), "order"),
        (h(3, 20.5), "percent"),
    ] {
        let e = Harmonics::from_slice(&[h(5, 1.0), bad]).expect_err(field);
        match e {
            PlantError::Harmonic {
                index, field: f, ..
            } => {
                assert_eq!((index, f), (1, field));
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(
        Harmonics::from_slice(&[h(5, 1.0), h(5, 2.0)]),
        Err(PlantError::DuplicateHarmonic { order: 5 })
    );
    let many: Vec<Harmonic> = (2..(3 + MAX_HARMONICS as u32)).map(|k| h(k, 0.1)).collect();
    assert_eq!(
        Harmonics::from_slice(&many),
        Err(PlantError::TooManyHarmonics { max: MAX_HARMONICS })
    );
    assert_eq!(
        Harmonics::from_slice(&many[..MAX_HARMONICS]).map(|l| l.len()),
        Ok(MAX_HARMONICS)
    );
}

#[test]
fn loads_events_and_schedule_are_checked() {
    for (load, name) in [
        (Load::Resistor { ohm: 0.5 }, "Resistor.ohm"),
        (Load::Short { ohm: 2.0 }, "Short.ohm"),
        (Load::ConstantPower { w: 2e5 }, "ConstantPower.w"),
    ] {
        assert_eq!(name_of(load.validate().expect_err(name)), name);
        let e = Plant::new(&PlantParams::table1(), 0.0, load, Schedule::empty()).expect_err(name);
        assert_eq!(name_of(e), name);
    }
    assert_eq!(
        name_of(Event::GridScale(2.5).validate().expect_err("scale")),
        "GridScale"
    );
    assert_eq!(
        name_of(Event::GridFreq(0.0).validate().expect_err("freq")),
        "GridFreq"
    );
    let e = Schedule::new(vec![
        (0.1, Event::GridScale(0.5)),
        (-1.0, Event::GridScale(0.5)),
    ])
    .expect_err("negative time");
    assert!(
        matches!(
            e,
            PlantError::Schedule {
                index: 1,
                name: "t_s",
                ..
            }
        ),
        "{e:?}"
    );
    let e =
        Schedule::new(vec![(0.1, Event::SetLoad(Load::Short { ohm: 0.0 }))]).expect_err("bad load");
    assert!(
        matches!(
            e,
            PlantError::Schedule {
                index: 0,
                name: "Short.ohm",
                ..
            }
        ),
        "{e:?}"
    );

    let s = Schedule::new(vec![
        (0.3, Event::GridFreq(51.0)),
        (0.1, Event::GridScale(0.5)),
        (0.1, Event::GridScale(0.8)),
    ])
    .expect("valid");
    let times: Vec<f64> = s.entries().iter().map(|e| e.0).collect();
    assert_eq!(times, vec![0.1, 0.1, 0.3]);
    assert_eq!(s.entries()[1].1, Event::GridScale(0.8), "stable for ties");

    let p = PlantParams::table1();
    assert_eq!(
        name_of(Plant::new(&p, -1.0, Load::Open, Schedule::empty()).expect_err("vo0")),
        "vo0"
    );
    let mut plant = Plant::new(&p, 400.0, Load::Open, Schedule::empty()).expect("valid");
    let before = plant.state();
    assert!(
        plant
            .apply(Event::SetLoad(Load::Resistor { ohm: 0.1 }))
            .is_err()
    );
    assert_eq!(plant.state(), before, "a rejected command changes nothing");
}
