//! Fault behaviour of the RT loop against a scripted stage on the
//! in-process bus: the CAN timeout commands PWM off by itself (without
//! waiting for a sample), fresh samples bring the loop back to running, and
//! stopping sends PWM-off Duty frames and a `shutdown` DaemonStatus.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::time::{Duration, Instant};

use ringbuf::HeapRb;
use ringbuf::traits::Split;
use vsc_bus::{Bus, LoopbackBus, monotonic_ns};
use vsc_control::Controller;
use vsc_proto::{CanBase, Counter, DaemonState, Duty, Faults, Message, Samples, decode, encode};
use vscd::r#loop::{Live, Record, RtLoop};
use vscd::rt::Clock;

// Well above this box's worst scheduling stalls (cyclictest max 10-16 ms).
const TIMEOUT_NS: u64 = 50_000_000;

/// What the stage saw in answer to its samples.
#[derive(Debug, Default)]
struct Seen {
    duties: Vec<Duty>,
    states: Vec<DaemonState>,
}

fn collect(base: CanBase, seen: &mut Seen, rx: vsc_bus::RxFrame) {
    match decode(&rx.frame, base) {
        Ok(Message::Duty(d)) => seen.duties.push(d),
        Ok(Message::DaemonStatus(s)) => seen.states.push(s.state),
        other => panic!("unexpected frame from the daemon: {other:?}"),
    }
}

/// Sends samples k0..k0+n of a 230 V / 50 Hz grid with a 400 V bus and
/// waits for each answer.
fn play(bus: &mut LoopbackBus, base: CanBase, k0: u64, n: u64, seen: &mut Seen) {
    for k in k0..k0 + n {
        let t = k as f64 / 20_000.0;
        let s = Samples {
            v_s: 325.27 * (core::f64::consts::TAU * 50.0 * t).sin(),
            i_s: 0.0,
            v_o: 400.0,
            pwm_active: true,
            stage_fault: false,
        };
        let f = encode(&s, Counter::wrapping(k), base).frame;
        bus.send(&f).expect("daemon end open");
        loop {
            let rx = bus
                .recv_until(monotonic_ns() + 1_000_000_000)
                .expect("open")
                .expect("the daemon answers within 1 s");
            let was_duty = matches!(decode(&rx.frame, base), Ok(Message::Duty(_)));
            collect(base, seen, rx);
            if was_duty {
                break;
            }
        }
    }
}

#[test]
fn can_timeout_commands_pwm_off_then_recovers_and_stop_shuts_down() {
    let mut settings = vscd::config::load(None).expect("embedded default is valid");
    settings.file.rt.overrun_limit = 0;
    let base = settings.base;
    let cfg = vscd::session::loop_config(&settings, Some(TIMEOUT_NS));
    let ctl = Controller::new(&settings.file.rig.controller).expect("controller");
    let (daemon_end, mut stage) = LoopbackBus::pair(1024);
    let stop = Arc::new(AtomicBool::new(false));
    let live = Arc::new(Live::default());
    let (stop_rt, live_rt) = (Arc::clone(&stop), Arc::clone(&live));
    let rt = std::thread::spawn(move || {
        let (prod, _cons) = HeapRb::<Record>::new(1 << 16).split();
        RtLoop::new(daemon_end, ctl, cfg, prod, live_rt, Clock::new()).run(&stop_rt)
    });

    // 0.6 s of grid: the PLL locks and the loops are enabled.
    let mut seen = Seen::default();
    play(&mut stage, base, 0, 12_000, &mut seen);
    assert_eq!(live.state(), DaemonState::Running);
    assert!(seen.duties.last().expect("answers").pwm_enable);
    assert!(
        seen.states.contains(&DaemonState::Running),
        "{:?}",
        seen.states
    );

    // The stage goes quiet for 6 timeouts: the daemon must command PWM off
    // on its own.
    let quiet = Instant::now();
    let mut during = Seen::default();
    while quiet.elapsed() < Duration::from_nanos(6 * TIMEOUT_NS) {
        if let Some(rx) = stage.recv_until(monotonic_ns() + 5_000_000).expect("open") {
            collect(base, &mut during, rx);
        }
    }
    assert_eq!(live.state(), DaemonState::Fault);
    assert!(
        Faults::from_bits_truncate(live.faults.load(Relaxed) as u16).contains(Faults::CAN_TIMEOUT)
    );
    assert!(
        !during.duties.is_empty() && during.duties.iter().all(|d| !d.pwm_enable),
        "PWM-off Duty during the silence: {:?}",
        during.duties
    );

    // Samples again: back to running with PWM on.
    let mut after = Seen::default();
    play(&mut stage, base, 12_000, 2_000, &mut after);
    assert_eq!(live.state(), DaemonState::Running);
    assert!(after.duties.last().expect("answers").pwm_enable);
    assert!(
        !after.duties[0].pwm_enable,
        "the first answer is still in fault"
    );

    // Stop: PWM-off frames and a shutdown status, then the loop returns.
    stop.store(true, Relaxed);
    let out = rt.join().expect("RT thread");
    let mut last = Seen::default();
    while let Ok(Some(rx)) = stage.try_recv() {
        collect(base, &mut last, rx);
    }
    assert!(
        last.duties.len() >= 3 && last.duties.iter().all(|d| !d.pwm_enable),
        "{last:?}"
    );
    assert_eq!(last.states.last(), Some(&DaemonState::Shutdown));
    assert!(out.faults_seen.contains(Faults::CAN_TIMEOUT));
    assert_eq!(out.e2e.timeouts, 1, "{:?}", out.e2e);
    assert_eq!(out.ticks, 14_000);
    assert!(out.error.is_none());
}
