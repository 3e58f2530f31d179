//! The real-time crates' dependency rule, checked on the crate graph: the
//! code that runs on the daemon's RT thread (`vsc-rt`, `vsc-tick`,
//! `vsc-control`, `vsc-proto`, `vsc-bus`) may depend only on each other and
//! on the packages of [`ALLOWED`] (each with its reason), so it cannot reach
//! tokio, zenoh, serde, a logger or the hub: not by discipline, by the
//! graph. `cargo tree` resolves the normal dependencies (proc macros are
//! compile-time only and left out) with the workspace's features.
//!
//! Also here: the shipped binaries' graphs hold no test support (the
//! `testing` features of `vsc-control`, `vsc-emu`, `vsc-telemetry` and `vsc-recorder`,
//! which only tests, benches and examples enable).

use anyhow::{Context, Result, ensure};

use crate::cargo;

/// The real-time crates.
pub const RT_CRATES: [&str; 5] = ["vsc-rt", "vsc-tick", "vsc-control", "vsc-proto", "vsc-bus"];

/// What else the RT crates' graph may hold, and why.
pub const ALLOWED: [(&str, &str); 16] = [
    (
        "libm",
        "f64 maths of the no_std builds (vsc-control, vsc-proto)",
    ),
    ("thiserror", "typed errors, derive only"),
    (
        "num-complex",
        "complex arithmetic of vsc-control's offline analysis (its std-only design modules, never called by the RT loop; pure arithmetic, no allocation)",
    ),
    ("num-traits", "num-complex's numeric traits"),
    ("ringbuf", "the RT loop's preallocated SPSC rings"),
    ("crossbeam-utils", "ringbuf's cache padding"),
    ("libc", "clock_nanosleep, SCHED_FIFO, mlockall (vsc-rt::rt)"),
    ("socketcan", "the SocketCAN bus (vsc-bus)"),
    ("socket2", "the raw PF_CAN socket set-up (vsc-bus)"),
    ("nix", "ppoll and clock_gettime (vsc-bus)"),
    ("embedded-can", "socketcan's frame traits"),
    ("nb", "embedded-can's non-blocking result"),
    ("bitflags", "socketcan's and nix's flags"),
    ("cfg-if", "nix's platform switches"),
    ("hex", "socketcan's frame parsing"),
    (
        "log",
        "socketcan 4's declared dependency: it calls no log macro in the code vsc-bus builds, and vscd installs no `log` logger",
    ),
];

/// Also allowed: small support crates of the above (not their features).
const ALLOWED_SUPPORT: [&str; 2] = ["memoffset", "smallvec"];

/// Checks the rule; returns the graph's packages.
pub fn check() -> Result<Vec<String>> {
    let mut args = vec!["tree".to_string()];
    for c in RT_CRATES {
        args.push("-p".into());
        args.push(c.into());
    }
    args.extend(
        [
            "-e",
            "normal,no-proc-macro",
            "--prefix",
            "none",
            "--format",
            "{p}",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    let out = cargo().args(&args).output().context("cargo tree")?;
    ensure!(
        out.status.success(),
        "cargo tree of the RT crates failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut names: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect();
    names.sort();
    names.dedup();
    violations(&names)?;
    Ok(names)
}

/// The packages whose binaries ship.
pub const SHIPPED: [&str; 3] = ["vscd", "vsc", "vsc-emu"];

/// Checks that no shipped binary's normal graph enables a `testing`
/// feature.
pub fn check_shipped() -> Result<()> {
    for p in SHIPPED {
        let out = cargo()
            .args(["tree", "-p", p, "-e", "normal,features", "--prefix", "none"])
            .output()
            .context("cargo tree")?;
        ensure!(out.status.success(), "cargo tree -p {p} failed");
        let text = String::from_utf8_lossy(&out.stdout);
        let with: Vec<&str> = text
            .lines()
            .filter(|l| l.contains("feature \"testing\""))
            .collect();
        ensure!(
            with.is_empty(),
            "the shipped package {p} enables test support: {with:?} (only dev-dependencies may enable `testing`)"
        );
    }
    Ok(())
}

/// The packages of `names` that are neither RT crates nor allowed.
fn violations(names: &[String]) -> Result<()> {
    let bad: Vec<&String> = names
        .iter()
        .filter(|n| {
            !RT_CRATES.contains(&n.as_str())
                && !ALLOWED.iter().any(|(a, _)| a == n)
                && !ALLOWED_SUPPORT.contains(&n.as_str())
        })
        .collect();
    ensure!(
        bad.is_empty(),
        "the real-time crates {RT_CRATES:?} reach {bad:?}: only each other and {:?} may be in their dependency graph (tools/xtask/src/rt_deps.rs says why each is there)",
        ALLOWED.iter().map(|(a, _)| *a).collect::<Vec<_>>()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(names: &[&str]) -> Vec<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_rule_refuses_a_non_rt_dependency() {
        assert!(violations(&v(&["vsc-rt", "vsc-tick", "libm", "ringbuf", "log"])).is_ok());
        let e = violations(&v(&["vsc-rt", "tokio", "libm"])).unwrap_err();
        assert!(e.to_string().contains("\"tokio\""), "{e}");
        assert!(violations(&v(&["vsc-proto", "serde"])).is_err());
        assert!(violations(&v(&["vsc-tick", "vsc-config"])).is_err());
    }
}
