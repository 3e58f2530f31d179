//! Bus impairment for fault injection: [`Impaired`] wraps any [`Bus`] and
//! drops, corrupts, delays or withholds the frames it sends (and, if asked,
//! the frames it receives), steered at run time through a shared
//! [`ImpairControl`].
//!
//! Wrap the stage's end of a bus to impair `Samples`, the daemon's end to
//! impair `Duty`. The control is a set of relaxed atomics, so a test or a
//! supervisor thread changes the impairment while the RT loop runs, and
//! reads the counters back from the same `Arc`.
//!
//! Per frame offered to [`Bus::send`], in order:
//! 1. frames already in the delay queue whose time has come are released
//!    (also on every [`Bus::recv_until`] call, which wakes up for them);
//! 2. while `frozen` is set nothing is sent at all: the frame, and every
//!    frame still in the delay queue, is discarded (`dropped_frozen`), as a
//!    controller that went bus-off;
//! 3. frames not matching the id filter ([`ImpairControl::set_id_filter`])
//!    pass untouched (`passed`);
//! 4. with probability `drop_ppm` / 1e6 the frame is dropped (`dropped`);
//! 5. with probability `corrupt_ppm` / 1e6 bit 0 of byte 0 (the E2E CRC) is
//!    flipped (`corrupted`): a one-bit error the CRC-8 always detects, so the
//!    receiver classifies the frame `WrongCrc`;
//! 6. with `delay_ns` > 0 the frame goes into the delay queue and is sent
//!    `delay_ns` after it was offered (`delayed`; counted `passed` when it
//!    leaves); frames leave in the order offered. A full queue drops the
//!    frame (`dropped` and `queue_full`).
//!
//! So at any time `offered = passed + dropped + dropped_frozen + refused +
//! queued`, where `queued` frames are in the delay queue
//! ([`Impaired::queued`]) and `refused` ones were refused by the wrapped bus
//! (its error, e.g. [`BusError::TxFull`], is returned to the caller).
//!
//! With `impair_rx` set, received frames matching the filter are dropped and
//! corrupted with the same probabilities (and discarded while frozen; they
//! are never delayed) and counted in the same counters.
//!
//! Randomness: one xorshift64* generator per [`Impaired`], seeded at
//! construction, drawn once per decision whose probability is neither 0 nor
//! 1e6 ppm: a given seed and sequence of frames gives the same pattern.
//!
//! Nothing allocates after [`Impaired::new`] (the delay queue is allocated
//! there with its capacity); no lock is taken.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering::Relaxed};

use crate::{Bus, BusError, Frame, RxFrame, monotonic_ns};

/// Probabilities are in parts per million.
pub const PPM: u32 = 1_000_000;

/// Run-time settings and counters of an [`Impaired`] bus (relaxed atomics).
#[derive(Debug, Default)]
pub struct ImpairControl {
    drop_ppm: AtomicU32,
    corrupt_ppm: AtomicU32,
    delay_ns: AtomicU64,
    frozen: AtomicBool,
    impair_rx: AtomicBool,
    /// bit 32: filter on; bits 16..27: mask; bits 0..11: id.
    filter: AtomicU64,
    offered: AtomicU64,
    passed: AtomicU64,
    dropped: AtomicU64,
    corrupted: AtomicU64,
    delayed: AtomicU64,
    dropped_frozen: AtomicU64,
    queue_full: AtomicU64,
    refused: AtomicU64,
}

/// A snapshot of the counters of an [`ImpairControl`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ImpairStats {
    /// Frames handed to the wrapper (sent, and received when `impair_rx`).
    pub offered: u64,
    /// Frames passed on (sent, or returned to the caller), delayed ones when released.
    pub passed: u64,
    /// Frames dropped by the drop probability or a full delay queue.
    pub dropped: u64,
    /// Frames passed on with a corrupted CRC (also counted in `passed`).
    pub corrupted: u64,
    /// Frames that entered the delay queue.
    pub delayed: u64,
    /// Frames discarded because the bus was frozen.
    pub dropped_frozen: u64,
    /// Frames dropped because the delay queue was full (also in `dropped`).
    pub queue_full: u64,
    /// Frames the wrapped bus refused when sent straight away (the error
    /// was returned to the caller).
    pub refused: u64,
}

impl ImpairControl {
    /// No impairment: every frame passes.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// Drop probability in ppm (clamped to 1e6).
    pub fn set_drop_ppm(&self, ppm: u32) {
        self.drop_ppm.store(ppm.min(PPM), Relaxed);
    }

    /// CRC-corruption probability in ppm (clamped to 1e6).
    pub fn set_corrupt_ppm(&self, ppm: u32) {
        self.corrupt_ppm.store(ppm.min(PPM), Relaxed);
    }

    /// Fixed delay of every matching sent frame \[ns\] (0 = none).
    pub fn set_delay_ns(&self, ns: u64) {
        self.delay_ns.store(ns, Relaxed);
    }

    /// While set, nothing is sent at all (see the module documentation).
    pub fn set_frozen(&self, frozen: bool) {
        self.frozen.store(frozen, Relaxed);
    }

    /// Also impair received frames (drop, corrupt, discard while frozen).
    pub fn set_impair_rx(&self, on: bool) {
        self.impair_rx.store(on, Relaxed);
    }

    /// Impair only frames with `frame.id & mask == id & mask` (11-bit ids;
    /// `mask` 0x7FF = exactly `id`); `None` = every frame. Freezing is not
    /// filtered.
    pub fn set_id_filter(&self, filter: Option<(u16, u16)>) {
        let v = match filter {
            Some((id, mask)) => {
                (1u64 << 32) | (u64::from(mask & 0x7FF) << 16) | u64::from(id & mask & 0x7FF)
            }
            None => 0,
        };
        self.filter.store(v, Relaxed);
    }

    /// Drop probability \[ppm\].
    pub fn drop_ppm(&self) -> u32 {
        self.drop_ppm.load(Relaxed)
    }

    /// Corruption probability \[ppm\].
    pub fn corrupt_ppm(&self) -> u32 {
        self.corrupt_ppm.load(Relaxed)
    }

    /// Delay \[ns\].
    pub fn delay_ns(&self) -> u64 {
        self.delay_ns.load(Relaxed)
    }

    /// Whether the bus is frozen.
    pub fn frozen(&self) -> bool {
        self.frozen.load(Relaxed)
    }

    /// The counters so far.
    pub fn stats(&self) -> ImpairStats {
        ImpairStats {
            offered: self.offered.load(Relaxed),
            passed: self.passed.load(Relaxed),
            dropped: self.dropped.load(Relaxed),
            corrupted: self.corrupted.load(Relaxed),
            delayed: self.delayed.load(Relaxed),
            dropped_frozen: self.dropped_frozen.load(Relaxed),
            queue_full: self.queue_full.load(Relaxed),
            refused: self.refused.load(Relaxed),
        }
    }

    fn matches(&self, id: u16) -> bool {
        let f = self.filter.load(Relaxed);
        if f >> 32 == 0 {
            return true;
        }
        let mask = ((f >> 16) & 0x7FF) as u16;
        id & mask == (f & 0x7FF) as u16
    }

    fn bump(c: &AtomicU64) {
        c.fetch_add(1, Relaxed);
    }
}

/// The xorshift64* generator (Vigna 2016): 64-bit state, never 0.
#[derive(Clone, Copy, Debug)]
struct XorShift64Star(u64);

impl XorShift64Star {
    fn new(seed: u64) -> Self {
        // Any seed works, including 0 (mapped to a fixed non-zero state).
        Self(if seed == 0 {
            0x9E37_79B9_7F4A_7C15
        } else {
            seed
        })
    }

    fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// True with probability `ppm` / 1e6 (no draw when 0 or 1e6).
    fn hit(&mut self, ppm: u32) -> bool {
        match ppm {
            0 => false,
            p if p >= PPM => true,
            p => ((self.next_u64() >> 32) * u64::from(PPM)) >> 32 < u64::from(p),
        }
    }
}

/// A [`Bus`] whose traffic is impaired as its [`ImpairControl`] says.
#[derive(Debug)]
pub struct Impaired<B: Bus> {
    inner: B,
    ctl: Arc<ImpairControl>,
    rng: XorShift64Star,
    queue: VecDeque<(Frame, u64)>,
    capacity: usize,
}

impl<B: Bus> Impaired<B> {
    /// Wraps `inner`; `queue_capacity` delayed frames can be in flight at
    /// once (allocated here); `seed` seeds the generator.
    pub fn new(inner: B, ctl: Arc<ImpairControl>, seed: u64, queue_capacity: usize) -> Self {
        let capacity = queue_capacity.max(1);
        Self {
            inner,
            ctl,
            rng: XorShift64Star::new(seed),
            queue: VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    /// The shared control.
    pub fn control(&self) -> &Arc<ImpairControl> {
        &self.ctl
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// The wrapped bus, mutably (frames sent through it bypass the impairment).
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }

    /// The wrapped bus, given back (frames still queued are discarded).
    pub fn into_inner(self) -> B {
        self.inner
    }

    /// Frames in the delay queue now.
    pub fn queued(&self) -> usize {
        self.queue.len()
    }

    /// When the head of the delay queue is due \[ns\], if any.
    pub fn next_release_ns(&self) -> Option<u64> {
        self.queue.front().map(|&(_, t)| t)
    }

    /// Sends the queued frames due at `now`; discards them all while frozen.
    /// A full transmit queue keeps the frame for the next call.
    fn release_due(&mut self, now: u64) -> Result<(), BusError> {
        if self.ctl.frozen() {
            let n = self.queue.len() as u64;
            self.queue.clear();
            self.ctl.dropped_frozen.fetch_add(n, Relaxed);
            return Ok(());
        }
        while let Some(&(f, due)) = self.queue.front() {
            if due > now {
                break;
            }
            match self.inner.send(&f) {
                Ok(()) => {}
                Err(BusError::TxFull) => return Ok(()),
                Err(e) => return Err(e),
            }
            self.queue.pop_front();
            ImpairControl::bump(&self.ctl.passed);
        }
        Ok(())
    }

    /// Sends `f` on the wrapped bus now, counting it `passed` or `refused`.
    fn send_now(&mut self, f: &Frame) -> Result<(), BusError> {
        match self.inner.send(f) {
            Ok(()) => {
                ImpairControl::bump(&self.ctl.passed);
                Ok(())
            }
            Err(e) => {
                ImpairControl::bump(&self.ctl.refused);
                Err(e)
            }
        }
    }

    /// Drop and corrupt decisions for one matching frame: `None` = dropped.
    fn drop_or_corrupt(&mut self, f: &Frame) -> Option<Frame> {
        if self.rng.hit(self.ctl.drop_ppm()) {
            ImpairControl::bump(&self.ctl.dropped);
            return None;
        }
        let mut out = *f;
        if self.rng.hit(self.ctl.corrupt_ppm()) {
            out.data[0] ^= 0x01;
            ImpairControl::bump(&self.ctl.corrupted);
        }
        Some(out)
    }
}

impl<B: Bus> Bus for Impaired<B> {
    fn error_frames(&self) -> u64 {
        self.inner.error_frames()
    }

    fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        let now = monotonic_ns();
        self.release_due(now)?;
        let ctl = Arc::clone(&self.ctl);
        ImpairControl::bump(&ctl.offered);
        if ctl.frozen() {
            ImpairControl::bump(&ctl.dropped_frozen);
            return Ok(());
        }
        if !ctl.matches(f.id) {
            return self.send_now(f);
        }
        let Some(out) = self.drop_or_corrupt(f) else {
            return Ok(());
        };
        let delay = ctl.delay_ns();
        if delay > 0 {
            if self.queue.len() >= self.capacity {
                ImpairControl::bump(&ctl.dropped);
                ImpairControl::bump(&ctl.queue_full);
                return Ok(());
            }
            self.queue.push_back((out, now.saturating_add(delay)));
            ImpairControl::bump(&ctl.delayed);
            return Ok(());
        }
        if !self.queue.is_empty() {
            // Keep the order: behind the frames still delayed.
            self.queue.push_back((out, now));
            ImpairControl::bump(&ctl.delayed);
            return self.release_due(now);
        }
        self.send_now(&out)
    }

    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RxFrame>, BusError> {
        loop {
            let now = monotonic_ns();
            self.release_due(now)?;
            // Wake for the next release as well as for the caller's deadline.
            let until = self
                .next_release_ns()
                .map_or(deadline_ns, |t| t.min(deadline_ns));
            let got = self.inner.recv_until(until)?;
            if let Some(mut rx) = got {
                if self.ctl.impair_rx.load(Relaxed) {
                    let ctl = Arc::clone(&self.ctl);
                    ImpairControl::bump(&ctl.offered);
                    if ctl.frozen() {
                        ImpairControl::bump(&ctl.dropped_frozen);
                        continue;
                    }
                    if ctl.matches(rx.frame.id) {
                        match self.drop_or_corrupt(&rx.frame) {
                            Some(f) => rx.frame = f,
                            None => continue,
                        }
                    }
                    ImpairControl::bump(&ctl.passed);
                }
                return Ok(Some(rx));
            }
            if monotonic_ns() >= deadline_ns {
                self.release_due(monotonic_ns())?;
                return Ok(None);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LoopbackBus;
    use vsc_proto::{
        CanBase, Counter, E2eConfig, E2eReceiver, E2eStatus, MsgKind, Samples, encode,
    };

    const MS: u64 = 1_000_000;

    fn samples_frame(k: u64) -> Frame {
        let s = Samples {
            v_s: k as f64 * 0.1,
            i_s: 1.0,
            v_o: 400.0,
            pwm_active: true,
            stage_fault: false,
        };
        let c = Counter::new((k % 15) as u8).unwrap_or(Counter::ZERO);
        encode(&s, c, CanBase::DEFAULT).frame
    }

    fn drain(b: &mut LoopbackBus) -> Vec<RxFrame> {
        let mut v = Vec::new();
        while let Ok(Some(rx)) = b.try_recv() {
            v.push(rx);
        }
        v
    }

    #[test]
    fn one_percent_drop_over_100k_frames_is_within_3_sigma() {
        const N: u64 = 100_000;
        let (a, mut b) = LoopbackBus::pair(1024);
        let ctl = ImpairControl::new();
        ctl.set_drop_ppm(10_000);
        let mut tx = Impaired::new(a, Arc::clone(&ctl), 0x1234_5678, 16);
        let mut received = 0u64;
        for k in 0..N {
            tx.send(&samples_frame(k)).expect("room");
            if k % 512 == 511 {
                received += drain(&mut b).len() as u64;
            }
        }
        received += drain(&mut b).len() as u64;
        let s = ctl.stats();
        // Binomial(1e5, 0.01): mean 1000, sigma = sqrt(1e5 0.01 0.99) = 31.46.
        let sigma = (N as f64 * 0.01 * 0.99).sqrt();
        println!(
            "1 % drop: {} of {N} dropped (3 sigma = {:.0})",
            s.dropped,
            3.0 * sigma
        );
        assert!((s.dropped as f64 - 1000.0).abs() <= 3.0 * sigma, "{s:?}");
        assert_eq!(s.offered, N);
        assert_eq!(s.offered, s.passed + s.dropped);
        assert_eq!(received, s.passed);
        // Same seed, same pattern; another seed, another pattern.
        let pattern = |seed| {
            let mut r = XorShift64Star::new(seed);
            (0..1000).map(|_| r.hit(10_000)).collect::<Vec<_>>()
        };
        assert_eq!(pattern(7), pattern(7));
        assert_ne!(pattern(7), pattern(8));
    }

    #[test]
    fn corrupted_frames_fail_the_e2e_crc_check() {
        const N: u64 = 20_000;
        let (a, mut b) = LoopbackBus::pair(64);
        let ctl = ImpairControl::new();
        ctl.set_corrupt_ppm(50_000); // 5 %
        let mut tx = Impaired::new(a, Arc::clone(&ctl), 42, 16);
        let cfg = E2eConfig::new(14, u64::MAX).expect("valid"); // runs of bad frames are not sequence errors
        let mut rx = E2eReceiver::new(MsgKind::Samples, cfg, 0);
        let (mut crc_fail, mut ok) = (0u64, 0u64);
        for k in 0..N {
            tx.send(&samples_frame(k)).expect("room");
            let got = b.try_recv().expect("open").expect("sent");
            match rx.check(&got.frame, got.t_rx_ns) {
                E2eStatus::WrongCrc => crc_fail += 1,
                s if s.is_usable() => ok += 1,
                s => panic!("frame {k}: {s:?}"),
            }
        }
        let s = ctl.stats();
        let sigma = (N as f64 * 0.05 * 0.95).sqrt();
        assert!((s.corrupted as f64 - 1000.0).abs() <= 3.0 * sigma, "{s:?}");
        assert_eq!(crc_fail, s.corrupted);
        assert_eq!(rx.counters().wrong_crc, s.corrupted);
        assert_eq!(ok + crc_fail, N);
        assert_eq!(s.passed, N);
    }

    #[test]
    fn delay_holds_frames_the_set_time_and_keeps_their_order() {
        let (a, mut b) = LoopbackBus::pair(64);
        let ctl = ImpairControl::new();
        ctl.set_delay_ns(20 * MS);
        let mut tx = Impaired::new(a, Arc::clone(&ctl), 1, 8);
        let t0 = monotonic_ns();
        for k in 0..3 {
            tx.send(&samples_frame(k)).expect("room");
        }
        assert_eq!(tx.queued(), 3);
        assert_eq!(b.try_recv(), Ok(None), "nothing before the delay");
        // The sender's recv call releases them when due (it wakes for it).
        assert_eq!(tx.recv_until(t0 + 200 * MS), Ok(None));
        assert_eq!(tx.queued(), 0);
        let got = drain(&mut b);
        assert_eq!(got.len(), 3);
        for (k, rx) in got.iter().enumerate() {
            assert_eq!(rx.frame, samples_frame(k as u64));
            let held = rx.t_rx_ns - t0;
            assert!(held >= 20 * MS, "frame {k} released after {held} ns");
            assert!(held < 100 * MS, "frame {k} released late: {held} ns");
        }
        // A frame sent undelayed behind delayed ones waits its turn.
        tx.send(&samples_frame(10)).expect("room");
        ctl.set_delay_ns(0);
        tx.send(&samples_frame(11)).expect("room");
        assert_eq!(b.try_recv(), Ok(None), "11 must not overtake 10");
        let _ = tx.recv_until(monotonic_ns() + 60 * MS);
        let ids: Vec<_> = drain(&mut b).iter().map(|r| r.frame).collect();
        assert_eq!(ids, [samples_frame(10), samples_frame(11)]);
        let s = ctl.stats();
        assert_eq!((s.offered, s.passed, s.delayed), (5, 5, 5));
    }

    #[test]
    fn full_delay_queue_drops_and_counts() {
        let (a, _b) = LoopbackBus::pair(64);
        let ctl = ImpairControl::new();
        ctl.set_delay_ns(10_000 * MS);
        let mut tx = Impaired::new(a, Arc::clone(&ctl), 1, 4);
        for k in 0..6 {
            tx.send(&samples_frame(k)).expect("room");
        }
        let s = ctl.stats();
        assert_eq!((s.delayed, s.dropped, s.queue_full), (4, 2, 2));
        assert_eq!(s.offered, s.passed + s.dropped + tx.queued() as u64);
    }

    #[test]
    fn frames_the_wrapped_bus_refuses_are_counted_and_reported() {
        let (a, _b) = LoopbackBus::pair(2);
        let ctl = ImpairControl::new();
        let mut tx = Impaired::new(a, Arc::clone(&ctl), 1, 8);
        for k in 0..3 {
            let r = tx.send(&samples_frame(k));
            assert_eq!(r.is_err(), k == 2, "frame {k}: {r:?}");
        }
        let s = ctl.stats();
        assert_eq!((s.offered, s.passed, s.refused), (3, 2, 1));
    }

    #[test]
    fn frozen_sends_nothing_and_discards_the_queue() {
        let (a, mut b) = LoopbackBus::pair(64);
        let ctl = ImpairControl::new();
        let mut tx = Impaired::new(a, Arc::clone(&ctl), 1, 8);
        ctl.set_delay_ns(50 * MS);
        tx.send(&samples_frame(0)).expect("room");
        ctl.set_frozen(true);
        for k in 1..=10 {
            tx.send(&samples_frame(k)).expect("room");
        }
        let _ = tx.recv_until(monotonic_ns() + 80 * MS);
        assert!(drain(&mut b).is_empty());
        ctl.set_frozen(false);
        ctl.set_delay_ns(0);
        tx.send(&samples_frame(11)).expect("room");
        let got = drain(&mut b);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].frame, samples_frame(11));
        let s = ctl.stats();
        assert_eq!((s.offered, s.dropped_frozen, s.passed), (12, 11, 1));
    }

    #[test]
    fn id_filter_limits_drop_and_corruption_to_matching_ids() {
        let (a, mut b) = LoopbackBus::pair(256);
        let ctl = ImpairControl::new();
        ctl.set_drop_ppm(PPM);
        let duty = CanBase::DEFAULT.id(MsgKind::Duty);
        ctl.set_id_filter(Some((duty, 0x7FF)));
        let mut tx = Impaired::new(a, Arc::clone(&ctl), 1, 8);
        let mut other = samples_frame(0);
        for k in 0..100u16 {
            other.id = if k % 2 == 0 { duty } else { duty + 1 };
            tx.send(&other).expect("room");
        }
        let got = drain(&mut b);
        assert_eq!(got.len(), 50);
        assert!(got.iter().all(|r| r.frame.id == duty + 1));
        let s = ctl.stats();
        assert_eq!((s.offered, s.passed, s.dropped), (100, 50, 50));
    }

    #[test]
    fn received_frames_are_impaired_when_asked() {
        let (mut a, b) = LoopbackBus::pair(256);
        let ctl = ImpairControl::new();
        ctl.set_impair_rx(true);
        ctl.set_corrupt_ppm(PPM);
        let mut rx_end = Impaired::new(b, Arc::clone(&ctl), 1, 8);
        for k in 0..10 {
            a.send(&samples_frame(k)).expect("room");
        }
        let mut n = 0;
        while let Ok(Some(rx)) = rx_end.try_recv() {
            assert_eq!(rx.frame.data[0], samples_frame(n).data[0] ^ 1);
            n += 1;
        }
        assert_eq!(n, 10);
        assert_eq!(ctl.stats().corrupted, 10);
    }
}
