//! A Router with two rigs (client mode, connected to it) and one monitor
//! (client, subscribed to every rig): the monitor sees the state messages
//! and events of both, and reaches each rig's params through the router.

use crate::common;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::time::timeout;
use vsc_payload::{EventMsg, StateMsg};
use vsc_telemetry::fixtures::run_info;
use vsc_telemetry::{Client, Incoming, Mode, Publisher, Router, ZenohSettings};

#[test]
fn a_monitor_sees_both_rigs_through_the_router() {
    crate::serial(async {
        let ep = common::free_endpoint();
        let router = Router::start(std::slice::from_ref(&ep)).await.unwrap();
        let rig_settings = ZenohSettings {
            mode: Mode::Client,
            listen: Vec::new(),
            connect: vec![ep.clone()],
            config_file: None,
        };
        let open = |rig: &'static str| {
            let s = rig_settings.clone();
            async move {
                Publisher::open(
                    &s,
                    rig,
                    Arc::new(common::FakeHandler::new()),
                    &run_info(rig),
                )
                .await
                .unwrap()
            }
        };
        let a = open("rig-a").await;
        let b = open("rig-b").await;
        let mon = Client::open(&ZenohSettings::client(&[ep])).await.unwrap();
        let mut rx = mon.subscribe(None).await.unwrap();

        // Each rig publishes its state (seq = 1000 for a, 2000 for b, + n) every
        // 20 ms until the monitor has seen 5 of each.
        let mut seen: BTreeMap<String, Vec<u64>> = BTreeMap::new();
        let start = Instant::now();
        let mut n = 0;
        while seen.values().filter(|v| v.len() >= 5).count() < 2 {
            assert!(
                start.elapsed() < Duration::from_secs(15),
                "after 15 s: {seen:?}"
            );
            n += 1;
            for (p, base) in [(&a, 1000), (&b, 2000)] {
                let m = StateMsg {
                    seq: base + n,
                    state: vsc_proto::DaemonState::Running,
                    vo_mean_v: 400.0,
                    ..StateMsg::default()
                };
                p.state(n, &m).await.unwrap();
            }
            while let Ok(Some(m)) = timeout(Duration::from_millis(20), rx.recv()).await {
                match m {
                    Incoming::State { rig, msg, msg_seq } => {
                        assert!(msg_seq <= n, "{msg_seq} > {n}");
                        assert_eq!(msg.state, vsc_proto::DaemonState::Running);
                        let base = if rig == "rig-a" { 1000 } else { 2000 };
                        assert!(msg.seq > base && msg.seq <= base + n, "{rig}: {msg:?}");
                        seen.entry(rig).or_default().push(msg.seq);
                    }
                    // Both rigs' liveliness and run information.
                    Incoming::Alive { alive: true, .. } | Incoming::Run { .. } => {}
                    other => panic!("unexpected {other:?}"),
                }
            }
        }
        assert_eq!(seen.keys().collect::<Vec<_>>(), ["rig-a", "rig-b"]);
        for v in seen.values() {
            assert!(v.windows(2).all(|w| w[1] > w[0]), "out of order: {v:?}");
        }

        // An event of rig-b arrives as such, with its rig.
        let ev = EventMsg {
            t_ns: 5,
            seq: 77,
            from: vsc_proto::DaemonState::Running,
            to: vsc_proto::DaemonState::Fault,
            cause: "trip".into(),
            faults: vec!["overvoltage".into()],
            latched: vec!["overvoltage".into()],
            detail: None,
        };
        b.event(0, &ev).await.unwrap();
        let got = loop {
            match timeout(Duration::from_secs(5), rx.recv())
                .await
                .unwrap()
                .unwrap()
            {
                Incoming::Event { rig, msg, msg_seq } => break (rig, msg_seq, msg),
                Incoming::State { .. } | Incoming::Alive { .. } | Incoming::Run { .. } => {}
                other => panic!("unexpected {other:?}"),
            }
        };
        assert_eq!(got, ("rig-b".to_string(), 0, ev));

        // Params of each rig through the router.
        for rig in ["rig-a", "rig-b"] {
            let r = mon.params_get(rig, Duration::from_secs(3)).await.unwrap();
            assert_eq!(r.params, common::initial_params());
        }
        println!(
            "router {}: states seen rig-a {}, rig-b {} after {} rounds",
            router.zid(),
            seen["rig-a"].len(),
            seen["rig-b"].len(),
            n
        );
        mon.close().await.unwrap();
        a.close().await.unwrap();
        b.close().await.unwrap();
        router.close().await.unwrap();
    });
}
