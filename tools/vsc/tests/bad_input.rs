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
    assert_error(&t, &["plant.co_f", "-0.0011", "> 0"]);
}

#[test]
fn zero_capacitance() {
    let t = example("example2.toml").replace("co_f = 1.1e-3", "co_f = 0.0");
    assert_error(&t, &["plant.co_f", "= 0", "> 0"]);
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
    assert!(err.contains("plant.co_f") && err.contains("> 0"), "{err}");
}
