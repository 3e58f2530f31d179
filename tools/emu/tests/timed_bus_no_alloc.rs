//! The timed loopback (`LoopbackBus::pair_timed`, both endpoints on one
//! modelled CAN wire) allocates nothing after construction on either
//! thread: sends, receives, the shared wire's arbitration and the wake-ups,
//! watched by a counting global allocator that counts per thread.

use std::thread;

use vsc_bus::{Bus, Frame, LoopbackBus, monotonic_ns};
use vsc_emu::alloc_count::{CountingAlloc, allocations_on_this_thread};
use vsc_proto::{Bitrate, Stuffing};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

const WARMUP: u64 = 10;
const N: u64 = 500;
const S: u64 = 1_000_000_000;

fn frame(id: u16, i: u64) -> Frame {
    Frame {
        id,
        len: 8,
        data: i.to_le_bytes(),
    }
}

#[test]
fn a_timed_pair_allocates_nothing_after_construction() {
    let (mut a, mut b) =
        LoopbackBus::pair_timed(64, Bitrate::Classic { bps: 1_000_000 }, Stuffing::WorstCase);
    let echo = thread::spawn(move || {
        let mut before = 0;
        for i in 0..WARMUP + N {
            if i == WARMUP {
                before = allocations_on_this_thread();
            }
            let rx = b
                .recv_until(monotonic_ns() + 2 * S)
                .expect("open")
                .expect("ping in time");
            // Two frames back: the second queues behind the first.
            b.send(&rx.frame).expect("room");
            b.send(&frame(0x180, i)).expect("room");
        }
        allocations_on_this_thread() - before
    });
    let mut before = 0;
    for i in 0..WARMUP + N {
        if i == WARMUP {
            before = allocations_on_this_thread();
        }
        a.send(&frame(0x100, i)).expect("room");
        for want in [0x100, 0x180] {
            let rx = a
                .recv_until(monotonic_ns() + 2 * S)
                .expect("open")
                .expect("pong in time");
            assert_eq!(rx.frame.id, want);
        }
    }
    let on_a = allocations_on_this_thread() - before;
    let on_b = echo.join().expect("echo thread");
    assert_eq!((on_a, on_b), (0, 0), "allocations after warm-up");
    let s = a.stats();
    assert_eq!(
        (s.sent, s.delivered, s.tx_full),
        (WARMUP + N, WARMUP + N, 0)
    );
}
