//! Sample batches at the daemon's real rate: 20 kHz records in batches of
//! 100 (200 batches/s) for 10.5 s from a publisher (peer, listening on a
//! loopback port) to a client on a second session connected over TCP.
//! At least 99.9 % of the batches must arrive, each intact.

use crate::common;

use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::time::timeout;
use vsc_payload::{StateMsg, TickRecord};
use vsc_telemetry::fixtures::run_info;
use vsc_telemetry::{Client, Incoming, Mode, Publisher, ZenohSettings};

const PERIOD_NS: u64 = 50_000; // 20 kHz
const BATCH: usize = 100;
const RECORDS: u64 = 210_000; // 10.5 s
const BATCHES: u64 = RECORDS / BATCH as u64;

/// Makes records at real 20 kHz pace (each at its own instant, absolute
/// schedule) and hands over a batch every 100.
fn produce(tx: tokio::sync::mpsc::Sender<Vec<TickRecord>>) -> u64 {
    vsc_bus::set_min_timer_slack().unwrap();
    let t0 = vsc_bus::monotonic_ns();
    let mut batch = Vec::with_capacity(BATCH);
    let mut full_channel = 0;
    for seq in 0..RECORDS {
        let due = t0 + seq * PERIOD_NS;
        let now = vsc_bus::monotonic_ns();
        if due > now {
            std::thread::sleep(Duration::from_nanos(due - now));
        }
        batch.push(common::record(seq, vsc_bus::monotonic_ns()));
        if batch.len() == BATCH {
            let b = std::mem::replace(&mut batch, Vec::with_capacity(BATCH));
            if tx.try_send(b).is_err() {
                full_channel += 1;
            }
        }
    }
    full_channel
}

#[test]
fn batches_at_20_khz_arrive_intact() {
    crate::serial(async {
        let ep = common::free_endpoint();
        let rig = "rig-20k";
        let ps = ZenohSettings {
            mode: Mode::Peer,
            listen: vec![ep.clone()],
            connect: Vec::new(),
            config_file: None,
        };
        let publisher = Arc::new(
            Publisher::open(
                &ps,
                rig,
                Arc::new(common::FakeHandler::new()),
                &run_info(rig),
            )
            .await
            .unwrap(),
        );
        let client = Client::open(&ZenohSettings::client(&[ep])).await.unwrap();
        let mut rx = client.subscribe(Some(rig)).await.unwrap();

        // Wait until the subscription is routed: state messages until one arrives.
        let start = Instant::now();
        let mut state_seq = 0;
        'ready: loop {
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "subscription never routed"
            );
            publisher
                .state(state_seq, &StateMsg::default())
                .await
                .unwrap();
            state_seq += 1;
            while let Ok(Some(m)) = timeout(Duration::from_millis(50), rx.recv()).await {
                if matches!(m, Incoming::State { .. }) {
                    break 'ready;
                }
            }
        }

        let (btx, mut brx) = tokio::sync::mpsc::channel::<Vec<TickRecord>>(256);
        let producer = std::thread::spawn(move || produce(btx));
        let p = publisher.clone();
        let forwarder = tokio::spawn(async move {
            let (mut ok, mut err) = (0u64, 0u64);
            let mut worst_put = Duration::ZERO;
            while let Some(b) = brx.recv().await {
                let t = Instant::now();
                let n = b[0].seq / BATCH as u64;
                match p.samples(n, &b).await {
                    Ok(()) => ok += 1,
                    Err(_) => err += 1,
                }
                worst_put = worst_put.max(t.elapsed());
            }
            (ok, err, worst_put)
        });

        let mut firsts = BTreeSet::new();
        let mut latencies = Vec::new();
        let mut bad = Vec::new();
        let mut other = 0u64;
        while firsts.len() < BATCHES as usize {
            let m = match timeout(Duration::from_secs(3), rx.recv()).await {
                Ok(Some(m)) => m,
                _ => break, // nothing for 3 s: the producer is done and what was lost is lost
            };
            match m {
                Incoming::Samples {
                    rig: r,
                    batch_seq,
                    records,
                    received_ns,
                } => {
                    assert_eq!(r, rig);
                    assert_eq!(batch_seq, records[0].seq / BATCH as u64);
                    let first = records[0].seq;
                    let intact = records.len() == BATCH
                        && first.is_multiple_of(BATCH as u64)
                        && records
                            .iter()
                            .enumerate()
                            .all(|(i, x)| *x == common::record(first + i as u64, x.t_ns))
                        && records.windows(2).all(|w| w[1].t_ns >= w[0].t_ns);
                    if !intact {
                        bad.push(first);
                    }
                    let last = records.last().unwrap();
                    latencies.push(received_ns.saturating_sub(last.t_ns));
                    assert!(firsts.insert(first), "batch {first} received twice");
                }
                _ => other += 1,
            }
        }
        let full_channel = producer.join().unwrap();
        let (sent, errors, worst_put) = forwarder.await.unwrap();
        let received = firsts.len() as u64;
        let pct = 100.0 * received as f64 / BATCHES as f64;
        let p50 = common::quantile(&mut latencies, 0.50);
        let p99 = common::quantile(&mut latencies, 0.99);
        let max = *latencies.last().unwrap();
        println!(
            "20 kHz x {RECORDS} records: batches made {BATCHES}, put {sent} (errors {errors}, \
         producer channel full {full_channel}), received {received} ({pct:.3} %), \
         corrupt {}; latency last record -> receipt p50 {:.1} us, p99 {:.1} us, max {:.1} us; \
         slowest put {:.1} us; other messages {other}; client dropped {}",
            bad.len(),
            p50 as f64 / 1e3,
            p99 as f64 / 1e3,
            max as f64 / 1e3,
            worst_put.as_secs_f64() * 1e6,
            client.dropped(),
        );
        assert!(bad.is_empty(), "corrupt batches: {bad:?}");
        assert!(
            received * 1000 >= BATCHES * 999,
            "only {received} of {BATCHES} batches arrived ({pct:.3} %)"
        );
        let stats = publisher.stats();
        assert_eq!(stats.sample_batches, sent);
        assert_eq!(stats.sample_records, sent * BATCH as u64);
        client.close().await.unwrap();
        Arc::into_inner(publisher).unwrap().close().await.unwrap();
    });
}
