//! The params queryable round trips through a Client: get, an accepted set,
//! a refused set (out of range; params unchanged), a set of the wrong type,
//! an unknown key, commands, and a rig nobody answers for.

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use vsc_telemetry::{Client, Mode, Publisher, TelemetryError, ZenohSettings};

const T: Duration = Duration::from_secs(3);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn params_round_trips() {
    let ep = common::free_endpoint();
    let handler = Arc::new(common::FakeHandler::new());
    let ps = ZenohSettings {
        mode: Mode::Peer,
        listen: vec![ep.clone()],
        connect: Vec::new(),
        config_file: None,
    };
    let publisher = Publisher::open(&ps, "rig-p", handler.clone())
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
    assert!(got.ok);
    assert_eq!(got.error, None);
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
    assert!(r.ok, "{r:?}");
    assert_eq!(r.params.vo_ref_v, 420.0);
    assert_eq!(r.params.scheme, "conventional");
    let g = client.params_get("rig-p", T).await.unwrap();
    assert_eq!(g.params.vo_ref_v, 420.0);

    // refused set: out of range, all-or-nothing (q_ref not applied either)
    let r = client
        .params_set("rig-p", r#"{"vo_ref_v": 500, "q_ref_var": 250}"#, T)
        .await
        .unwrap();
    assert!(!r.ok);
    let e = r.error.unwrap();
    assert!(
        e.contains("vo_ref_v") && e.contains("500") && e.contains("350..=450"),
        "{e}"
    );
    assert_eq!(r.params.vo_ref_v, 420.0);
    assert_eq!(r.params.q_ref_var, 0.0);
    let g = client.params_get("rig-p", T).await.unwrap();
    assert_eq!((g.params.vo_ref_v, g.params.q_ref_var), (420.0, 0.0));

    // wrong type
    let r = client
        .params_set("rig-p", r#"{"vo_ref_v": "four hundred"}"#, T)
        .await
        .unwrap();
    assert!(!r.ok);
    let e = r.error.unwrap();
    assert!(e.contains("invalid type"), "{e}");
    assert_eq!(r.params.vo_ref_v, 420.0);

    // unknown key (ParamsRequest denies unknown fields)
    let r = client
        .params_set("rig-p", r#"{"kp": 1.0}"#, T)
        .await
        .unwrap();
    assert!(!r.ok);
    assert!(r.error.unwrap().contains("kp"));

    // commands
    let r = client.command("rig-p", "reset-fault", T).await.unwrap();
    assert!(r.ok, "{r:?}");
    let r = client.command("rig-p", "stop", T).await.unwrap();
    assert!(r.ok);
    let r = client.command("rig-p", "explode", T).await.unwrap();
    assert!(!r.ok);
    assert!(r.error.unwrap().contains("explode"));
    assert_eq!(
        *handler.commands.lock().unwrap(),
        ["reset-fault", "stop", "explode"]
    );
    assert!(client.command("rig-p", "a;b", T).await.is_err());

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

    // 3 gets, 4 sets, 3 commands reached the rig and were all answered
    // (more if the first get was retried).
    let s = publisher.stats();
    assert!(s.queries >= 10, "{s:?}");
    assert_eq!(s.errors, 0);
    client.close().await.unwrap();
    publisher.close().await.unwrap();
}
