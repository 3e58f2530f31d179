//! The daemon benchmarks: `cargo xtask bench-rt` and `cargo xtask bench-vcan`.
//!
//! - [`bench_rt`]: wake-up latency of the daemon's RT loop against
//!   cyclictest, one after the other in the same invocation, at the same
//!   interval (the 20 kHz period, 50 us) and SCHED_FIFO priority. cyclictest
//!   (`-m -p P -i 50 -D Ns -q -h 1000`) first; then the daemon's loop alone
//!   (`daemon/vscd/benches/rt_loop.rs`: `RtLoop` in timer mode as vscd builds
//!   it, fed one sample per ms by a normal thread, so the second CPU is as
//!   free as for cyclictest); then the real daemon binary with its emulated
//!   stage (`vscd --emulate CONFIG --timing timer --priority P -q`, design
//!   example 2 with `daemon.duration_s = N`), each for as long. All keep
//!   a 1 us-bin histogram with 1000 bins (cyclictest's `-h`, the daemon's
//!   `deadline::Stat`), and p99 is taken from each the same way (smallest
//!   bin holding at least ceil(0.99 n) values), so the ratios
//!   daemon / cyclictest compare like with like. rt-tests is installed with
//!   apt when cyclictest is missing.
//! - [`bench_vcan`]: the sample -> duty round trip of `vscd --interface
//!   vcan0 --timing sample` against a raw socket echo peer, measured by
//!   `tests/vcan/rtt_bench.rs` where vcan exists (natively, or in the
//!   microVM through [`vm::run_vcan_tests`]).
//!
//! Both print the machine (CPU model, CPUs, kernel, load) with the figures:
//! they are figures, not pass/fail. On the 2-vCPU KVM guests this project
//! runs on, the hypervisor dominates the worst case and the two cores are
//! shared with whatever else runs, so the tail moves from run to run.
//! Reports are also written to `target/bench/`.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail, ensure};

use crate::vm;

/// Histogram bins of both tools (1 us each), as the daemon's `HIST_BINS`.
const HIST_BINS: usize = 1000;
/// The daemon's period with design example 2 (20 kHz) \[us\].
const INTERVAL_US: u32 = 50;

/// A latency distribution from a 1 us histogram \[us\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latency {
    /// Values.
    pub count: u64,
    /// Smallest \[us\].
    pub min_us: f64,
    /// Mean \[us\].
    pub mean_us: f64,
    /// 99th percentile, whole us from the histogram (the max when it falls in
    /// the overflow bin).
    pub p99_us: f64,
    /// Largest \[us\].
    pub max_us: f64,
}

/// p99 from histogram `bins` plus `overflow` values above it, the rule of
/// the daemon's `Stat::percentile_us`: the smallest bin `b` such that at
/// least ceil(0.99 n) values lie in bins `0..=b`; `None` if that point is in
/// the overflow.
fn p99_of(bins: &[u64], overflow: u64) -> Option<u64> {
    let n: u64 = bins.iter().sum::<u64>() + overflow;
    let need = ((0.99 * n as f64).ceil() as u64).max(1);
    let mut acc = 0;
    for (i, &c) in bins.iter().enumerate() {
        acc += c;
        if acc >= need {
            return Some(i as u64);
        }
    }
    None
}

/// Parses `cyclictest -q -h N` output of one thread.
fn parse_cyclictest(out: &str) -> Result<Latency> {
    let mut bins = Vec::new();
    let field = |name: &str| -> Option<f64> {
        out.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|r| r.split_whitespace().next())
            .and_then(|v| v.parse().ok())
    };
    let min = field("# Min Latencies:");
    let avg = field("# Avg Latencies:");
    let max = field("# Max Latencies:");
    let overflow = field("# Histogram Overflows:").unwrap_or(0.0) as u64;
    for l in out.lines().filter(|l| !l.starts_with('#')) {
        let mut t = l.split_whitespace();
        if let (Some(Ok(bin)), Some(Ok(c))) = (
            t.next().map(str::parse::<usize>),
            t.next().map(str::parse::<u64>),
        ) {
            if bins.len() <= bin {
                bins.resize(bin + 1, 0);
            }
            bins[bin] = c;
        }
    }
    let (Some(min), Some(avg), Some(max)) = (min, avg, max) else {
        bail!("cyclictest printed no Min/Avg/Max Latencies line:\n{out}");
    };
    ensure!(!bins.is_empty(), "cyclictest printed no histogram:\n{out}");
    let count = bins.iter().sum::<u64>() + overflow;
    Ok(Latency {
        count,
        min_us: min,
        mean_us: avg,
        p99_us: p99_of(&bins, overflow).map_or(max, |b| b as f64),
        max_us: max,
    })
}

/// `min X mean Y p99 Z max W us` of a vscd summary timing line.
fn parse_timing_line(l: &str) -> Option<[f64; 4]> {
    let t: Vec<&str> = l.split_whitespace().collect();
    let after = |k: &str| {
        t.iter()
            .position(|&w| w == k)
            .and_then(|i| t.get(i + 1))
            .and_then(|v| v.parse::<f64>().ok())
    };
    Some([after("min")?, after("mean")?, after("p99")?, after("max")?])
}

/// The daemon's run: the 20 kHz group's wake latency, ticks and overruns,
/// and the RT line.
#[derive(Debug, Clone, PartialEq)]
struct DaemonRun {
    wake: Latency,
    overruns: u64,
    rt: String,
}

fn parse_vscd_summary(out: &str) -> Result<DaemonRun> {
    let rt = out
        .lines()
        .find(|l| l.contains("deadlines ("))
        .map(|l| {
            let l = l.trim().trim_end_matches(':');
            let l = l.strip_prefix("deadlines (").unwrap_or(l);
            l.strip_suffix(')').unwrap_or(l).to_owned()
        })
        .unwrap_or_default();
    let mut lines = out
        .lines()
        .skip_while(|l| !l.contains("20 kHz current loop:"));
    let head = lines
        .next()
        .with_context(|| format!("no 20 kHz group in the vscd summary:\n{out}"))?;
    let nums: Vec<u64> = head
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    // "20 kHz current loop: N ticks, M overruns, ..."
    let (ticks, overruns) = match nums.as_slice() {
        [_, n, m, ..] => (*n, *m),
        _ => bail!("cannot read ticks/overruns from {head:?}"),
    };
    let wake = lines
        .find(|l| l.contains("wake latency"))
        .and_then(parse_timing_line)
        .with_context(|| format!("no wake latency line in the vscd summary:\n{out}"))?;
    Ok(DaemonRun {
        wake: Latency {
            count: ticks,
            min_us: wake[0],
            mean_us: wake[1],
            p99_us: wake[2],
            max_us: wake[3],
        },
        overruns,
        rt,
    })
}

/// The `rt_loop` bench's output: its `rt_loop: N ticks at P us, M overruns`
/// line, the RT set-up line and the wake latency line.
fn parse_rt_loop(out: &str) -> Result<DaemonRun> {
    let rt = out
        .lines()
        .find_map(|l| l.strip_prefix("rt_loop: vscd: "))
        .unwrap_or_default()
        .to_owned();
    let counts = out
        .lines()
        .find(|l| l.contains(" ticks at "))
        .with_context(|| format!("no tick count in the rt_loop output:\n{out}"))?;
    let nums: Vec<u64> = counts
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    let (ticks, overruns) = match nums.as_slice() {
        [n, _, m, ..] => (*n, *m),
        _ => bail!("cannot read ticks/overruns from {counts:?}"),
    };
    let w = out
        .lines()
        .find(|l| l.contains("wake latency"))
        .and_then(parse_timing_line)
        .with_context(|| format!("no wake latency line in the rt_loop output:\n{out}"))?;
    Ok(DaemonRun {
        wake: Latency {
            count: ticks,
            min_us: w[0],
            mean_us: w[1],
            p99_us: w[2],
            max_us: w[3],
        },
        overruns,
        rt,
    })
}

/// CPU model, CPUs, kernel.
fn machine() -> String {
    let cpuinfo = fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .map(|r| r.trim_start_matches([' ', '\t', ':']).to_owned())
        .unwrap_or_else(|| "unknown CPU".into());
    let virt = if cpuinfo.contains(" hypervisor") {
        "virtual machine"
    } else {
        "bare metal"
    };
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let kernel = fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    format!(
        "machine: {model}, {cpus} CPUs ({virt}), kernel {}; the CPUs are shared with \
         everything else running (other builds and tests), so figures vary run to run",
        kernel.trim()
    )
}

fn loadavg() -> String {
    let l = fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let f: Vec<&str> = l.split_whitespace().take(3).collect();
    format!("load average {}", f.join(" "))
}

/// `target/bench/`.
fn bench_dir(root: &Path) -> Result<PathBuf> {
    let d = root.join("target").join("bench");
    fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
    Ok(d)
}

/// Runs cargo with `args` and JSON messages, returns the executable of the
/// target `name` of kind `kind` (`bin`, `bench`).
fn cargo_executable(root: &Path, args: &[&str], kind: &str, name: &str) -> Result<PathBuf> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(root)
        .args(args)
        .arg("--message-format=json-render-diagnostics")
        .stderr(Stdio::inherit());
    eprintln!("xtask: building {name}: {cmd:?}");
    let out = cmd.output().context("running cargo")?;
    ensure!(
        out.status.success(),
        "building {name} failed ({})",
        out.status
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find_map(|m| {
            if m.get("reason")?.as_str()? != "compiler-artifact" {
                return None;
            }
            let t = m.get("target")?;
            let kinds = t.get("kind")?.as_array()?;
            if t.get("name")?.as_str()? != name || !kinds.iter().any(|k| k.as_str() == Some(kind)) {
                return None;
            }
            Some(PathBuf::from(m.get("executable")?.as_str()?))
        })
        .with_context(|| format!("cargo reported no executable for {kind} {name}"))
}

/// The release `vscd` binary (the figures the README quotes are release).
fn build_vscd(root: &Path) -> Result<PathBuf> {
    cargo_executable(
        root,
        &["build", "--release", "-p", "vscd", "--bin", "vscd"],
        "bin",
        "vscd",
    )
}

fn on_path(prog: &str) -> bool {
    Command::new(prog)
        .arg("--help")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok()
}

/// Installs rt-tests with apt when cyclictest is missing (as the VM harness
/// installs qemu): `apt-get install`, and `apt-get update` once if that fails.
fn ensure_cyclictest(dir: &Path) -> Result<()> {
    if on_path("cyclictest") {
        return Ok(());
    }
    crate::apt::install(
        "rt-tests",
        "bench-rt needs cyclictest from rt-tests",
        &dir.join("apt.log"),
    )?;
    ensure!(
        on_path("cyclictest"),
        "rt-tests installed but no cyclictest on PATH"
    );
    Ok(())
}

fn value<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> Result<T> {
    match args.iter().position(|a| a == name) {
        None => Ok(default),
        Some(i) => args
            .get(i + 1)
            .and_then(|v| v.parse().ok())
            .with_context(|| format!("{name} needs a number")),
    }
}

fn latency_line(what: &str, l: &Latency) -> String {
    format!(
        "  {what:<11} {:>9} samples  min {:>6.1}  mean {:>6.1}  p99 {:>5.0}  max {:>8.1} us",
        l.count, l.min_us, l.mean_us, l.p99_us, l.max_us
    )
}

/// A PM QoS CPU latency request of 0 us (`/dev/cpu_dma_latency`), in force
/// while this is alive: what cyclictest does by default. On a KVM guest with
/// the haltpoll cpuidle driver it keeps idle vCPUs polling instead of halting
/// (a halt is a VM exit, and the wake-up then waits for the host to run the
/// vCPU again), so it moves the wake-up latency by several microseconds.
struct PmQos {
    _file: fs::File,
}

impl PmQos {
    fn zero() -> Result<Self> {
        use std::io::Write as _;
        let mut f = fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .context("opening /dev/cpu_dma_latency")?;
        f.write_all(&0i32.to_ne_bytes())
            .context("writing 0 to /dev/cpu_dma_latency")?;
        Ok(Self { _file: f })
    }
}

/// Runs `cmd`, returns its stdout; a failure carries its stderr and stdout.
fn output_of(what: &str, mut cmd: Command) -> Result<String> {
    cmd.stdin(Stdio::null());
    eprintln!("xtask: {cmd:?}");
    let out = cmd.output().with_context(|| format!("running {what}"))?;
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    ensure!(
        out.status.success(),
        "{what} failed ({}): {}{text}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(text)
}

fn log_run(report: &mut String, what: &str) {
    let _ = writeln!(report, "bench-rt: run {what} ({})", loadavg());
}

/// The latency lines of cyclictest and of `runs`, then each run's ratios to it.
fn rows(report: &mut String, head: &str, base: &Latency, runs: &[(&str, &DaemonRun)]) {
    let ratio = |a: f64, b: f64| a / b.max(1e-9);
    let _ = writeln!(report, "{head}");
    let _ = writeln!(report, "{}", latency_line("cyclictest", base));
    for (what, r) in runs {
        let _ = writeln!(report, "{}", latency_line(what, &r.wake));
    }
    for (what, r) in runs {
        let _ = writeln!(
            report,
            "  ratio {what} / cyclictest: p99 {:.2}, max {:.2}   ({} ticks overran the period)",
            ratio(r.wake.p99_us, base.p99_us),
            ratio(r.wake.max_us, base.max_us),
            r.overruns
        );
    }
}

/// `cargo xtask bench-rt [--duration S] [--priority P]`: cyclictest, then the
/// daemon's RT loop in timer mode, at 50 us and priority P (80) for S s (10)
/// per run; prints p99 and max wake latency of each and the ratios
/// daemon / cyclictest under the same PM QoS condition.
///
/// Runs, one after the other: cyclictest as given (it requests a 0 us PM QoS
/// CPU latency while it runs); the `rt_loop` bench and `vscd --emulate` with
/// the same 0 us request held by this process; then cyclictest `--laptop`
/// (no request) and `vscd --emulate` with `rt.cpu_dma_latency_zero = false`
/// (no request).
pub fn bench_rt(root: &Path, args: &[String]) -> Result<()> {
    let duration: u32 = value(args, "--duration", 10)?;
    let priority: u8 = value(args, "--priority", 80)?;
    ensure!(
        (2..=3600).contains(&duration),
        "--duration {duration}: accepted 2 ..= 3600 s (the emulated sequence needs 1.6 s)"
    );
    ensure!(
        (1..=99).contains(&priority),
        "--priority {priority}: accepted 1 ..= 99"
    );
    let dir = bench_dir(root)?;
    ensure_cyclictest(&dir)?;
    let vscd = build_vscd(root)?;
    let rt_loop = cargo_executable(
        root,
        &["bench", "--no-run", "-p", "vscd", "--bench", "rt_loop"],
        "bench",
        "rt_loop",
    )?;
    // Design example 2 (the daemon's embedded default) run for `duration`.
    let example = fs::read_to_string(root.join("config/example2.toml"))
        .context("reading config/example2.toml")?;
    // vscd holds the 0 us PM QoS request itself (rt.cpu_dma_latency_zero,
    // default on, like cyclictest); the second file turns it off for the
    // comparison with `cyclictest --laptop`.
    let config = dir.join("bench-rt.toml");
    let daemon = format!("\n[daemon]\nduration_s = {duration}.0\nstatus_hz = 0.0\n");
    fs::write(&config, format!("{example}{daemon}"))?;
    let config_no_qos = dir.join("bench-rt-no-qos.toml");
    fs::write(
        &config_no_qos,
        format!("{example}{daemon}\n[rt]\ncpu_dma_latency_zero = false\n"),
    )?;
    let prio = priority.to_string();
    let secs = duration.to_string();

    let mut report = String::new();
    let _ = writeln!(report, "bench-rt: {}", machine());
    let _ = writeln!(
        report,
        "bench-rt: interval {INTERVAL_US} us, SCHED_FIFO {priority}, {duration} s per run, \
         one run after the other; 1 us histograms of {HIST_BINS} bins"
    );

    let cyclictest = |laptop: bool| -> Result<Latency> {
        let mut c = Command::new("cyclictest");
        c.args(["-m", "-p", &prio, "-i", &INTERVAL_US.to_string()])
            .args(["-D", &format!("{duration}s"), "-q"])
            .args(["-h", &HIST_BINS.to_string()]);
        if laptop {
            c.arg("--laptop");
        }
        parse_cyclictest(&output_of("cyclictest", c)?)
    };
    let rt_loop_run = || -> Result<DaemonRun> {
        let mut c = Command::new(&rt_loop);
        c.args(["--duration", &secs, "--priority", &prio]);
        parse_rt_loop(&output_of("the rt_loop bench", c)?)
    };
    let vscd_run = |config: &Path| -> Result<DaemonRun> {
        let mut c = Command::new(&vscd);
        c.arg("--emulate")
            .arg(config)
            .args(["--timing", "timer", "--priority", &prio, "-q"]);
        parse_vscd_summary(&output_of("vscd --emulate", c)?)
    };

    log_run(&mut report, "cyclictest (PM QoS 0 us, its default)");
    let cyc = cyclictest(false)?;
    let (alone, emu, qos_note) = match PmQos::zero() {
        Ok(q) => {
            log_run(
                &mut report,
                "rt_loop (RtLoop alone), PM QoS 0 us held by xtask",
            );
            let alone = rt_loop_run()?;
            log_run(&mut report, "vscd --emulate (PM QoS 0 us, its default)");
            let emu = vscd_run(&config)?;
            drop(q);
            (Some(alone), Some(emu), None)
        }
        Err(e) => (None, None, Some(format!("{e:#}"))),
    };
    log_run(&mut report, "cyclictest --laptop (no PM QoS request)");
    let cyc_laptop = cyclictest(true)?;
    log_run(
        &mut report,
        "vscd --emulate with rt.cpu_dma_latency_zero = false (no PM QoS request)",
    );
    let today = vscd_run(&config_no_qos)?;

    match (&alone, &emu) {
        (Some(a), Some(e)) => rows(
            &mut report,
            "wake-up latency, PM QoS CPU latency 0 us (cyclictest's default) in every run:",
            &cyc,
            &[("RtLoop", a), ("vscd --emu", e)],
        ),
        _ => {
            let _ = writeln!(
                report,
                "wake-up latency with PM QoS 0 us: only cyclictest ran, the request was refused: {}",
                qos_note.unwrap_or_default()
            );
            let _ = writeln!(report, "{}", latency_line("cyclictest", &cyc));
        }
    }
    rows(
        &mut report,
        "wake-up latency, no PM QoS request (cyclictest --laptop; vscd with rt.cpu_dma_latency_zero = false):",
        &cyc_laptop,
        &[("vscd --emu", &today)],
    );
    let _ = writeln!(
        report,
        "  RtLoop: daemon/vscd/benches/rt_loop.rs, the loop alone fed 1 sample/ms; vscd --emu: \
         the release binary, {}, its emulated stage beside it at SCHED_FIFO {} (20 kHz plant)",
        today.rt,
        priority.saturating_sub(1).max(1)
    );
    let _ = writeln!(
        report,
        "  target ratio <= 1.2: a figure, not a pass/fail; the hypervisor dominates the worst case"
    );
    print!("{report}");
    let path = dir.join("bench-rt.txt");
    fs::write(&path, &report)?;
    eprintln!("xtask: report written to {}", path.display());
    Ok(())
}

/// `cargo xtask bench-vcan [--n N] [--rounds R] [--period-us US] [--priority P] [--cpus N]`: the
/// sample -> duty round trip of vscd against a raw socket echo on vcan
/// (natively, or in the microVM).
pub fn bench_vcan(root: &Path, args: &[String]) -> Result<()> {
    let n: u64 = value(args, "--n", 10_000)?;
    let period_us: u64 = value(args, "--period-us", u64::from(INTERVAL_US))?;
    let priority: u8 = value(args, "--priority", 80)?;
    let rounds: u64 = value(args, "--rounds", 3)?;
    let mut opts = vm::VmOptions::new(root)?;
    opts.cpus = value(args, "--cpus", opts.cpus)?;
    ensure!(
        (1..=8).contains(&opts.cpus),
        "--cpus {}: accepted 1 ..= 8",
        opts.cpus
    );
    let dir = bench_dir(root)?;
    let vscd = build_vscd(root)?;
    let bench = cargo_executable(
        root,
        &[
            "bench",
            "--no-run",
            "-p",
            "vsc-vcan-tests",
            "--features",
            "vcan",
            "--bench",
            "rtt_bench",
        ],
        "bench",
        "rtt_bench",
    )?;
    // Design example 2 (vscd's default) with the deadline and CAN-timeout
    // faults out of the way: under qemu TCG nearly every tick takes longer
    // than the 50 us period and stalls of milliseconds happen, and a daemon
    // in Fault (PWM off, loops disabled) would not run the path measured.
    let example = fs::read_to_string(root.join("config/example2.toml"))
        .context("reading config/example2.toml")?;
    let config = dir.join("bench-vcan.toml");
    fs::write(
        &config,
        format!("{example}\n[rt]\noverrun_limit = 0\n\n[bus]\ncan_timeout_periods = 20000\n"),
    )?;
    let host = machine();
    let test = vm::GuestTest::command(
        "rtt_bench",
        &bench,
        [
            "--vscd".to_owned(),
            vscd.display().to_string(),
            "--vscd-config".into(),
            config.display().to_string(),
            "--n".into(),
            n.to_string(),
            "--rounds".into(),
            rounds.to_string(),
            "--period-us".into(),
            period_us.to_string(),
            "--priority".into(),
            priority.to_string(),
        ],
        Duration::from_secs(300),
    );
    let report = vm::run_vcan_tests(&opts, &[test])?;
    let log = report
        .outcomes
        .first()
        .map(|o| fs::read_to_string(&o.log).unwrap_or_default())
        .unwrap_or_default();
    let where_ = match report.mode {
        vm::Mode::Vm => format!(
            "in the microVM (qemu TCG, {} vCPU(s), Debian 6.1 kernel) on the host below",
            opts.cpus
        ),
        _ => "natively on".to_owned(),
    };
    let mut out = format!("bench-vcan: ran {where_}\nbench-vcan: {host}\n");
    for l in log.lines().filter(|l| {
        l.starts_with("rtt_bench")
            || l.starts_with("raw echo")
            || l.starts_with("vscd")
            || l.starts_with("ratio")
            || l.contains("WARNING")
    }) {
        let _ = writeln!(out, "  {l}");
    }
    print!("{out}");
    let path = dir.join("bench-vcan.txt");
    fs::write(&path, &out)?;
    eprintln!(
        "xtask: report written to {} (run directory {})",
        path.display(),
        report.run_dir.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn p99_is_the_bin_where_99_percent_is_reached() {
        // 990 values in bin 3, 10 in bin 40: ceil(0.99 * 1000) = 990 -> bin 3.
        let mut bins = vec![0u64; 50];
        bins[3] = 990;
        bins[40] = 10;
        assert_eq!(p99_of(&bins, 0), Some(3));
        // One more slow value: 991 of 1001 needed, the 991st is in bin 40.
        bins[40] = 11;
        assert_eq!(p99_of(&bins, 0), Some(40));
        // Over 1 % in the overflow: the point is not in the histogram.
        bins[40] = 0;
        assert_eq!(p99_of(&bins, 20), None);
    }

    #[test]
    fn cyclictest_histogram_output_is_read() {
        let out = "# /dev/cpu_dma_latency set to 0us\n# Histogram\n000000 000000\n000001 000000\n\
                   000002 000095\n000003 000004\n000004 000000\n# Total: 000000100\n\
                   # Min Latencies: 00002\n# Avg Latencies: 00002\n# Max Latencies: 01234\n\
                   # Histogram Overflows: 00001\n# Histogram Overflow at cycle number:\n# Thread 0: 00042\n";
        let l = parse_cyclictest(out).expect("parsed");
        // 95 + 4 + 1 overflow = 100 values; the 99th is in bin 3.
        assert_eq!(l.count, 100);
        assert_eq!((l.min_us, l.p99_us, l.max_us), (2.0, 3.0, 1234.0));
    }

    #[test]
    fn vscd_summary_wake_latency_is_read() {
        let out = "  deadlines (SCHED_FIFO 80, timer timing):\n   20 kHz current loop: 199000 ticks, 812 overruns, 900 missed periods (longest run 3)\n\
                   \x20   wake latency  min      6.1  mean     17.9  p99      41  max   10321.5 us\n\
                   \x20   execution     min      2.0  mean      3.0  p99       5  max      80.0 us\n\
                   \x20  4 kHz DC-bus loop ticks: 39800 ticks, 160 overruns, 170 missed periods (longest run 2)\n\
                   \x20   wake latency  min      7.0  mean     18.0  p99      43  max     500.0 us\n";
        let d = parse_vscd_summary(out).expect("parsed");
        assert_eq!(d.wake.count, 199_000);
        assert_eq!(d.overruns, 812);
        assert_eq!(
            (d.wake.min_us, d.wake.p99_us, d.wake.max_us),
            (6.1, 41.0, 10321.5)
        );
        assert_eq!(d.rt, "SCHED_FIFO 80, timer timing");
    }
}

/// One `vscd --emulate` run's figures (from its `--json` summary).
#[derive(Clone, Copy, Debug)]
struct EmulateRun {
    dv_connect: f64,
    dv_disconnect: f64,
    /// %I3 (full topology only: in split the daemon does not see i_s).
    i3: Option<f64>,
    /// A fault was latched or the run did not end in running.
    tripped: bool,
}

fn emulate_run(
    vscd: &Path,
    config: Option<&Path>,
    lockstep: bool,
    out: &Path,
) -> Result<EmulateRun> {
    let mut c = Command::new(vscd);
    c.arg("--emulate");
    if let Some(p) = config {
        c.arg(p);
    }
    if lockstep {
        c.arg("--lockstep");
    }
    c.arg("--json")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let status = c.status().context("running vscd --emulate")?;
    let text = fs::read_to_string(out)
        .with_context(|| format!("{} not written ({status})", out.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).context("the --json summary")?;
    let dv = |k: &str| v[k]["deviation_v"].as_f64().unwrap_or(f64::NAN);
    let latched = v["latched_at_stop"]
        .as_array()
        .is_some_and(|a| !a.is_empty());
    let faults = v["faults"].as_array().is_some_and(|a| !a.is_empty());
    Ok(EmulateRun {
        dv_connect: dv("connect"),
        dv_disconnect: dv("disconnect"),
        i3: v["harmonics"]["i3_percent"].as_f64(),
        tripped: latched || faults || v["state_before_stop"].as_str() != Some("running"),
    })
}

fn spread(mut x: Vec<f64>) -> String {
    x.retain(|v| v.is_finite());
    if x.is_empty() {
        return "-".into();
    }
    x.sort_by(f64::total_cmp);
    format!(
        "{:.2} / {:.2} / {:.2}",
        x[0],
        x[x.len() / 2],
        x[x.len() - 1]
    )
}

/// `cargo xtask bench-emulate [--runs N] [--dev]`: N real-time runs of
/// `vscd --emulate` (design example 2, the paper's sequence) in each
/// topology (full: `config/example2.toml`; split at 2 kHz, the classic
/// 1 Mbit/s budget: the embedded default),
/// each against its own lockstep run: how many stay within 0.3 pp of the
/// lockstep %I3 (full; split's daemon does not see i_s) and 1.5 V of its dV
/// at connect and disconnect, and how many trip. `--dev` uses the dev
/// profile (opt-level 2) instead of a release build.
pub fn bench_emulate(root: &Path, args: &[String]) -> Result<()> {
    let runs: usize = value(args, "--runs", 20)?;
    let vscd = if args.iter().any(|a| a == "--dev") {
        cargo_executable(
            root,
            &["build", "-p", "vscd", "--bin", "vscd"],
            "bin",
            "vscd",
        )?
    } else {
        build_vscd(root)?
    };
    let dir = bench_dir(root)?;
    let full_cfg = root.join("config/example2.toml");
    println!("{}", machine());
    println!(
        "{runs} real-time runs of `vscd --emulate` per topology ({})",
        loadavg()
    );
    println!(
        "| topology | within 0.3 pp / 1.5 V of lockstep | tripped | dV connect min / median / max [V] | dV disconnect [V] | %I3 [%] | lockstep dV connect / disconnect [V], %I3 |"
    );
    println!("|---|---|---|---|---|---|---|");
    let json = dir.join("emulate.json");
    for (name, cfg) in [("full", Some(full_cfg.as_path())), ("split 2 kHz", None)] {
        let r = emulate_run(&vscd, cfg, true, &json)?;
        ensure!(!r.tripped, "the lockstep {name} run tripped");
        let mut all = Vec::with_capacity(runs);
        for _ in 0..runs {
            all.push(emulate_run(&vscd, cfg, false, &json)?);
        }
        let ok = all
            .iter()
            .filter(|x| {
                !x.tripped
                    && (x.dv_connect - r.dv_connect).abs() <= 1.5
                    && (x.dv_disconnect - r.dv_disconnect).abs() <= 1.5
                    && match (x.i3, r.i3) {
                        (Some(a), Some(b)) => (a - b).abs() <= 0.3,
                        _ => true,
                    }
            })
            .count();
        let tripped = all.iter().filter(|x| x.tripped).count();
        println!(
            "| {name} | {ok} of {runs} | {tripped} | {} | {} | {} | {:.2} / {:.2}, {} |",
            spread(all.iter().map(|x| x.dv_connect).collect()),
            spread(all.iter().map(|x| x.dv_disconnect).collect()),
            spread(all.iter().filter_map(|x| x.i3).collect()),
            r.dv_connect,
            r.dv_disconnect,
            r.i3.map_or("-".into(), |v| format!("{v:.2}"))
        );
    }
    Ok(())
}
