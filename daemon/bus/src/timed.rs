//! The shared [`Wire`] of a timed loopback pair
//! ([`crate::LoopbackBus::pair_timed`]): who advances the model, and why
//! neither endpoint's thread can be blocked by the other.
//!
//! Both endpoints run on real-time threads, so nothing here waits for the
//! other thread:
//!
//! - a sender pushes its frame, stamped with CLOCK_MONOTONIC, into its own
//!   `ringbuf` SPSC staging queue (lock-free, never blocks), then *kicks*
//!   the wire;
//! - a kick raises the `work` flag and makes one `try_lock` of the mutex
//!   around the model (never `lock`: nobody ever waits on it). The winner
//!   drains both
//!   staging queues into the [`Wire`], polls it up to the clock and pushes
//!   every frame that won an arbitration into its destination's receive
//!   ring with `ready_ns` = the frame's end (so the receiver's existing
//!   wait-for-`ready_ns` logic applies unchanged), publishes the next
//!   arbitration instant, releases the flag, and looks at `work` again
//!   (at most [`MAX_ROUNDS`] rounds). A loser returns at once: the holder
//!   will see its `work` (SeqCst fences on both sides make the two
//!   outcomes exhaustive: either the holder's re-check sees the flag, or
//!   the loser's attempt sees the lock free). No thread ever spins on the
//!   lock or sleeps holding it; the critical section is arithmetic on
//!   fixed-capacity queues, bounded by the frames queued (at most twice the
//!   capacity);
//! - a receiver kicks, pops what is ready, and parks until the earliest of
//!   its deadline, its head frame's `ready_ns` and the published next
//!   arbitration instant (re-polled at most every [`REPOLL_NS`], so a
//!   holder stalled by the scheduler is not spun on). A holder that gave
//!   the peer a frame or moved the next arbitration earlier unparks it
//!   (the loopback's `waiting` flag protocol).
//!
//! So the [`Wire`] is touched only by the holder of the mutex, whose
//! Acquire/Release orders one holder's writes before the next holder's
//! reads, and no thread can be blocked by a holder that the scheduler
//! stalled: a stalled holder only delays the model's next step. A frame that reached a staging queue after the holder
//! drained it, while the model had moved past its stamp, counts as
//! submitted at the model's time (the wire's clamping): an error of the
//! race window, microseconds.
//!
//! A transmit buffer is freed when its frame wins the arbitration (not
//! when it ends, 1 frame time later).

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering, fence};
use std::sync::{Mutex, TryLockError};

use ringbuf::traits::{Consumer, Producer};
use ringbuf::{HeapCons, HeapProd};

use crate::loopback::Slot;
use crate::monotonic_ns;
use crate::wire::Wire;

/// Most rounds one kick runs for frames other threads staged meanwhile.
pub(crate) const MAX_ROUNDS: u32 = 4;

/// Shortest interval between two polls of the wire by a waiting receiver \[ns\].
pub(crate) const REPOLL_NS: u64 = 2_000;

/// The wire and the queues only the lock holder touches.
struct Inner {
    wire: Wire,
    /// Consumers of each node's staging queue (`ready_ns` = submission time).
    staging: [HeapCons<Slot>; 2],
    /// Producers into each node's receive ring.
    out: [HeapProd<Slot>; 2],
}

/// What the kicks of one thread did.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Kick {
    /// Frames were pushed into node i's receive ring.
    pub to_node: [bool; 2],
    /// The next arbitration instant moved earlier.
    pub next_earlier: bool,
}

/// The wire shared by the two endpoints of a timed pair.
pub(crate) struct SharedWire {
    /// Someone staged frames or wants the model advanced.
    work: AtomicBool,
    /// Only ever `try_lock`ed.
    inner: Mutex<Inner>,
    /// Transmit buffers per node.
    pub capacity: usize,
    /// Frames accepted from node i and not yet through an arbitration.
    pub in_flight: [AtomicUsize; 2],
    /// Frames of node i that won an arbitration.
    pub delivered: [AtomicU64; 2],
    /// Longest wait of a frame of node i for the wire \[ns\].
    pub max_queue_delay_ns: [AtomicU64; 2],
    /// Frames to node i lost because its receive ring was full.
    pub rx_overflow: [AtomicU64; 2],
    /// The next arbitration instant (`u64::MAX`: nothing pending) \[ns\].
    pub next_start_ns: AtomicU64,
}

impl SharedWire {
    pub(crate) fn new(wire: Wire, staging: [HeapCons<Slot>; 2], out: [HeapProd<Slot>; 2]) -> Self {
        Self {
            work: AtomicBool::new(false),
            capacity: wire.capacity(),
            inner: Mutex::new(Inner { wire, staging, out }),
            in_flight: Default::default(),
            delivered: Default::default(),
            max_queue_delay_ns: Default::default(),
            rx_overflow: Default::default(),
            next_start_ns: AtomicU64::new(u64::MAX),
        }
    }

    /// Advances the wire to now if no other thread is doing it (see the
    /// module documentation); never waits.
    pub(crate) fn kick(&self) -> Kick {
        let mut k = Kick::default();
        // Release: a holder that takes the flag sees our staging push.
        self.work.store(true, Ordering::Release);
        fence(Ordering::SeqCst);
        for round in 0..MAX_ROUNDS {
            let mut inner = match self.inner.try_lock() {
                Ok(g) => g,
                // A holder that panicked left the model consistent: every
                // step of `advance` completes a frame's bookkeeping.
                Err(TryLockError::Poisoned(p)) => p.into_inner(),
                // The holder re-checks `work` after releasing.
                Err(TryLockError::WouldBlock) => break,
            };
            // Acquire: see the staging pushes of whoever raised `work`.
            self.work.swap(false, Ordering::Acquire);
            self.advance(&mut inner, &mut k);
            drop(inner);
            fence(Ordering::SeqCst);
            if !self.work.load(Ordering::Relaxed) {
                break;
            }
            if round + 1 == MAX_ROUNDS {
                // Left for the next kick: have the peer make one.
                k.next_earlier = true;
            }
        }
        k
    }

    fn advance(&self, inner: &mut Inner, k: &mut Kick) {
        for node in 0..2 {
            while let Some(s) = inner.staging[node].try_pop() {
                // Cannot be full: in_flight <= capacity counts these too.
                if inner.wire.submit(node, s.ready_ns, s.frame).is_err() {
                    self.in_flight[node].fetch_sub(1, Ordering::Release);
                }
            }
        }
        let now = monotonic_ns();
        while let Some(t) = inner.wire.poll(now) {
            let dest = 1 - t.node;
            self.in_flight[t.node].fetch_sub(1, Ordering::Release);
            self.delivered[t.node].fetch_add(1, Ordering::Relaxed);
            self.max_queue_delay_ns[t.node].fetch_max(t.queue_delay_ns(), Ordering::Relaxed);
            let slot = Slot {
                frame: t.frame,
                ready_ns: t.end_ns,
            };
            if inner.out[dest].try_push(slot).is_ok() {
                k.to_node[dest] = true;
            } else {
                self.rx_overflow[dest].fetch_add(1, Ordering::Relaxed);
            }
        }
        let next = inner.wire.next_start_ns().unwrap_or(u64::MAX);
        let old = self.next_start_ns.swap(next, Ordering::SeqCst);
        k.next_earlier |= next < old;
    }
}
