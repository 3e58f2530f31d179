//! Installing a missing Debian package for an xtask step (systemd-analyze
//! for the unit check, cyclictest for `bench-rt`): `apt-get install`, and
//! `apt-get update` once if that fails, with apt's output in a log file. A
//! step whose tool cannot be installed fails with the log's path; none
//! skips.

use std::fs;
use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, ensure};

/// Installs `package` (what `why` needs), logging to `log`.
pub fn install(package: &str, why: &str, log: &Path) -> Result<()> {
    if let Some(dir) = log.parent() {
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let apt = |args: &[&str]| -> Result<bool> {
        let f = fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .with_context(|| format!("opening {}", log.display()))?;
        eprintln!("xtask: apt-get {} (log {})", args.join(" "), log.display());
        Ok(Command::new("apt-get")
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .stdin(Stdio::null())
            .stdout(f.try_clone()?)
            .stderr(f)
            .status()
            .with_context(|| format!("running apt-get ({why})"))?
            .success())
    };
    let install = ["install", "-y", "--no-install-recommends", package];
    if !apt(&install)? {
        ensure!(
            apt(&["update"])? && apt(&install)?,
            "cannot install {package} ({why}); run as root or install it; see {}",
            log.display()
        );
    }
    Ok(())
}
