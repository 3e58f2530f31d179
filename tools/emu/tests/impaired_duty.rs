//! The controller's `Duty` frames impaired on the way (`vsc_bus::Impaired`
//! around the controller's end, seeded, 0.5 % dropped and 0.5 % corrupted):
//! in lockstep each lost answer costs one answer wait of wall time, counts
//! as one unanswered period, and, being isolated, keeps the previous duty
//! without tripping the PWM watchdog; corrupted ones fail the stage's E2E.

mod common;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::thread;

use common::*;
use vsc_bus::{ImpairControl, Impaired, LoopbackBus};
use vsc_emu::testing::{PeerConfig, run_controller_peer};
use vsc_emu::{EmuClock, Emulator};
use vsc_proto::MsgKind;

const MS: u64 = 1_000_000;

#[test]
fn lost_and_corrupted_duty_frames_are_unanswered_periods_that_hold_the_duty() {
    const N: u64 = 4_000;
    let cfg = example2();
    let (mut emu_bus, peer_bus) = LoopbackBus::pair(64);
    let ctl = ImpairControl::new();
    ctl.set_id_filter(Some((BASE.id(MsgKind::Duty), 0x7FF)));
    ctl.set_drop_ppm(5_000);
    ctl.set_corrupt_ppm(5_000);
    let mut peer_bus = Impaired::new(peer_bus, Arc::clone(&ctl), 0x5EED, 16);
    let mut ctl_peer = controller(&cfg);
    let peer = thread::spawn(move || {
        let log = run_controller_peer(&mut peer_bus, &mut ctl_peer, &PeerConfig::new(BASE, N));
        (log, peer_bus)
    });
    // 20 ms per lost answer on the wall; the watchdog at 200 ms.
    let mut emu = Emulator::new(&emu_config(&cfg, EmuClock::Lockstep, 200 * MS)).expect("valid");
    emu.set_answer_wait_ns(20 * MS);
    let stats = emu
        .run_periods(&mut emu_bus, &AtomicBool::new(false), N)
        .expect("loopback ok");
    let (log, _bus) = peer.join().expect("peer thread");
    let log = log.expect("peer bus ok");
    assert!(log.completed);
    let imp = ctl.stats();
    println!("impaired Duty: {imp:?}; stage {stats:?}");
    // About 20 of each (binomial, 3 sigma = 13).
    assert!((7..=33).contains(&imp.dropped), "{imp:?}");
    assert!((7..=33).contains(&imp.corrupted), "{imp:?}");
    assert_eq!(imp.offered, N);
    assert_eq!(imp.offered, imp.passed + imp.dropped);
    assert_eq!(stats.duty_e2e.wrong_crc, imp.corrupted);
    assert_eq!(stats.duty_bad, imp.corrupted);
    assert_eq!(stats.duty_ok, N - imp.dropped - imp.corrupted);
    assert_eq!(stats.unanswered_periods, imp.dropped + imp.corrupted);
    // No two losses within 200 ms / 20 ms = 10 consecutive periods.
    assert_eq!(stats.pwm_timeouts, 0);
    assert!(emu.faults().is_empty());
    // Each loss cost one answer wait.
    let wall_s = stats.wall_ns as f64 * 1e-9;
    let lost = (imp.dropped + imp.corrupted) as f64;
    assert!(wall_s >= lost * 0.020, "{wall_s} s for {lost} lost answers");
    // The PWM stayed on from the lock on.
    let first_on = log.pwm_active.iter().position(|&a| a).expect("PWM on");
    assert!(log.pwm_active[first_on..].iter().all(|&a| a));
}
