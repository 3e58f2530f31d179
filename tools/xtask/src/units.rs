//! The `systemd/` files checked as part of `cargo xtask test`.
//!
//! - `*.service`: `systemd-analyze verify` (installed with apt when missing,
//!   never skipped). verify insists that every `Exec*=` binary exists, so the
//!   units are copied into `target/xtask-units/` with `/usr/local/bin/`
//!   rewritten to the directory of the freshly built `vscd` and `vsc-emu`;
//!   nothing else changes. Every `--flag` of an `Exec*=` line must also
//!   appear in that binary's `--help`, so a renamed flag fails here rather
//!   than on the rig.
//! - `*.netdev`, `*.network`: `systemd-analyze verify` does not take
//!   systemd-networkd files (and `networkctl` needs a running networkd), so
//!   they get a minimal parse: every line blank, a comment, a known
//!   `[Section]` or `Key=Value`; the netdev is `Kind=vcan`, the network
//!   matches the netdev's name, and both services use that interface.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail, ensure};

/// Where the units say the binaries are installed.
const INSTALL_BIN: &str = "/usr/local/bin/";
/// The service units and the binary (package, bin) each runs.
const SERVICES: &[(&str, &str)] = &[("vscd.service", "vscd"), ("vsc-emu.service", "vsc-emu")];

/// Section -> (key, value) pairs of one INI-style systemd file.
type Ini = BTreeMap<String, Vec<(String, String)>>;

/// Verifies `root/systemd/`: see the module documentation.
pub fn verify(root: &Path) -> Result<()> {
    let dir = root.join("systemd");
    let netdev = parse_file(&dir.join("vcan0.netdev"), &["NetDev", "VCAN"])?;
    let network = parse_file(
        &dir.join("vcan0.network"),
        &["Match", "Link", "Network", "CAN"],
    )?;
    let iface = check_networkd(&netdev, &network)?;
    eprintln!("xtask: systemd: vcan0.netdev / vcan0.network parse (interface {iface})");

    ensure_systemd_analyze(&root.join("target"))?;
    let opts = crate::vm::VmOptions::new(root)?;
    let out = root.join("target").join("xtask-units");
    fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut units = Vec::new();
    for &(unit, bin) in SERVICES {
        let exe = crate::vm::build_binary(&opts, bin, bin)?;
        let text = fs::read_to_string(dir.join(unit))
            .with_context(|| format!("reading systemd/{unit}"))?;
        let ini = parse(&text, &["Unit", "Service", "Install"])
            .with_context(|| format!("systemd/{unit}"))?;
        check_service(unit, &ini, &exe, &iface)?;
        let bin_dir = exe.parent().context("binary without a directory")?;
        let rewritten = text.replace(INSTALL_BIN, &format!("{}/", bin_dir.display()));
        let path = out.join(unit);
        fs::write(&path, rewritten).with_context(|| format!("writing {}", path.display()))?;
        units.push(path);
    }
    let mut c = Command::new("systemd-analyze");
    c.args(["verify", "--man=no", "--recursive-errors=no"])
        .args(&units);
    // verify reports problems on stderr but exits 0 for some of them
    // (unknown keys are warnings): any output is a failure.
    eprintln!("xtask: systemd-analyze verify: {c:?}");
    let o = c.output().context("running systemd-analyze")?;
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    ensure!(
        o.status.success() && said.trim().is_empty(),
        "systemd-analyze verify ({}):\n{said}",
        o.status
    );
    Ok(())
}

/// Installs the `systemd` package (for `systemd-analyze`) when it is missing,
/// as the VM harness installs qemu: `apt-get install`, `apt-get update` once
/// if that fails.
fn ensure_systemd_analyze(target: &Path) -> Result<()> {
    let present = || {
        Command::new("systemd-analyze")
            .arg("--version")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if present() {
        return Ok(());
    }
    crate::apt::install(
        "systemd",
        "the unit check needs systemd-analyze",
        &target.join("xtask-apt.log"),
    )?;
    ensure!(
        present(),
        "systemd installed but no systemd-analyze on PATH"
    );
    Ok(())
}

fn parse_file(path: &Path, sections: &[&str]) -> Result<Ini> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse(&text, sections).with_context(|| format!("{}", path.display()))
}

/// Parses systemd's INI syntax (comments `#`/`;`, `[Section]`, `Key=Value`,
/// trailing `\` continuations), accepting only `sections`.
fn parse(text: &str, sections: &[&str]) -> Result<Ini> {
    let mut ini = Ini::new();
    let mut current: Option<String> = None;
    let mut pending = String::new();
    for (i, raw) in text.lines().enumerate() {
        let n = i + 1;
        let line = raw.trim();
        if pending.is_empty() && (line.is_empty() || line.starts_with('#') || line.starts_with(';'))
        {
            continue;
        }
        if let Some(cont) = line.strip_suffix('\\') {
            pending.push_str(cont);
            pending.push(' ');
            continue;
        }
        let full = std::mem::take(&mut pending) + line;
        if let Some(name) = full.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
            ensure!(
                sections.contains(&name),
                "line {n}: section [{name}] is not one of {sections:?}"
            );
            current = Some(name.to_owned());
            ini.entry(name.to_owned()).or_default();
            continue;
        }
        let Some((k, v)) = full.split_once('=') else {
            bail!("line {n}: neither a comment, a [Section] nor Key=Value: {raw:?}");
        };
        let k = k.trim();
        ensure!(
            !k.is_empty() && k.bytes().all(|b| b.is_ascii_alphanumeric()),
            "line {n}: bad key {k:?}"
        );
        let Some(sec) = &current else {
            bail!("line {n}: {k}= before any [Section]");
        };
        ini.get_mut(sec)
            .expect("section entered")
            .push((k.to_owned(), v.trim().to_owned()));
    }
    ensure!(pending.is_empty(), "file ends in a line continuation");
    Ok(ini)
}

/// The values of `key` in `section`.
fn values<'a>(ini: &'a Ini, section: &str, key: &str) -> Vec<&'a str> {
    ini.get(section)
        .map(|kv| {
            kv.iter()
                .filter(|(k, _)| k == key)
                .map(|(_, v)| v.as_str())
                .collect()
        })
        .unwrap_or_default()
}

fn one<'a>(ini: &'a Ini, section: &str, key: &str) -> Result<&'a str> {
    match values(ini, section, key).as_slice() {
        [v] => Ok(v),
        [] => bail!("[{section}] has no {key}="),
        vs => bail!("[{section}] has {} {key}= lines", vs.len()),
    }
}

/// The netdev is a vcan, the network matches it; returns its name.
fn check_networkd(netdev: &Ini, network: &Ini) -> Result<String> {
    let name = one(netdev, "NetDev", "Name").context("vcan0.netdev")?;
    let kind = one(netdev, "NetDev", "Kind").context("vcan0.netdev")?;
    ensure!(kind == "vcan", "vcan0.netdev: Kind={kind}, expected vcan");
    ensure!(
        !name.is_empty() && name.len() < 16 && !name.contains(char::is_whitespace),
        "vcan0.netdev: Name={name:?} is not an interface name"
    );
    let m = one(network, "Match", "Name").context("vcan0.network")?;
    ensure!(
        m.split_whitespace().any(|n| n == name),
        "vcan0.network matches Name={m}, not the netdev's {name}"
    );
    Ok(name.to_owned())
}

/// A service runs `exe` (installed under [`INSTALL_BIN`]) with flags `exe
/// --help` knows, on `iface`, and is bound to that interface's device.
fn check_service(unit: &str, ini: &Ini, exe: &Path, iface: &str) -> Result<()> {
    let bin = exe.file_name().and_then(|s| s.to_str()).unwrap_or_default();
    let help = Command::new(exe)
        .arg("--help")
        .output()
        .with_context(|| format!("running {} --help", exe.display()))?;
    let help = String::from_utf8_lossy(&help.stdout).into_owned();
    let mut starts = 0;
    for key in ["ExecStartPre", "ExecStart", "ExecStartPost", "ExecStop"] {
        for line in values(ini, "Service", key) {
            let mut words = line.split_whitespace();
            let prog = words.next().unwrap_or_default();
            ensure!(
                prog == format!("{INSTALL_BIN}{bin}"),
                "{unit}: {key}={prog}: expected {INSTALL_BIN}{bin}"
            );
            let args: Vec<&str> = words.collect();
            for flag in args.iter().filter(|a| a.starts_with("--")) {
                let flag = flag.split('=').next().unwrap_or(flag);
                ensure!(
                    help.contains(flag),
                    "{unit}: {key} uses {flag}, which `{bin} --help` does not list"
                );
            }
            if key == "ExecStart" {
                starts += 1;
                let on = args
                    .windows(2)
                    .find(|w| w[0] == "--interface")
                    .map(|w| w[1]);
                ensure!(
                    on == Some(iface),
                    "{unit}: ExecStart runs on {on:?}, the netdev creates {iface}"
                );
            }
        }
    }
    ensure!(starts == 1, "{unit}: {starts} ExecStart= lines");
    let device = format!("sys-subsystem-net-devices-{iface}.device");
    ensure!(
        values(ini, "Unit", "BindsTo")
            .iter()
            .any(|v| v.split_whitespace().any(|u| u == device)),
        "{unit}: not BindsTo={device}"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;

    fn repo() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    #[test]
    fn the_shipped_networkd_files_describe_one_vcan() {
        let d = repo().join("systemd");
        let netdev = parse_file(&d.join("vcan0.netdev"), &["NetDev", "VCAN"]).unwrap();
        let network = parse_file(
            &d.join("vcan0.network"),
            &["Match", "Link", "Network", "CAN"],
        )
        .unwrap();
        assert_eq!(check_networkd(&netdev, &network).unwrap(), "vcan0");
    }

    #[test]
    fn parse_rejects_what_systemd_would_not_read() {
        let s = &["NetDev"];
        assert!(parse("[NetDev]\nName=vcan0\nKind=vcan\n", s).is_ok());
        let e = |t: &str| format!("{:#}", parse(t, s).unwrap_err());
        assert!(e("[Netdev]\nName=vcan0\n").contains("section [Netdev]"));
        assert!(e("Name=vcan0\n").contains("before any [Section]"));
        assert!(e("[NetDev]\nName vcan0\n").contains("neither a comment"));
        assert!(e("[NetDev]\nNa-me=x\n").contains("bad key"));
        assert!(e("[NetDev]\nName=a \\\n").contains("continuation"));
        let ini = parse("# c\n; c\n[NetDev]\nName=a \\\n b\n", s).unwrap();
        assert_eq!(values(&ini, "NetDev", "Name"), ["a  b"]);
    }

    #[test]
    fn networkd_cross_checks() {
        let netdev = |kind: &str| {
            parse(&format!("[NetDev]\nName=vcan1\nKind={kind}\n"), &["NetDev"]).unwrap()
        };
        let network = |name: &str| parse(&format!("[Match]\nName={name}\n"), &["Match"]).unwrap();
        assert_eq!(
            check_networkd(&netdev("vcan"), &network("vcan1")).unwrap(),
            "vcan1"
        );
        assert!(check_networkd(&netdev("vxcan"), &network("vcan1")).is_err());
        assert!(check_networkd(&netdev("vcan"), &network("vcan0")).is_err());
    }

    /// The whole check as `cargo xtask test` runs it (builds the daemon and
    /// the emulator, runs systemd-analyze): `cargo test -p xtask -- --ignored`.
    #[test]
    #[ignore]
    fn verify_the_shipped_units() {
        verify(&repo().canonicalize().unwrap()).unwrap();
    }
}
