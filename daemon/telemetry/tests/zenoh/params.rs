//! The parameter and command queryables round trip through a Client: get on
//! `vsc/<rig>/params`, an accepted set on `params/set`, refused sets (out of
//! range, wrong type, unknown key: zenoh error replies naming the key, the
//! value and the range, params unchanged), commands on `cmd/<name>` (an
//! unknown one refused), the first version's `?set` / `?cmd=` selectors
//! refused with the new keys named, and a rig nobody answers for.

use crate::common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use vsc_payload::RemoteCommand;
use vsc_telemetry::fixtures::run_info;
use vsc_telemetry::{Client, Mode, Publisher, TelemetryError, ZenohSettings};

const T: Duration = Duration::from_secs(3);

/// The reason of a refusal.
fn refused(r: Result<vsc_payload::ParamsReply, TelemetryError>, key: &str) -> String {
    match r {
        Err(TelemetryError::Refused { key: k, reason }) => {
            assert_eq!(k, key);
            reason
        }
        other => panic!("not a refusal on {key}: {other:?}"),
    }
}

#[test]
fn params_round_trips() {
    crate::serial(async {
        let ep = common::free_endpoint();
        let handler = Arc::new(common::FakeHandler::new());
        let ps = ZenohSettings {
            mode: Mode::Peer,
            listen: vec![ep.clone()],
            connect: Vec::new(),
            config_file: None,
        };
        let publisher = Publisher::open(&ps, "rig-p", handler.clone(), &run_info("rig-p"))
            .await
            .unwrap();
        let client = Client::open(&ZenohSettings::client(&[ep])).await.unwrap();

        // get (retried until the queryable is routed to the client).
        let start = Instant::now();
        let got = loop {
            match client.params_get("rig-p", Duration::from_millis(500)).await {
                Ok(r) => break r,
                Err(e) => {
                    assert!(start.elapsed() < Duration::from_secs(10), "no answer: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            }
        };
        assert_eq!(got.params, common::initial_params());

        // accepted set
        let r = client
            .params_set(
                "rig-p",
                r#"{"vo_ref_v": 420.0, "scheme": "conventional"}"#,
                T,
            )
            .await
            .unwrap();
        assert_eq!(r.params.vo_ref_v, 420.0);
        assert_eq!(r.params.scheme, "conventional");
        let g = client.params_get("rig-p", T).await.unwrap();
        assert_eq!(g.params.vo_ref_v, 420.0);

        // refused set: out of range, all-or-nothing (q_ref not applied either)
        let set_key = "vsc/rig-p/params/set";
        let e = refused(
            client
                .params_set("rig-p", r#"{"vo_ref_v": 500, "q_ref_var": 250}"#, T)
                .await,
            set_key,
        );
        assert!(
            e.contains("vo_ref_v") && e.contains("500") && e.contains("350..=450"),
            "{e}"
        );
        let g = client.params_get("rig-p", T).await.unwrap();
        assert_eq!((g.params.vo_ref_v, g.params.q_ref_var), (420.0, 0.0));

        // wrong type
        let e = refused(
            client
                .params_set("rig-p", r#"{"vo_ref_v": "four hundred"}"#, T)
                .await,
            set_key,
        );
        assert!(e.contains("invalid type"), "{e}");

        // unknown key (ParamsRequest denies unknown fields)
        let e = refused(
            client.params_set("rig-p", r#"{"kp": 1.0}"#, T).await,
            set_key,
        );
        assert!(e.contains("kp"), "{e}");
        assert_eq!(
            client.params_get("rig-p", T).await.unwrap().params,
            g.params
        );

        // commands, each on its own key; an unknown one never reaches the
        // handler.
        client.command("rig-p", "reset-fault", T).await.unwrap();
        client.command("rig-p", "stop", T).await.unwrap();
        let e = refused(
            client.command("rig-p", "explode", T).await,
            "vsc/rig-p/cmd/explode",
        );
        assert!(
            e.contains("\"explode\"") && e.contains("reset-fault"),
            "{e}"
        );
        assert_eq!(
            *handler.commands.lock().unwrap(),
            [RemoteCommand::ResetFault, RemoteCommand::Stop]
        );
        assert!(client.command("rig-p", "a;b", T).await.is_err());
        assert!(client.command("rig-p", "a/b", T).await.is_err());

        // The first version's selectors on the get key: refused, nothing done.
        for sel in ["vsc/rig-p/params?set", "vsc/rig-p/params?cmd=stop"] {
            let replies = client
                .session()
                .get(sel)
                .payload(r#"{"vo_ref_v": 400}"#)
                .timeout(T)
                .await
                .unwrap();
            let r = replies.recv_async().await.unwrap();
            let e = r.result().expect_err("an error reply");
            let text = e.payload().try_to_string().unwrap().into_owned();
            assert!(text.contains("vsc/rig-p/params/set"), "{sel}: {text}");
        }
        assert_eq!(handler.commands.lock().unwrap().len(), 2);
        assert_eq!(
            client.params_get("rig-p", T).await.unwrap().params,
            g.params
        );

        // nobody answers for another rig
        let t0 = Instant::now();
        let e = client
            .params_get("rig-none", Duration::from_millis(300))
            .await
            .unwrap_err();
        assert!(t0.elapsed() < Duration::from_secs(2));
        assert!(matches!(e, TelemetryError::NoReply { .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            "no rig rig-none answered on vsc/rig-none/params within 300 ms"
        );
        assert!(matches!(
            client.params_get("rig/*", T).await,
            Err(TelemetryError::RigId(_))
        ));

        // 5 gets, 4 sets, 3 commands, 2 old selectors reached the rig and were
        // all answered (more if the first get was retried).
        let s = publisher.stats();
        assert!(s.queries >= 14, "{s:?}");
        assert_eq!(s.errors, 0);
        client.close().await.unwrap();
        publisher.close().await.unwrap();
    });
}
