//! The lab example (`config/zenoh-lab.json5` with `config/vscd-lab.toml`)
//! run for real on 127.0.0.1.
//!
//! A throwaway PKI is made with the `openssl` CLI in `CARGO_TARGET_TMPDIR`:
//! a lab CA, the rig's certificate (CN `vscd-lab`, subjectAltName
//! IP:127.0.0.1), client certificates for a desk (`vsc-desk-1`), the
//! operator (`vsc-operator`) and a guest whose CN is in no ACL subject
//! (`vsc-guest`), all signed by the lab CA, and a rogue `vsc-desk-1` signed
//! by another CA. The example file is copied with only its
//! `/etc/vsc-hil/tls/` paths and its listen endpoint rewritten, and a
//! [`Publisher`] opens it as the daemon does (`listen` empty: the file's).
//!
//! What is proved:
//! - mTLS: a client without a certificate, and one whose certificate the
//!   lab CA did not sign (even with a desk's CN), get no session;
//! - the desk (subscribed to every rig, `vsc/*/...`) receives sample
//!   batches, state, deadline statistics and events intact, the rig's
//!   liveliness token and run information, and gets the params; the
//!   operator sets them and sends a command;
//! - the ACL (default deny, subjects by certificate CN) refuses the guest
//!   everything although its TLS link is up: no messages, no params reply;
//!   a desk's puts (even on the rig's own telemetry keys) never reach the
//!   daemon, and a queryable a desk declares (a fake rig) is not reachable;
//! - reading and writing are separate keys, so the ACL tells them apart: a
//!   desk's set (`vsc/<rig>/params/set`) and stop (`vsc/<rig>/cmd/stop`)
//!   never reach the handler, the operator's do;
//! - control: the same file with `default_permission: "allow"` lets every
//!   one of those denied probes through, so each denial above is the ACL's.
//!
//! And `vsc_config::daemon::parse_daemon_str` accepts `config/vscd-lab.toml`
//! (refusing it without `allow_non_loopback`), whose listen endpoint and
//! zenoh file agree with the JSON5 example.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::mpsc::Receiver;
use tokio::time::timeout;
use vsc_payload::{DeadlineRecord, EventMsg, RemoteCommand, StateMsg};
use vsc_telemetry::fixtures::run_info;
use vsc_telemetry::{Client, Incoming, Mode, Publisher, TelemetryError, ZenohSettings};
use zenoh::Wait;

const RIG: &str = "lab-rig";
/// The placeholder lab endpoint of the example files.
const LAB_LISTEN: &str = "tls/192.0.2.10:7447";
/// The certificate folder of the example files.
const LAB_TLS_DIR: &str = "/etc/vsc-hil/tls/";

fn repo_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config")
        .join(name)
}

fn openssl(dir: &Path, args: &[&str]) {
    let out = Command::new("openssl")
        .current_dir(dir)
        .args(args)
        .output()
        .expect("the openssl CLI");
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A P-256 key and a CSR with common name `cn`: `NAME.key`, `NAME.csr`.
fn key_and_csr(dir: &Path, name: &str, cn: &str) {
    let key = format!("{name}.key");
    openssl(
        dir,
        &[
            "genpkey",
            "-algorithm",
            "EC",
            "-pkeyopt",
            "ec_paramgen_curve:P-256",
            "-out",
            &key,
        ],
    );
    let subj = format!("/CN={cn}");
    let csr = format!("{name}.csr");
    openssl(
        dir,
        &["req", "-new", "-key", &key, "-subj", &subj, "-out", &csr],
    );
}

/// A self-signed CA `NAME.pem` / `NAME.key`.
fn ca(dir: &Path, name: &str, cn: &str) {
    key_and_csr(dir, name, cn);
    let ext = format!("{name}.ext");
    std::fs::write(
        dir.join(&ext),
        "basicConstraints=critical,CA:TRUE\nkeyUsage=critical,keyCertSign,cRLSign\nsubjectKeyIdentifier=hash\n",
    )
    .unwrap();
    openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            &format!("{name}.csr"),
            "-signkey",
            &format!("{name}.key"),
            "-days",
            "2",
            "-extfile",
            &ext,
            "-out",
            &format!("{name}.pem"),
        ],
    );
}

/// A leaf certificate `NAME.pem` / `NAME.key` signed by the CA `ca`.
fn leaf(dir: &Path, ca: &str, name: &str, cn: &str, serial: u32, server: bool) {
    key_and_csr(dir, name, cn);
    let ext = format!("{name}.ext");
    let usage = if server {
        "extendedKeyUsage=serverAuth\nsubjectAltName=IP:127.0.0.1\n"
    } else {
        "extendedKeyUsage=clientAuth\n"
    };
    std::fs::write(
        dir.join(&ext),
        format!(
            "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n\
             subjectKeyIdentifier=hash\nauthorityKeyIdentifier=keyid\n{usage}"
        ),
    )
    .unwrap();
    openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            &format!("{name}.csr"),
            "-CA",
            &format!("{ca}.pem"),
            "-CAkey",
            &format!("{ca}.key"),
            "-set_serial",
            &serial.to_string(),
            "-days",
            "2",
            "-extfile",
            &ext,
            "-out",
            &format!("{name}.pem"),
        ],
    );
}

/// The throwaway PKI in a fresh folder of `CARGO_TARGET_TMPDIR`; the rig's
/// files have the example's names (`ca.pem`, `vscd.pem`, `vscd.key`).
fn make_pki() -> PathBuf {
    let dir =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("lab-pki-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    ca(&dir, "ca", "vsc-lab-test-ca");
    leaf(&dir, "ca", "vscd", "vscd-lab", 1, true);
    leaf(&dir, "ca", "desk-1", "vsc-desk-1", 2, false);
    leaf(&dir, "ca", "operator", "vsc-operator", 3, false);
    leaf(&dir, "ca", "guest", "vsc-guest", 4, false);
    ca(&dir, "rogue-ca", "someone-else");
    leaf(&dir, "rogue-ca", "rogue-desk", "vsc-desk-1", 5, false);
    dir
}

/// The example JSON5 with its certificate folder and listen endpoint
/// rewritten; `default_allow` also turns the default permission to allow
/// (the control run).
fn rig_file(pki: &Path, listen: &str, default_allow: bool) -> PathBuf {
    let text = std::fs::read_to_string(repo_file("zenoh-lab.json5")).unwrap();
    assert!(text.contains(LAB_LISTEN) && text.contains(LAB_TLS_DIR));
    let mut text = text
        .replace(LAB_TLS_DIR, &format!("{}/", pki.display()))
        .replace(LAB_LISTEN, listen);
    if default_allow {
        let deny = r#"default_permission: "deny""#;
        assert_eq!(text.matches(deny).count(), 1);
        text = text.replace(deny, r#"default_permission: "allow""#);
    }
    // The rewrite reached the real keys, not only the comments.
    let c = zenoh::Config::from_json5(&text).unwrap();
    assert_eq!(
        c.get_json("listen/endpoints").unwrap(),
        format!("[\"{listen}\"]")
    );
    assert_eq!(
        c.get_json("transport/link/tls/listen_certificate").unwrap(),
        format!("\"{}/vscd.pem\"", pki.display())
    );
    let name = if default_allow { "rig-allow" } else { "rig" };
    let path = pki.join(format!("{name}.json5"));
    std::fs::write(&path, text).unwrap();
    path
}

/// A tool's zenoh file: client, the lab CA, and the certificate `NAME.pem`
/// if `cert` is given (mTLS).
fn tool_file(pki: &Path, cert: Option<&str>) -> PathBuf {
    let d = pki.display();
    let client_cert = match cert {
        Some(n) => format!(
            "enable_mtls: true, connect_certificate: \"{d}/{n}.pem\", connect_private_key: \"{d}/{n}.key\","
        ),
        None => "enable_mtls: false,".to_string(),
    };
    let text = format!(
        "{{\n  mode: \"client\",\n  scouting: {{ multicast: {{ enabled: false }} }},\n  \
         transport: {{ link: {{ tls: {{ root_ca_certificate: \"{d}/ca.pem\", {client_cert} }} }} }},\n}}\n"
    );
    let path = pki.join(format!("tool-{}.json5", cert.unwrap_or("nocert")));
    std::fs::write(&path, text).unwrap();
    path
}

fn tool_settings(file: PathBuf, ep: &str) -> ZenohSettings {
    ZenohSettings {
        mode: Mode::Client,
        listen: Vec::new(),
        connect: vec![ep.to_string()],
        config_file: Some(file),
    }
}

async fn open_tool(file: PathBuf, ep: &str) -> Result<Client, TelemetryError> {
    timeout(
        Duration::from_secs(20),
        Client::open(&tool_settings(file, ep)),
    )
    .await
    .expect("Client::open hung")
}

/// Counts of what a subscription received, by topic.
#[derive(Debug, Default)]
struct Seen {
    batches: usize,
    records: usize,
    states: usize,
    deadlines: usize,
    events: usize,
    alive: usize,
    runs: usize,
}

impl Seen {
    fn total(&self) -> usize {
        self.batches + self.states + self.deadlines + self.events + self.alive + self.runs
    }

    fn every_topic(&self, n: usize) -> bool {
        self.batches >= n && self.states >= n && self.deadlines >= n && self.events >= n
    }

    fn take(&mut self, m: Incoming) {
        match m {
            Incoming::Samples { rig, records, .. } => {
                assert_eq!(rig, RIG);
                for r in &records {
                    assert_eq!(*r, common::record(r.seq, r.seq * 50_000), "damaged");
                }
                self.batches += 1;
                self.records += records.len();
            }
            Incoming::State { rig, msg, .. } => {
                assert_eq!((rig.as_str(), msg.vo_mean_v), (RIG, 400.0));
                self.states += 1;
            }
            Incoming::Deadline { rig, msg, .. } => {
                assert_eq!((rig.as_str(), msg.exec_max_ns), (RIG, 7_000));
                self.deadlines += 1;
            }
            Incoming::Event { rig, msg, .. } => {
                assert_eq!((rig.as_str(), msg.cause.as_str()), (RIG, "locked"));
                self.events += 1;
            }
            Incoming::Alive { rig, alive } => {
                assert_eq!(rig, RIG);
                if alive {
                    self.alive += 1;
                }
            }
            Incoming::Run { rig, info } => {
                assert_eq!((rig.as_str(), info.rig_id.as_str()), (RIG, RIG));
                self.runs += 1;
            }
            other => panic!("undecodable: {other:?}"),
        }
    }
}

fn drain(rx: &mut Receiver<Incoming>, seen: &mut Seen) {
    while let Ok(m) = rx.try_recv() {
        seen.take(m);
    }
}

/// One round of the daemon's traffic: a batch of 10 records, a state, a
/// deadline message and an event.
async fn publish_round(p: &Publisher, round: u64) {
    let batch: Vec<_> = (round * 10..round * 10 + 10)
        .map(|s| common::record(s, s * 50_000))
        .collect();
    p.samples(round, &batch).await.unwrap();
    let state = StateMsg {
        seq: round,
        state: vsc_proto::DaemonState::Running,
        vo_mean_v: 400.0,
        ..StateMsg::default()
    };
    p.state(round, &state).await.unwrap();
    let d = DeadlineRecord {
        ticks: round,
        exec_max_ns: 7_000,
        ..DeadlineRecord::default()
    };
    p.deadline(round, &d).await.unwrap();
    let e = EventMsg {
        t_ns: round,
        seq: round,
        from: vsc_proto::DaemonState::WaitGrid,
        to: vsc_proto::DaemonState::Ramp,
        cause: "locked".into(),
        faults: Vec::new(),
        latched: Vec::new(),
        detail: None,
    };
    p.event(round, &e).await.unwrap();
}

/// What the probes of one run observed.
#[derive(Debug)]
struct Observed {
    desk: Seen,
    guest: Seen,
    guest_params: bool,
    desk_set_reached: bool,
    desk_stop_reached: bool,
    spoofs_at_daemon: usize,
    locals_at_daemon: usize,
    fake_rig_answered: bool,
}

/// The daemon on the (rewritten) example file, a desk, the operator and a
/// guest connected over TLS; the ACL-independent facts are asserted here,
/// the rest is returned.
async fn run(pki: &Path, default_allow: bool) -> Observed {
    let ep = common::free_endpoint().replacen("tcp/", "tls/", 1);
    let handler = Arc::new(common::FakeHandler::new());
    let daemon_settings = ZenohSettings {
        mode: Mode::Peer,
        listen: Vec::new(),
        connect: Vec::new(),
        config_file: Some(rig_file(pki, &ep, default_allow)),
    };
    let publisher = Publisher::open(&daemon_settings, RIG, handler.clone(), &run_info(RIG))
        .await
        .unwrap();
    let desk = open_tool(tool_file(pki, Some("desk-1")), &ep)
        .await
        .unwrap();
    let operator = open_tool(tool_file(pki, Some("operator")), &ep)
        .await
        .unwrap();
    let guest = open_tool(tool_file(pki, Some("guest")), &ep).await.unwrap();
    // The guest's TLS link is up: only the ACL can stop its traffic.
    let daemon_zid = publisher.session().zid();
    let peers: Vec<_> = guest.session().info().peers_zid().await.collect();
    assert_eq!(peers, vec![daemon_zid], "guest not connected to the rig");

    let mut desk_rx = desk.subscribe(None).await.unwrap();
    let mut guest_rx = guest.subscribe(None).await.unwrap();
    let (mut desk_seen, mut guest_seen) = (Seen::default(), Seen::default());

    // Publish every 20 ms until the desk has 5 of each topic, then 1 s more.
    let start = Instant::now();
    let mut round = 0;
    while !desk_seen.every_topic(5) {
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "desk after 15 s: {desk_seen:?}"
        );
        publish_round(&publisher, round).await;
        round += 1;
        tokio::time::sleep(Duration::from_millis(20)).await;
        drain(&mut desk_rx, &mut desk_seen);
        drain(&mut guest_rx, &mut guest_seen);
    }
    let until = Instant::now() + Duration::from_secs(1);
    while Instant::now() < until {
        publish_round(&publisher, round).await;
        round += 1;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    drain(&mut desk_rx, &mut desk_seen);
    drain(&mut guest_rx, &mut guest_seen);
    assert!(desk_seen.records >= 10 * desk_seen.batches);

    // Params: the desk gets them (retried until the queryable is routed),
    // the operator sets them.
    let t = Duration::from_secs(3);
    let start = Instant::now();
    let got = loop {
        match desk.params_get(RIG, Duration::from_millis(500)).await {
            Ok(r) => break r,
            Err(e) => assert!(start.elapsed() < Duration::from_secs(10), "desk get: {e}"),
        }
    };
    assert_eq!(got.params, common::initial_params());
    let r = operator
        .params_set(RIG, r#"{"vo_ref_v": 410.0}"#, t)
        .await
        .unwrap();
    assert_eq!(r.params.vo_ref_v, 410.0, "{r:?}");
    operator.command(RIG, "reset-fault", t).await.unwrap();
    assert_eq!(
        *handler.commands.lock().unwrap(),
        [RemoteCommand::ResetFault]
    );

    // A desk's set and stop: separate keys, which the ACL refuses to desks
    // (no answer at all), so nothing reaches the handler.
    let short = Duration::from_millis(700);
    let desk_set = desk.params_set(RIG, r#"{"vo_ref_v": 415.0}"#, short).await;
    let desk_set_reached = match desk_set {
        Ok(r) => {
            assert_eq!(r.params.vo_ref_v, 415.0);
            true
        }
        Err(TelemetryError::NoReply { .. }) => false,
        Err(e) => panic!("desk set: {e}"),
    };
    let desk_stop_reached = match desk.command(RIG, "stop", short).await {
        Ok(_) => true,
        Err(TelemetryError::NoReply { .. }) => false,
        Err(e) => panic!("desk stop: {e}"),
    };
    let after_desk = operator.params_get(RIG, t).await.unwrap().params.vo_ref_v;
    assert_eq!(after_desk, if desk_set_reached { 415.0 } else { 410.0 });
    assert_eq!(
        handler.commands.lock().unwrap().len(),
        1 + usize::from(desk_stop_reached)
    );

    // The guest's params query, tried for 3 s.
    let queries_before = publisher.stats().queries;
    let start = Instant::now();
    let guest_params = loop {
        match guest.params_get(RIG, Duration::from_millis(500)).await {
            Ok(_) => break true,
            Err(TelemetryError::NoReply { .. }) if start.elapsed() < Duration::from_secs(3) => {}
            Err(TelemetryError::NoReply { .. }) => break false,
            Err(e) => panic!("guest get: {e}"),
        }
    };
    let guest_queries = publisher.stats().queries - queries_before;
    assert_eq!(guest_queries, u64::from(guest_params));

    // The desk puts on the rig's own keys (a spoofed state, a fake params
    // sample) while the daemon's session subscribes to vsc/**; the daemon's
    // own local put shows the subscriber works.
    let spoofs = Arc::new(AtomicUsize::new(0));
    let locals = Arc::new(AtomicUsize::new(0));
    let (s, l) = (spoofs.clone(), locals.clone());
    let sub = publisher
        .session()
        .declare_subscriber("vsc/**")
        .callback(move |sample| match &*sample.payload().to_bytes() {
            b"spoof" => {
                s.fetch_add(1, Ordering::Relaxed);
            }
            b"local" => {
                l.fetch_add(1, Ordering::Relaxed);
            }
            _ => {}
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    for _ in 0..20 {
        for key in ["vsc/lab-rig/telemetry/state", "vsc/lab-rig/params"] {
            desk.session().put(key, "spoof").await.unwrap();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    publisher
        .session()
        .put("vsc/lab-rig/telemetry/other", "local")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    sub.undeclare().await.unwrap();

    // A desk declares a queryable for a rig that does not exist; the
    // operator asks that rig for 3 s.
    let fake = desk
        .session()
        .declare_queryable("vsc/fake-rig/params")
        .callback(|q| {
            let body = serde_json::json!({ "params": common::initial_params() }).to_string();
            let _ = q.reply("vsc/fake-rig/params", body).wait();
        })
        .await
        .unwrap();
    let start = Instant::now();
    let fake_rig_answered = loop {
        match operator
            .params_get("fake-rig", Duration::from_millis(500))
            .await
        {
            Ok(_) => break true,
            Err(TelemetryError::NoReply { .. }) if start.elapsed() < Duration::from_secs(3) => {}
            Err(TelemetryError::NoReply { .. }) => break false,
            Err(e) => panic!("operator get of the fake rig: {e}"),
        }
    };
    fake.undeclare().await.unwrap();

    println!(
        "default {}: {round} rounds; desk {desk_seen:?}; guest {guest_seen:?}; guest params {guest_params}; \
         desk spoofs at the daemon {} (local {}); fake rig answered {fake_rig_answered}; daemon {:?}",
        if default_allow { "allow" } else { "deny" },
        spoofs.load(Ordering::Relaxed),
        locals.load(Ordering::Relaxed),
        publisher.stats(),
    );
    desk.close().await.unwrap();
    operator.close().await.unwrap();
    guest.close().await.unwrap();
    publisher.close().await.unwrap();
    Observed {
        desk: desk_seen,
        guest: guest_seen,
        guest_params,
        desk_set_reached,
        desk_stop_reached,
        spoofs_at_daemon: spoofs.load(Ordering::Relaxed),
        locals_at_daemon: locals.load(Ordering::Relaxed),
        fake_rig_answered,
    }
}

#[test]
fn the_lab_example_runs_over_mtls_with_its_acl() {
    crate::serial(async {
        let pki = make_pki();

        // mTLS: no certificate, or one the lab CA did not sign, gives no
        // session at all (the rig listens on TLS only).
        {
            let ep = common::free_endpoint().replacen("tcp/", "tls/", 1);
            let s = ZenohSettings {
                mode: Mode::Peer,
                listen: Vec::new(),
                connect: Vec::new(),
                config_file: Some(rig_file(&pki, &ep, false)),
            };
            let publisher = Publisher::open(
                &s,
                RIG,
                Arc::new(common::FakeHandler::new()),
                &run_info(RIG),
            )
            .await
            .unwrap();
            for cert in [None, Some("rogue-desk")] {
                let r = open_tool(tool_file(&pki, cert), &ep).await;
                let e = r.err().unwrap_or_else(|| panic!("{cert:?} got a session"));
                assert!(matches!(e, TelemetryError::Open(_)), "{cert:?}: {e}");
                println!("client {cert:?} refused: {e}");
            }
            // A lab certificate connects on the same endpoint.
            let desk = open_tool(tool_file(&pki, Some("desk-1")), &ep)
                .await
                .unwrap();
            desk.close().await.unwrap();
            publisher.close().await.unwrap();
        }

        let deny = run(&pki, false).await;
        assert!(deny.desk.every_topic(5), "{:?}", deny.desk);
        assert!(
            deny.desk.alive >= 1 && deny.desk.runs >= 1,
            "{:?}",
            deny.desk
        );
        assert_eq!(deny.guest.total(), 0, "guest got {:?}", deny.guest);
        assert!(!deny.guest_params, "guest got the params");
        assert!(!deny.desk_set_reached, "a desk's set reached the rig");
        assert!(!deny.desk_stop_reached, "a desk's stop reached the rig");
        assert_eq!(deny.spoofs_at_daemon, 0, "a desk's put reached the daemon");
        assert_eq!(deny.locals_at_daemon, 1);
        assert!(!deny.fake_rig_answered, "a desk's queryable was reachable");

        // Control: the same file with default allow lets every probe through.
        let allow = run(&pki, true).await;
        assert!(allow.desk.every_topic(5), "{:?}", allow.desk);
        assert!(allow.guest.every_topic(1), "guest got {:?}", allow.guest);
        assert!(allow.guest_params);
        assert!(allow.desk_set_reached && allow.desk_stop_reached);
        assert_eq!(allow.spoofs_at_daemon, 40);
        assert_eq!(allow.locals_at_daemon, 1);
        assert!(allow.fake_rig_answered);

        std::fs::remove_dir_all(&pki).unwrap();
    });
}

#[test]
fn the_lab_vscd_file_validates_and_agrees_with_the_zenoh_file() {
    use vsc_config::daemon::parse_daemon_str;
    use vsc_config::telemetry::{RecordCompression, ZenohMode};

    let text = std::fs::read_to_string(repo_file("vscd-lab.toml")).unwrap();
    let f = parse_daemon_str(&text, "vscd-lab").unwrap_or_else(|e| panic!("{e}"));
    let t = &f.telemetry;
    assert!(t.enabled && t.required);
    assert_eq!(t.mode, ZenohMode::Peer);
    assert_eq!(t.listen, [LAB_LISTEN]);
    assert!(t.connect.is_empty());
    assert_eq!(
        t.zenoh_config.as_deref(),
        Some(Path::new("/etc/vsc-hil/zenoh-lab.json5"))
    );
    let r = &f.remote;
    assert!(r.allow_set && !r.allow_scheme_change);
    assert_eq!((r.vo_ref_min_v, r.vo_ref_max_v), (380.0, 420.0));
    assert_eq!(r.q_ref_max_var, 500.0);
    let c = &f.record;
    assert!(c.enabled);
    assert_eq!(c.dir, Path::new("/var/lib/vsc-hil/runs"));
    assert_eq!(c.max_file_bytes, 512_000_000);
    assert_eq!(c.compression, RecordCompression::Zstd);

    // The loopback rule: without allow_non_loopback the lab endpoint is
    // refused, naming the key.
    let line = "allow_non_loopback = true";
    assert_eq!(text.matches(line).count(), 1);
    let e = parse_daemon_str(&text.replace(line, ""), "vscd-lab")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("telemetry.listen") && e.contains("192.0.2.10"),
        "{e}"
    );

    // telemetry.listen replaces the file's list: they must agree, and the
    // unmodified example must be a valid zenoh configuration.
    let z =
        zenoh::Config::from_json5(&std::fs::read_to_string(repo_file("zenoh-lab.json5")).unwrap())
            .unwrap_or_else(|e| panic!("zenoh-lab.json5: {e}"));
    assert_eq!(
        z.get_json("listen/endpoints").unwrap(),
        format!("[\"{LAB_LISTEN}\"]")
    );
    assert_eq!(z.get_json("mode").unwrap(), "\"peer\"");
    assert_eq!(z.get_json("scouting/multicast/enabled").unwrap(), "false");
    assert_eq!(
        z.get_json("access_control/default_permission").unwrap(),
        "\"deny\""
    );
    assert_eq!(
        z.get_json("transport/link/tls/enable_mtls").unwrap(),
        "true"
    );
}
