//! In-process bus: two connected endpoints carrying the same encoded
//! [`Frame`]s a CAN socket would, for `vscd --emulate` and lockstep tests.
//!
//! Each direction is a `ringbuf` SPSC queue of fixed capacity, allocated in
//! [`LoopbackBus::pair`]; nothing allocates afterwards. A receiver with an
//! empty queue announces itself in a `waiting` flag and parks with a timeout;
//! the sender pushes, then unparks it if the flag was set (a SeqCst fence on
//! both sides, so either the receiver's re-check sees the frame or the sender
//! sees the flag). The receiver's `Thread` handle is published under a mutex
//! only when the receiving thread changes (normally once); the sender keeps
//! its own clone, refreshed when a generation counter moves. So the hot path
//! takes no lock: a push/pop, two atomics and, when the peer sleeps, one
//! futex wake.
//!
//! Invariants: frames arrive in the order sent (FIFO, also under a delay);
//! a full queue makes [`Bus::send`] return [`BusError::TxFull`] without
//! blocking; once the peer is dropped, sends fail with [`BusError::Closed`]
//! and receives return what is queued, then [`BusError::Closed`].
//!
//! Fault injection ([`FaultFilter`]) acts on the frames an endpoint sends and
//! is deterministic: a fraction `p` drops (or corrupts) exactly the frames at
//! which an accumulator of `p` per frame crosses an integer, so 0.25 hits
//! the 4th, 8th, 12th, ... matching frame; a delay holds every frame back
//! until `send time + delay_ns`.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering, fence};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::{self, Thread, ThreadId};
use std::time::Duration;

use ringbuf::traits::{Consumer, Producer, Split};
use ringbuf::{HeapCons, HeapProd, HeapRb};

use crate::{Bus, BusError, Frame, RxFrame, monotonic_ns};

/// Deterministic faults applied to the frames an endpoint sends.
///
/// `Default` is no fault. Fractions outside [0, 1] are clamped (NaN = 0).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FaultFilter {
    /// Only frames with this id are affected (`None`: every frame).
    pub only_id: Option<u16>,
    /// Fraction of the affected frames silently dropped.
    pub drop_fraction: f64,
    /// Fraction of the (not dropped) affected frames sent with a wrong E2E
    /// CRC (byte 0 inverted), so the receiver's E2E check rejects them.
    pub corrupt_crc_fraction: f64,
    /// Every affected frame becomes receivable this long after it was sent \[ns\].
    pub delay_ns: u64,
}

impl FaultFilter {
    fn clamp(f: f64) -> f64 {
        if f.is_nan() { 0.0 } else { f.clamp(0.0, 1.0) }
    }
}

/// Counters of one endpoint (frames it sent, and what its fault filter did).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopbackStats {
    /// Frames queued to the peer.
    pub sent: u64,
    /// Frames received from the peer.
    pub received: u64,
    /// Frames dropped by the fault filter.
    pub dropped: u64,
    /// Frames whose CRC the fault filter corrupted.
    pub corrupted: u64,
    /// Sends refused because the queue was full.
    pub tx_full: u64,
}

/// Wake-up state of one direction's receiver.
#[derive(Debug, Default)]
struct Chan {
    /// The receiver is about to park or parked (cleared by the waker).
    waiting: AtomicBool,
    /// Bumped whenever `thread` changes.
    generation: AtomicU64,
    /// The receiving thread; locked only when it changes, or on close.
    thread: Mutex<Option<Thread>>,
    /// The sending endpoint was dropped.
    sender_closed: AtomicBool,
    /// The receiving endpoint was dropped.
    receiver_closed: AtomicBool,
}

impl Chan {
    fn wake_now(&self) {
        let t = self
            .thread
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        if let Some(t) = t {
            t.unpark();
        }
    }
}

/// A frame in flight and when it may be received.
#[derive(Clone, Copy, Debug)]
struct Slot {
    frame: Frame,
    ready_ns: u64,
}

/// One endpoint of an in-process bus (see the module documentation).
pub struct LoopbackBus {
    tx: HeapProd<Slot>,
    rx: HeapCons<Slot>,
    /// Direction this endpoint sends on (the peer receives).
    tx_chan: Arc<Chan>,
    /// Direction this endpoint receives on.
    rx_chan: Arc<Chan>,
    /// The peer's receiving thread as of `peer_generation`.
    peer_thread: Option<Thread>,
    peer_generation: u64,
    /// The thread registered in `rx_chan`.
    registered: Option<ThreadId>,
    faults: FaultFilter,
    drop_acc: f64,
    corrupt_acc: f64,
    stats: LoopbackStats,
}

impl core::fmt::Debug for LoopbackBus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LoopbackBus")
            .field("faults", &self.faults)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl LoopbackBus {
    /// Two connected endpoints, each direction queueing up to `capacity`
    /// frames (at least 1). All memory is allocated here.
    pub fn pair(capacity: usize) -> (LoopbackBus, LoopbackBus) {
        let cap = capacity.max(1);
        let (ab_tx, ab_rx) = HeapRb::<Slot>::new(cap).split();
        let (ba_tx, ba_rx) = HeapRb::<Slot>::new(cap).split();
        let ab = Arc::new(Chan::default());
        let ba = Arc::new(Chan::default());
        let end = |tx, rx, tx_chan: &Arc<Chan>, rx_chan: &Arc<Chan>| LoopbackBus {
            tx,
            rx,
            tx_chan: Arc::clone(tx_chan),
            rx_chan: Arc::clone(rx_chan),
            peer_thread: None,
            peer_generation: 0,
            registered: None,
            faults: FaultFilter::default(),
            drop_acc: 0.0,
            corrupt_acc: 0.0,
            stats: LoopbackStats::default(),
        };
        let a = end(ab_tx, ba_rx, &ab, &ba);
        let b = end(ba_tx, ab_rx, &ba, &ab);
        (a, b)
    }

    /// Sets the faults applied to frames this endpoint sends from now on
    /// (the accumulators restart, so the pattern is reproducible).
    pub fn set_tx_faults(&mut self, f: FaultFilter) {
        self.faults = FaultFilter {
            drop_fraction: FaultFilter::clamp(f.drop_fraction),
            corrupt_crc_fraction: FaultFilter::clamp(f.corrupt_crc_fraction),
            ..f
        };
        self.drop_acc = 0.0;
        self.corrupt_acc = 0.0;
    }

    /// The faults applied to sent frames.
    pub fn tx_faults(&self) -> FaultFilter {
        self.faults
    }

    /// This endpoint's counters.
    pub fn stats(&self) -> LoopbackStats {
        self.stats
    }

    /// Makes the calling thread the one the peer wakes (cheap when unchanged).
    fn register_current_thread(&mut self) {
        let me = thread::current();
        if self.registered != Some(me.id()) {
            self.registered = Some(me.id());
            *self
                .rx_chan
                .thread
                .lock()
                .unwrap_or_else(PoisonError::into_inner) = Some(me);
            self.rx_chan.generation.fetch_add(1, Ordering::Release);
        }
    }

    fn wake_peer(&mut self) {
        fence(Ordering::SeqCst);
        if !self.tx_chan.waiting.swap(false, Ordering::SeqCst) {
            return;
        }
        let g = self.tx_chan.generation.load(Ordering::Acquire);
        if g != self.peer_generation || self.peer_thread.is_none() {
            self.peer_thread = self
                .tx_chan
                .thread
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .clone();
            self.peer_generation = g;
        }
        if let Some(t) = &self.peer_thread {
            t.unpark();
        }
    }

    /// Pops the head frame if it is ready at `now`; else its ready time.
    fn pop_ready(&mut self, now: u64) -> Result<RxFrame, Option<u64>> {
        match self.rx.try_peek() {
            Some(s) if s.ready_ns <= now => {}
            Some(s) => return Err(Some(s.ready_ns)),
            None => return Err(None),
        }
        match self.rx.try_pop() {
            Some(s) => {
                self.stats.received += 1;
                Ok(RxFrame {
                    frame: s.frame,
                    t_rx_ns: s.ready_ns,
                })
            }
            None => Err(None),
        }
    }
}

impl Bus for LoopbackBus {
    fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        if self.tx_chan.receiver_closed.load(Ordering::Acquire) {
            return Err(BusError::Closed);
        }
        let mut frame = *f;
        let affected = self.faults.only_id.is_none_or(|id| id == f.id);
        let mut ready_ns = monotonic_ns();
        if affected {
            self.drop_acc += self.faults.drop_fraction;
            if self.drop_acc >= 1.0 {
                self.drop_acc -= 1.0;
                self.stats.dropped += 1;
                return Ok(());
            }
            self.corrupt_acc += self.faults.corrupt_crc_fraction;
            if self.corrupt_acc >= 1.0 {
                self.corrupt_acc -= 1.0;
                frame.data[0] = !frame.data[0];
                self.stats.corrupted += 1;
            }
            ready_ns = ready_ns.saturating_add(self.faults.delay_ns);
        }
        if self.tx.try_push(Slot { frame, ready_ns }).is_err() {
            self.stats.tx_full += 1;
            return Err(BusError::TxFull);
        }
        self.stats.sent += 1;
        self.wake_peer();
        Ok(())
    }

    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RxFrame>, BusError> {
        loop {
            let now = monotonic_ns();
            let head_ready = match self.pop_ready(now) {
                Ok(rx) => return Ok(Some(rx)),
                Err(head) => head,
            };
            if head_ready.is_none() && self.rx_chan.sender_closed.load(Ordering::Acquire) {
                // Closed after the last push: a final re-check drains it.
                return match self.pop_ready(u64::MAX) {
                    Ok(rx) => Ok(Some(rx)),
                    Err(_) => Err(BusError::Closed),
                };
            }
            if now >= deadline_ns {
                return Ok(None);
            }
            self.register_current_thread();
            self.rx_chan.waiting.store(true, Ordering::SeqCst);
            fence(Ordering::SeqCst);
            // Re-read the clock: a frame pushed since `now` was read carries a
            // later ready time and must not look delayed (its sender may have
            // seen `waiting` still false and not woken us).
            let (must_wait, wake_at) = match self.rx.try_peek() {
                None => (
                    !self.rx_chan.sender_closed.load(Ordering::Acquire),
                    deadline_ns,
                ),
                Some(s) => (s.ready_ns > monotonic_ns(), s.ready_ns.min(deadline_ns)),
            };
            if must_wait {
                let left = wake_at.saturating_sub(monotonic_ns());
                thread::park_timeout(Duration::from_nanos(left));
            }
            self.rx_chan.waiting.store(false, Ordering::Relaxed);
        }
    }
}

impl Drop for LoopbackBus {
    fn drop(&mut self) {
        self.tx_chan.sender_closed.store(true, Ordering::Release);
        self.rx_chan.receiver_closed.store(true, Ordering::Release);
        self.tx_chan.wake_now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn frame(id: u16, b: u8) -> Frame {
        Frame {
            id,
            len: 8,
            data: [b; 8],
        }
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn frames_cross_in_order_both_ways() {
        let (mut a, mut b) = LoopbackBus::pair(16);
        for i in 0..10 {
            a.send(&frame(0x100, i)).expect("queue has room");
        }
        b.send(&frame(0x101, 99)).expect("queue has room");
        for i in 0..10 {
            let rx = b.try_recv().expect("open").expect("queued");
            assert_eq!(rx.frame, frame(0x100, i));
        }
        assert_eq!(b.try_recv(), Ok(None));
        assert_eq!(
            a.try_recv().expect("open").map(|r| r.frame),
            Some(frame(0x101, 99))
        );
        assert_eq!((a.stats().sent, b.stats().received), (10, 10));
    }

    #[test]
    fn full_queue_refuses_without_blocking() {
        let (mut a, mut b) = LoopbackBus::pair(4);
        for i in 0..4 {
            a.send(&frame(1, i)).expect("room for 4");
        }
        assert_eq!(a.send(&frame(1, 4)), Err(BusError::TxFull));
        assert_eq!(a.stats().tx_full, 1);
        assert!(b.try_recv().expect("open").is_some());
        a.send(&frame(1, 5)).expect("room again");
    }

    #[test]
    fn recv_times_out_at_the_deadline() {
        let (_a, mut b) = LoopbackBus::pair(4);
        let t0 = monotonic_ns();
        assert_eq!(b.recv_until(t0 + 20 * MS), Ok(None));
        let waited = monotonic_ns() - t0;
        assert!(
            waited >= 20 * MS,
            "returned after {waited} ns, before the deadline"
        );
        assert!(waited < 200 * MS, "overslept: {waited} ns");
        // A deadline in the past polls once.
        assert_eq!(b.recv_until(0), Ok(None));
    }

    #[test]
    fn blocked_receiver_is_woken_by_a_send() {
        let (mut a, mut b) = LoopbackBus::pair(4);
        let rx = thread::spawn(move || {
            let got = b.recv_until(monotonic_ns() + 5_000 * MS);
            (got, monotonic_ns())
        });
        thread::sleep(Duration::from_millis(50));
        let t_send = monotonic_ns();
        a.send(&frame(7, 7)).expect("room");
        let (got, t_back) = rx.join().expect("receiver thread");
        let got = got.expect("open").expect("a frame, not a timeout");
        assert_eq!(got.frame, frame(7, 7));
        // Woken by the send, not by the 5 s timeout.
        assert!(t_back >= t_send && got.t_rx_ns >= t_send);
        let waited = t_back - t_send;
        assert!(waited < 2_000 * MS, "woke {waited} ns after the send");
    }

    #[test]
    fn ping_pong_between_threads_loses_nothing() {
        const N: u32 = 20_000;
        let (mut a, mut b) = LoopbackBus::pair(8);
        let echo = thread::spawn(move || {
            for _ in 0..N {
                let rx = b
                    .recv_until(monotonic_ns() + 2_000 * MS)
                    .expect("open")
                    .expect("ping in time");
                b.send(&rx.frame).expect("room");
            }
        });
        let t0 = Instant::now();
        for i in 0..N {
            let f = Frame {
                id: 0x100,
                len: 8,
                data: i.to_le_bytes().repeat(2).try_into().expect("8 bytes"),
            };
            a.send(&f).expect("room");
            let back = a
                .recv_until(monotonic_ns() + 2_000 * MS)
                .expect("open")
                .expect("pong in time");
            assert_eq!(back.frame, f, "round trip {i}");
        }
        let dt = t0.elapsed();
        echo.join().expect("echo thread");
        println!(
            "loopback ping-pong: {N} round trips in {dt:?} ({:.1} us each)",
            dt.as_secs_f64() * 1e6 / f64::from(N)
        );
    }

    #[test]
    fn dropping_one_end_closes_the_other_after_draining() {
        let (mut a, mut b) = LoopbackBus::pair(4);
        a.send(&frame(1, 1)).expect("room");
        drop(a);
        assert_eq!(b.send(&frame(2, 2)), Err(BusError::Closed));
        assert!(b.try_recv().expect("queued frame first").is_some());
        assert_eq!(b.try_recv(), Err(BusError::Closed));
    }

    #[test]
    fn drop_wakes_a_blocked_receiver() {
        let (a, mut b) = LoopbackBus::pair(4);
        let rx = thread::spawn(move || {
            let t0 = Instant::now();
            (b.recv_until(monotonic_ns() + 5_000 * MS), t0.elapsed())
        });
        thread::sleep(Duration::from_millis(50));
        drop(a);
        let (got, waited) = rx.join().expect("receiver thread");
        assert_eq!(got, Err(BusError::Closed));
        assert!(waited < Duration::from_millis(2_000), "waited {waited:?}");
    }

    #[test]
    fn drop_fraction_hits_exactly_the_accumulator_crossings() {
        let (mut a, mut b) = LoopbackBus::pair(64);
        a.set_tx_faults(FaultFilter {
            drop_fraction: 0.25,
            ..FaultFilter::default()
        });
        for i in 0..40 {
            a.send(&frame(0x100, i)).expect("room");
        }
        let mut got = Vec::new();
        while let Some(rx) = b.try_recv().expect("open") {
            got.push(rx.frame.data[1]);
        }
        let want: Vec<u8> = (0..40).filter(|i| i % 4 != 3).collect();
        assert_eq!(got, want);
        assert_eq!(a.stats().dropped, 10);
    }

    #[test]
    fn corrupt_crc_only_touches_the_selected_id() {
        let (mut a, mut b) = LoopbackBus::pair(64);
        a.set_tx_faults(FaultFilter {
            only_id: Some(0x101),
            corrupt_crc_fraction: 0.5,
            ..FaultFilter::default()
        });
        for i in 0..8u8 {
            a.send(&frame(0x100 + u16::from(i % 2), i)).expect("room");
        }
        let mut corrupted = Vec::new();
        while let Some(rx) = b.try_recv().expect("open") {
            if rx.frame.data[0] != rx.frame.data[1] {
                corrupted.push((rx.frame.id, rx.frame.data[1]));
                assert_eq!(rx.frame.data[0], !rx.frame.data[1]);
            }
        }
        // 0x101 frames are i = 1, 3, 5, 7; every second one is corrupted.
        assert_eq!(corrupted, [(0x101, 3), (0x101, 7)]);
    }

    #[test]
    fn delay_holds_frames_back_in_order() {
        let (mut a, mut b) = LoopbackBus::pair(8);
        a.set_tx_faults(FaultFilter {
            delay_ns: 30 * MS,
            ..FaultFilter::default()
        });
        let t0 = monotonic_ns();
        a.send(&frame(1, 1)).expect("room");
        a.send(&frame(1, 2)).expect("room");
        assert_eq!(b.try_recv(), Ok(None), "visible before its delay");
        let r1 = b
            .recv_until(t0 + 1_000 * MS)
            .expect("open")
            .expect("after delay");
        let r2 = b
            .recv_until(t0 + 1_000 * MS)
            .expect("open")
            .expect("after delay");
        let now = monotonic_ns();
        assert_eq!((r1.frame.data[0], r2.frame.data[0]), (1, 2));
        assert!(r1.t_rx_ns >= t0 + 30 * MS && now >= t0 + 30 * MS);
        assert!(now - t0 < 500 * MS, "woke late: {} ns", now - t0);
    }
}
