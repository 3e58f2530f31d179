//! Which vcan tests run, and the two-process rig runs among them: what each
//! run is (configuration, interfaces, clock, checker). How a run goes is
//! `tests/vcan/rigs/rig.sh`, beside its checkers in `tests/vcan/rig_checks.rs`;
//! this module only writes each run's configuration and exports the
//! script's `RIG_*` variables.

use std::fs;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};

use super::build::{build_binary, build_test_binaries};
use super::{CAN_PAIR, CAN_PAIR_BITRATE, GuestTest, RunReport, TestBinary, VmOptions};

/// The vcan smoke tests: the integration-test executables of `vsc-vcan-tests`
/// built with `--features vcan`, run single-threaded with output shown (the
/// round-trip test prints its median), plus [`emu_process_test`] and the
/// two-process rig runs of [`rig_specs`]. The library's unit tests need no
/// vcan and run in the normal `cargo test`; `rig_checks` holds only the
/// rig runs' checkers (all ignored) and is run by the rig runs alone.
pub fn smoke_tests(opts: &VmOptions) -> Result<Vec<GuestTest>> {
    let bins = build_test_binaries(opts, "vsc-vcan-tests", &["vcan"])?;
    let emu = build_binary(opts, "vsc-emu", "vsc-emu")?;
    let vscd = build_binary(opts, "vscd", "vscd")?;
    let mut tests: Vec<GuestTest> = bins
        .iter()
        .filter(|b| b.kind.iter().any(|k| k == "test") && b.name != RIG_CHECKS)
        .map(|b| {
            // kill_tests runs the binaries as processes (by these paths).
            let t = b
                .to_test(
                    &["--test-threads=1", "--nocapture"],
                    Duration::from_secs(if b.name == "kill_tests" { 500 } else { 90 }),
                )
                .with_env("VSC_VSCD_BIN", &vscd)
                .with_env("VSC_EMU_BIN", &emu);
            if b.name == CAN_PAIR_TESTS {
                t.on_can_pair()
            } else {
                t
            }
        })
        .collect();
    ensure!(
        !tests.is_empty(),
        "vsc-vcan-tests has no integration tests with --features vcan"
    );
    let peer = bins
        .iter()
        .find(|b| b.name == "emu_lockstep")
        .context("vsc-vcan-tests has no emu_lockstep test")?;
    tests.push(emu_process_test(opts, peer, &emu));
    let checks = rig_checks(&bins)?;
    // The split topology in real time over the pair is in: its stage runs
    // the current loop itself, so a stall of the guest cannot open it
    // (3 of 3 runs held v_o at 399.74-400.24 V; the full topology in real
    // time, REALTIME_TEST, is not).
    for spec in rig_specs(opts)? {
        if spec.name != REALTIME_TEST {
            tests.push(rig_test(opts, checks, &emu, &vscd, &spec));
        }
    }
    Ok(tests)
}

/// The test target of `vsc-vcan-tests` on the real CAN pair (`can_pair.rs`).
pub const CAN_PAIR_TESTS: &str = "can_pair";

/// Name of the full topology's realtime rig run, which [`smoke_tests`]
/// leaves out.
pub const REALTIME_TEST: &str = "rig_realtime";

/// Only the realtime rig runs (`cargo xtask vcan-realtime`): `rig_realtime`
/// and the split topology's over the real CAN pair (the latter is also in
/// [`smoke_tests`]). `rig_realtime` is not part of [`smoke_tests`] (so not
/// of `cargo xtask test` and CI): under TCG the
/// daemon's sample -> duty response (0.3-1.9 ms mean, tens of ms at p99) is
/// of the order of the 0.5 ms period, so in timer mode against the
/// free-running stage the stage often applies a duty that answers an older
/// sample; the current loop, designed for one period of delay, then loses
/// its margin and v_o swings (seen: 293-643 V, mean 436 V, on a quiet host),
/// in about one run of three. That is the VM's timing, not a result about the
/// controller, and a test that fails by chance cannot gate a landing; on a
/// machine with vcan natively this test is meaningful and should pass.
pub fn realtime_tests(opts: &VmOptions) -> Result<Vec<GuestTest>> {
    let bins = build_test_binaries(opts, "vsc-vcan-tests", &["vcan"])?;
    let checks = rig_checks(&bins)?;
    let emu = build_binary(opts, "vsc-emu", "vsc-emu")?;
    let vscd = build_binary(opts, "vscd", "vscd")?;
    let tests: Vec<GuestTest> = rig_specs(opts)?
        .iter()
        .filter(|s| s.name == REALTIME_TEST || s.name == SPLIT_PAIR_REALTIME_TEST)
        .map(|s| rig_test(opts, checks, &emu, &vscd, s))
        .collect();
    ensure!(tests.len() == 2, "the rig runs have no {REALTIME_TEST}");
    Ok(tests)
}

/// The test target of `vsc-vcan-tests` with the rig runs' checkers.
pub const RIG_CHECKS: &str = "rig_checks";

fn rig_checks(bins: &[TestBinary]) -> Result<&TestBinary> {
    bins.iter()
        .find(|b| b.name == RIG_CHECKS)
        .with_context(|| format!("vsc-vcan-tests has no {RIG_CHECKS} test"))
}

/// Default CAN id base of the wire format (the DBC's ids); `cansend` targets
/// its Samples id.
const DEFAULT_BASE: i64 = 0x100;

/// Lockstep sequence of the rig tests [s]: the paper's (connect 0.8 s,
/// disconnect 1.6 s) shortened for TCG, where a lockstep period over vcan
/// costs 0.3-3 ms. Example 1 settles about 0.22 s after each step, so
/// connect 0.5 s, disconnect 1.0 s and 0.2 s after it still measure the
/// paper's figures (24 000 periods).
const LOCKSTEP_CONNECT_S: f64 = 0.5;
const LOCKSTEP_DISCONNECT_S: f64 = 1.0;
const LOCKSTEP_END_S: f64 = 1.2;

/// The frame `cansend` injects at the Samples id: a wrong CRC byte (the
/// checker verifies that vsc-proto rejects it for its CRC).
const BAD_CRC_FRAME: &str = "100#DEADBEEFCAFEF00D";

/// The rig runs whose `candump -L` log `run.log` is checked on the host,
/// after the VM, by `proto/tests/cantools_check.py candump` with the
/// project's cantools venv (`cargo xtask clients`): (test, topology, the
/// frame injected with a bad CRC, if any). Each frame is decoded by
/// cantools (strict) and its CRC and alive counter checked by the script's
/// own CRC-8; on the host because Python under TCG is ten times slower.
pub const CANTOOLS_CHECKS: [(&str, &str, Option<&str>); 2] = [
    ("rig_candump_interop", "full", Some(BAD_CRC_FRAME)),
    (SPLIT_PAIR_RIG_TEST, "split", None),
];

/// Runs [`CANTOOLS_CHECKS`] on the logs of `report`'s tests that have one;
/// fails if the venv is missing or a check fails.
pub fn cantools_checks(opts: &VmOptions, report: &RunReport) -> Result<()> {
    let py = opts.target_dir.join("clients/py/bin/python");
    for (name, topology, bad) in CANTOOLS_CHECKS {
        if !report.outcomes.iter().any(|o| o.name == name) {
            continue;
        }
        ensure!(
            py.exists(),
            "no client venv at {}: `cargo xtask clients` installs it",
            py.display()
        );
        let log = report.run_dir.join(name).join("run.log");
        let mut c = Command::new(&py);
        c.arg(opts.root.join("proto/tests/cantools_check.py"))
            .arg("candump")
            .arg(opts.root.join("proto/vsc.dbc"))
            .arg(&log)
            .args(["--topology", topology]);
        if let Some(b) = bad {
            c.args(["--bad-frame", b]);
        }
        let t0 = Instant::now();
        crate::run(&format!("cantools check of {name}'s candump log"), c)?;
        eprintln!(
            "xtask: cantools check of {name}: {:.1} s",
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// Name of the lockstep rig run over the real CAN pair.
pub const CAN_PAIR_RIG_TEST: &str = "rig_can_pair_lockstep";

/// Name of its twin on vcan (the same configuration, both processes on vcan0).
pub const VCAN_2KHZ_RIG_TEST: &str = "rig_lockstep_2khz";

/// Name of the split-topology lockstep run over the real CAN pair.
pub const SPLIT_PAIR_RIG_TEST: &str = "rig_split_can_pair_lockstep";

/// Name of the split-topology realtime run over the real CAN pair (in the
/// smoke list, and with [`REALTIME_TEST`] in `cargo xtask vcan-realtime`).
pub const SPLIT_PAIR_REALTIME_TEST: &str = "rig_split_can_pair_realtime";

/// Split topology over classic 1 Mbit/s: the stage's 20 kHz divided by 10,
/// a 2 kHz outer rate (StageReport + Reference each outer period fit the
/// 80 % budget; 4 kHz does not).
const SPLIT_DIVIDER: i64 = 10;

/// The realtime split run's divider on `config/vcan_realtime.toml`'s 2 kHz
/// base rate: a 1 kHz outer rate.
const SPLIT_REALTIME_DIVIDER: i64 = 2;

/// What `candump` does in a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Candump {
    /// Not started.
    Off,
    /// Records the daemon's interface into `run.log`.
    Log,
    /// Records, and `cansend` injects [`BAD_CRC_FRAME`] once the run is
    /// under way.
    LogAndInject,
}

/// One two-process rig run (`tests/vcan/rigs/rig.sh`).
struct RigSpec {
    /// Test name (and its directory under `$VSC_RUN_DIR`).
    name: &'static str,
    /// vscd on the pair's first controller and vsc-emu on the second, or
    /// both on `$VSC_VCAN_IF`.
    on_pair: bool,
    /// The configuration, whole.
    config: String,
    /// Lockstep (`vscd --timing sample --stage-sequence`, `vsc-emu --clock
    /// lockstep --sequence`, [`LOCKSTEP_END_S`]) or realtime (`--timing
    /// timer`, `--clock realtime`, 3 s, no load steps).
    lockstep: bool,
    /// Extra `vsc-emu` arguments.
    emu_args: &'static str,
    /// The ignored checker of `rig_checks` that judges the run.
    checker: &'static str,
    /// A run whose record this one must equal (`VSC_CHECK_TWIN_RECORD`).
    twin: Option<&'static str>,
    /// The design example the checker compares with the paper.
    example: Option<u32>,
    candump: Candump,
}

/// The two-process rig runs, in the order they run:
///
/// - `rig_lockstep_example1`, `rig_lockstep_example2` (vcan0): design
///   example 1 or 2 with the shortened paper sequence, lockstep; checker
///   `lockstep_run_reproduces_tables_2_and_3`;
/// - `rig_candump_interop` (vcan0): the same for example 2 with `candump -L`
///   recording the bus and one `cansend` frame with a bad CRC at the
///   Samples id; checker `candump_log_decodes_to_what_the_daemon_recorded`,
///   and on the host after the VM the cantools check of [`CANTOOLS_CHECKS`];
/// - `rig_realtime` (vcan0, only in `cargo xtask vcan-realtime`, see
///   [`realtime_tests`]): `config/vcan_realtime.toml` (2 kHz, 3 s of plant
///   time, no load steps) in real time; checker `realtime_run_holds_400_v`;
/// - `rig_lockstep_2khz` (vcan0) and `rig_can_pair_lockstep` (the pair, vscd
///   on its first controller and vsc-emu on the second, one emulated bus of
///   two SJA1000, `bus.bitrate = 1000000`): the full topology on
///   `config/vcan_realtime.toml` (design example 2's controllers at 2 kHz
///   sampling: 20 kHz needs 40 000 frames/s, which a classic 1 Mbit/s bus
///   cannot carry, and vscd refuses it over the bus-load budget, at most
///   2863 Hz) as a lockstep run. Checker `lockstep_2khz_run_holds_400_v`:
///   the lockstep figures of the vcan runs (one tick per sample, nothing
///   lost or rejected, the steps where the emulator applied them) and the
///   2 kHz configuration's own (mean v_o within 400 V +- 2 % from 0.5 s);
///   over the pair also the record bit-identical to the twin's on vcan
///   (which runs first). The in-process `vscd --emulate --lockstep` run is
///   compared and printed, not asserted: at this 2 kHz / f_sw 1 kHz
///   configuration the two-process run leaves it where the PWM comes on;
/// - `rig_split_can_pair_lockstep`: the split topology (the stage runs PLL,
///   current loop and PWM at 20 kHz, vscd the DC-bus loop at 20 kHz / 10 =
///   2 kHz over StageReport and Reference) on `config/example2.toml`,
///   lockstep; checker `split_lockstep_run_holds_400_v`; `candump -L`
///   records the daemon's controller for the host's cantools check;
/// - `rig_split_can_pair_realtime`: the split topology on
///   `config/vcan_realtime.toml`'s 2 kHz base rate (the guest cannot run the
///   stage's 20 kHz in real time), DC-bus loop at 1 kHz, in real time for
///   3 s without load steps; checker `realtime_run_holds_400_v`.
fn rig_specs(opts: &VmOptions) -> Result<Vec<RigSpec>> {
    let example = |n: u32| opts.root.join(format!("config/example{n}.toml"));
    let realtime_2khz = opts.root.join("config/vcan_realtime.toml");
    let vcan_lockstep = |name, n: u32, candump| -> Result<RigSpec> {
        Ok(RigSpec {
            name,
            on_pair: false,
            config: rig_config(&example(n), &lockstep_sets("vcan-lockstep", false))?,
            lockstep: true,
            emu_args: "",
            checker: if candump == Candump::Off {
                "lockstep_run_reproduces_tables_2_and_3"
            } else {
                "candump_log_decodes_to_what_the_daemon_recorded"
            },
            twin: None,
            example: Some(n),
            candump,
        })
    };
    let full_2khz = rig_config(&realtime_2khz, &lockstep_sets("can-pair-lockstep", true))?;
    let mut split_lockstep = lockstep_sets("can-pair-split-lockstep", true);
    split_lockstep.extend(split_sets(SPLIT_DIVIDER));
    // Real time in the TCG guest: the stage at the 2 kHz base rate the
    // guest sustains (it manages about 3100 periods/s, not 20 000), so the
    // realtime configuration's, with the DC-bus loop at 1 kHz.
    let mut split_realtime = realtime_sets("can-pair-split-realtime");
    split_realtime.extend(split_sets(SPLIT_REALTIME_DIVIDER));
    let twin_2khz = |name, on_pair, twin| RigSpec {
        name,
        on_pair,
        config: full_2khz.clone(),
        lockstep: true,
        emu_args: "",
        checker: "lockstep_2khz_run_holds_400_v",
        twin,
        example: None,
        candump: Candump::Off,
    };
    let split = |name, config, lockstep, checker, candump| RigSpec {
        name,
        on_pair: true,
        config,
        lockstep,
        emu_args: "--topology split",
        checker,
        twin: None,
        example: None,
        candump,
    };
    Ok(vec![
        vcan_lockstep("rig_lockstep_example1", 1, Candump::Off)?,
        vcan_lockstep("rig_lockstep_example2", 2, Candump::Off)?,
        vcan_lockstep("rig_candump_interop", 2, Candump::LogAndInject)?,
        RigSpec {
            name: REALTIME_TEST,
            on_pair: false,
            config: rig_config(&realtime_2khz, &[])?,
            lockstep: false,
            emu_args: "",
            checker: "realtime_run_holds_400_v",
            twin: None,
            example: None,
            candump: Candump::Off,
        },
        twin_2khz(VCAN_2KHZ_RIG_TEST, false, None),
        twin_2khz(CAN_PAIR_RIG_TEST, true, Some(VCAN_2KHZ_RIG_TEST)),
        split(
            SPLIT_PAIR_RIG_TEST,
            rig_config(&example(2), &split_lockstep)?,
            true,
            "split_lockstep_run_holds_400_v",
            Candump::Log,
        ),
        split(
            SPLIT_PAIR_REALTIME_TEST,
            rig_config(&realtime_2khz, &split_realtime)?,
            false,
            "realtime_run_holds_400_v",
            Candump::Off,
        ),
    ])
}

/// One [`RigSpec`] as a test: its configuration written into the run's
/// directory, then `tests/vcan/rigs/rig.sh` with the spec exported, in the
/// checkers' package directory.
fn rig_test(
    opts: &VmOptions,
    checks: &TestBinary,
    emu: &Path,
    vscd: &Path,
    spec: &RigSpec,
) -> GuestTest {
    let script = format!(
        r#"mkdir -p "$VSC_RUN_DIR/{name}" || exit 1
cat >"$VSC_RUN_DIR/{name}/config.toml" <<'VSC_EOF' || exit 1
{config}
VSC_EOF
exec sh {script}"#,
        name = spec.name,
        config = spec.config,
        script = super::sh_quote(opts.root.join("tests/vcan/rigs/rig.sh").as_os_str()),
    );
    let t = GuestTest::shell(spec.name, script, Duration::from_secs(170))
        .with_env("RIG_NAME", spec.name)
        .with_env("RIG_ON_PAIR", if spec.on_pair { "1" } else { "0" })
        .with_env(
            "RIG_CLOCK",
            if spec.lockstep {
                "lockstep"
            } else {
                "realtime"
            },
        )
        .with_env("RIG_LOCKSTEP_END_S", format!("{LOCKSTEP_END_S:?}"))
        .with_env("RIG_EMU_ARGS", spec.emu_args)
        .with_env(
            "RIG_CANDUMP",
            if spec.candump == Candump::Off {
                "0"
            } else {
                "1"
            },
        )
        .with_env(
            "RIG_BAD_FRAME",
            if spec.candump == Candump::LogAndInject {
                BAD_CRC_FRAME
            } else {
                ""
            },
        )
        .with_env("RIG_CHECKER", spec.checker)
        .with_env("RIG_TWIN", spec.twin.unwrap_or(""))
        .with_env(
            "RIG_EXAMPLE",
            spec.example.map(|n| n.to_string()).unwrap_or_default(),
        )
        .with_env("RIG_BASE", format!("{DEFAULT_BASE:#x}"))
        .with_env("VSC_VSCD_BIN", vscd)
        .with_env("VSC_EMU_BIN", emu)
        .with_env("VSC_RIG_CHECKS_BIN", &checks.path)
        .with_env("CARGO_MANIFEST_DIR", &checks.manifest_dir)
        .with_env("RUST_BACKTRACE", "1")
        .in_dir(&checks.manifest_dir);
    if spec.on_pair { t.on_can_pair() } else { t }
}

/// A `(table, key, value)` to set in a configuration.
type Set = (&'static str, &'static str, toml::Value);

/// The keys that make a configuration a lockstep rig run: the shortened
/// paper sequence, `[rt]` unprioritised (lockstep is deterministic whatever
/// the scheduling; SCHED_FIFO would only compete with the emulator for the
/// guest's 2 vCPUs) and sample-paced, a CAN timeout no TCG stall reaches;
/// on the real pair also its interface and 1 Mbit/s.
fn lockstep_sets(rig_id: &'static str, on_pair: bool) -> Vec<Set> {
    use toml::Value::{Boolean, Float, Integer, String as Str};
    let mut sets = vec![
        ("daemon", "rig_id", Str(rig_id.into())),
        ("daemon", "vo_init_v", Float(325.27)),
        ("daemon", "load_ohm", Float(166.67)),
        ("daemon", "connect_s", Float(LOCKSTEP_CONNECT_S)),
        ("daemon", "disconnect_s", Float(LOCKSTEP_DISCONNECT_S)),
        ("daemon", "status_hz", Float(0.0)),
        ("rt", "priority", Integer(0)),
        ("rt", "mlockall", Boolean(false)),
        ("rt", "timing", Str("sample".into())),
        ("rt", "overrun_limit", Integer(0)),
        ("bus", "base_id", Integer(DEFAULT_BASE)),
        // 5 s at 20 kHz: a TCG stall must not fault a lockstep run.
        ("bus", "can_timeout_periods", Integer(100_000)),
    ];
    if on_pair {
        sets.extend([
            ("bus", "interface", Str(CAN_PAIR[0].into())),
            ("bus", "bitrate", Integer(i64::from(CAN_PAIR_BITRATE))),
        ]);
    }
    sets
}

/// The keys of a realtime rig run on the 1 Mbit/s pair, as
/// `config/vcan_realtime.toml` has them: SCHED_FIFO 80, timer-paced, no
/// load steps (the stage runs without `--sequence`), a 2 s CAN timeout.
fn realtime_sets(rig_id: &'static str) -> Vec<Set> {
    use toml::Value::{Boolean, Float, Integer, String as Str};
    vec![
        ("daemon", "rig_id", Str(rig_id.into())),
        ("daemon", "vo_init_v", Float(325.27)),
        ("daemon", "load_ohm", Float(166.67)),
        ("daemon", "status_hz", Float(0.0)),
        ("rt", "priority", Integer(80)),
        ("rt", "mlockall", Boolean(true)),
        ("rt", "timing", Str("timer".into())),
        ("rt", "overrun_limit", Integer(0)),
        ("bus", "interface", Str(CAN_PAIR[0].into())),
        ("bus", "bitrate", Integer(i64::from(CAN_PAIR_BITRATE))),
        ("bus", "base_id", Integer(DEFAULT_BASE)),
        ("bus", "can_timeout_periods", Integer(40_000)),
    ]
}

/// The split topology with the outer loop at f_sample / `divider`.
fn split_sets(divider: i64) -> Vec<Set> {
    use toml::Value::{Integer, String as Str};
    vec![
        ("control", "topology", Str("split".into())),
        ("control", "voltage_divider", Integer(divider)),
    ]
}

/// `base` (a vscd configuration) with `sets` applied (tables created as
/// needed; vscd rejects a misspelt key, so a wrong one fails the run);
/// without sets, the file as it is.
fn rig_config(base: &Path, sets: &[Set]) -> Result<String> {
    let text = fs::read_to_string(base).with_context(|| format!("reading {}", base.display()))?;
    if sets.is_empty() {
        return Ok(text);
    }
    let mut t: toml::Table =
        toml::from_str(&text).with_context(|| format!("parsing {}", base.display()))?;
    for (table, key, v) in sets {
        let tab = t
            .entry(*table)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .with_context(|| format!("{} has a {table} that is not a table", base.display()))?;
        tab.insert((*key).to_owned(), v.clone());
    }
    Ok(format!(
        "# {} made a rig run (tools/xtask/src/vm/rigs.rs, rig_config)\n{}",
        base.display(),
        toml::to_string(&t).context("writing the configuration")?
    ))
}

/// Two processes on vcan (`tests/vcan/rigs/emu_process.sh`): the `vsc-emu`
/// binary in lockstep and the `emu_lockstep` test binary's ignored
/// `controller_process_drives_the_vsc_emu_binary` as its controller.
pub fn emu_process_test(opts: &VmOptions, peer: &TestBinary, emu: &Path) -> GuestTest {
    let script = format!(
        "exec sh {}",
        super::sh_quote(opts.root.join("tests/vcan/rigs/emu_process.sh").as_os_str())
    );
    GuestTest::shell("vsc_emu_process", script, Duration::from_secs(90))
        .with_env("VSC_EMU_BIN", emu)
        .with_env("VSC_EMU_PEER_BIN", &peer.path)
        .with_env(
            "VSC_EMU_CONFIG",
            opts.root.join("config/example2.toml").as_os_str(),
        )
        .with_env("CARGO_MANIFEST_DIR", &peer.manifest_dir)
        .in_dir(&peer.manifest_dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> VmOptions {
        VmOptions {
            root: Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."),
            target_dir: "/nonexistent".into(),
            mode: super::super::Mode::Vm,
            iface: "vcan0".into(),
            boot_timeout: Duration::from_secs(1),
            memory_mib: 1024,
            cpus: 2,
        }
    }

    #[test]
    fn rig_configs_are_the_files_with_the_run_keys_set() {
        let root = opts().root;
        let text = rig_config(
            &root.join("config/vcan_realtime.toml"),
            &lockstep_sets("t", true),
        )
        .expect("config");
        let t: toml::Table = toml::from_str(&text).expect("TOML");
        let get = |a: &str, b: &str| t[a][b].clone();
        assert_eq!(get("bus", "bitrate").as_integer(), Some(1_000_000));
        assert_eq!(get("bus", "interface").as_str(), Some("can0"));
        assert_eq!(get("rt", "timing").as_str(), Some("sample"));
        assert_eq!(get("daemon", "connect_s").as_float(), Some(0.5));
        assert_eq!(get("daemon", "disconnect_s").as_float(), Some(1.0));
        // Everything else as in the file: 2 kHz, within 1 Mbit/s's 2863 Hz.
        assert_eq!(get("control", "f_sample_hz").as_float(), Some(2000.0));
        assert_eq!(get("plant", "f_sw_hz").as_float(), Some(1000.0));
        // On vcan: no interface or bit rate (vcan's 0 and the command line's).
        let text = rig_config(
            &root.join("config/example1.toml"),
            &lockstep_sets("v", false),
        )
        .expect("config");
        let t: toml::Table = toml::from_str(&text).expect("TOML");
        assert!(t["bus"].get("bitrate").is_none() && t["bus"].get("interface").is_none());
        assert_eq!(t["bus"]["can_timeout_periods"].as_integer(), Some(100_000));
        // example2.toml has no [daemon], [rt], [bus]: they are created.
        let mut sets = realtime_sets("s");
        sets.extend(split_sets(SPLIT_DIVIDER));
        let text = rig_config(&root.join("config/example2.toml"), &sets).expect("config");
        let t: toml::Table = toml::from_str(&text).expect("TOML");
        assert_eq!(t["control"]["topology"].as_str(), Some("split"));
        assert_eq!(t["control"]["voltage_divider"].as_integer(), Some(10));
        assert_eq!(t["control"]["f_sample_hz"].as_float(), Some(20000.0));
        assert_eq!(t["rt"]["timing"].as_str(), Some("timer"));
        assert_eq!(t["daemon"]["rig_id"].as_str(), Some("s"));
    }

    #[test]
    fn every_rig_run_has_its_checker_a_whole_config_and_its_twin_before_it() {
        let specs = rig_specs(&opts()).expect("specs");
        let checks = fs::read_to_string(opts().root.join("tests/vcan/rig_checks.rs"))
            .expect("rig_checks.rs");
        let mut names: Vec<_> = specs.iter().map(|s| s.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), specs.len(), "names are unique");
        for s in &specs {
            assert!(
                checks.contains(&format!("fn {}()", s.checker)),
                "{}: no checker {}",
                s.name,
                s.checker
            );
            let t: toml::Table = toml::from_str(&s.config).expect("TOML");
            assert!(
                t.contains_key("control") && t.contains_key("plant"),
                "{}",
                s.name
            );
            if let Some(twin) = s.twin {
                let pos = |n| specs.iter().position(|x| x.name == n);
                assert!(pos(twin) < pos(s.name), "{}'s twin runs first", s.name);
            }
        }
        // Every CANTOOLS_CHECKS run records a log.
        for (name, _, bad) in CANTOOLS_CHECKS {
            let s = specs.iter().find(|s| s.name == name).expect("a rig run");
            assert_ne!(s.candump, Candump::Off, "{name}");
            assert_eq!(bad.is_some(), s.candump == Candump::LogAndInject, "{name}");
        }
    }
}
