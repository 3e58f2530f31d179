//! A load sequence played by the stage itself: timed `EmuCommand`s slipped
//! into the emulator's receive stream by a [`StageSide`] wrapped around its
//! bus end, when the stage's own sample count reaches each event.
//!
//! Timing the events by the samples the stage has sent, rather than by wall
//! time, makes a lockstep run deterministic (over an in-process bus or a real
//! CAN interface alike) and keeps a realtime run's events on the plant's time
//! axis. Used by `vscd --emulate` and by `vsc-emu --sequence`.
//!
//! Invariant: event `i` acts from sample [`acting_sample`]`(t_s, dt)` on (the
//! first `Samples` taken after the command), and [`Sequencer::applied`]
//! reports exactly that number once it has been injected; a controller that
//! knows the schedule can therefore place the steps on its own sample axis
//! without seeing the commands.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};

use vsc_bus::{Bus, BusError, RxFrame, monotonic_ns};
use vsc_proto::{CanBase, Counter, EmuCommand, MsgKind, encode};

/// One timed command of the sequence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeqEvent {
    /// Plant time \[s\].
    pub t_s: f64,
    /// The whole desired emulator state from then on.
    pub command: EmuCommand,
}

/// The paper's sequence (section 6): connect `load_ohm` at `connect_s`,
/// disconnect at `disconnect_s`.
pub fn paper_sequence(load_ohm: f64, connect_s: f64, disconnect_s: f64) -> Vec<SeqEvent> {
    let on = EmuCommand {
        load_connect: true,
        load_resistance: load_ohm,
        ..EmuCommand::default()
    };
    let off = EmuCommand {
        load_connect: false,
        ..on
    };
    vec![
        SeqEvent {
            t_s: connect_s,
            command: on,
        },
        SeqEvent {
            t_s: disconnect_s,
            command: off,
        },
    ]
}

/// Index of the first sample an event at `t_s` acts on, with sampling period
/// `dt_s`: the first sample `n >= 1` whose time `(n + 0.5) dt` (rounded to
/// the nearest sample) reaches `t_s`.
pub fn acting_sample(t_s: f64, dt_s: f64) -> u64 {
    let mut n = 1u64;
    // A closed form would be ceil(t/dt - 0.5); the loop-free version below
    // applies exactly the comparison `StageSide` makes, so the two agree bit
    // for bit.
    let guess = (t_s / dt_s - 0.5).ceil();
    if guess.is_finite() && guess > 1.0 {
        n = guess as u64;
        while n > 1 && ((n - 1) as f64 + 0.5) * dt_s >= t_s {
            n -= 1;
        }
    }
    while (n as f64 + 0.5) * dt_s < t_s {
        n += 1;
    }
    n
}

/// The tick from which an event at `t_s` acts when the stage applies it at
/// its [`acting_sample`] (sampling period `dt_s`) and the daemon ticks on
/// every `divider`-th sample (the split topology's StageReports, sent on
/// samples 0, divider, 2 divider, ...): the first report at or after that
/// sample. `divider` 1 is the full topology (a tick per sample).
pub fn acting_tick(t_s: f64, dt_s: f64, divider: u32) -> u64 {
    acting_sample(t_s, dt_s).div_ceil(u64::from(divider.max(1)))
}

/// `events` as (acting sample, command) at sampling period `dt_s`: what a
/// stage that counts its own periods applies (`inject::run_with_injections`'s
/// commands), used in split, where no Samples frame gives a [`StageSide`]
/// its time axis.
pub fn by_period(events: &[SeqEvent], dt_s: f64) -> Vec<(u64, EmuCommand)> {
    events
        .iter()
        .map(|e| (acting_sample(e.t_s, dt_s), e.command))
        .collect()
}

/// Plays timed `EmuCommand`s into the stage's receive stream.
#[derive(Debug)]
pub struct Sequencer {
    events: Vec<SeqEvent>,
    next: usize,
    /// Sample sequence number from which event i acts (u64::MAX = not yet).
    applied: Arc<Vec<AtomicU64>>,
    counter: Counter,
    dt_s: f64,
    end_samples: u64,
    stop: Arc<AtomicBool>,
}

impl Sequencer {
    /// `events` in time order; `stop` is raised once `duration_s` of samples
    /// has been sent (the next `Samples` after that is the last).
    pub fn new(events: Vec<SeqEvent>, dt_s: f64, duration_s: f64, stop: Arc<AtomicBool>) -> Self {
        let applied = Arc::new(events.iter().map(|_| AtomicU64::new(u64::MAX)).collect());
        Self {
            events,
            next: 0,
            applied,
            counter: Counter::ZERO,
            dt_s,
            end_samples: (duration_s / dt_s).round() as u64,
            stop,
        }
    }

    /// Where each event took effect (sample sequence numbers).
    pub fn applied(&self) -> Arc<Vec<AtomicU64>> {
        Arc::clone(&self.applied)
    }
}

/// The emulator's end of the bus with the sequencer in front of it.
pub struct StageSide<B: Bus> {
    inner: B,
    base: CanBase,
    seq: Sequencer,
    samples_sent: u64,
    /// The frame whose count is the sequencer's time axis: Samples (full
    /// topology) or StageReport (split: one per outer period).
    counted: MsgKind,
}

impl<B: Bus> StageSide<B> {
    /// Wraps `inner`.
    pub fn new(inner: B, base: CanBase, seq: Sequencer) -> Self {
        Self {
            inner,
            base,
            seq,
            samples_sent: 0,
            counted: MsgKind::Samples,
        }
    }

    /// Counts `kind` frames instead of Samples as the time axis (the split
    /// topology's StageReport; the sequencer's `dt_s` is then the report
    /// period and [`Sequencer::applied`] counts reports).
    pub fn counting(mut self, kind: MsgKind) -> Self {
        self.counted = kind;
        self
    }

    /// The wrapped bus, given back.
    pub fn into_inner(self) -> B {
        self.inner
    }

    /// The next due command as a frame: a command acts from the next sample
    /// on, so it is due once that sample's time reaches the event's.
    fn due(&mut self) -> Option<RxFrame> {
        let ev = self.seq.events.get(self.seq.next)?;
        let next_sample = self.samples_sent;
        if self.samples_sent == 0 || (next_sample as f64 + 0.5) * self.seq.dt_s < ev.t_s {
            return None;
        }
        let f = encode(&ev.command, self.seq.counter, self.base).frame;
        self.seq.counter = self.seq.counter.next();
        self.seq.applied[self.seq.next].store(next_sample, Relaxed);
        self.seq.next += 1;
        Some(RxFrame {
            frame: f,
            t_rx_ns: monotonic_ns(),
        })
    }
}

impl<B: Bus> Bus for StageSide<B> {
    fn send(&mut self, f: &vsc_proto::Frame) -> Result<(), BusError> {
        if f.id == self.base.id(self.counted) {
            self.samples_sent += 1;
            if self.samples_sent > self.seq.end_samples {
                self.seq.stop.store(true, Relaxed);
            }
        }
        self.inner.send(f)
    }

    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RxFrame>, BusError> {
        if let Some(rx) = self.due() {
            return Ok(Some(rx));
        }
        self.inner.recv_until(deadline_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn acting_tick_is_the_first_report_at_or_after_the_acting_sample() {
        // 0.3 s at 20 kHz: sample 6000, report 1200 of a divider of 5; a
        // sample between two reports goes to the next one.
        assert_eq!(acting_tick(0.3, 50e-6, 5), 1200);
        assert_eq!(acting_tick(0.3, 50e-6, 1), 6000);
        assert_eq!(acting_sample(0.30005, 50e-6), 6001);
        assert_eq!(acting_tick(0.30005, 50e-6, 5), 1201);
    }

    #[test]
    fn acting_sample_is_the_first_sample_at_or_after_the_event() {
        let dt = 5e-5;
        // 0.8 s at 20 kHz: (n + 0.5) dt >= 0.8 first at n = 16000 (the
        // comparison is on floats, so check it rather than assume).
        let n = acting_sample(0.8, dt);
        assert!((n as f64 + 0.5) * dt >= 0.8);
        assert!(((n - 1) as f64 + 0.5) * dt < 0.8);
        assert!((15_999..=16_000).contains(&n), "{n}");
        assert_eq!(acting_sample(0.0, dt), 1);
        assert_eq!(acting_sample(1e-6, dt), 1);
        let n = acting_sample(0.6, 1.0 / 2000.0);
        assert!((1199..=1200).contains(&n), "{n}");
    }

    #[test]
    fn stage_side_injects_each_command_at_its_acting_sample() {
        use vsc_bus::LoopbackBus;
        let dt = 5e-5;
        let base = CanBase::DEFAULT;
        let (mut peer, stage) = LoopbackBus::pair(64);
        let stop = Arc::new(AtomicBool::new(false));
        let seq = Sequencer::new(
            paper_sequence(166.67, 0.01, 0.02),
            dt,
            0.03,
            Arc::clone(&stop),
        );
        let applied = seq.applied();
        let mut side = StageSide::new(stage, base, seq);
        let samples = encode(&vsc_proto::Samples::default(), Counter::ZERO, base).frame;
        let mut injected = Vec::new();
        for k in 0..700u64 {
            side.send(&samples).expect("loopback send");
            // The controller's end takes the sample (the queue stays short).
            assert!(matches!(peer.try_recv(), Ok(Some(_))));
            if let Ok(Some(rx)) = side.recv_until(0)
                && rx.frame.id == base.id(MsgKind::EmuCommand)
            {
                // Sent after Samples k: acts from Samples k + 1.
                injected.push(k + 1);
            }
        }
        let want = [acting_sample(0.01, dt), acting_sample(0.02, dt)];
        assert_eq!(injected, want);
        let got: Vec<u64> = applied.iter().map(|a| a.load(Relaxed)).collect();
        assert_eq!(got, want);
        assert!(stop.load(Relaxed), "600 samples = 0.03 s were sent");
    }
}
