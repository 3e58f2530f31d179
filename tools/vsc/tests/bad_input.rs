//! Bad configuration input: each case gets a clear error on stderr naming the
//! key, the value and the accepted range, and a non-zero exit (2) — never a
//! panic (exit 101).

use std::path::PathBuf;
use std::process::Command;

fn example(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../config")
        .join(name);
    std::fs::read_to_string(p).expect("example config")
}

/// Write `text` to a temp file, run `vsc <args> FILE`, return (exit code, stderr).
fn run_with(text: &str, args: &[&str]) -> (i32, String) {
    let dir = std::env::temp_dir().join(format!("vsc-bad-input-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!(
        "cfg-{:x}.toml",
        fxhash(text) ^ fxhash(&args.concat())
    ));
    std::fs::write(&path, text).expect("write config");
    let out = Command::new(env!("CARGO_BIN_EXE_vsc"))
        .args(args)
        .arg(&path)
        .arg("--no-files")
        .output()
        .expect("run vsc");
    let _ = std::fs::remove_file(&path);
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn fxhash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

fn assert_error(text: &str, needles: &[&str]) {
    let (code, err) = run_with(text, &["sim"]);
    assert_eq!(code, 2, "exit code {code}, stderr:\n{err}");
    assert!(!err.contains("panicked"), "panicked:\n{err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}:\n{err}");
    }
}

#[test]
fn the_good_example_runs() {
    let (code, err) = run_with(&example("example2.toml"), &["sim"]);
    assert_eq!(code, 0, "stderr:\n{err}");
}

#[test]
fn negative_capacitance() {
    let t = example("example2.toml").replace("co_f = 1.1e-3", "co_f = -1.1e-3");
    assert_error(&t, &["plant.co_f", "-0.0011", "1e-6 ..= 10"]);
}

#[test]
fn zero_capacitance() {
    let t = example("example2.toml").replace("co_f = 1.1e-3", "co_f = 0.0");
    assert_error(&t, &["plant.co_f", "= 0", "1e-6 ..= 10"]);
}

#[test]
fn beta_not_above_one() {
    let t = example("example2.toml").replace("phase_margin_deg = 45.0", "beta = 1.0");
    assert_error(&t, &["control.beta", "1", "> 1"]);
    let t = example("example2.toml").replace("phase_margin_deg = 45.0", "beta = 0.5");
    assert_error(&t, &["control.beta", "0.5"]);
}

#[test]
fn unreachable_i3_target() {
    let t = example("example2.toml").replace("natural_freq_hz = 12.93", "target_i3_percent = 80.0");
    assert_error(&t, &["control.target_i3_percent", "80", "accepted"]);
}

#[test]
fn vo_ref_at_or_below_the_grid_peak() {
    for v in ["325.0", "300.0"] {
        let t = example("example2.toml").replace("vo_ref_v = 400.0", &format!("vo_ref_v = {v}"));
        assert_error(
            &t,
            &[
                "control.vo_ref_v",
                v.trim_end_matches(".0"),
                "grid peak",
                "325.27",
            ],
        );
    }
}

#[test]
fn unknown_key() {
    let t = example("example2.toml").replace("[control]", "[control]\nvo_ref = 400.0");
    assert_error(&t, &["unknown field", "vo_ref", "vo_ref_v"]);
    let t = example("example2.toml").replace("[plant]", "[plant]\ncapacitance = 1e-3");
    assert_error(&t, &["unknown field", "capacitance"]);
}

#[test]
fn wrong_type_and_bad_enum() {
    let t = example("example2.toml").replace("co_f = 1.1e-3", "co_f = \"big\"");
    assert_error(&t, &["co_f"]);
    let t = example("example2.toml").replace("scheme = \"improved\"", "scheme = \"fancy\"");
    assert_error(&t, &["control.scheme", "fancy", "conventional"]);
}

#[test]
fn both_bandwidth_keys() {
    let t = example("example2.toml").replace(
        "natural_freq_hz = 12.93",
        "natural_freq_hz = 12.93\ntarget_i3_percent = 2.0",
    );
    assert_error(
        &t,
        &[
            "control.natural_freq_hz",
            "control.target_i3_percent",
            "only one",
        ],
    );
}

#[test]
fn bad_event() {
    let t = example("example2.toml").replace("action = \"load_open\"", "action = \"explode\"");
    assert_error(
        &t,
        &["scenario.events[1].action", "explode", "load_resistor"],
    );
    let t = example("example2.toml").replace("value = 166.67", "value = -5.0");
    assert_error(&t, &["scenario.events[0].value", "-5", "1 ..= 10000000"]);
}

#[test]
fn design_subcommand_reports_the_same_errors() {
    let t = example("example1.toml").replace("co_f = 1.1e-3", "co_f = -1.0");
    let dir = std::env::temp_dir().join(format!("vsc-bad-design-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("bad.toml");
    std::fs::write(&path, t).expect("write");
    let out = Command::new(env!("CARGO_BIN_EXE_vsc"))
        .arg("design")
        .arg(&path)
        .output()
        .expect("run vsc");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("plant.co_f") && err.contains("1e-6 ..= 10"),
        "{err}"
    );
}

/// `vsc design FILE`: (exit code, stdout, stderr).
fn design(text: &str) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!("vsc-design-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!("cfg-{:x}.toml", fxhash(text)));
    std::fs::write(&path, text).expect("write config");
    let out = Command::new(env!("CARGO_BIN_EXE_vsc"))
        .arg("design")
        .arg(&path)
        .output()
        .expect("run vsc");
    let _ = std::fs::remove_file(&path);
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Both `vsc design` and `vsc sim` refuse `text` (exit 2) with every needle.
fn both_refuse(text: &str, needles: &[&str]) {
    let (code, _, err) = design(text);
    assert_eq!(code, 2, "design: exit {code}:\n{err}");
    for n in needles {
        assert!(err.contains(n), "design: stderr lacks {n:?}:\n{err}");
    }
    assert_error(text, needles);
}

/// Issue 13 item 4: three designs the procedure makes but that cannot run.
#[test]
fn infeasible_designs_are_refused_with_the_reason() {
    let ex2 = example("example2.toml");
    // PM 89 deg: Tf = 0.107 ms, shorter than the 0.25 ms voltage-loop period.
    let t = ex2.replace("phase_margin_deg = 45.0", "phase_margin_deg = 89.0");
    both_refuse(
        &t,
        &[
            "control.phase_margin_deg = 89",
            "not feasible",
            "Tf = 0.1074 ms",
            "0.2500 ms",
            "control.voltage_divider = 5",
        ],
    );
    // PM 5 deg: never settles after the disconnection.
    let t = ex2.replace("phase_margin_deg = 45.0", "phase_margin_deg = 5.0");
    both_refuse(
        &t,
        &[
            "control.phase_margin_deg = 5",
            "does not settle",
            "within 0.8 s after the full-load disconnection",
        ],
    );
    // f_n 99 Hz: %I3 65 %.
    let t = ex2.replace("natural_freq_hz = 12.93", "natural_freq_hz = 99.0");
    both_refuse(
        &t,
        &[
            "control.natural_freq_hz = 99",
            "%I3 = 64.90 %",
            "above 50 %",
        ],
    );
}

/// The paper's four examples are feasible, and `vsc design` says by what.
#[test]
fn the_papers_examples_are_feasible() {
    for ex in 1..=4 {
        let (code, out, err) = design(&example(&format!("example{ex}.toml")));
        assert_eq!(code, 0, "example {ex}: {err}");
        assert!(
            out.contains("feasible at a 0.250 ms voltage loop") && !err.contains("warning"),
            "example {ex}:\n{out}{err}"
        );
    }
}

/// One validation path: the daemon's tables are refused by `vsc design`
/// and `vsc sim` as `vscd --check-config` refuses them.
#[test]
fn the_daemon_tables_are_validated_too() {
    let ex2 = example("example2.toml");
    for (table, key) in [
        ("[daemon]\nstatus_hz = 99\n", "daemon.status_hz"),
        ("[rt]\npriority = 120\n", "rt.priority"),
        ("[bus]\nmax_bus_load = 1.5\n", "bus.max_bus_load"),
        (
            "[supervisor]\nramp_v_per_s = 0\n",
            "supervisor.ramp_v_per_s",
        ),
        ("[protect]\nvo_max_v = 390\n", "protect.vo_max_v"),
        (
            "[telemetry]\nbatch_samples = 0\n",
            "telemetry.batch_samples",
        ),
        ("[record]\ncompression = \"xz\"\n", "record.compression"),
        ("[remote]\nq_ref_max_var = -1\n", "remote.q_ref_max_var"),
    ] {
        both_refuse(&format!("{ex2}\n{table}"), &[key, "out of range"]);
    }
}

/// A name that is a path would write outside `--out`: refused, nothing written.
#[test]
fn a_name_that_leaves_the_output_folder_is_refused() {
    let root = std::env::temp_dir().join(format!("vsc-name-{}", std::process::id()));
    let out = root.join("a/b");
    std::fs::create_dir_all(&out).expect("temp dir");
    let t = example("example2.toml").replace("name = \"example2\"", "name = \"../../x\"");
    let path = root.join("cfg.toml");
    std::fs::write(&path, &t).expect("write");
    let o = Command::new(env!("CARGO_BIN_EXE_vsc"))
        .arg("sim")
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run vsc");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("name = \"../../x\"") && err.contains("'/'"),
        "{err}"
    );
    for f in ["x.csv", "x_fig11.svg", "x_fig12.svg"] {
        assert!(!root.join(f).exists(), "{f} written outside --out");
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// A huge number is shown readably, under its table's key, with the range
/// config/README.md states.
#[test]
fn a_huge_capacitance_is_named_readably() {
    let t = example("example2.toml").replace("co_f = 1.1e-3", "co_f = 1e300");
    assert_error(
        &t,
        &["plant.co_f = 1e300 is out of range: accepted 1e-6 ..= 10"],
    );
    let (_, err) = run_with(&t, &["sim"]);
    assert!(err.len() < 300, "{err}");
}

/// `protect.vo_max_v = 410` is valid (>= 1.01 x Vo_ref): accepted; the
/// derived `remote.vo_ref_max_v` is Vo_ref itself. The `--emulate`
/// sequence's disconnection peaks at 423 V, so it is said as a warning.
#[test]
fn a_low_overvoltage_trip_is_accepted_with_a_warning() {
    let t = example("example2.toml") + "\n[protect]\nvo_max_v = 410\n";
    let (code, _, err) = design(&t);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("warning")
            && err.contains("peaks at 423")
            && err.contains("protect.vo_max_v = 410"),
        "{err}"
    );
}

#[test]
fn unknown_sensing() {
    let t = example("example2.toml").replace(
        "model = \"switched\"",
        "model = \"switched\"\nsensing = \"adc\"",
    );
    assert_error(
        &t,
        &["scenario.sensing", "\"adc\"", "\"ideal\" or \"wire\""],
    );
}
