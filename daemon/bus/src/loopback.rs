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
//!
//! # Timed pairs
//!
//! [`LoopbackBus::pair_timed`] puts a CAN [`Wire`] model between the two
//! endpoints: a frame becomes receivable at the end of its modelled
//! transmission (its `t_rx_ns` is that instant), frames cross one at a
//! time at the bus's bit rate, the lowest id wins when several are pending
//! as the wire goes idle, and each endpoint's transmit queue holds
//! `capacity` frames not yet through an arbitration ([`BusError::TxFull`]
//! beyond). A receiver whose ring is full loses the frame
//! ([`LoopbackStats::rx_overflow`]), as a controller's receive FIFO.
//! Sends take no lock and never wait for the other thread: see the
//! `timed` module for who advances the shared model and why that is
//! safe on two real-time threads. The fault filter acts before the wire
//! (a delay submits the frame to the wire `delay_ns` late). With
//! [`LoopbackBus::pair`] none of this exists: the untimed path only tests
//! that the endpoint has no wire.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering, fence};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::{self, Thread, ThreadId};
use std::time::Duration;

use ringbuf::traits::{Consumer, Producer, Split};
use ringbuf::{HeapCons, HeapProd, HeapRb};

use vsc_proto::busload::{Bitrate, Stuffing};

use crate::timed::{Kick, REPOLL_NS, SharedWire};
use crate::wire::Wire;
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
    /// Timed pairs: frames of this endpoint that won an arbitration (their
    /// delivery time is fixed; they are in the peer's receive ring).
    pub delivered: u64,
    /// Timed pairs: longest wait of one of this endpoint's frames for the
    /// wire, from send to the start of its transmission \[ns\].
    pub max_queue_delay_ns: u64,
    /// Timed pairs: frames to this endpoint lost because its receive ring
    /// was full.
    pub rx_overflow: u64,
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

/// A frame in flight and when it may be received (in a timed pair's
/// staging queue: when it was submitted).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Slot {
    pub(crate) frame: Frame,
    pub(crate) ready_ns: u64,
}

/// The wire of a timed pair and this endpoint's node on it.
struct TimedEnd {
    shared: Arc<SharedWire>,
    node: usize,
}

/// One endpoint of an in-process bus (see the module documentation).
pub struct LoopbackBus {
    /// To the peer's receive ring; in a timed pair to the staging queue.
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
    /// `Some` in a timed pair.
    timed: Option<TimedEnd>,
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
            timed: None,
        };
        let a = end(ab_tx, ba_rx, &ab, &ba);
        let b = end(ba_tx, ab_rx, &ba, &ab);
        (a, b)
    }

    /// Two endpoints joined by a modelled CAN wire of `bitrate` (frame
    /// times with `stuffing`, see [`crate::wire`]): each has `capacity`
    /// (at least 1) transmit buffers and a receive ring of `capacity`
    /// frames. The first endpoint is node 0, the second node 1. All memory
    /// is allocated here. A [`Bitrate::Virtual`] wire takes no time but
    /// still serialises and arbitrates.
    pub fn pair_timed(
        capacity: usize,
        bitrate: Bitrate,
        stuffing: Stuffing,
    ) -> (LoopbackBus, LoopbackBus) {
        let cap = capacity.max(1);
        let (a_stage, a_stage_rx) = HeapRb::<Slot>::new(cap).split();
        let (b_stage, b_stage_rx) = HeapRb::<Slot>::new(cap).split();
        let (a_out, a_rx) = HeapRb::<Slot>::new(cap).split();
        let (b_out, b_rx) = HeapRb::<Slot>::new(cap).split();
        let shared = Arc::new(SharedWire::new(
            Wire::with_nodes(bitrate, stuffing, 2, cap),
            [a_stage_rx, b_stage_rx],
            [a_out, b_out],
        ));
        // The untimed pair's wake-up machinery, over the new rings.
        let (mut a, mut b) = Self::pair(1);
        a.tx = a_stage;
        a.rx = a_rx;
        b.tx = b_stage;
        b.rx = b_rx;
        a.timed = Some(TimedEnd {
            shared: Arc::clone(&shared),
            node: 0,
        });
        b.timed = Some(TimedEnd { shared, node: 1 });
        (a, b)
    }

    /// Whether this endpoint is on a modelled wire
    /// ([`LoopbackBus::pair_timed`]), not a plain [`LoopbackBus::pair`].
    pub fn is_timed(&self) -> bool {
        self.timed.is_some()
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
        let mut s = self.stats;
        if let Some(t) = &self.timed {
            let sh = &t.shared;
            s.delivered = sh.delivered[t.node].load(Ordering::Relaxed);
            s.max_queue_delay_ns = sh.max_queue_delay_ns[t.node].load(Ordering::Relaxed);
            s.rx_overflow = sh.rx_overflow[t.node].load(Ordering::Relaxed);
        }
        s
    }

    /// Timed pair: advances the shared wire (never waits) and wakes the
    /// peer if it got a frame or the next arbitration moved earlier.
    fn kick_wire(&mut self) {
        let Some(t) = &self.timed else { return };
        let k: Kick = t.shared.kick();
        let peer = 1 - t.node;
        if k.to_node[peer] || k.next_earlier {
            self.wake_peer();
        }
    }

    /// Timed pair: queues `frame` for the wire, submitted at `submit_ns`.
    fn send_timed(&mut self, frame: Frame, submit_ns: u64) -> Result<(), BusError> {
        let Some(t) = &self.timed else {
            return Err(BusError::Closed);
        };
        let (sh, node) = (Arc::clone(&t.shared), t.node);
        if sh.in_flight[node].load(Ordering::Acquire) >= sh.capacity {
            // Frames whose arbitration has come free their buffers.
            self.kick_wire();
            if sh.in_flight[node].load(Ordering::Acquire) >= sh.capacity {
                self.stats.tx_full += 1;
                return Err(BusError::TxFull);
            }
        }
        // Counted before the push, so the holder's decrement never underflows.
        sh.in_flight[node].fetch_add(1, Ordering::AcqRel);
        let slot = Slot {
            frame,
            ready_ns: submit_ns,
        };
        if self.tx.try_push(slot).is_err() {
            sh.in_flight[node].fetch_sub(1, Ordering::AcqRel);
            self.stats.tx_full += 1;
            return Err(BusError::TxFull);
        }
        self.stats.sent += 1;
        self.kick_wire();
        Ok(())
    }

    /// Timed pair: nothing of the peer's can still arrive (its frames have
    /// all been through an arbitration). Always true for an untimed pair.
    fn peer_drained(&self) -> bool {
        self.timed
            .as_ref()
            .is_none_or(|t| t.shared.in_flight[1 - t.node].load(Ordering::Acquire) == 0)
    }

    /// Timed pair: when the wire must next be polled (never sooner than
    /// [`REPOLL_NS`] after `now`); `u64::MAX` for an untimed pair.
    fn wire_wake_ns(&self, now: u64) -> u64 {
        self.timed.as_ref().map_or(u64::MAX, |t| {
            t.shared
                .next_start_ns
                .load(Ordering::SeqCst)
                .max(now.saturating_add(REPOLL_NS))
        })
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
        if self.timed.is_some() {
            return self.send_timed(frame, ready_ns);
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
            self.kick_wire();
            let now = monotonic_ns();
            let head_ready = match self.pop_ready(now) {
                Ok(rx) => return Ok(Some(rx)),
                Err(head) => head,
            };
            if head_ready.is_none()
                && self.rx_chan.sender_closed.load(Ordering::Acquire)
                && self.peer_drained()
            {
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
            let wire_wake = self.wire_wake_ns(now);
            let (must_wait, wake_at) = match self.rx.try_peek() {
                None => (
                    !self.rx_chan.sender_closed.load(Ordering::Acquire) || !self.peer_drained(),
                    deadline_ns.min(wire_wake),
                ),
                Some(s) => (
                    s.ready_ns > monotonic_ns(),
                    s.ready_ns.min(deadline_ns).min(wire_wake),
                ),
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

    /// 2 kbit/s: 67.5 ms per 8-byte frame, long enough that two threads
    /// reach the wire within one frame time on a loaded machine.
    const SLOW: Bitrate = Bitrate::Classic { bps: 2_000 };
    const SLOW_FRAME_NS: u64 = 67_500_000;
    const US: u64 = 1_000;

    fn slow_pair(capacity: usize) -> (LoopbackBus, LoopbackBus) {
        LoopbackBus::pair_timed(capacity, SLOW, Stuffing::WorstCase)
    }

    #[test]
    fn timed_frames_cross_one_at_a_time_and_a_full_tx_queue_refuses() {
        // Retried only if the machine stalls this thread for a frame time
        // while it sends (then the first frame is over before the others
        // are queued, and the spacing below does not apply).
        for _attempt in 0..3 {
            let (mut a, mut b) = slow_pair(4);
            assert!(a.is_timed() && !LoopbackBus::pair(1).0.is_timed());
            let t0 = monotonic_ns();
            // The first wins the idle wire at once and frees its buffer; four
            // more wait in the 4 buffers; the sixth finds them full.
            for i in 0..5 {
                a.send(&frame(0x100, i)).expect("room");
            }
            let sixth = a.send(&frame(0x100, 5));
            let sent_by = monotonic_ns();
            if sent_by - t0 >= SLOW_FRAME_NS {
                continue;
            }
            assert_eq!(sixth, Err(BusError::TxFull));
            assert_eq!(
                b.try_recv(),
                Ok(None),
                "nothing before the first frame ends"
            );
            let mut got = Vec::new();
            for _ in 0..5 {
                let rx = b
                    .recv_until(monotonic_ns() + 5_000 * MS)
                    .expect("open")
                    .expect("within 5 s");
                assert!(
                    monotonic_ns() >= rx.t_rx_ns,
                    "received before its delivery time"
                );
                got.push(rx);
            }
            let first = got[0].t_rx_ns;
            assert!(first >= t0 + SLOW_FRAME_NS && first <= sent_by + SLOW_FRAME_NS);
            // Back to back on a busy wire: exactly one frame time apart.
            for (i, rx) in got.iter().enumerate() {
                assert_eq!(rx.frame.data[0], i as u8);
                assert_eq!(rx.t_rx_ns, first + i as u64 * SLOW_FRAME_NS, "frame {i}");
            }
            let s = a.stats();
            assert_eq!((s.sent, s.tx_full, s.delivered), (5, 1, 5));
            // The fifth waited for the four before it.
            assert!(s.max_queue_delay_ns >= 4 * SLOW_FRAME_NS - (sent_by - t0));
            assert_eq!(b.stats().received, 5);
            return;
        }
        panic!("three attempts stalled for a whole frame time (67.5 ms)");
    }

    #[test]
    fn timed_two_busy_threads_share_one_wire_and_account_for_every_frame() {
        const N: u8 = 200;
        const FRAME: u64 = 135 * US;
        let (a, b) =
            LoopbackBus::pair_timed(64, Bitrate::Classic { bps: 1_000_000 }, Stuffing::WorstCase);
        // Each thread offers its N frames in bursts until its 64 buffers
        // are full, while receiving the other's.
        let done = std::sync::Arc::new(std::sync::Barrier::new(2));
        let node = |mut bus: LoopbackBus, id: u16| {
            let done = std::sync::Arc::clone(&done);
            thread::spawn(move || {
                let (mut next, mut got) = (0u8, Vec::new());
                let t_end = monotonic_ns() + 10_000 * MS;
                let other_done = |bus: &LoopbackBus, got: &Vec<RxFrame>| {
                    got.len() as u64 + bus.stats().rx_overflow >= u64::from(N)
                };
                while (next < N || !other_done(&bus, &got)) && monotonic_ns() < t_end {
                    while next < N {
                        match bus.send(&frame(id, next)) {
                            Ok(()) => next += 1,
                            Err(BusError::TxFull) => break,
                            Err(e) => panic!("{e}"),
                        }
                    }
                    while let Some(rx) = bus.try_recv().expect("open") {
                        got.push(rx);
                    }
                    if let Some(rx) = bus.recv_until(monotonic_ns() + 20 * US).expect("open") {
                        got.push(rx);
                    }
                }
                // Counters once the other side is through too.
                done.wait();
                (got, bus.stats())
            })
        };
        let ta = node(a, 0x200);
        let tb = node(b, 0x100);
        let (from_b, sa) = ta.join().expect("thread a");
        let (from_a, sb) = tb.join().expect("thread b");
        // Every frame went over the wire; each one either reached the
        // receiver, in order, or is counted lost at its full receive ring
        // (a receiving thread stalled for 64 frame times, 8.6 ms).
        assert_eq!((sa.sent, sb.sent), (u64::from(N), u64::from(N)));
        assert_eq!((sa.delivered, sb.delivered), (u64::from(N), u64::from(N)));
        for (got, id, lost) in [
            (&from_b, 0x100, sa.rx_overflow),
            (&from_a, 0x200, sb.rx_overflow),
        ] {
            assert_eq!(got.len() as u64 + lost, u64::from(N), "id {id:#x}");
            assert!(got.iter().all(|r| r.frame.id == id));
            assert!(
                got.windows(2)
                    .all(|w| w[1].frame.data[0] > w[0].frame.data[0]),
                "id {id:#x} out of order"
            );
        }
        // Both directions on one wire: no two frames ever overlap.
        let mut ends: Vec<u64> = from_a.iter().chain(&from_b).map(|r| r.t_rx_ns).collect();
        ends.sort_unstable();
        let min_gap = ends.windows(2).map(|w| w[1] - w[0]).min().unwrap_or(0);
        assert!(min_gap >= FRAME, "two deliveries {min_gap} ns apart");
        // The first burst filled the buffers; a's frames (the higher id)
        // queued behind b's.
        assert!(sa.tx_full > 0 && sb.tx_full > 0, "{sa:?} {sb:?}");
        assert!(sa.max_queue_delay_ns >= 32 * FRAME, "{sa:?}");
    }

    #[test]
    fn timed_arbitration_lets_the_lower_id_of_another_thread_go_first() {
        // Retried only if the machine stalls a thread for a whole frame time
        // (then the scenario did not happen and proves nothing).
        for _attempt in 0..3 {
            let (mut a, mut b) = slow_pair(8);
            let t_busy = monotonic_ns();
            a.send(&frame(0x140, 0)).expect("room"); // occupies the wire
            let barrier = std::sync::Arc::new(std::sync::Barrier::new(2));
            let bar = std::sync::Arc::clone(&barrier);
            let other = thread::spawn(move || {
                bar.wait();
                b.send(&frame(0x100, 1)).expect("room");
                let done = monotonic_ns();
                let mut rx = Vec::new();
                for _ in 0..2 {
                    rx.push(
                        b.recv_until(monotonic_ns() + 5_000 * MS)
                            .expect("open")
                            .expect("within 5 s"),
                    );
                }
                (rx, done, b.stats())
            });
            barrier.wait();
            a.send(&frame(0x120, 2)).expect("room");
            let a_done = monotonic_ns();
            let from_b = a
                .recv_until(monotonic_ns() + 5_000 * MS)
                .expect("open")
                .expect("within 5 s");
            let (to_b, b_done, b_stats) = other.join().expect("thread");
            let end0 = to_b[0].t_rx_ns;
            assert_eq!(to_b[0].frame.id, 0x140);
            assert!(end0 >= t_busy + SLOW_FRAME_NS);
            if a_done.max(b_done) >= end0 {
                continue;
            }
            // Both pending as the wire went idle at end0: 0x100 (from b)
            // wins over 0x120 (from a, sent by a first or not).
            assert_eq!(from_b.frame.id, 0x100);
            assert_eq!(from_b.t_rx_ns, end0 + SLOW_FRAME_NS);
            assert_eq!(to_b[1].frame.id, 0x120);
            assert_eq!(to_b[1].t_rx_ns, end0 + 2 * SLOW_FRAME_NS);
            assert_eq!(b_stats.delivered, 1);
            assert!(a.stats().max_queue_delay_ns >= SLOW_FRAME_NS);
            return;
        }
        panic!("three attempts stalled for a whole frame time (67.5 ms)");
    }

    #[test]
    fn timed_ping_pong_at_1_mbit_takes_at_least_two_frame_times() {
        const N: u64 = 300;
        let (mut a, mut b) =
            LoopbackBus::pair_timed(8, Bitrate::Classic { bps: 1_000_000 }, Stuffing::WorstCase);
        let echo = thread::spawn(move || {
            for _ in 0..N {
                let rx = b
                    .recv_until(monotonic_ns() + 2_000 * MS)
                    .expect("open")
                    .expect("ping in time");
                assert!(monotonic_ns() >= rx.t_rx_ns);
                b.send(&rx.frame).expect("room");
            }
            b.stats()
        });
        let t0 = monotonic_ns();
        let mut min_rtt = u64::MAX;
        for i in 0..N {
            let f = frame(0x100, i as u8);
            let t_send = monotonic_ns();
            a.send(&f).expect("room");
            let back = a
                .recv_until(monotonic_ns() + 2_000 * MS)
                .expect("open")
                .expect("pong in time");
            assert_eq!(back.frame, f);
            assert!(monotonic_ns() >= back.t_rx_ns);
            min_rtt = min_rtt.min(back.t_rx_ns - t_send);
        }
        let total = monotonic_ns() - t0;
        let b_stats = echo.join().expect("echo thread");
        println!(
            "timed ping-pong at 1 Mbit/s: {N} round trips in {:.1} ms, min {:.1} us",
            total as f64 / 1e6,
            min_rtt as f64 / 1e3
        );
        // Two 135 us frames per round trip, never less.
        assert!(min_rtt >= 270 * US, "round trip {min_rtt} ns");
        assert!(total >= N * 270 * US);
        // Each frame found the wire idle: no queueing.
        let s = a.stats();
        assert_eq!((s.delivered, s.max_queue_delay_ns), (N, 0));
        assert_eq!((b_stats.delivered, b_stats.max_queue_delay_ns), (N, 0));
    }

    #[test]
    fn timed_peer_drop_delivers_the_frames_on_the_wire_then_closes() {
        let (mut a, mut b) = slow_pair(4);
        let t0 = monotonic_ns();
        a.send(&frame(1, 1)).expect("room");
        a.send(&frame(1, 2)).expect("room");
        drop(a);
        assert_eq!(b.send(&frame(2, 2)), Err(BusError::Closed));
        for want in [1, 2] {
            let rx = b
                .recv_until(t0 + 5_000 * MS)
                .expect("still on the wire")
                .expect("within 5 s");
            assert_eq!(rx.frame.data[0], want);
            assert!(rx.t_rx_ns >= t0 + u64::from(want) * SLOW_FRAME_NS);
        }
        assert_eq!(b.try_recv(), Err(BusError::Closed));
    }

    #[test]
    fn timed_receiver_that_does_not_read_loses_frames_at_its_ring() {
        // Capacity 2 both ways; the wire never backs up at 0 bit time, so
        // the receiver's ring is what fills.
        let (mut a, mut b) = LoopbackBus::pair_timed(2, Bitrate::Virtual, Stuffing::WorstCase);
        for i in 0..5 {
            a.send(&frame(0x100, i))
                .expect("the wire frees each buffer at once");
        }
        assert_eq!(b.stats().rx_overflow, 3);
        let got: Vec<u8> = std::iter::from_fn(|| b.try_recv().expect("open"))
            .map(|r| r.frame.data[0])
            .collect();
        assert_eq!(got, [0, 1]);
        assert_eq!(a.stats().delivered, 5);
    }
}
