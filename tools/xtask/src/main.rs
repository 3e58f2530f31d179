//! `cargo xtask`: the one entry point shared by local runs and CI.
//!
//! - `cargo xtask test`: rustfmt check, clippy (-D warnings), the `no_std`
//!   rule of the stage crates (also alone: `cargo xtask no-std`), the whole
//!   test suite, a short run of every fuzz target, then the vcan tests (natively where the kernel has vcan,
//!   otherwise in a throwaway microVM the harness provisions itself; see
//!   [`vm`]). `.ci/run` calls exactly this;
//! - `cargo xtask vcan [TEST...]`: only the vcan tests (or only those named);
//! - `cargo xtask vcan-realtime`: the realtime rig runs (timer-mode daemon
//!   against the free-running stage; full topology on vcan0, split over the
//!   real CAN pair), kept out of `test` because under TCG they can fail by
//!   chance (see [`vm::realtime_tests`]);
//! - `cargo xtask vcan-sh SNIPPET`: run a shell snippet on vcan (dev aid);
//! - `cargo xtask vcan-provision`: install/fetch what the microVM needs;
//! - `cargo xtask bench`: the benchmarks whose figures the README quotes;
//! - `cargo xtask bench-rt`: the daemon's wake-up latency against cyclictest
//!   (see `bench.rs`);
//! - `cargo xtask bench-vcan`: the sample -> duty round trip over vcan against
//!   a raw socket echo (natively or in the microVM; see `bench.rs`).
//! - `cargo xtask bench-emulate [--runs N] [--dev]`: N real-time
//!   `vscd --emulate` runs per topology against their lockstep runs (see
//!   `bench.rs`);
//! - `cargo xtask mcap-check`: two short `vscd --emulate` recordings
//!   (lockstep and real time) read with Python's `mcap` and every message
//!   validated against its channel's schema with `jsonschema` (a venv under
//!   the clients' venv, see [`clients`]); part of `test`;
//! - `cargo xtask stress [--burners N] SUBCOMMAND...`: a subcommand run
//!   while N threads (default one per CPU) keep the cores busy (see
//!   [`stress`]);
//! - `cargo xtask clients`: install (or reuse) the third-party clients of
//!   the interoperability tests under `<target>/clients/` (see [`clients`]);
//! - `cargo xtask fuzz-build [RUNS]`: build the cargo-fuzz targets of `fuzz/`
//!   on the stable toolchain (coverage-instrumented, no sanitizer) and run
//!   each for RUNS inputs (default 20000; 0 = build only); see `fuzz/README.md`.
//!
//! Every step prints what it runs; the first failure stops the run with a
//! non-zero exit.

mod apt;
mod bench;
mod clients;
mod rt_deps;
mod stress;
mod units;
mod vm;

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use anyhow::{Context, Result, bail};

fn workspace_root() -> PathBuf {
    // tools/xtask -> workspace root
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    here.canonicalize().unwrap_or(here)
}

fn cargo() -> Command {
    let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    c.current_dir(workspace_root());
    c
}

fn run(what: &str, mut cmd: Command) -> Result<()> {
    eprintln!("xtask: {what}: {cmd:?}");
    let t0 = std::time::Instant::now();
    let st = cmd.status().with_context(|| format!("starting {what}"))?;
    // Each step's time, so a slow CI run says where the time went.
    eprintln!("xtask: {what}: {:.0} s", t0.elapsed().as_secs_f64());
    if !st.success() {
        bail!("{what} failed ({st})");
    }
    Ok(())
}

/// The vcan tests (or the realtime one); with `only`, just the tests whose
/// names are listed (a development aid: `cargo xtask vcan kill_tests`).
fn vcan(realtime: bool, only: &[String]) -> Result<()> {
    let opts = vm::VmOptions::new(workspace_root())?;
    if !realtime {
        // The host-side cantools checks of the candump logs.
        clients::ensure(&workspace_root())?;
    }
    let mut tests = if realtime {
        vm::realtime_tests(&opts)?
    } else {
        vm::smoke_tests(&opts)?
    };
    if !only.is_empty() {
        tests.retain(|t| only.contains(&t.name));
        anyhow::ensure!(!tests.is_empty(), "no vcan test is named {only:?}");
    }
    let report = vm::run_vcan_tests(&opts, &tests)?;
    vm::cantools_checks(&opts, &report)?;
    eprintln!(
        "xtask: vcan tests ran in {:?} mode, run directory {}",
        report.mode,
        report.run_dir.display()
    );
    if let Some(c) = &report.console_log {
        eprintln!("xtask: vcan console log {}", c.display());
    }
    Ok(())
}

fn test() -> Result<()> {
    let mut c = cargo();
    c.args(["fmt", "--all", "--", "--check"]);
    run("rustfmt", c)?;
    let mut c = cargo();
    c.args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--",
        "-D",
        "warnings",
    ]);
    run("clippy", c)?;
    no_std()?;
    let graph = rt_deps::check()?;
    rt_deps::check_shipped()?;
    eprintln!(
        "xtask: rt-deps: the real-time crates' graph holds only {} packages, all allowed; no shipped binary enables test support",
        graph.len()
    );
    units::verify(&workspace_root())?;
    // The lab-config test (daemon/telemetry/tests/zenoh/lab_config.rs) makes its
    // throwaway TLS certificates with the openssl CLI.
    ensure_tool(
        "openssl",
        "version",
        "openssl",
        "the lab TLS test makes its certificates with the openssl CLI",
    )?;
    // The interoperability tests' clients (Python: cantools, eclipse-zenoh,
    // mcap, jsonschema; node: @foxglove/ws-protocol) under <target>/clients,
    // where the tests find them.
    clients::ensure(&workspace_root())?;
    let mut c = cargo();
    c.args(["test", "--workspace"]);
    run("tests", c)?;
    // A short run of every fuzz target (libfuzzer-sys compiles libFuzzer's
    // C++ sources: g++ is installed when missing).
    ensure_tool(
        "g++",
        "--version",
        "g++",
        "libfuzzer-sys builds libFuzzer from its C++ sources",
    )?;
    fuzz_build(&[CI_FUZZ_RUNS.to_string()])?;
    mcap_check()?;
    vcan(false, &[])
}

/// Installs Debian's `package` when `tool probe` cannot be started.
fn ensure_tool(tool: &str, probe: &str, package: &str, why: &str) -> Result<()> {
    let found = Command::new(tool)
        .arg(probe)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok();
    if found {
        return Ok(());
    }
    apt::install(package, why, &workspace_root().join("target/xtask-apt.log"))
}

/// Inputs per fuzz target in `cargo xtask test`: a smoke run (seconds once
/// built), so a decoder that panics on an easy input fails CI.
const CI_FUZZ_RUNS: u64 = 20_000;

/// `cargo xtask mcap-check`: records a lockstep and a real-time
/// `vscd --emulate` run (example 2, 0.6 s) and checks the
/// files with independent readers (`tools/py/mcap_check.py`): every
/// message valid against its channel's JSON Schema, the lockstep file
/// holding every tick on the plant time axis.
fn mcap_check() -> Result<()> {
    let root = workspace_root();
    let t0 = std::time::Instant::now();
    let (python, _) = clients::ensure(&root)?;
    // The binary as `cargo test --workspace` builds it (same features, so
    // after the test step this builds nothing).
    let vscd = vm::build_binary(&vm::VmOptions::new(root.clone())?, "vscd", "vscd")?;
    // Example 2, 0.6 s (12 001 ticks): enough for every channel and the
    // start-up events; validating each message in Python costs about 1 ms.
    let base = root.join("target/xtask/mcap-check");
    std::fs::create_dir_all(&base)?;
    let cfg = base.join("run.toml");
    let text = std::fs::read_to_string(root.join("config/example2.toml"))?
        + "\n# --- appended by cargo xtask mcap-check ---\n[daemon]\nduration_s = 0.6\nconnect_s = 0.3\ndisconnect_s = 0.5\nstatus_hz = 0.0\n\n[rt]\npriority = 0\nmlockall = false\ncpu_dma_latency_zero = false\n";
    std::fs::write(&cfg, text)?;
    for (mode, lockstep) in [("plant", true), ("wall", false)] {
        let dir = base.join(mode);
        let _ = std::fs::remove_dir_all(&dir);
        let mut c = Command::new(&vscd);
        c.args(["--emulate", "-q", "--no-telemetry", "--mcap"])
            .arg(&dir)
            .arg(&cfg);
        if lockstep {
            c.arg("--lockstep");
        }
        eprintln!("xtask: record ({mode} time): {c:?}");
        let out = c.output().context("starting vscd")?;
        let stdout = String::from_utf8_lossy(&out.stdout);
        // Exit 4: a real-time run on a loaded machine may trip; its file is
        // checked all the same.
        if !(out.status.success() || out.status.code() == Some(4)) {
            bail!(
                "vscd --emulate failed ({}): {stdout}{}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let samples = stdout
            .split_once(" samples), ")
            .and_then(|(a, _)| a.rsplit('(').next())
            .and_then(|n| n.trim().parse::<u64>().ok())
            .with_context(|| format!("no recording line in the summary: {stdout}"))?;
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)?
            .map(|e| e.map(|e| e.path()))
            .collect::<std::io::Result<_>>()?;
        files.sort();
        let mut c = Command::new(&python);
        c.arg(root.join("tools/py/mcap_check.py"))
            .args(["--expect-samples", &samples.to_string()])
            .args(["--expect-time-base", mode])
            .args(&files);
        run(&format!("mcap_check ({mode} time)"), c)?;
        if lockstep && samples != 12_001 {
            bail!("the 0.6 s lockstep recording holds {samples} of 12001 samples");
        }
    }
    eprintln!(
        "xtask: mcap-check passed in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Crates a stage's firmware builds from, and what their normal (non
/// proc-macro) dependency graph may hold: the rule that keeps them `no_std`
/// and free of allocation-heavy or std-only crates, checked on the graph
/// rather than left to discipline.
const NO_STD_ALLOWED: [&str; 5] = ["vsc-stage", "vsc-control", "vsc-proto", "libm", "thiserror"];

/// `vsc-stage` builds as `#![no_std]` with vsc-control and vsc-proto
/// without their `std` features, and its dependency graph (normal edges,
/// proc macros excluded: they run on the build host) is only
/// [`NO_STD_ALLOWED`], none of them with a `std` feature on.
fn no_std() -> Result<()> {
    let mut c = cargo();
    c.args(["build", "-p", "vsc-stage"]);
    run("no_std build of vsc-stage", c)?;
    for (pkg, what) in [
        ("vsc-control", "no_std build of vsc-control"),
        ("vsc-proto", "no_std build of vsc-proto"),
    ] {
        let mut c = cargo();
        c.args(["build", "-p", pkg, "--no-default-features"]);
        run(what, c)?;
    }
    let out = cargo()
        .args([
            "tree",
            "-p",
            "vsc-stage",
            "-e",
            "normal,no-proc-macro",
            "--prefix",
            "none",
            "--format",
            "{p} {f}",
        ])
        .output()
        .context("cargo tree")?;
    anyhow::ensure!(out.status.success(), "cargo tree -p vsc-stage failed");
    let tree = String::from_utf8_lossy(&out.stdout);
    for line in tree.lines().filter(|l| !l.trim().is_empty()) {
        let name = line.split_whitespace().next().unwrap_or("");
        anyhow::ensure!(
            NO_STD_ALLOWED.contains(&name),
            "vsc-stage's dependency graph holds {line:?}: only {NO_STD_ALLOWED:?} may be there (stage firmware is no_std)"
        );
        anyhow::ensure!(
            !line.split([' ', ',']).any(|f| f == "std"),
            "{line:?}: the `std` feature is on in vsc-stage's dependency graph"
        );
    }
    eprintln!(
        "xtask: no_std: vsc-stage, vsc-control, vsc-proto build without std; graph {NO_STD_ALLOWED:?}"
    );
    Ok(())
}

fn bench() -> Result<()> {
    let mut c = cargo();
    c.args(["bench", "--workspace"]);
    run("benchmarks", c)
}

/// The fuzz targets of `fuzz/` and the extra seed directory each one reads.
const FUZZ_TARGETS: [(&str, Option<&str>); 3] = [
    ("decode_frame", None),
    ("e2e_stream", None),
    ("config_toml", Some("config")),
];

/// `cargo xtask fuzz-build [RUNS]`: builds `fuzz/` (its own workspace) as
/// `cargo fuzz build -s none` would, with the stable toolchain: libFuzzer's
/// coverage instrumentation through `-Cpasses=sancov-module` and
/// `--cfg fuzzing`, for an explicit `--target` so build scripts and proc
/// macros stay uninstrumented. Then runs each target for `runs` inputs from
/// a scratch corpus under `fuzz/target/` (crashes go to `fuzz/artifacts/`).
fn fuzz_build(args: &[String]) -> Result<()> {
    let runs: u64 = match args.first() {
        Some(n) => n
            .parse()
            .with_context(|| format!("RUNS {n:?} is not a number"))?,
        None => 20_000,
    };
    let root = workspace_root();
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let vv = Command::new(&rustc)
        .arg("-vV")
        .output()
        .context("running rustc -vV")?;
    let host = String::from_utf8_lossy(&vv.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: ").map(str::to_owned))
        .context("rustc -vV names no host")?;
    let flags = [
        "--cfg fuzzing",
        "-Cpasses=sancov-module",
        "-Cllvm-args=-sanitizer-coverage-level=4",
        "-Cllvm-args=-sanitizer-coverage-inline-8bit-counters",
        "-Cllvm-args=-sanitizer-coverage-pc-table",
        "-Cllvm-args=-sanitizer-coverage-trace-compares",
        "-Cdebug-assertions",
        "-Coverflow-checks",
    ];
    let mut c = cargo();
    c.args([
        "build",
        "--release",
        "--manifest-path",
        "fuzz/Cargo.toml",
        "--target",
        &host,
    ])
    .env("RUSTFLAGS", flags.join(" "))
    .env_remove("CARGO_ENCODED_RUSTFLAGS")
    .env_remove("CARGO_TARGET_DIR");
    let t0 = std::time::Instant::now();
    run("fuzz build", c)?;
    eprintln!(
        "xtask: fuzz targets built in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    if runs == 0 {
        return Ok(());
    }
    let bin_dir = root.join("fuzz/target").join(&host).join("release");
    for (target, seeds) in FUZZ_TARGETS {
        let corpus = root.join("fuzz/target/xtask-corpus").join(target);
        let artifacts = root.join("fuzz/artifacts").join(target);
        std::fs::create_dir_all(&corpus).with_context(|| format!("creating {corpus:?}"))?;
        std::fs::create_dir_all(&artifacts).with_context(|| format!("creating {artifacts:?}"))?;
        let mut c = Command::new(bin_dir.join(target));
        c.current_dir(&root)
            .arg(format!("-runs={runs}"))
            .arg(format!("-artifact_prefix={}/", artifacts.display()))
            .arg(&corpus);
        if target == "config_toml" {
            c.arg(format!(
                "-dict={}",
                root.join("fuzz/config_toml.dict").display()
            ));
        }
        if let Some(s) = seeds {
            c.arg(root.join(s));
        }
        // libFuzzer reports every new input: keep that in a log, show it on failure.
        let log_path = root
            .join("fuzz/target/xtask-corpus")
            .join(format!("{target}.log"));
        let log = std::fs::File::create(&log_path).with_context(|| format!("{log_path:?}"))?;
        c.stderr(log);
        let t0 = std::time::Instant::now();
        if let Err(e) = run(&format!("fuzz {target}"), c) {
            let text = std::fs::read_to_string(&log_path).unwrap_or_default();
            let lines: Vec<&str> = text.lines().collect();
            eprintln!("{}", lines[lines.len().saturating_sub(60)..].join("\n"));
            return Err(e.context(format!("fuzz {target}: log {}", log_path.display())));
        }
        eprintln!(
            "xtask: fuzz {target}: {runs} runs in {:.1} s",
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    dispatch(&args)
}

/// One subcommand with its arguments.
fn dispatch(args: &[String]) -> Result<()> {
    match args.first().map(String::as_str) {
        Some("test") | Some("ci") => test(),
        Some("vcan") => vcan(false, &args[1..]),
        Some("vcan-realtime") => vcan(true, &[]),
        Some("vcan-sh") => {
            let opts = vm::VmOptions::new(workspace_root())?;
            let snippet = args[1..].join(" ");
            let t = vm::GuestTest::shell("sh", snippet, Duration::from_secs(30));
            vm::run_vcan_tests(&opts, &[t]).map(|_| ())
        }
        Some("vcan-provision") => {
            let opts = vm::VmOptions::new(workspace_root())?;
            let img = vm::provision(&opts)?;
            eprintln!(
                "xtask: vm ready: {} ({})",
                img.kernel.display(),
                img.kernel_package
            );
            Ok(())
        }
        Some("bench") => bench(),
        Some("bench-rt") => bench::bench_rt(&workspace_root(), &args[1..]),
        Some("bench-vcan") => bench::bench_vcan(&workspace_root(), &args[1..]),
        Some("fuzz-build") => fuzz_build(&args[1..]),
        Some("no-std") => no_std(),
        Some("rt-deps") => rt_deps::check().and_then(|g| {
            rt_deps::check_shipped()?;
            eprintln!("xtask: rt-deps: {g:?}; no shipped binary enables test support");
            Ok(())
        }),
        Some("mcap-check") => mcap_check(),
        Some("clients") => clients::ensure(&workspace_root()).map(|_| ()),
        Some("bench-emulate") => bench::bench_emulate(&workspace_root(), &args[1..]),
        Some("stress") => stress::run(&args[1..], dispatch),
        _ => {
            eprintln!(
                "usage: cargo xtask <test|ci|stress [--burners N] SUBCOMMAND...|clients|vcan [TEST...]|vcan-realtime|vcan-sh SNIPPET|vcan-provision|bench|bench-rt|bench-vcan|fuzz-build [RUNS]|no-std|rt-deps|mcap-check|bench-emulate [--runs N] [--dev]>"
            );
            std::process::exit(2)
        }
    }
}
