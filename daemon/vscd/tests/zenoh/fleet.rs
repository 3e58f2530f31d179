//! A fleet on loopback: a zenoh router (the zenoh library in router mode,
//! [`vsc_telemetry::Router`], started by this test on a free 127.0.0.1
//! port), two rigs (`vscd --emulate --lockstep` as processes, zenoh client
//! mode connected to the router) and one `vsc mon --all --duration S
//! --json` connected to the router too: the monitor sees both rigs, their
//! sample batches, state, v_o, %I3 and the compliance verdict of their
//! line current; each rig's params answer through the router.
//!
//! The `vsc` binary is taken from beside `vscd` in the target folder: `cargo
//! test --workspace` (the README's `cargo xtask test`) builds both.

use crate::free_port;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use vsc_telemetry::{Client, Router, ZenohSettings};

fn tmp(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name)
}

/// A process of ours, stopped by its PID when the test ends.
struct Guard(Option<Child>);

impl Guard {
    fn stop(mut self) -> std::process::Output {
        let c = self.0.take().expect("running");
        let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGTERM);
        c.wait_with_output().expect("exits")
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGKILL);
            let _ = c.wait();
        }
    }
}

fn rig(id: &str, router: &str) -> Guard {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let mut text = std::fs::read_to_string(root.join("example2.toml")).expect("example2.toml");
    text.push_str(&format!(
        "\n# --- appended by daemon/vscd/tests/zenoh/fleet.rs ---\n[daemon]\nrig_id = \"{id}\"\nduration_s = 600.0\nconnect_s = 0.5\ndisconnect_s = 500.0\nstatus_hz = 0.0\n\n[rt]\npriority = 0\nmlockall = false\ncpu_dma_latency_zero = false\n\n[telemetry]\nrequired = true\nmode = \"client\"\nconnect = [\"{router}\"]\n"
    ));
    let cfg = tmp(&format!("vscd-fleet-{id}.toml"));
    std::fs::write(&cfg, text).expect("config");
    Command::new(env!("CARGO_BIN_EXE_vscd"))
        .args(["--emulate", "--lockstep", "-q"])
        .arg(&cfg)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(tmp(&format!("vscd-fleet-{id}.err"))).expect("stderr"))
        .spawn()
        .map(|c| Guard(Some(c)))
        .expect("vscd starts")
}

fn vsc_bin() -> PathBuf {
    let p = Path::new(env!("CARGO_BIN_EXE_vscd")).with_file_name("vsc");
    assert!(
        p.exists(),
        "{} is missing: build it with `cargo build -p vsc` (cargo xtask test does)",
        p.display()
    );
    p
}

#[test]
fn one_monitor_sees_two_rigs_through_a_router() {
    crate::serial(async {
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let router = Router::start(std::slice::from_ref(&ep))
            .await
            .expect("a zenoh router on loopback");
        let a = rig("fleet-a", &ep);
        let b = rig("fleet-b", &ep);

        // Both rigs answer their params through the router once they are up.
        let c = Client::open(&ZenohSettings::client(std::slice::from_ref(&ep)))
            .await
            .expect("client");
        for id in ["fleet-a", "fleet-b"] {
            let t0 = Instant::now();
            loop {
                if let Ok(r) = c.params_get(id, Duration::from_millis(500)).await {
                    assert_eq!(r.params.vo_ref_v, 400.0, "{r:?}");
                    break;
                }
                assert!(
                    t0.elapsed() < Duration::from_secs(30),
                    "{id} did not answer: {}",
                    std::fs::read_to_string(tmp(&format!("vscd-fleet-{id}.err")))
                        .unwrap_or_default()
                );
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
        // Let both reach Running under load.
        tokio::time::sleep(Duration::from_secs(2)).await;
        let mon = Command::new(vsc_bin())
            .args([
                "mon",
                "--all",
                "--connect",
                &ep,
                "--duration",
                "5",
                "--json",
            ])
            .output()
            .expect("vsc mon runs");
        let text = String::from_utf8_lossy(&mon.stdout).to_string();
        assert!(
            mon.status.success(),
            "vsc mon: {text}\n{}",
            String::from_utf8_lossy(&mon.stderr)
        );
        let j: serde_json::Value = serde_json::from_str(&text).expect("JSON on stdout");
        for id in ["fleet-a", "fleet-b"] {
            let r = &j["rigs"][id];
            assert!(r.is_object(), "{id} not seen: {text}");
            let batches = r["batches"].as_u64().unwrap_or(0);
            assert!(batches >= 100, "{id}: {batches} batches in 5 s: {r}");
            assert_eq!(r["state"], "running", "{id}: {r}");
            let vo = r["vo_mean"].as_f64().unwrap_or(0.0);
            assert!((vo - 400.0).abs() < 3.0, "{id}: v_o {vo}");
            // 960 W on example 2: %I3 near Table 3's 1.96.
            let i3 = r["i3_percent"].as_f64().unwrap_or(f64::NAN);
            assert!((1.5..=2.6).contains(&i3), "{id}: %I3 {i3}: {r}");
            // The verdict from the state messages' harmonics: at 960 W both
            // standards pass, IEEE 519's least margin at the 3rd (2 % of I_L
            // against 4 %).
            let c = &r["compliance"];
            assert_eq!(c["iec_61000_3_2_class_a"]["pass"], true, "{id}: {c}");
            assert_eq!(c["ieee_519"]["pass"], true, "{id}: {c}");
            assert_eq!(c["ieee_519"]["worst_order"], 3, "{id}: {c}");
            assert!(
                r["deadline"].is_object(),
                "{id}: no deadline statistics: {r}"
            );
        }
        eprintln!(
            "fleet: a {} batches, b {} batches seen by one vsc mon through the router",
            j["rigs"]["fleet-a"]["batches"], j["rigs"]["fleet-b"]["batches"]
        );
        c.close().await.ok();
        for (id, g) in [("fleet-a", a), ("fleet-b", b)] {
            let out = g.stop();
            assert_eq!(
                out.status.code(),
                Some(0),
                "{id}: {}",
                String::from_utf8_lossy(&out.stdout)
            );
        }
        router.close().await.ok();
    });
}
