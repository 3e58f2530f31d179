//! The vcan test harness: runs test commands where a real vcan interface
//! exists, natively when the host kernel has vcan, otherwise inside a microVM
//! (Debian's 6.1 kernel under qemu TCG, host root shared read-only over 9p).
//!
//! Entry points: [`run_vcan_tests`] runs a list of [`GuestTest`]s;
//! [`smoke_tests`] builds the `vsc-vcan-tests` package and lists its test
//! binaries; [`provision`] only installs and caches the VM.
//!
//! Invariants:
//! - A failure is never a skip: a VM that does not boot, dies, or leaves any
//!   test without a result is an error naming the console log and its tail.
//! - Both modes run the same `tools/vm/guest-run.sh` over the same run
//!   directory (`<target>/vm/runs/<id>/`), so a test sees identical paths.
//! - `<target>` is cargo's target directory (`CARGO_TARGET_DIR`, the
//!   `build.target-dir` setting, or `target/`), the one the test binaries are
//!   built into: the VM's cache and runs live beside them, and a target
//!   directory outside the workspace that the guest would hide under a tmpfs
//!   is shared into the guest at its own path.
//! - In the VM the guest also has a pair of real CAN controllers (two emulated
//!   Kvaser PCIcan boards, SJA1000, on one QEMU `can-bus`), driven by the
//!   kernel's `sja1000` + `kvaser_pci` drivers: `can0` and `can1`
//!   ([`CAN_PAIR`]), set up by `guest-run.sh` for every test at 1 Mbit/s.
//!   A test that needs them ([`GuestTest::on_can_pair`]) runs natively only
//!   where `VSC_CAN_PAIR` names such a pair on the host.
//! - The only process ever killed is the qemu child this module spawned.

mod cpio;
mod provision;

use std::ffi::OsStr;
use std::fmt::Write as _;
use std::fs;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail, ensure};

pub use provision::VmImage;

/// Where the tests run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Native if the host kernel has vcan, else the microVM.
    Auto,
    /// On the host; fails if the host has no vcan.
    Native,
    /// In the microVM even if the host has vcan.
    Vm,
}

impl Mode {
    /// Reads `VSC_VCAN_MODE` (`auto`, `native`, `vm`); unset means `auto`.
    pub fn from_env() -> Result<Self> {
        match std::env::var("VSC_VCAN_MODE").as_deref() {
            Err(_) | Ok("") | Ok("auto") => Ok(Self::Auto),
            Ok("native") => Ok(Self::Native),
            Ok("vm") => Ok(Self::Vm),
            Ok(other) => bail!("VSC_VCAN_MODE={other:?}: expected auto, native or vm"),
        }
    }
}

/// The guest's two real CAN interfaces, joined by one emulated bus.
pub const CAN_PAIR: [&str; 2] = ["can0", "can1"];

/// Bit rate `guest-run.sh` gives the pair (`ip link set canX type can bitrate`).
pub const CAN_PAIR_BITRATE: u32 = 1_000_000;

/// Harness settings.
#[derive(Debug, Clone)]
pub struct VmOptions {
    /// Workspace root (holds `tools/vm/`).
    pub root: PathBuf,
    /// Cargo's target directory (absolute): the test binaries and `vm/`.
    pub target_dir: PathBuf,
    /// Native, VM, or decide by probing.
    pub mode: Mode,
    /// CAN interface the tests use (exported as `VSC_VCAN_IF`).
    pub iface: String,
    /// Time from starting qemu to the guest's "booted" marker.
    pub boot_timeout: Duration,
    /// Guest memory in MiB.
    pub memory_mib: u32,
    /// Guest CPUs.
    pub cpus: u32,
}

impl VmOptions {
    /// Defaults for `root`: target directory from `cargo metadata`, mode
    /// from `VSC_VCAN_MODE`, interface from `VSC_VCAN_IF` (or `vcan0`), boot
    /// timeout from `VSC_VM_BOOT_TIMEOUT` seconds (or 120), 1 GiB, 2 CPUs.
    pub fn new(root: impl Into<PathBuf>) -> Result<Self> {
        let root = root.into();
        let target_dir = cargo_target_dir(&root)?;
        let iface = std::env::var("VSC_VCAN_IF")
            .ok()
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "vcan0".to_owned());
        ensure!(
            !iface.is_empty()
                && iface.len() < 16
                && iface
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_'),
            "VSC_VCAN_IF={iface:?} is not a plain interface name"
        );
        let boot_timeout = match std::env::var("VSC_VM_BOOT_TIMEOUT") {
            Ok(v) => Duration::from_secs(v.parse().with_context(|| {
                format!("VSC_VM_BOOT_TIMEOUT={v:?} is not a number of seconds")
            })?),
            Err(_) => Duration::from_secs(120),
        };
        Ok(Self {
            root,
            target_dir,
            mode: Mode::from_env()?,
            iface,
            boot_timeout,
            memory_mib: 1024,
            cpus: 2,
        })
    }

    /// `<target>/vm/`: cached kernel, debs, logs and run directories.
    pub fn vm_dir(&self) -> PathBuf {
        self.target_dir.join("vm")
    }

    /// True if the guest must mount the target directory itself: it lies
    /// outside the workspace, below a directory the guest covers with a tmpfs.
    fn target_needs_share(&self) -> bool {
        !self.target_dir.starts_with(&self.root) && hidden_in_guest(&self.target_dir)
    }
}

/// Cargo's target directory for the workspace at `root`, as `cargo
/// metadata` resolves it (`CARGO_TARGET_DIR`, relative to `root` as for the
/// cargo commands this harness runs there; `build.target-dir`; `target/`).
pub(crate) fn cargo_target_dir(root: &Path) -> Result<PathBuf> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(root)
        .args(["metadata", "--format-version", "1", "--no-deps"])
        .stderr(Stdio::inherit())
        .output()
        .context("running cargo metadata")?;
    ensure!(
        out.status.success(),
        "cargo metadata failed ({})",
        out.status
    );
    target_dir_from_metadata(&out.stdout)
}

/// `target_directory` of `cargo metadata`'s JSON, canonicalised when it exists.
fn target_dir_from_metadata(json: &[u8]) -> Result<PathBuf> {
    let v: serde_json::Value =
        serde_json::from_slice(json).context("parsing cargo metadata output")?;
    let dir = v
        .get("target_directory")
        .and_then(|d| d.as_str())
        .map(PathBuf::from)
        .context("cargo metadata names no target_directory")?;
    ensure!(
        dir.is_absolute(),
        "cargo metadata gave a relative target directory {}",
        dir.display()
    );
    // The guest resolves paths inside its chroot of the host root: a symlink
    // in the path must not point elsewhere than the host sees.
    Ok(fs::canonicalize(&dir).unwrap_or(dir))
}

/// One test: a shell snippet run by `/bin/sh` in a directory, with a timeout.
/// In the VM it runs in a chroot of the host root, so host paths are valid.
#[derive(Debug, Clone)]
pub struct GuestTest {
    /// Name shown in the summary.
    pub name: String,
    /// Shell snippet (POSIX sh). May start background processes: on timeout
    /// the whole process group is signalled.
    pub script: String,
    /// Working directory (host path); the workspace root if `None`.
    pub cwd: Option<PathBuf>,
    /// Killed (TERM, then KILL 5 s later) after this long.
    pub timeout: Duration,
    /// Needs the real CAN pair ([`CAN_PAIR`] in the VM, `VSC_CAN_PAIR` natively).
    pub needs_can_pair: bool,
}

impl GuestTest {
    /// A test that runs a shell snippet.
    pub fn shell(name: impl Into<String>, script: impl Into<String>, timeout: Duration) -> Self {
        Self {
            name: name.into(),
            script: script.into(),
            cwd: None,
            timeout,
            needs_can_pair: false,
        }
    }

    /// Marks the test as needing the real CAN pair (`VSC_CAN_PAIR`).
    pub fn on_can_pair(mut self) -> Self {
        self.needs_can_pair = true;
        self
    }

    /// A test that execs one program with arguments (quoted for the shell).
    pub fn command<I, S>(
        name: impl Into<String>,
        program: impl AsRef<OsStr>,
        args: I,
        timeout: Duration,
    ) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        let mut script = format!("exec {}", sh_quote(program.as_ref()));
        for a in args {
            script.push(' ');
            script.push_str(&sh_quote(a.as_ref()));
        }
        Self::shell(name, script, timeout)
    }

    /// Sets the working directory.
    pub fn in_dir(mut self, dir: impl Into<PathBuf>) -> Self {
        self.cwd = Some(dir.into());
        self
    }

    /// Prepends `export KEY=value` to the script.
    pub fn with_env(mut self, key: &str, value: impl AsRef<OsStr>) -> Self {
        self.script = format!("export {key}={}\n{}", sh_quote(value.as_ref()), self.script);
        self
    }
}

/// A test executable built by cargo.
#[derive(Debug, Clone)]
pub struct TestBinary {
    /// Cargo target name, e.g. `vcan_smoke`.
    pub name: String,
    /// The executable.
    pub path: PathBuf,
    /// Directory of the package's Cargo.toml (cargo runs tests there).
    pub manifest_dir: PathBuf,
    /// Cargo target kinds, e.g. `["test"]` for an integration test, `["lib"]` for unit tests.
    pub kind: Vec<String>,
}

impl TestBinary {
    /// A [`GuestTest`] running this binary the way `cargo test` would (cwd and
    /// `CARGO_MANIFEST_DIR` set), with extra libtest arguments.
    pub fn to_test<S: AsRef<OsStr>>(&self, args: &[S], timeout: Duration) -> GuestTest {
        GuestTest::command(&self.name, &self.path, args, timeout)
            .with_env("CARGO_MANIFEST_DIR", &self.manifest_dir)
            .with_env("RUST_BACKTRACE", "1")
            .in_dir(&self.manifest_dir)
    }
}

/// How one test ended.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Test name.
    pub name: String,
    /// Exit code from the runner (124 = timed out, 137 = killed after the grace period).
    pub exit_code: i32,
    /// Wall time inside the runner.
    pub elapsed: Duration,
    /// Combined stdout/stderr.
    pub log: PathBuf,
}

impl Outcome {
    /// Exit code 0.
    pub fn passed(&self) -> bool {
        self.exit_code == 0
    }
}

/// Result of a harness run in which every test produced a result.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// `Native` or `Vm`, as resolved.
    pub mode: Mode,
    /// Per-test outcomes in input order.
    pub outcomes: Vec<Outcome>,
    /// The run directory.
    pub run_dir: PathBuf,
    /// qemu's console log (VM mode only).
    pub console_log: Option<PathBuf>,
}

impl RunReport {
    /// Number of tests that exited 0.
    pub fn passed(&self) -> usize {
        self.outcomes.iter().filter(|o| o.passed()).count()
    }

    /// Number of tests that did not.
    pub fn failed(&self) -> usize {
        self.outcomes.len() - self.passed()
    }
}

/// Installs and caches what the VM needs (host packages, guest kernel and modules).
pub fn provision(opts: &VmOptions) -> Result<VmImage> {
    provision::provision(&opts.vm_dir())
}

/// Builds `package`'s test targets with `features` (dev profile) and returns the executables.
pub fn build_test_binaries(
    opts: &VmOptions,
    package: &str,
    features: &[&str],
) -> Result<Vec<TestBinary>> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    // `--workspace`, as the test step builds: with `-p PACKAGE` cargo
    // resolves that package's features alone and rebuilt zenoh, tokio and
    // the rest a second time. `PACKAGE/FEATURE` changes only the package.
    cmd.current_dir(&opts.root).args([
        "test",
        "--workspace",
        "--no-run",
        "--message-format=json-render-diagnostics",
    ]);
    if !features.is_empty() {
        let qualified: Vec<String> = features.iter().map(|f| format!("{package}/{f}")).collect();
        cmd.arg("--features").arg(qualified.join(","));
    }
    let mut child = cmd
        .stdout(Stdio::piped())
        .spawn()
        .context("running cargo test --no-run")?;
    let stdout = child.stdout.take().context("cargo stdout")?;
    let mut bins = Vec::new();
    for line in BufReader::new(stdout).lines() {
        let line = line.context("reading cargo output")?;
        let Ok(msg) = serde_json::from_str::<serde_json::Value>(&line) else {
            continue;
        };
        let ours = msg
            .get("package_id")
            .and_then(|p| p.as_str())
            .is_some_and(|p| package_id_names(p, package));
        if let Some(b) = test_binary_from_message(&msg).filter(|_| ours) {
            bins.push(b);
        }
    }
    let st = child.wait()?;
    ensure!(st.success(), "building {package} tests failed ({st})");
    ensure!(
        !bins.is_empty(),
        "cargo built no test executables for {package}"
    );
    Ok(bins)
}

/// Extracts an integration-test or unit-test executable from one cargo JSON message.
fn test_binary_from_message(msg: &serde_json::Value) -> Option<TestBinary> {
    if msg.get("reason")?.as_str()? != "compiler-artifact" {
        return None;
    }
    if !msg.get("profile")?.get("test")?.as_bool()? {
        return None;
    }
    let path = PathBuf::from(msg.get("executable")?.as_str()?);
    let name = msg.get("target")?.get("name")?.as_str()?.to_owned();
    let manifest_dir = Path::new(msg.get("manifest_path")?.as_str()?)
        .parent()?
        .to_path_buf();
    let kind = msg
        .get("target")?
        .get("kind")?
        .as_array()?
        .iter()
        .filter_map(|k| k.as_str().map(str::to_owned))
        .collect();
    Some(TestBinary {
        name,
        path,
        manifest_dir,
        kind,
    })
}

/// Builds binary `bin` of `package` as `cargo test --workspace` builds it
/// and returns its path. The same command as the test step, so the
/// binary, its features and every dependency are the ones the tests use
/// and are built once: `cargo build -p PACKAGE` resolves the features of
/// that package alone and rebuilt zenoh, tokio and the rest a second time
/// (14 min of a clean-clone CI run on this machine).
pub fn build_binary(opts: &VmOptions, package: &str, bin: &str) -> Result<PathBuf> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(&opts.root)
        .args([
            "test",
            "--workspace",
            "--no-run",
            "--message-format=json-render-diagnostics",
        ])
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| {
            format!("running cargo test --workspace --no-run (for {package} --bin {bin})")
        })?;
    ensure!(
        out.status.success(),
        "building the workspace's tests (for {package} --bin {bin}) failed ({})",
        out.status
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|m| {
            m.get("package_id")
                .and_then(|p| p.as_str())
                .is_some_and(|p| package_id_names(p, package))
        })
        // The binary itself, not its unit-test harness (also kind "bin").
        .filter(|m| m.pointer("/profile/test").and_then(|t| t.as_bool()) == Some(false))
        .find_map(|m| binary_from_message(&m, bin))
        .with_context(|| format!("cargo reported no executable for {package} --bin {bin}"))
}

/// Whether cargo's `package_id` (`path+file:///...#name@0.1.0`, or
/// `path+file:///.../name#0.1.0` when the folder is the package's name)
/// names `package`.
fn package_id_names(id: &str, package: &str) -> bool {
    let Some((head, version)) = id.rsplit_once('#') else {
        return false;
    };
    match version.split_once('@') {
        Some((name, _)) => name == package,
        None => head.rsplit('/').next() == Some(package),
    }
}

/// The executable of binary target `bin` from one cargo JSON message.
fn binary_from_message(msg: &serde_json::Value, bin: &str) -> Option<PathBuf> {
    if msg.get("reason")?.as_str()? != "compiler-artifact" {
        return None;
    }
    let target = msg.get("target")?;
    let is_bin = target
        .get("kind")?
        .as_array()?
        .iter()
        .any(|k| k.as_str() == Some("bin"));
    if !is_bin || target.get("name")?.as_str()? != bin {
        return None;
    }
    Some(PathBuf::from(msg.get("executable")?.as_str()?))
}

/// The vcan smoke tests: the integration-test executables of `vsc-vcan-tests`
/// built with `--features vcan`, run single-threaded with output shown (the
/// round-trip test prints its median), plus [`emu_process_test`] and the
/// two-process rig runs of [`rig_tests`]. The library's unit tests need no
/// vcan and run in the normal `cargo test`; `rig_checks` holds only the
/// rig runs' checkers (all ignored) and is run by [`rig_tests`] alone.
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
    let checks = bins
        .iter()
        .find(|b| b.name == RIG_CHECKS)
        .with_context(|| format!("vsc-vcan-tests has no {RIG_CHECKS} test"))?;
    tests.extend(
        rig_tests(opts, checks, &emu, &vscd)
            .into_iter()
            .filter(|t| t.name != REALTIME_TEST),
    );
    // The split topology in real time over the pair is in: its stage runs
    // the current loop itself, so a stall of the guest cannot open it
    // (3 of 3 runs held v_o at 399.74-400.24 V; the full topology in real
    // time, REALTIME_TEST, is not).
    tests.extend(pair_rig_tests(opts, checks, &emu, &vscd)?);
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
    let checks = bins
        .iter()
        .find(|b| b.name == RIG_CHECKS)
        .with_context(|| format!("vsc-vcan-tests has no {RIG_CHECKS} test"))?;
    let emu = build_binary(opts, "vsc-emu", "vsc-emu")?;
    let vscd = build_binary(opts, "vscd", "vscd")?;
    let mut tests: Vec<GuestTest> = rig_tests(opts, checks, &emu, &vscd)
        .into_iter()
        .filter(|t| t.name == REALTIME_TEST)
        .collect();
    ensure!(tests.len() == 1, "the rig tests have no {REALTIME_TEST}");
    tests.extend(
        pair_rig_tests(opts, checks, &emu, &vscd)?
            .into_iter()
            .filter(|t| t.name == SPLIT_PAIR_REALTIME_TEST),
    );
    Ok(tests)
}

/// The test target of `vsc-vcan-tests` with the rig runs' checkers.
pub const RIG_CHECKS: &str = "rig_checks";

/// Default CAN id base of the wire format (the DBC's ids); `cansend` targets
/// its Samples id.
const DEFAULT_BASE: &str = "0x100";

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

/// The two-process rig runs of the issue, each a shell snippet that starts
/// the processes, leaves their files in `$VSC_RUN_DIR/<test>/`, and then runs
/// one ignored checker of `rig_checks` on them (which must report exactly
/// one test passed, so a renamed checker cannot pass by running nothing):
///
/// - `rig_lockstep_example1`, `rig_lockstep_example2`: `vscd --interface
///   --timing sample --stage-sequence` started first, then `vsc-emu --clock
///   lockstep --sequence` on the design example with the shortened paper
///   sequence; checker `lockstep_run_reproduces_tables_2_and_3`;
/// - `rig_candump_interop`: the same for example 2 with `candump -L`
///   recording the bus and one `cansend` frame with a bad CRC at the Samples
///   id; checker `candump_log_decodes_to_what_the_daemon_recorded`, and on
///   the host after the VM the cantools check of [`CANTOOLS_CHECKS`];
/// - `rig_realtime`: `vscd --timing timer` and `vsc-emu --clock realtime` on
///   `config/vcan_realtime.toml` (2 kHz, 3 s of plant time, no load steps); checker
///   `realtime_run_holds_400_v`.
pub fn rig_tests(opts: &VmOptions, checks: &TestBinary, emu: &Path, vscd: &Path) -> Vec<GuestTest> {
    let lockstep_extra = format!(
        r#"
# --- appended by the rig test (tools/xtask/src/vm.rs) ---
[daemon]
rig_id = "vcan-lockstep"
vo_init_v = 325.27
load_ohm = 166.67
connect_s = {LOCKSTEP_CONNECT_S:?}
disconnect_s = {LOCKSTEP_DISCONNECT_S:?}
status_hz = 0.0

[rt]
# Lockstep is deterministic whatever the scheduling; SCHED_FIFO would only
# compete with the emulator for the guest's 2 vCPUs.
priority = 0
mlockall = false
timing = "sample"
overrun_limit = 0

[bus]
base_id = {DEFAULT_BASE}
# 5 s: a TCG stall must not fault a lockstep run.
can_timeout_periods = 100000
"#
    );
    let lockstep = |name: &str, example: u32, interop: bool| -> GuestTest {
        let file = opts.root.join(format!("config/example{example}.toml"));
        let (checker, start_dump, inject, stop_dump) = if interop {
            (
                "candump_log_decodes_to_what_the_daemon_recorded",
                CANDUMP_START.to_owned(),
                format!(
                    r#"# Inject once the run is well under way (64 kB of log, ~1400 frames).
n=0
while [ "$(wc -c <"$log")" -lt 65536 ]; do
	n=$((n + 1)); [ $n -gt 600 ] && fail "candump logged under 64 kB in 60 s"
	kill -0 $epid 2>/dev/null || fail "vsc-emu ended before the injection"
	sleep 0.1
done
cansend "$VSC_VCAN_IF" {BAD_CRC_FRAME} || fail "cansend failed"
echo "injected {BAD_CRC_FRAME} with cansend""#
                ),
                CANDUMP_STOP.to_owned(),
            )
        } else {
            (
                "lockstep_run_reproduces_tables_2_and_3",
                String::new(),
                String::new(),
                String::new(),
            )
        };
        let script = format!(
            r#"d="$VSC_RUN_DIR/{name}"
mkdir -p "$d"
cfg="$d/config.toml"
{{ cat {file}; cat <<'VSC_EOF'
{lockstep_extra}
VSC_EOF
}} >"$cfg" || exit 1
{prelude}
{start_dump}
{start_vscd}
t0=$(date +%s%N)
{emu} --interface "$VSC_VCAN_IF" --clock lockstep --config "$cfg" --sequence 	--duration-s {LOCKSTEP_END_S:?} --base {DEFAULT_BASE} --pwm-timeout-ms 5000 >"$d/emu.out" 2>&1 &
epid=$!
{inject}
emu_rc=0
wait $epid || emu_rc=$?
t1=$(date +%s%N)
{stop_vscd}
{stop_dump}
cat "$d/emu.out" "$d/vscd.out"
echo "two-process lockstep run: $(( (t1 - t0) / 1000000 )) ms wall; vsc-emu exit $emu_rc, vscd exit $vrc"
[ $emu_rc -eq 0 ] && [ $vrc -eq 0 ] || fail "vsc-emu or vscd failed"
export VSC_CHECK_EXAMPLE={example}
{run_check}"#,
            file = sh_quote(file.as_os_str()),
            prelude = RIG_PRELUDE,
            start_vscd = start_vscd(vscd, "sample", true),
            stop_vscd = STOP_VSCD,
            emu = sh_quote(emu.as_os_str()),
            run_check = run_check(checks, checker),
        );
        rig_test(name, script, checks)
    };
    let realtime = {
        let cfg = opts.root.join("config/vcan_realtime.toml");
        let script = format!(
            r#"d="$VSC_RUN_DIR/rig_realtime"
mkdir -p "$d"
cfg={cfg}
{prelude}
{start_vscd}
t0=$(date +%s%N)
# The PWM watchdog at 20 ms (40 periods): the hypervisor stalls the guest for
# up to ~15 ms, which a real 2 kHz rig would not see. The stage is the
# "hardware": SCHED_FIFO just below the daemon's 80 where allowed (root in the VM).
rt=
chrt -f 1 true 2>/dev/null && rt="chrt -f 70"
# No load steps: a hypervisor stall of the guest (up to 0.6 s seen under host
# load) leaves the stage on a stale duty or trips its watchdog, which under
# load would sag the bus whatever the controller does; without load the bus
# stays put, so v_o is judged sample by sample.
$rt {emu} --interface "$VSC_VCAN_IF" --clock realtime --config "$cfg" --duration-s 3.0 	--base {DEFAULT_BASE} --pwm-timeout-ms 20 >"$d/emu.out" 2>&1 &
epid=$!
emu_rc=0
wait $epid || emu_rc=$?
t1=$(date +%s%N)
{stop_vscd}
cat "$d/emu.out" "$d/vscd.out"
echo "two-process realtime run: $(( (t1 - t0) / 1000000 )) ms wall; vsc-emu exit $emu_rc, vscd exit $vrc"
[ $emu_rc -eq 0 ] && [ $vrc -eq 0 ] || fail "vsc-emu or vscd failed"
{run_check}"#,
            cfg = sh_quote(cfg.as_os_str()),
            prelude = RIG_PRELUDE,
            start_vscd = start_vscd(vscd, "timer", false),
            stop_vscd = STOP_VSCD,
            emu = sh_quote(emu.as_os_str()),
            run_check = run_check(checks, "realtime_run_holds_400_v"),
        );
        rig_test(REALTIME_TEST, script, checks)
    };
    vec![
        lockstep("rig_lockstep_example1", 1, false),
        lockstep("rig_lockstep_example2", 2, false),
        lockstep("rig_candump_interop", 2, true),
        realtime,
    ]
}

/// Starts `candump -L` on `$VSC_VCAN_IF` into a log on the guest's tmpfs.
/// candump is a third process on 2 vCPUs: a large receive buffer (-r,
/// SO_RCVBUFFORCE as root) rides out its scheduling gaps, -d reports any
/// drop in the log (which [`CANDUMP_STOP`] and the checkers reject), and the
/// log goes to the tmpfs rather than the 9p run directory until the end.
const CANDUMP_START: &str = r#"log="/tmp/vsc-candump-$$.log"
candump -d -r 16777216 -L "$VSC_VCAN_IF" >"$log" 2>"$d/candump.err" &
dpid=$!"#;

/// Stops [`CANDUMP_START`]'s candump and moves its log to `$d/run.log`.
const CANDUMP_STOP: &str = r#"sleep 0.5
kill -TERM $dpid
wait $dpid || true
dpid=
mv "$log" "$d/run.log" || fail "moving the candump log"
echo "candump logged $(wc -l <"$d/run.log") frames"
cat "$d/candump.err"
grep DROPCOUNT "$d/run.log" && fail "candump dropped frames""#;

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

/// One two-process rig run of [`pair_rig_test`].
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
    /// Record the daemon's interface with `candump -L` into `run.log`
    /// (checked on the host by [`CANTOOLS_CHECKS`]).
    candump: bool,
}

/// The two-process rig runs over the real CAN pair (and the vcan twin of
/// the first), each `vscd` on the first controller and `vsc-emu` on the
/// second, one emulated bus between them (SJA1000s, the kernel's sja1000
/// driver), `bus.bitrate = 1000000`:
///
/// - `rig_lockstep_2khz` (vcan0) and `rig_can_pair_lockstep`: the full
///   topology on `config/vcan_realtime.toml` (design example 2's
///   controllers at 2 kHz sampling: 20 kHz needs 40 000 frames/s, which a
///   classic 1 Mbit/s bus cannot carry, and vscd refuses it over the
///   bus-load budget, at most 2863 Hz) made a lockstep run as the vcan rig
///   runs are: `[rt]` unprioritised and sample-paced, the shortened paper
///   sequence (connect 0.5 s, disconnect 1.0 s, end 1.2 s), a 5 s CAN
///   timeout. Checker `lockstep_2khz_run_holds_400_v`: the lockstep figures
///   of the vcan runs (one tick per sample, nothing lost or rejected, the
///   steps where the emulator applied them) and the 2 kHz configuration's
///   own (mean v_o within 400 V +- 2 % from 0.5 s); over the pair also the
///   record bit-identical to the twin's on vcan (which runs first). The
///   in-process `vscd --emulate --lockstep` run is compared and printed, not
///   asserted: at this 2 kHz / f_sw 1 kHz configuration the two-process run
///   leaves it where the PWM comes on, on vcan as on the pair;
/// - `rig_split_can_pair_lockstep`: the split topology (`control.topology =
///   "split"`: the stage runs PLL, current loop and PWM at 20 kHz, vscd the
///   DC-bus loop at 20 kHz / 10 = 2 kHz over StageReport and Reference) on
///   `config/example2.toml`, lockstep, the same sequence; checker
///   `split_lockstep_run_holds_400_v`; `candump -L` records the daemon's
///   controller, and the host checks the log with cantools
///   ([`CANTOOLS_CHECKS`]);
/// - `rig_split_can_pair_realtime` (in CI, and in `cargo xtask
///   vcan-realtime`): the split topology on `config/vcan_realtime.toml`'s
///   2 kHz base rate (the guest cannot run the stage's 20 kHz in real
///   time), DC-bus loop at 1 kHz, with `vscd --timing timer` and
///   `vsc-emu --clock realtime` for 3 s without load steps; checker
///   `realtime_run_holds_400_v`.
pub fn pair_rig_tests(
    opts: &VmOptions,
    checks: &TestBinary,
    emu: &Path,
    vscd: &Path,
) -> Result<Vec<GuestTest>> {
    let realtime_2khz = opts.root.join("config/vcan_realtime.toml");
    let example2 = opts.root.join("config/example2.toml");
    let full = rig_config(&realtime_2khz, &lockstep_sets("can-pair-lockstep"))?;
    let split = |lockstep: bool| -> Result<String> {
        if lockstep {
            let mut sets = lockstep_sets("can-pair-split-lockstep");
            sets.extend(split_sets(SPLIT_DIVIDER));
            rig_config(&example2, &sets)
        } else {
            // Real time in the TCG guest: the stage at the 2 kHz base rate
            // the guest sustains (it manages about 3100 periods/s, not
            // 20 000), so the realtime configuration's, with the DC-bus loop
            // at 1 kHz.
            let mut sets = realtime_sets("can-pair-split-realtime");
            sets.extend(split_sets(SPLIT_REALTIME_DIVIDER));
            rig_config(&realtime_2khz, &sets)
        }
    };
    let specs = [
        RigSpec {
            name: VCAN_2KHZ_RIG_TEST,
            on_pair: false,
            config: full.clone(),
            lockstep: true,
            emu_args: "",
            checker: "lockstep_2khz_run_holds_400_v",
            twin: None,
            candump: false,
        },
        RigSpec {
            name: CAN_PAIR_RIG_TEST,
            on_pair: true,
            config: full,
            lockstep: true,
            emu_args: "",
            checker: "lockstep_2khz_run_holds_400_v",
            twin: Some(VCAN_2KHZ_RIG_TEST),
            candump: false,
        },
        RigSpec {
            name: SPLIT_PAIR_RIG_TEST,
            on_pair: true,
            config: split(true)?,
            lockstep: true,
            emu_args: "--topology split",
            checker: "split_lockstep_run_holds_400_v",
            twin: None,
            candump: true,
        },
        RigSpec {
            name: SPLIT_PAIR_REALTIME_TEST,
            on_pair: true,
            config: split(false)?,
            lockstep: false,
            emu_args: "--topology split",
            checker: "realtime_run_holds_400_v",
            twin: None,
            candump: false,
        },
    ];
    Ok(specs
        .into_iter()
        .map(|spec| pair_rig_test(checks, emu, vscd, spec))
        .collect())
}

/// One [`RigSpec`] as a shell snippet (see [`pair_rig_tests`]).
fn pair_rig_test(checks: &TestBinary, emu: &Path, vscd: &Path, spec: RigSpec) -> GuestTest {
    let RigSpec {
        name,
        on_pair,
        config,
        lockstep,
        emu_args,
        checker,
        twin,
        candump,
    } = spec;
    let (start_dump, stop_dump) = if candump {
        (CANDUMP_START.replace("$VSC_VCAN_IF", "$ifa"), CANDUMP_STOP)
    } else {
        (String::new(), "")
    };
    let pick = if on_pair {
        r#"ifa=${VSC_CAN_PAIR%,*} ifb=${VSC_CAN_PAIR#*,}
[ -n "$ifa" ] && [ -n "$ifb" ] && [ "$ifa" != "$ifb" ] || fail "VSC_CAN_PAIR=$VSC_CAN_PAIR is not a pair""#
    } else {
        r#"ifa=$VSC_VCAN_IF ifb=$VSC_VCAN_IF"#
    };
    let (mode, clock) = if lockstep {
        (
            "lockstep",
            format!(
                "--clock lockstep --sequence --duration-s {LOCKSTEP_END_S:?} --pwm-timeout-ms 5000"
            ),
        )
    } else {
        // As rig_realtime: a 20 ms watchdog (the hypervisor stalls the guest
        // for up to ~15 ms), no load steps, the stage just below the daemon.
        (
            "realtime",
            "--clock realtime --duration-s 3.0 --pwm-timeout-ms 20".to_owned(),
        )
    };
    let check_state = if on_pair {
        r#"[ "$(grep -c 'can state ERROR-ACTIVE' "$d/link-after.txt")" -eq 2 ] || fail "a controller left ERROR-ACTIVE""#
    } else {
        ""
    };
    let twin = twin
        .map(|t| format!(r#"export VSC_CHECK_TWIN_RECORD="$VSC_RUN_DIR/{t}/record.csv""#))
        .unwrap_or_default();
    let script = format!(
        r#"d="$VSC_RUN_DIR/{name}"
mkdir -p "$d"
cfg="$d/config.toml"
cat >"$cfg" <<'VSC_EOF' || exit 1
{config}
VSC_EOF
{prelude}
{pick}
ip -details -statistics link show dev "$ifa" >"$d/link-before.txt" || fail "no $ifa"
ip -details -statistics link show dev "$ifb" >>"$d/link-before.txt" || fail "no $ifb"
{start_dump}
{start_vscd}
t0=$(date +%s%N)
rt=
[ {lockstep} = false ] && chrt -f 1 true 2>/dev/null && rt="chrt -f 70"
$rt {emu} --interface "$ifb" --config "$cfg" {emu_args} {clock} --base {DEFAULT_BASE} >"$d/emu.out" 2>&1 &
epid=$!
emu_rc=0
wait $epid || emu_rc=$?
t1=$(date +%s%N)
{stop_vscd}
{stop_dump}
ip -details -statistics link show dev "$ifa" >"$d/link-after.txt"
ip -details -statistics link show dev "$ifb" >>"$d/link-after.txt"
cat "$d/emu.out" "$d/vscd.out" "$d/link-after.txt"
echo "two-process {mode} run over $ifa/$ifb: $(( (t1 - t0) / 1000000 )) ms wall; vsc-emu exit $emu_rc, vscd exit $vrc"
[ $emu_rc -eq 0 ] && [ $vrc -eq 0 ] || fail "vsc-emu or vscd failed"
{check_state}
{twin}
{run_check}"#,
        prelude = RIG_PRELUDE,
        start_vscd = start_vscd_on(
            vscd,
            "\"$ifa\"",
            if lockstep { "sample" } else { "timer" },
            lockstep
        ),
        stop_vscd = STOP_VSCD,
        emu = sh_quote(emu.as_os_str()),
        run_check = run_check(checks, checker),
    );
    let t = rig_test(name, script, checks);
    if on_pair { t.on_can_pair() } else { t }
}

/// A `(table, key, value)` to set in a configuration.
type Set = (&'static str, &'static str, toml::Value);

/// The keys that make a configuration a lockstep rig run on the 1 Mbit/s
/// pair, as the vcan rig runs are: the shortened paper sequence, `[rt]`
/// unprioritised and sample-paced, a CAN timeout no TCG stall reaches.
fn lockstep_sets(rig_id: &'static str) -> Vec<Set> {
    use toml::Value::{Boolean, Float, Integer, String as Str};
    vec![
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
        ("bus", "interface", Str(CAN_PAIR[0].into())),
        ("bus", "bitrate", Integer(i64::from(CAN_PAIR_BITRATE))),
        ("bus", "base_id", Integer(0x100)),
        // 5 s at 20 kHz: a TCG stall must not fault a lockstep run.
        ("bus", "can_timeout_periods", Integer(100_000)),
    ]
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
        ("bus", "base_id", Integer(0x100)),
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
/// needed; vscd rejects a misspelt key, so a wrong one fails the run).
fn rig_config(base: &Path, sets: &[Set]) -> Result<String> {
    let text = fs::read_to_string(base).with_context(|| format!("reading {}", base.display()))?;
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
        "# {} made a rig run (tools/xtask/src/vm.rs, rig_config)\n{}",
        base.display(),
        toml::to_string(&t).context("writing the configuration")?
    ))
}

/// A rig snippet as a test run in the checkers' package directory.
fn rig_test(name: &str, script: String, checks: &TestBinary) -> GuestTest {
    GuestTest::shell(name, script, Duration::from_secs(170))
        .with_env("CARGO_MANIFEST_DIR", &checks.manifest_dir)
        .with_env("RUST_BACKTRACE", "1")
        .in_dir(&checks.manifest_dir)
}

/// `fail MESSAGE`: stops the processes this snippet started (by PID) and exits 1.
const RIG_PRELUDE: &str = r#"vpid= epid= dpid=
fail() {
	echo "FAIL: $*"
	for p in $epid $vpid $dpid; do kill -TERM "$p" 2>/dev/null; done
	for f in "$d"/*.out "$d"/*.err; do [ -f "$f" ] && { echo "--- $f"; tail -n 40 "$f"; }; done
	exit 1
}"#;

/// Starts vscd on the interface and waits until it has reported its RT
/// set-up (its socket is bound then), so it sees the stage's first sample.
fn start_vscd(vscd: &Path, timing: &str, stage_sequence: bool) -> String {
    start_vscd_on(vscd, "\"$VSC_VCAN_IF\"", timing, stage_sequence)
}

/// [`start_vscd`] on the interface the shell word `iface` expands to.
fn start_vscd_on(vscd: &Path, iface: &str, timing: &str, stage_sequence: bool) -> String {
    format!(
        r#"{vscd} --interface {iface} "$cfg" --timing {timing} {seq} 	--record "$d/record.csv" --json "$d/summary.json" -q --no-telemetry >"$d/vscd.out" 2>"$d/vscd.err" &
vpid=$!
n=0
while [ ! -s "$d/vscd.err" ]; do
	kill -0 $vpid 2>/dev/null || fail "vscd exited at start"
	n=$((n + 1)); [ $n -gt 600 ] && fail "vscd did not start within 60 s"
	sleep 0.1
done
sleep 0.2
kill -0 $vpid 2>/dev/null || fail "vscd exited at start"
cat "$d/vscd.err""#,
        vscd = sh_quote(vscd.as_os_str()),
        seq = if stage_sequence {
            "--stage-sequence"
        } else {
            ""
        },
    )
}

/// SIGTERM to vscd (it prints its summary and writes its files at exit).
const STOP_VSCD: &str = r#"kill -TERM $vpid
vrc=0
wait $vpid || vrc=$?
vpid="#;

/// Runs one ignored checker and insists that exactly it ran and passed.
fn run_check(checks: &TestBinary, name: &str) -> String {
    format!(
        r#"export VSC_CHECK_CONFIG="$cfg" VSC_CHECK_JSON="$d/summary.json" VSC_CHECK_RECORD="$d/record.csv"
export VSC_CHECK_EMU_OUT="$d/emu.out" VSC_CHECK_LOG="$d/run.log" VSC_CHECK_BAD_FRAME={bad}
c0=$(date +%s%N)
crc=0
{bin} --ignored --exact {name} --nocapture >"$d/check.out" 2>&1 || crc=$?
cat "$d/check.out"
echo "checker {name}: exit $crc in $(( ($(date +%s%N) - c0) / 1000000 )) ms"
[ $crc -eq 0 ] || exit 1
grep -q "test result: ok. 1 passed" "$d/check.out" || fail "checker {name} did not run""#,
        bin = sh_quote(checks.path.as_os_str()),
        bad = BAD_CRC_FRAME,
    )
}

/// Two processes on vcan: the `vsc-emu` binary in lockstep (example 2,
/// base 0x500) and the `emu_lockstep` test binary's ignored
/// `controller_process_drives_the_vsc_emu_binary` as its controller, which
/// checks the frames against the reference loop. The emulator is then
/// stopped with SIGTERM and must exit 0 and print its counters.
pub fn emu_process_test(opts: &VmOptions, peer: &TestBinary, emu: &Path) -> GuestTest {
    let config = opts.root.join("config/example2.toml");
    let script = format!(
        r#"out="$VSC_RUN_DIR/vsc-emu.out"
{peer} --ignored --exact controller_process_drives_the_vsc_emu_binary --nocapture &
peer_pid=$!
# The controller listens first, so it sees Samples 0.
sleep 2
{emu} --interface "$VSC_VCAN_IF" --clock lockstep --config {config} --base 0x500     --pwm-timeout-ms 5000 >"$out" 2>&1 &
emu_pid=$!
peer_rc=0
wait $peer_pid || peer_rc=$?
kill -TERM $emu_pid
emu_rc=0
wait $emu_pid || emu_rc=$?
cat "$out"
echo "controller exit $peer_rc, vsc-emu exit $emu_rc after SIGTERM"
[ $peer_rc -eq 0 ] && [ $emu_rc -eq 0 ] && grep -q '^vsc-emu: periods' "$out""#,
        peer = sh_quote(peer.path.as_os_str()),
        emu = sh_quote(emu.as_os_str()),
        config = sh_quote(config.as_os_str()),
    );
    GuestTest::shell("vsc_emu_process", script, Duration::from_secs(90))
        .with_env("CARGO_MANIFEST_DIR", &peer.manifest_dir)
        .in_dir(&peer.manifest_dir)
}

/// Runs `tests` on a vcan interface, natively or in the microVM, prints one
/// line per test plus `N passed, N failed`, and returns the report.
///
/// Errors if any test failed, or if the harness itself failed (VM did not boot
/// within [`VmOptions::boot_timeout`], qemu died, a result is missing).
pub fn run_vcan_tests(opts: &VmOptions, tests: &[GuestTest]) -> Result<RunReport> {
    ensure!(!tests.is_empty(), "no vcan tests to run");
    let pair_needed = tests.iter().any(|t| t.needs_can_pair);
    let host_pair = native_can_pair();
    let mode = match opts.mode {
        Mode::Auto if native_vcan(&opts.iface) && (!pair_needed || host_pair.is_some()) => {
            Mode::Native
        }
        Mode::Auto => Mode::Vm,
        Mode::Native => {
            ensure!(
                native_vcan(&opts.iface),
                "VSC_VCAN_MODE=native but the host kernel cannot create {}",
                opts.iface
            );
            ensure!(
                !pair_needed || host_pair.is_some(),
                "VSC_VCAN_MODE=native, but tests need a pair of real CAN interfaces on one \
                 bus: set VSC_CAN_PAIR=canA,canB (both up), or run them in the microVM"
            );
            Mode::Native
        }
        Mode::Vm => Mode::Vm,
    };
    let image = match mode {
        Mode::Vm => Some(provision(opts)?),
        _ => None,
    };
    if mode == Mode::Vm {
        for t in tests {
            let cwd = t.cwd.as_deref().unwrap_or(&opts.root);
            ensure!(
                cwd.starts_with(&opts.root) || !hidden_in_guest(cwd),
                "test {:?} runs in {}, which the guest covers with a tmpfs",
                t.name,
                cwd.display()
            );
        }
    }
    let run_dir = new_run_dir(opts, tests, mode)?;
    let console_log = match &image {
        Some(img) => Some(boot_and_run(opts, img, &run_dir, tests)?),
        None => {
            run_native(opts, &run_dir, tests)?;
            None
        }
    };
    let outcomes = collect(&run_dir, tests, console_log.as_deref())?;
    let report = RunReport {
        mode,
        outcomes,
        run_dir,
        console_log,
    };
    print_summary(&report);
    ensure!(
        report.failed() == 0,
        "{} of {} vcan tests failed (run directory {})",
        report.failed(),
        report.outcomes.len(),
        report.run_dir.display()
    );
    Ok(report)
}

/// Host directories the guest mounts a fresh tmpfs over (the shared root is
/// read-only); host files below them are invisible to guest tests, except
/// the workspace, which the guest mounts again on top (9p tag `ws`).
const GUEST_TMPFS: &[&str] = &["/tmp", "/run", "/var/tmp"];

fn hidden_in_guest(p: &Path) -> bool {
    GUEST_TMPFS.iter().any(|d| p.starts_with(d))
}

/// The host's `VSC_CAN_PAIR` (`canA,canB`) if set and both interfaces exist.
fn native_can_pair() -> Option<String> {
    let v = std::env::var("VSC_CAN_PAIR").ok()?;
    let (a, b) = v.split_once(',')?;
    [a, b]
        .iter()
        .all(|i| !i.is_empty() && Path::new("/sys/class/net").join(i).exists())
        .then_some(v)
}

/// True if `iface` exists or the host kernel lets us create it as a vcan.
fn native_vcan(iface: &str) -> bool {
    if Path::new("/sys/class/net").join(iface).exists() {
        return true;
    }
    Command::new("ip")
        .args(["link", "add", "dev", iface, "type", "vcan"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Creates `target/vm/runs/<id>/` with the runner, env and test scripts.
fn new_run_dir(opts: &VmOptions, tests: &[GuestTest], mode: Mode) -> Result<PathBuf> {
    let runs = opts.vm_dir().join("runs");
    fs::create_dir_all(&runs)?;
    prune_runs(&runs, 5)?;
    let id = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or_default();
    let run = runs.join(format!("{id}-{}", std::process::id()));
    fs::create_dir_all(&run)?;
    // The guest mounts the output share over this path inside its chroot of
    // the host root, where a symlinked target/ would resolve outside the chroot.
    let run = fs::canonicalize(&run)?;
    // The path goes on the kernel command line (split at whitespace) and into
    // a qemu -virtfs option (split at commas).
    ensure!(
        !run.to_string_lossy()
            .contains(|c: char| c.is_whitespace() || c == ','),
        "run directory {} contains whitespace or a comma",
        run.display()
    );
    fs::create_dir_all(run.join("tests"))?;
    fs::create_dir_all(run.join("results"))?;
    fs::copy(
        opts.root.join("tools/vm/guest-run.sh"),
        run.join("guest-run.sh"),
    )
    .context("copying tools/vm/guest-run.sh")?;
    let in_vm = if mode == Mode::Vm { "1" } else { "0" };
    // The pair: the guest's own in the VM; natively the host's VSC_CAN_PAIR
    // (configured by its owner; guest-run.sh only checks it), or none.
    let pair = match mode {
        Mode::Vm => CAN_PAIR.join(","),
        _ => native_can_pair().unwrap_or_default(),
    };
    fs::write(
        run.join("env.sh"),
        format!(
            "export VSC_VCAN_IF={}\nexport VSC_RUN_DIR={}\nexport VSC_IN_VM={in_vm}\n\
             export VSC_CAN_PAIR={}\nexport VSC_CAN_BITRATE={CAN_PAIR_BITRATE}\n",
            sh_quote(OsStr::new(&opts.iface)),
            sh_quote(run.as_os_str()),
            sh_quote(OsStr::new(&pair)),
        ),
    )?;
    for (i, t) in tests.iter().enumerate() {
        ensure!(
            !t.name.contains('\n') && !t.name.is_empty(),
            "test name {:?} must be one non-empty line",
            t.name
        );
        let cwd = t.cwd.as_deref().unwrap_or(&opts.root);
        let script = format!(
            "cd {} || exit 125\n{}\n",
            sh_quote(cwd.as_os_str()),
            t.script
        );
        fs::write(run.join(format!("tests/{i}.sh")), script)?;
        fs::write(run.join(format!("tests/{i}.name")), &t.name)?;
        let secs = t.timeout.as_secs().max(1);
        fs::write(run.join(format!("tests/{i}.timeout")), secs.to_string())?;
    }
    Ok(run)
}

/// Keeps the newest `keep` run directories (names start with a millisecond timestamp).
fn prune_runs(runs: &Path, keep: usize) -> Result<()> {
    let mut dirs: Vec<PathBuf> = fs::read_dir(runs)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    let excess = dirs.len().saturating_sub(keep);
    for d in &dirs[..excess] {
        // Best effort: a concurrent run may be removing the same directory.
        let _ = fs::remove_dir_all(d);
    }
    Ok(())
}

fn run_native(opts: &VmOptions, run: &Path, tests: &[GuestTest]) -> Result<()> {
    println!(
        "vcan: host kernel has vcan; running {} tests natively",
        tests.len()
    );
    let st = Command::new("sh")
        .arg(run.join("guest-run.sh"))
        .arg(run)
        .current_dir(&opts.root)
        .stdin(Stdio::null())
        .status()
        .context("running guest-run.sh")?;
    ensure!(st.success(), "guest-run.sh failed natively ({st})");
    Ok(())
}

/// Kills the spawned qemu (by its own PID) unless it has already been reaped.
struct QemuGuard(Option<Child>);

impl Drop for QemuGuard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Boots the guest on `run`, streams its markers, waits for it to power off.
/// Returns the console log path.
fn boot_and_run(
    opts: &VmOptions,
    img: &VmImage,
    run: &Path,
    tests: &[GuestTest],
) -> Result<PathBuf> {
    let initrd = run.join("initramfs.cpio.gz");
    provision::build_initramfs(img, &opts.root.join("tools/vm/init.sh"), &initrd)?;
    let console = run.join("console.log");
    let log = fs::File::create(&console)?;
    let mut cmd = Command::new("qemu-system-x86_64");
    cmd.args(["-accel", "tcg", "-nographic", "-no-reboot", "-nic", "none"])
        .args(["-m", &opts.memory_mib.to_string()])
        .args(["-smp", &opts.cpus.to_string()])
        .arg("-kernel")
        .arg(&img.kernel)
        .arg("-initrd")
        .arg(&initrd)
        .arg("-append")
        .arg(format!(
            "console=ttyS0 panic=-1 quiet vsc_run={} vsc_ws={}{}",
            run.display(),
            opts.root.display(),
            if opts.target_needs_share() {
                format!(" vsc_tgt={}", opts.target_dir.display())
            } else {
                String::new()
            }
        ))
        // The real CAN pair: two Kvaser PCIcan boards (one SJA1000 each) on
        // one emulated bus; the guest's kvaser_pci driver makes them can0, can1.
        .args(["-object", "can-bus,id=canbus0"])
        .args(["-device", "kvaser_pci,canbus=canbus0"])
        .args(["-device", "kvaser_pci,canbus=canbus0"])
        // multidevs=remap: the host root spans several filesystems (/proc and
        // /sys both have inode 1); without it their 9p file IDs collide and the
        // guest mounts sysfs over what it thinks is /proc as well.
        .args([
            "-virtfs",
            "local,path=/,mount_tag=host,security_model=none,readonly=on,multidevs=remap",
        ])
        // The workspace again, on its own tag: the guest mounts tmpfs over
        // /tmp, /run and /var/tmp (GUEST_TMPFS), and a clone that lives there
        // (CI may clone anywhere) must stay visible at the same path.
        .arg("-virtfs")
        .arg(format!(
            "local,path={},mount_tag=ws,security_model=none,readonly=on,multidevs=remap",
            opts.root.display()
        ))
        .arg("-virtfs")
        .arg(format!(
            "local,path={},mount_tag=out,security_model=none",
            run.display()
        ));
    if opts.target_needs_share() {
        // A target directory under /tmp (outside the workspace): the test
        // binaries and the run directory, at their own path (9p tag tgt).
        cmd.arg("-virtfs").arg(format!(
            "local,path={},mount_tag=tgt,security_model=none,readonly=on,multidevs=remap",
            opts.target_dir.display()
        ));
    }
    cmd.stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    println!(
        "vcan: host kernel has no vcan; booting {} in qemu (TCG), console {}",
        img.kernel_package,
        console.display()
    );
    let started = Instant::now();
    let mut guard = QemuGuard(Some(cmd.spawn().context("starting qemu-system-x86_64")?));
    // Budget after boot: every test's timeout plus its kill grace and some slack.
    let run_budget = tests
        .iter()
        .map(|t| t.timeout + Duration::from_secs(10))
        .sum::<Duration>()
        + Duration::from_secs(30);
    let mut booted: Option<Instant> = None;
    let mut shown = 0usize;
    let fail = |what: String, guard: &mut QemuGuard| -> anyhow::Error {
        if let Some(mut c) = guard.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        anyhow::anyhow!(
            "{what}; console log {}, last lines:\n{}",
            console.display(),
            provision::tail(&console, 30)
        )
    };
    let status: ExitStatus = loop {
        std::thread::sleep(Duration::from_millis(100));
        let text = fs::read(&console)
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .unwrap_or_default();
        // Only whole lines are shown; a partial last line waits for the next poll.
        let complete =
            text.lines().count() - usize::from(!text.is_empty() && !text.ends_with('\n'));
        for line in text.lines().take(complete).skip(shown) {
            // The first line can carry SeaBIOS's terminal escapes before the marker.
            if let Some(at) = line.find("VSC-VM: ") {
                println!("vm: {}", line[at + 8..].trim_end());
            }
        }
        shown = complete;
        if text.contains("VSC-VM: FATAL") {
            return Err(fail("the guest reported a fatal error".into(), &mut guard));
        }
        if booted.is_none() && text.contains("VSC-VM: booted") {
            booted = Some(Instant::now());
            println!("vm: boot took {:.1} s", started.elapsed().as_secs_f64());
        }
        let child = guard.0.as_mut().context("qemu child")?;
        if let Some(st) = child.try_wait()? {
            guard.0 = None;
            break st;
        }
        match booted {
            None if started.elapsed() > opts.boot_timeout => {
                return Err(fail(
                    format!("the VM did not boot within {:?}", opts.boot_timeout),
                    &mut guard,
                ));
            }
            Some(b) if b.elapsed() > run_budget => {
                return Err(fail(
                    format!("the guest did not finish within {run_budget:?} of booting"),
                    &mut guard,
                ));
            }
            _ => {}
        }
    };
    let tail = || provision::tail(&console, 30);
    ensure!(
        booted.is_some(),
        "qemu exited ({status}) before the guest booted; console log {}:\n{}",
        console.display(),
        tail()
    );
    ensure!(
        run.join("results/done").is_file(),
        "qemu exited ({status}) before the guest finished its tests; console log {}:\n{}",
        console.display(),
        tail()
    );
    ensure!(
        status.success(),
        "qemu exited with {status}; console log {}:\n{}",
        console.display(),
        tail()
    );
    println!(
        "vm: guest ran and powered off in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    Ok(console)
}

/// Reads every test's result; a missing one is a harness error.
fn collect(run: &Path, tests: &[GuestTest], console: Option<&Path>) -> Result<Vec<Outcome>> {
    let mut out = Vec::with_capacity(tests.len());
    for (i, t) in tests.iter().enumerate() {
        let rc_path = run.join(format!("results/{i}.rc"));
        let rc = fs::read_to_string(&rc_path).with_context(|| {
            let mut m = format!(
                "test {:?} left no result file {}",
                t.name,
                rc_path.display()
            );
            if let Some(c) = console {
                let _ = write!(
                    m,
                    "; console log {}:\n{}",
                    c.display(),
                    provision::tail(c, 30)
                );
            }
            m
        })?;
        let mut f = rc.split_whitespace();
        let exit_code: i32 = f
            .next()
            .and_then(|s| s.parse().ok())
            .with_context(|| format!("bad result file {}: {rc:?}", rc_path.display()))?;
        let ns: u64 = f.next().and_then(|s| s.parse().ok()).unwrap_or_default();
        out.push(Outcome {
            name: t.name.clone(),
            exit_code,
            elapsed: Duration::from_nanos(ns),
            log: run.join(format!("results/{i}.log")),
        });
    }
    Ok(out)
}

fn print_summary(report: &RunReport) {
    for o in &report.outcomes {
        let verdict = if o.passed() { "PASS" } else { "FAIL" };
        let why = match o.exit_code {
            0 => String::new(),
            124 | 137 => format!(" (timed out, exit {})", o.exit_code),
            c => format!(" (exit {c})"),
        };
        println!(
            "vcan: {verdict} {}{why} in {:.2} s, log {}",
            o.name,
            o.elapsed.as_secs_f64(),
            o.log.display()
        );
        for line in provision::tail(&o.log, 60).lines() {
            println!("    | {line}");
        }
    }
    println!("{} passed, {} failed", report.passed(), report.failed());
}

/// Quotes for POSIX sh: single quotes, with `'` spelled `'\''`.
fn sh_quote(s: &OsStr) -> String {
    format!("'{}'", s.to_string_lossy().replace('\'', r"'\''"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn package_ids_name_their_package() {
        assert!(package_id_names("path+file:///w/daemon/vscd#0.1.0", "vscd"));
        assert!(package_id_names(
            "path+file:///w/tools/emu#vsc-emu@0.1.0",
            "vsc-emu"
        ));
        assert!(!package_id_names(
            "path+file:///w/tools/emu#vsc-emu@0.1.0",
            "vscd"
        ));
        assert!(!package_id_names("path+file:///w/daemon/vscd#0.1.0", "vsc"));
        assert!(!package_id_names("registry+https://x#zenoh@1.0.0", "vscd"));
    }

    #[test]
    fn guest_tmpfs_hides_tmp_but_not_the_workspace() {
        assert!(hidden_in_guest(Path::new("/tmp/target/debug")));
        assert!(hidden_in_guest(Path::new("/run/user/0")));
        assert!(!hidden_in_guest(Path::new("/work/main/target")));
        assert!(!hidden_in_guest(Path::new("/tmpx")));
    }

    #[test]
    fn sh_quote_survives_single_quotes() {
        assert_eq!(sh_quote(OsStr::new("a b")), "'a b'");
        assert_eq!(sh_quote(OsStr::new("it's")), r"'it'\''s'");
    }

    #[test]
    fn command_test_quotes_every_argument() {
        let t = GuestTest::command("x", "/bin/echo", ["a b", "$HOME"], Duration::from_secs(1));
        assert_eq!(t.script, "exec '/bin/echo' 'a b' '$HOME'");
        let t = t.with_env("K", "v w");
        assert_eq!(t.script, "export K='v w'\nexec '/bin/echo' 'a b' '$HOME'");
    }

    #[test]
    fn target_directory_comes_from_cargo_metadata() {
        let json = br#"{"packages":[],"target_directory":"/nonexistent/target-x","version":1}"#;
        assert_eq!(
            target_dir_from_metadata(json).expect("valid"),
            Path::new("/nonexistent/target-x")
        );
        assert!(target_dir_from_metadata(br#"{"target_directory":"rel"}"#).is_err());
        assert!(target_dir_from_metadata(b"{}").is_err());
    }

    #[test]
    fn rig_configs_are_the_files_with_the_run_keys_set() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let text = rig_config(&root.join("config/vcan_realtime.toml"), &lockstep_sets("t"))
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
    fn cargo_artifact_message_yields_test_binary() {
        let msg = serde_json::json!({
            "reason": "compiler-artifact",
            "manifest_path": "/w/tests/vcan/Cargo.toml",
            "target": {"name": "vcan_smoke", "kind": ["test"]},
            "profile": {"test": true},
            "executable": "/w/target/debug/deps/vcan_smoke-abc"
        });
        let b = test_binary_from_message(&msg).expect("test artifact");
        assert_eq!(b.name, "vcan_smoke");
        assert_eq!(b.manifest_dir, Path::new("/w/tests/vcan"));
        assert_eq!(b.kind, ["test"]);
        let mut lib = msg.clone();
        lib["profile"]["test"] = serde_json::json!(false);
        lib["executable"] = serde_json::Value::Null;
        assert!(test_binary_from_message(&lib).is_none());
    }
}
