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

mod boot;
mod build;
mod cpio;
mod provision;
mod rigs;

use std::ffi::OsStr;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail, ensure};

pub use build::build_binary;
pub use provision::VmImage;
pub use rigs::{cantools_checks, realtime_tests, smoke_tests};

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
        Some(img) => Some(boot::boot_and_run(opts, img, &run_dir, tests)?),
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
}
