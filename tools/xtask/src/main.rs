//! `cargo xtask`: the one entry point shared by local runs and CI.
//!
//! - `cargo xtask test`: rustfmt check, clippy (-D warnings), the whole test
//!   suite, then the vcan tests (natively where the kernel has vcan,
//!   otherwise in a throwaway microVM the harness provisions itself; see
//!   [`vm`]). `.ci/run` calls exactly this;
//! - `cargo xtask vcan`: only the vcan tests;
//! - `cargo xtask vcan-realtime`: the realtime rig run (timer-mode daemon
//!   against the free-running stage), kept out of `test` because under TCG it
//!   fails by chance (see [`vm::realtime_tests`]);
//! - `cargo xtask vcan-sh SNIPPET`: run a shell snippet on vcan (dev aid);
//! - `cargo xtask vcan-provision`: install/fetch what the microVM needs;
//! - `cargo xtask bench`: the benchmarks whose figures the README quotes;
//! - `cargo xtask bench-rt`: the daemon's wake-up latency against cyclictest
//!   (see `bench.rs`);
//! - `cargo xtask bench-vcan`: the sample -> duty round trip over vcan against
//!   a raw socket echo (natively or in the microVM; see `bench.rs`).
//!
//! Every step prints what it runs; the first failure stops the run with a
//! non-zero exit.

mod bench;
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
    let st = cmd.status().with_context(|| format!("starting {what}"))?;
    if !st.success() {
        bail!("{what} failed ({st})");
    }
    Ok(())
}

fn vcan(realtime: bool) -> Result<()> {
    let opts = vm::VmOptions::new(workspace_root())?;
    let tests = if realtime {
        vm::realtime_tests(&opts)?
    } else {
        vm::smoke_tests(&opts)?
    };
    let report = vm::run_vcan_tests(&opts, &tests)?;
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
    let mut c = cargo();
    c.args(["test", "--workspace"]);
    run("tests", c)?;
    vcan(false)
}

fn bench() -> Result<()> {
    let mut c = cargo();
    c.args(["bench", "--workspace"]);
    run("benchmarks", c)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("test") | Some("ci") => test(),
        Some("vcan") => vcan(false),
        Some("vcan-realtime") => vcan(true),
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
        _ => {
            eprintln!(
                "usage: cargo xtask <test|ci|vcan|vcan-realtime|vcan-sh SNIPPET|vcan-provision|bench|bench-rt|bench-vcan>"
            );
            std::process::exit(2)
        }
    }
}
