//! zenoh conventions of a rig, seen by a Client that joins late: the
//! liveliness token `vsc/<rig>/alive` (discovered by `Client::rigs`, and
//! reported as it comes and goes), the run information, the last state
//! message and every event so far from the publisher's cache (each once,
//! even when it also arrives live), zenoh timestamps on the puts, and the
//! per-kind counters (`batch_seq`, `msg_seq`).

use crate::common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::mpsc::Receiver;
use vsc_payload::{EventMsg, RunClock, StateMsg};
use vsc_telemetry::fixtures::run_info;
use vsc_telemetry::{Client, Incoming, Mode, Publisher, ZenohSettings};

fn event(i: u64) -> EventMsg {
    EventMsg {
        t_ns: 1_000 + i,
        seq: 100 * i,
        from: vsc_proto::DaemonState::ALL[i as usize % vsc_proto::DaemonState::ALL.len()],
        to: vsc_proto::DaemonState::ALL[(i as usize + 1) % vsc_proto::DaemonState::ALL.len()],
        cause: "test".into(),
        faults: Vec::new(),
        latched: Vec::new(),
        detail: None,
    }
}

fn state(vo: f64) -> StateMsg {
    StateMsg {
        state: vsc_proto::DaemonState::Running,
        vo_mean_v: vo,
        ..StateMsg::default()
    }
}

/// Messages until `done` says so (or 10 s pass).
async fn collect(rx: &mut Receiver<Incoming>, done: impl Fn(&[Incoming]) -> bool) -> Vec<Incoming> {
    let t0 = Instant::now();
    let mut got = Vec::new();
    while !done(&got) {
        assert!(t0.elapsed() < Duration::from_secs(10), "{got:#?}");
        if let Ok(Some(m)) = tokio::time::timeout(Duration::from_millis(100), rx.recv()).await {
            got.push(m);
        }
    }
    got
}

fn events_of(got: &[Incoming]) -> Vec<u64> {
    got.iter()
        .filter_map(|m| match m {
            Incoming::Event { msg_seq, .. } => Some(*msg_seq),
            _ => None,
        })
        .collect()
}

#[test]
fn a_late_joiner_gets_the_run_so_far_and_sees_the_rig_go() {
    crate::serial(async {
        let ep = common::free_endpoint();
        let ps = ZenohSettings {
            mode: Mode::Peer,
            listen: vec![ep.clone()],
            connect: Vec::new(),
            config_file: None,
        };
        let rig = "rig-late";
        let p = Publisher::open(
            &ps,
            rig,
            Arc::new(common::FakeHandler::new()),
            &run_info(rig),
        )
        .await
        .unwrap();
        // The run so far, before anyone listens.
        for i in 0..3 {
            p.event(i, &event(i)).await.unwrap();
        }
        p.state(0, &state(399.0)).await.unwrap();
        p.state(1, &state(400.5)).await.unwrap();

        let c = Client::open(&ZenohSettings::client(&[ep])).await.unwrap();
        // Discovery through the liveliness token.
        let t0 = Instant::now();
        loop {
            let rigs = c.rigs(Duration::from_millis(500)).await.unwrap();
            if rigs == [rig] {
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(10), "{rigs:?}");
        }
        let mut rx = c.subscribe(None).await.unwrap();
        let got = collect(&mut rx, |g| {
            events_of(g).len() == 3
                && g.iter().any(|m| matches!(m, Incoming::State { .. }))
                && g.iter().any(|m| matches!(m, Incoming::Run { .. }))
                && g.iter().any(|m| matches!(m, Incoming::Alive { .. }))
        })
        .await;
        assert_eq!(events_of(&got), [0, 1, 2], "every event so far, in order");
        for m in &got {
            match m {
                Incoming::Event {
                    rig: r,
                    msg_seq,
                    msg,
                } => {
                    assert_eq!(r, rig);
                    assert_eq!(*msg, event(*msg_seq));
                }
                Incoming::State { msg_seq, msg, .. } => {
                    assert_eq!(*msg_seq, 1, "the last state only");
                    assert_eq!(msg.vo_mean_v, 400.5);
                }
                Incoming::Run { info, .. } => {
                    assert_eq!(*info, run_info(rig));
                    assert_eq!(info.clock, RunClock::Realtime);
                }
                Incoming::Alive { rig: r, alive } => assert!(*alive && r == rig),
                other => panic!("unexpected {other:?}"),
            }
        }

        // Live from here on: numbered, and an event is delivered once although
        // the subscriber also asked for the history.
        p.event(3, &event(3)).await.unwrap();
        p.samples(0, &[common::record(0, 1), common::record(1, 2)])
            .await
            .unwrap();
        p.samples(2, &[common::record(5, 3)]).await.unwrap();
        let got = collect(&mut rx, |g| {
            g.iter()
                .filter(|m| matches!(m, Incoming::Samples { .. }))
                .count()
                == 2
                && events_of(g) == [3]
        })
        .await;
        let seqs: Vec<u64> = got
            .iter()
            .filter_map(|m| match m {
                Incoming::Samples { batch_seq, .. } => Some(*batch_seq),
                _ => None,
            })
            .collect();
        assert_eq!(seqs, [0, 2], "the batch numbers as put: one lost between");

        // The puts carry zenoh timestamps.
        let sub = c
            .session()
            .declare_subscriber("vsc/rig-late/events")
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(200)).await;
        p.event(4, &event(4)).await.unwrap();
        let s = tokio::time::timeout(Duration::from_secs(5), sub.recv_async())
            .await
            .unwrap()
            .unwrap();
        assert!(s.timestamp().is_some(), "no zenoh timestamp");
        let json: serde_json::Value = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
        assert_eq!(json["msg_seq"], 4);
        assert_eq!(json["to"], event(4).to.label());

        // The rig goes: its token with it.
        p.close().await.unwrap();
        let got = collect(&mut rx, |g| {
            g.iter()
                .any(|m| matches!(m, Incoming::Alive { alive: false, .. }))
        })
        .await;
        assert!(got.iter().any(|m| m.rig() == Some(rig)));
        assert!(c.rigs(Duration::from_millis(300)).await.unwrap().is_empty());
        c.close().await.unwrap();
    });
}
