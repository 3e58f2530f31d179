//! The state messages say the state as it is, after a stop too.
//!
//! - a remote `stop` under the 960 W load (lockstep, in process, telemetry
//!   on loopback): the supervisor goes to `shutdown` and the daemon goes on
//!   answering samples with PWM off (it records no ticks then); every state
//!   message from the stop on says `shutdown`, and its v_o is the bus's, as
//!   it sags to the diode-rectified level, not the last running window
//!   again (before: `running` and 400 V for as long as the daemon ran);
//! - the end of a run: the last state message (zenoh and the MCAP file's
//!   `/state`) says `shutdown`.

use crate::free_port;
use crate::peer;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use vsc_payload::{EventMsg, StateMsg};
use vsc_recorder::read_run;
use vsc_telemetry::Incoming;
use vscd::emulate::{self, EmulateOptions};
use vscd::session::Signals;

const Q: Duration = Duration::from_secs(5);

fn tmp(name: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn settings(port: Option<u16>, duration_s: f64) -> vscd::config::Settings {
    let mut s = vscd::config::example2().expect("embedded example 2 is valid");
    s.file.rt.priority = None;
    s.file.rt.mlockall = false;
    s.file.rt.cpu_dma_latency_zero = false;
    s.file.daemon.duration_s = Some(duration_s);
    // The load stays on until just before the end.
    s.file.daemon.disconnect_s = duration_s - 0.1;
    let t = &mut s.file.telemetry;
    t.enabled = port.is_some();
    if let Some(p) = port {
        s.file.daemon.rig_id = format!("stopstate-{p}");
        t.required = true;
        t.listen = vec![format!("tcp/127.0.0.1:{p}")];
        t.connect = Vec::new();
    }
    s
}

fn lockstep() -> EmulateOptions {
    EmulateOptions {
        lockstep: true,
        status: false,
        ..EmulateOptions::default()
    }
}

#[test]
fn after_a_remote_stop_the_state_messages_say_shutdown_and_the_sagging_bus() {
    let _one = crate::serial_lock();
    let port = free_port();
    let s = settings(Some(port), 8.0);
    let rig = s.file.daemon.rig_id.clone();
    let rt = tokio::runtime::Runtime::new().expect("tokio");
    let daemon = std::thread::spawn(move || {
        emulate::run_with_hub(&s, lockstep(), Signals::default(), |h| {
            h.print_events = false
        })
        .expect("the run finishes")
    });
    let c = peer::client(&rt, port, || daemon.is_finished());
    let mut feed = rt.block_on(c.subscribe(Some(&rig))).expect("subscribe");
    let mut states: Vec<StateMsg> = Vec::new();
    let mut events: Vec<EventMsg> = Vec::new();
    let mut stopped = false;
    rt.block_on(async {
        let mut quiet_since = None;
        loop {
            match tokio::time::timeout(Duration::from_millis(100), feed.recv()).await {
                Ok(Some(Incoming::State { msg, .. })) => {
                    // Under load (connected at 0.8 s) and running: stop.
                    if !stopped && msg.state == vsc_proto::DaemonState::Running && msg.seq >= 24_000
                    {
                        stopped = true;
                        c.command(&rig, "stop", Q).await.expect("stop accepted");
                    }
                    states.push(msg);
                }
                Ok(Some(Incoming::Event { msg, .. })) => events.push(msg),
                Ok(Some(_)) => {}
                Ok(None) => break,
                Err(_) if daemon.is_finished() => {
                    let t = *quiet_since.get_or_insert_with(Instant::now);
                    if t.elapsed() > Duration::from_secs(1) {
                        break;
                    }
                }
                Err(_) => {}
            }
        }
    });
    let r = daemon.join().expect("the run's thread");
    rt.block_on(c.close()).ok();
    assert!(stopped, "no running state message after 1.2 s: {states:?}");
    let stop = events
        .iter()
        .find(|e| e.to == vsc_proto::DaemonState::Shutdown && e.cause == "stop")
        .unwrap_or_else(|| panic!("no stop event: {events:?}"));
    // The daemon went on (no records) until the end of the sequence.
    assert_eq!(
        r.run.outcome.state_at_stop,
        vsc_proto::DaemonState::Shutdown
    );
    let after: Vec<&StateMsg> = states.iter().filter(|m| m.seq >= stop.seq).collect();
    assert!(
        after.len() >= 3,
        "{} state messages after the stop at sample {}",
        after.len(),
        stop.seq
    );
    for m in &after {
        assert_eq!(m.state, vsc_proto::DaemonState::Shutdown, "{m:?}");
    }
    // 0.1 s after the stop the bus has sagged under 960 W with PWM off:
    // the live v_o, not the last running window's 400 V.
    let sagged: Vec<f64> = after
        .iter()
        .filter(|m| m.seq >= stop.seq + 2000)
        .map(|m| m.vo_mean_v)
        .collect();
    assert!(!sagged.is_empty(), "{after:?}");
    for v in &sagged {
        assert!(*v < 360.0, "v_o {v} V after the stop: {sagged:?}");
    }
    // The last `running` one came before the stop (a message made just
    // after it from records before it already says `shutdown`).
    let before = states
        .iter()
        .rev()
        .find(|m| m.state == vsc_proto::DaemonState::Running)
        .expect("a running state message");
    assert!(before.seq < stop.seq, "{before:?}");
    assert!((before.vo_mean_v - 400.0).abs() < 10.0, "{before:?}");
    eprintln!(
        "remote stop at sample {} ({:.3} s): {} state messages after it, all shutdown; v_o {:.1} V before, {:.1} ..= {:.1} V from 0.1 s after",
        stop.seq,
        stop.seq as f64 * 50e-6,
        after.len(),
        before.vo_mean_v,
        sagged.iter().copied().fold(f64::INFINITY, f64::min),
        sagged.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
}

#[test]
fn the_last_state_message_of_a_run_says_shutdown() {
    let _one = crate::serial_lock();
    let dir = tmp("stopstate-mcap");
    let mut s = settings(None, 2.4);
    s.file.daemon.disconnect_s = 1.6;
    s.file.record.enabled = true;
    s.file.record.dir = dir.clone();
    let r = emulate::run_with_hub(&s, lockstep(), Signals::default(), |h| {
        h.print_events = false
    })
    .expect("runs");
    assert_eq!(
        r.run.outcome.state_after_stop,
        vsc_proto::DaemonState::Shutdown
    );
    let files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("the MCAP folder")
        .map(|e| e.unwrap().path())
        .collect();
    let data = read_run(&files[0]).expect("reads");
    let last = data.states.last().expect("state messages");
    assert_eq!(last.state, vsc_proto::DaemonState::Shutdown, "{last:?}");
    assert!(
        data.states[..data.states.len() - 1]
            .iter()
            .any(|m| m.state == vsc_proto::DaemonState::Running),
        "running before it"
    );
    std::fs::remove_dir_all(&dir).ok();
}
