//! In real time a drop is allowed only where a deadline forces it, and
//! then it is published as an explicit gap (issue 14 item 1): a real-time
//! `--emulate` run (in process, telemetry through a zenoh router on
//! 127.0.0.1) with the recorder slowed by its test hook (a 1-item queue,
//! 20 ms per item) and the hub's queue to the publisher shrunk to 2 with a
//! publisher that takes 10 ms per put (half the sample batches' rate), seen
//! by a `vsc_telemetry` client subscribed before the daemon starts:
//!
//! - gap messages arrive on `vsc/<rig>/telemetry/gaps`, numbered 0, 1, 2,
//!   ... with none missing (a gap is never dropped), as many as the
//!   publisher put;
//! - summed per reason they equal the daemon's own drop counters: the RT
//!   ring's `records_dropped` (`rt_ring_full` on `/samples`), the
//!   recorder's refused ticks (`recorder_queue_full` on `/samples`) and its
//!   refused state/deadline/event messages (the `/gaps` records of the
//!   file, per channel), and the telemetry messages dropped at the
//!   publisher's queue (`publisher_queue_full`, on their zenoh keys);
//! - the sample batches the subscriber did not get are exactly those the
//!   daemon declared dropped: received + declared = made, every declared
//!   range holds at least its count of batch numbers not received.

use crate::free_port;
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::Duration;

use vsc_payload::{GapMsg, GapReason};
use vsc_recorder::RecorderTuning;
use vsc_telemetry::{Client, Incoming, Router, ZenohSettings};
use vscd::emulate::{self, EmulateOptions};
use vscd::session::Signals;

const RIG: &str = "gaps-rig";

fn settings(dir: &std::path::Path, ep: &str) -> vscd::config::Settings {
    let mut s = vscd::config::example2().expect("embedded example 2 (full, 20 kHz) is valid");
    s.file.daemon.rig_id = RIG.into();
    s.file.daemon.duration_s = Some(1.5);
    s.file.rt.priority = None;
    s.file.rt.mlockall = false;
    s.file.rt.cpu_dma_latency_zero = false;
    let t = &mut s.file.telemetry;
    t.enabled = true;
    t.required = true;
    t.mode = vsc_config::telemetry::ZenohMode::Client;
    t.listen.clear();
    t.connect = vec![ep.to_string()];
    s.file.record.enabled = true;
    s.file.record.dir = dir.to_path_buf();
    s
}

/// The hooks: a slow recorder and a slow link behind a 2-message queue.
fn slow(hub: &mut vscd::hub::HubConfig) {
    hub.print_events = false;
    hub.recorder_tuning = RecorderTuning {
        queue_items: 1,
        write_delay: Duration::from_millis(20),
        fail_after_bytes: None,
    };
    hub.publish_queue = 2;
    hub.publish_delay = Duration::from_millis(10);
}

#[derive(Default)]
struct Seen {
    gaps: Vec<(u64, GapMsg)>,
    batches: BTreeSet<u64>,
}

#[test]
fn real_time_drops_are_published_as_gaps_that_add_up_to_the_drop_counters() {
    crate::serial(async {
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let router = Router::start(std::slice::from_ref(&ep))
            .await
            .expect("a zenoh router on loopback");
        let client = Client::open(&ZenohSettings::client(std::slice::from_ref(&ep)))
            .await
            .expect("client");
        let mut rx = client.subscribe(Some(RIG)).await.expect("subscribes");
        let collector = tokio::spawn(async move {
            let mut seen = Seen::default();
            let mut gone = false;
            loop {
                // Until the daemon's liveliness token went, and 1 s more for
                // what it put just before.
                let wait = if gone {
                    Duration::from_secs(1)
                } else {
                    Duration::from_secs(60)
                };
                match tokio::time::timeout(wait, rx.recv()).await {
                    Ok(Some(Incoming::Gap { msg_seq, msg, .. })) => seen.gaps.push((msg_seq, msg)),
                    Ok(Some(Incoming::Samples { batch_seq, .. })) => {
                        seen.batches.insert(batch_seq);
                    }
                    Ok(Some(Incoming::Alive { alive: false, .. })) => gone = true,
                    Ok(Some(_)) => {}
                    Ok(None) | Err(_) => break,
                }
            }
            seen
        });

        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("gaps-published");
        let _ = std::fs::remove_dir_all(&dir);
        let s = settings(&dir, &ep);
        let r = tokio::task::spawn_blocking(move || {
            let opts = EmulateOptions {
                lockstep: false,
                status: false,
                ..EmulateOptions::default()
            };
            emulate::run_with_hub(&s, opts, Signals::default(), slow).expect("runs")
        })
        .await
        .expect("the run's thread");
        let seen = collector.await.expect("collector");
        let dropped_by_client = client.dropped();
        let _ = client.close().await;
        let _ = router.close().await;

        let run = &r.run;
        let stats = run.telemetry.expect("telemetry on");
        let rec = run
            .recording
            .as_ref()
            .expect("recording on")
            .as_ref()
            .expect("finished");
        let ring = run.outcome.records_dropped;
        let sum = |channel: &str, reasons: &[GapReason]| -> u64 {
            seen.gaps
                .iter()
                .filter(|(_, g)| g.channel == channel && reasons.contains(&g.reason))
                .map(|(_, g)| g.count)
                .sum()
        };
        let mut by_reason: BTreeMap<&str, u64> = BTreeMap::new();
        for (_, g) in &seen.gaps {
            *by_reason.entry(g.reason.label()).or_default() += g.count;
        }
        let rec_loss = [GapReason::RecorderQueueFull, GapReason::RecorderStopped];
        let pub_loss = [GapReason::PublisherQueueFull];
        let declared_batches = sum("telemetry/samples", &pub_loss);
        eprintln!(
            "real time, slowed recorder and link: {} gap messages {by_reason:?}; daemon: {} records lost in the RT ring, \
         recorder refused {} items ({} ticks), {} telemetry messages dropped at the queue; \
         subscriber: {} batches, {} put, {declared_batches} declared dropped; client dropped {dropped_by_client}",
            seen.gaps.len(),
            ring,
            rec.dropped_items,
            rec.dropped_ticks,
            run.telemetry_dropped,
            seen.batches.len(),
            stats.sample_batches,
        );
        assert_eq!(dropped_by_client, 0, "the test's subscriber lagged");
        // The hooks bite.
        assert!(rec.dropped_ticks > 0, "the slowed recorder must refuse");
        assert!(run.telemetry_dropped > 0, "the slowed link must drop");

        // Every gap message, numbered without a hole.
        let seqs: Vec<u64> = seen.gaps.iter().map(|(n, _)| *n).collect();
        assert_eq!(seqs, (0..stats.gaps).collect::<Vec<_>>());
        assert!(stats.gaps > 0);
        for (_, g) in &seen.gaps {
            assert!(
                g.count >= 1
                    && g.first_seq <= g.last_seq
                    && g.count <= g.last_seq - g.first_seq + 1,
                "{g:?}"
            );
            assert_ne!(g.reason, GapReason::NotTicked, "{g:?}");
        }

        // They add up to the daemon's counters.
        assert_eq!(sum("/samples", &[GapReason::RtRingFull]), ring);
        assert_eq!(sum("/samples", &rec_loss), rec.dropped_ticks);
        assert_eq!(sum("/state", &rec_loss), rec.gap_records.state);
        assert_eq!(sum("/deadline", &rec_loss), rec.gap_records.deadline);
        assert_eq!(sum("/events", &rec_loss), rec.gap_records.events);
        let published_drops: u64 = seen
            .gaps
            .iter()
            .filter(|(_, g)| g.reason == GapReason::PublisherQueueFull)
            .map(|(_, g)| g.count)
            .sum();
        assert_eq!(published_drops, run.telemetry_dropped);
        assert_eq!(
            published_drops,
            declared_batches + sum("telemetry/state", &pub_loss) + sum("deadline", &pub_loss)
        );

        // The batches: none lost in transit, the missing ones declared.
        assert_eq!(seen.batches.len() as u64, stats.sample_batches);
        let made = stats.sample_batches + declared_batches;
        assert!(seen.batches.iter().all(|&b| b < made), "{made}");
        for (_, g) in seen
            .gaps
            .iter()
            .filter(|(_, g)| g.channel == "telemetry/samples")
        {
            let received = seen.batches.range(g.first_seq..=g.last_seq).count() as u64;
            assert!(
                g.count + received <= g.last_seq - g.first_seq + 1,
                "{g:?}: {received} of its range received"
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    });
}
