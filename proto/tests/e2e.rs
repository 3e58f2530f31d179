//! E2E receiver: one test per classification, plus timeouts and counters.

use vsc_proto::{
    CanBase, Counter, Duty, E2eConfig, E2eConfigError, E2eReceiver, E2eStatus, Frame, MsgKind,
    Samples, encode,
};

const PERIOD_NS: u64 = 50_000; // 20 kHz
const TIMEOUT_NS: u64 = 3 * PERIOD_NS;

fn sample_frame(counter: u8) -> Frame {
    let c = Counter::new(counter).expect("counter in 0..=14");
    let s = Samples {
        v_s: 100.0,
        i_s: 1.0,
        v_o: 400.0,
        pwm_active: true,
        stage_fault: false,
    };
    encode(&s, c, CanBase::DEFAULT).frame
}

fn receiver(max_delta: u8) -> E2eReceiver {
    let cfg = E2eConfig::new(max_delta, TIMEOUT_NS).expect("valid config");
    E2eReceiver::new(MsgKind::Samples, cfg, 0)
}

#[test]
fn consecutive_counters_are_ok_across_the_wrap() {
    let mut rx = receiver(1);
    let mut t = 0;
    assert_eq!(rx.check(&sample_frame(10), t), E2eStatus::Initial);
    // 11, 12, 13, 14, 0, 1, ... 40 frames: wraps twice.
    let mut c = Counter::new(10).expect("valid");
    for _ in 0..40 {
        c = c.next();
        t += PERIOD_NS;
        assert_eq!(
            rx.check(&sample_frame(c.get()), t),
            E2eStatus::Ok,
            "counter {}",
            c.get()
        );
    }
    let n = rx.counters();
    assert_eq!((n.initial, n.ok, n.errors()), (1, 40, 0));
}

#[test]
fn repeated_counter_is_reported_and_does_not_feed_the_timeout() {
    let mut rx = receiver(1);
    assert_eq!(rx.check(&sample_frame(3), 0), E2eStatus::Initial);
    // A sender stuck on counter 3 keeps sending fresh-looking frames...
    for i in 1..=5 {
        assert_eq!(
            rx.check(&sample_frame(3), i * PERIOD_NS),
            E2eStatus::Repeated
        );
    }
    assert_eq!(rx.counters().repeated, 5);
    // ...but only fresh data restarts the timeout: 4 periods after the last fresh one.
    assert!(rx.check_timeout(4 * PERIOD_NS));
    assert_eq!(
        rx.check(&sample_frame(4), 6 * PERIOD_NS),
        E2eStatus::Initial
    );
}

#[test]
fn jump_beyond_max_delta_is_wrong_sequence_then_resyncs() {
    let mut rx = receiver(1);
    rx.check(&sample_frame(0), 0);
    assert_eq!(rx.check(&sample_frame(1), PERIOD_NS), E2eStatus::Ok);
    // One frame lost (counter 2): with max_delta 1 that is a wrong sequence.
    assert_eq!(
        rx.check(&sample_frame(3), 3 * PERIOD_NS),
        E2eStatus::WrongSequence { delta: 2 }
    );
    // The receiver follows the new counter: the next consecutive one is Ok.
    assert_eq!(rx.check(&sample_frame(4), 4 * PERIOD_NS), E2eStatus::Ok);
    // Wrap-around jump 13 -> 1 is a delta of 3, not -12.
    rx.check(&sample_frame(13), 5 * PERIOD_NS);
    assert_eq!(
        rx.check(&sample_frame(1), 6 * PERIOD_NS),
        E2eStatus::WrongSequence { delta: 3 }
    );
    assert_eq!(rx.counters().wrong_sequence, 3);
}

#[test]
fn jump_within_max_delta_is_ok_with_losses_counted() {
    let mut rx = receiver(3);
    rx.check(&sample_frame(13), 0);
    assert_eq!(
        rx.check(&sample_frame(1), PERIOD_NS),
        E2eStatus::OkSomeLost { lost: 2 }
    );
    assert_eq!(
        rx.check(&sample_frame(5), 2 * PERIOD_NS),
        E2eStatus::WrongSequence { delta: 4 }
    );
    let n = rx.counters();
    assert_eq!((n.ok_some_lost, n.lost, n.wrong_sequence), (1, 2, 1));
}

#[test]
fn corrupted_frame_is_wrong_crc_and_does_not_move_the_sequence() {
    let mut rx = receiver(1);
    rx.check(&sample_frame(5), 0);
    let mut bad = sample_frame(6);
    bad.data[5] ^= 0x40; // one bit of i_s
    assert_eq!(rx.check(&bad, PERIOD_NS), E2eStatus::WrongCrc);
    // The good copy of frame 6 is still the next one in sequence.
    assert_eq!(rx.check(&sample_frame(6), PERIOD_NS + 1000), E2eStatus::Ok);
    // A Duty frame routed to the Samples receiver fails on the data ID.
    let duty = encode(
        &Duty::default(),
        Counter::new(7).expect("valid"),
        CanBase::DEFAULT,
    )
    .frame;
    assert_eq!(rx.check(&duty, 2 * PERIOD_NS), E2eStatus::WrongCrc);
    assert_eq!(rx.counters().wrong_crc, 2);
}

#[test]
fn wrong_length_and_counter_fifteen_are_malformed() {
    let mut rx = receiver(1);
    let mut short = sample_frame(0);
    short.len = 6;
    assert_eq!(rx.check(&short, 0), E2eStatus::Malformed);
    let mut f = sample_frame(0);
    f.data[1] |= 0x0F;
    f.data[0] = vsc_proto::crc::e2e_crc(MsgKind::Samples.def().data_id, &f.data[1..]);
    assert_eq!(rx.check(&f, 0), E2eStatus::Malformed);
    assert_eq!(rx.counters().malformed, 2);
}

#[test]
fn timeout_is_counted_once_per_outage_and_cleared_by_fresh_data() {
    let mut rx = receiver(1);
    // Nothing received yet: the timeout runs from construction (t = 0).
    assert!(!rx.check_timeout(TIMEOUT_NS));
    assert!(rx.check_timeout(TIMEOUT_NS + 1));
    assert!(rx.check_timeout(10 * TIMEOUT_NS));
    assert_eq!(rx.counters().timeouts, 1);

    let t0 = 20 * TIMEOUT_NS;
    assert_eq!(rx.check(&sample_frame(9), t0), E2eStatus::Initial);
    assert!(!rx.is_timed_out());
    for k in 1..=3u64 {
        let c = Counter::new(9).expect("valid");
        let c = (0..k).fold(c, |c, _| c.next());
        assert_eq!(
            rx.check(&sample_frame(c.get()), t0 + k * PERIOD_NS),
            E2eStatus::Ok
        );
        assert!(!rx.check_timeout(t0 + k * PERIOD_NS + PERIOD_NS / 2));
    }
    let last = t0 + 3 * PERIOD_NS;
    assert!(!rx.check_timeout(last + TIMEOUT_NS));
    assert!(rx.check_timeout(last + TIMEOUT_NS + 1));
    // After the outage any valid counter restarts the sequence.
    assert_eq!(
        rx.check(&sample_frame(2), last + 2 * TIMEOUT_NS),
        E2eStatus::Initial
    );
    assert_eq!(rx.counters().timeouts, 2);
    assert_eq!(rx.counters().initial, 2);
}

#[test]
fn config_is_validated() {
    assert_eq!(
        E2eConfig::new(0, 1),
        Err(E2eConfigError::BadMaxDelta { max_delta: 0 })
    );
    assert_eq!(
        E2eConfig::new(15, 1),
        Err(E2eConfigError::BadMaxDelta { max_delta: 15 })
    );
    assert_eq!(E2eConfig::new(1, 0), Err(E2eConfigError::ZeroTimeout));
    assert!(E2eConfig::new(14, 1).is_ok());
}
