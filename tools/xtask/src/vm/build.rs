//! Building what the vcan tests run, with the same cargo command as the
//! workspace's test step (`cargo test --workspace --no-run`), so that the
//! binaries, their features and every dependency are the ones the host
//! tests use and are built once.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{Context, Result, ensure};

use super::{TestBinary, VmOptions};

/// Builds `package`'s test targets with `features` (dev profile) and returns the executables.
pub(crate) fn build_test_binaries(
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
