//! A CAN wire as a pure discrete-event model: when each frame starts and
//! ends on a bus of a given bit rate, one frame at a time, arbitration by id.
//!
//! Sans-IO: no clock, no thread, no lock. Nodes [`Wire::submit`] frames at
//! times they choose; [`Wire::poll`] tells, in wire order, which frame goes
//! next and when it starts and ends. The timed loopback
//! ([`crate::LoopbackBus::pair_timed`]) drives it with CLOCK_MONOTONIC; a
//! test drives it with numbers.
//!
//! # Model
//!
//! - A frame of `len` bytes occupies the wire for the worst-case (or
//!   unstuffed) length of `vsc_proto::busload` ([`classic_frame_bits`],
//!   [`fd_frame_bits`] with the data phase at the data rate), the 3-bit
//!   intermission included: an 8-byte classic frame at 1 Mbit/s takes
//!   135 us worst case, at CAN FD 1/5 Mbit/s 56.6 us. A virtual bus (or a
//!   bit rate of 0) takes no time: frames still leave one at a time, in
//!   arbitration order, each at its submission instant.
//! - The wire goes idle at the end of a frame. At the instant it is idle
//!   and some frame is pending (the arbitration instant, [`Wire::next_start_ns`]:
//!   the later of the end of the last frame and the earliest pending
//!   submission), the frames submitted at or before that instant compete;
//!   the lowest id wins, equal ids leave in submission order. A frame
//!   submitted later waits for the next arbitration, as on a real bus
//!   (a transmission is never pre-empted).
//! - Each node has a transmit queue of fixed capacity. [`TxOrder::ById`]
//!   (default) lets every pending frame of the node compete, like a
//!   controller whose transmit buffers arbitrate by id; [`TxOrder::Fifo`]
//!   lets only the oldest compete, like a SocketCAN interface's FIFO queue
//!   in front of a single transmit buffer. A full queue refuses the frame
//!   ([`WireError::TxFull`]), as a controller's "TX buffer full".
//! - Delivery time is the end of the frame (intermission included, so
//!   3 bit times late against a real receiver's end-of-frame interrupt).
//!
//! Not modelled: error frames and retransmissions, bus-off, the receiver's
//! own acceptance filtering and receive FIFO, bit timing jitter, and
//! clock-level effects of a node that joins the arbitration a fraction of
//! a bit late.
//!
//! # Time and invariants
//!
//! `poll(now)` says "time has reached `now`": arbitrations at instants up to
//! `now` are decided and final. A frame submitted afterwards with an earlier
//! time is taken as submitted at the latest `now` polled (it reached the
//! controller after the wire had moved on); per node, submission times are
//! also made non-decreasing. So the transmissions [`Wire::poll`] returns
//! have non-decreasing, non-overlapping `[start_ns, end_ns)` intervals, and
//! `start_ns >= submit_ns` for each.
//!
//! Every queue is allocated in [`Wire::with_nodes`]; submit and poll never
//! allocate.

use std::collections::VecDeque;

use vsc_proto::busload::{Bitrate, Stuffing, classic_frame_bits, fd_frame_bits};

use crate::Frame;

/// Nodes of a wire made by [`Wire::new`] (the stage and the daemon).
pub const DEFAULT_NODES: usize = 2;

/// Transmit queue capacity per node of a wire made by [`Wire::new`] \[frames\].
pub const DEFAULT_QUEUE: usize = 64;

/// Errors of [`Wire::submit`]: small and `Copy`, for the RT path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// The node's transmit queue is full; the frame was not queued.
    #[error("node {node}: transmit queue full ({capacity} frames)")]
    TxFull {
        /// The submitting node.
        node: usize,
        /// Its queue capacity.
        capacity: usize,
    },
    /// There is no such node on this wire.
    #[error("no node {node} on this wire ({nodes} nodes)")]
    NoSuchNode {
        /// The node asked for.
        node: usize,
        /// Nodes on the wire.
        nodes: usize,
    },
}

/// Which of a node's pending frames enter an arbitration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TxOrder {
    /// All of them (the node's lowest id competes): transmit buffers that
    /// arbitrate by id, as most CAN controllers' mailboxes.
    #[default]
    ById,
    /// Only the oldest (head-of-line): a FIFO queue before one buffer.
    Fifo,
}

/// One frame's passage over the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Transmission {
    /// The sending node.
    pub node: usize,
    /// The frame.
    pub frame: Frame,
    /// When it was submitted (after the clamping described in the module
    /// documentation) \[ns\].
    pub submit_ns: u64,
    /// When it won the arbitration and started \[ns\].
    pub start_ns: u64,
    /// When it ended (intermission included): its delivery time \[ns\].
    pub end_ns: u64,
}

impl Transmission {
    /// Time spent waiting for the wire \[ns\].
    pub fn queue_delay_ns(&self) -> u64 {
        self.start_ns - self.submit_ns
    }
}

/// Counters of one node.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NodeStats {
    /// Frames accepted into the transmit queue.
    pub queued: u64,
    /// Frames refused because the queue was full.
    pub refused: u64,
    /// Frames that won an arbitration (their delivery time is fixed).
    pub transmitted: u64,
    /// Longest wait from submission to start \[ns\].
    pub max_queue_delay_ns: u64,
    /// Most frames pending in the queue at once.
    pub max_pending: usize,
}

#[derive(Clone, Copy, Debug)]
struct Pending {
    frame: Frame,
    submit_ns: u64,
    /// Global submission order: the tie-break for equal ids.
    seq: u64,
}

#[derive(Debug)]
struct Node {
    queue: VecDeque<Pending>,
    capacity: usize,
    order: TxOrder,
    /// Latest submission time, so a node's times are non-decreasing.
    last_submit_ns: u64,
    stats: NodeStats,
}

/// The wire model (see the module documentation).
#[derive(Debug)]
pub struct Wire {
    bitrate: Bitrate,
    stuffing: Stuffing,
    /// Frame time by data length 0..=8 \[ns\].
    frame_ns: [u64; 9],
    nodes: Box<[Node]>,
    /// End of the last frame: the wire is idle from then.
    idle_from_ns: u64,
    /// Latest `now` polled: arbitrations up to here are final.
    horizon_ns: u64,
    seq: u64,
    busy_ns: u64,
}

/// Time on the wire of a `len`-byte frame \[ns, rounded up\] (0 without a
/// bit time).
pub fn frame_ns(bitrate: Bitrate, len: u8, stuffing: Stuffing) -> u64 {
    const NS: u128 = 1_000_000_000;
    let ceil = |num: u128, den: u128| num.div_ceil(den) as u64;
    match bitrate {
        Bitrate::Classic { bps } if bps > 0 => ceil(
            u128::from(classic_frame_bits(len, stuffing)) * NS,
            u128::from(bps),
        ),
        Bitrate::Fd {
            nominal_bps,
            data_bps,
        } if nominal_bps > 0 && data_bps > 0 => {
            let b = fd_frame_bits(len, stuffing);
            let (n, d) = (u128::from(nominal_bps), u128::from(data_bps));
            ceil(
                (u128::from(b.nominal) * d + u128::from(b.data) * n) * NS,
                n * d,
            )
        }
        _ => 0,
    }
}

impl Wire {
    /// A wire of [`DEFAULT_NODES`] nodes with [`DEFAULT_QUEUE`] frames of
    /// transmit queue each.
    pub fn new(bitrate: Bitrate, stuffing: Stuffing) -> Self {
        Self::with_nodes(bitrate, stuffing, DEFAULT_NODES, DEFAULT_QUEUE)
    }

    /// A wire of `nodes` nodes (at least 1) with `capacity` frames (at
    /// least 1) of transmit queue each, all [`TxOrder::ById`]. All memory
    /// is allocated here.
    pub fn with_nodes(bitrate: Bitrate, stuffing: Stuffing, nodes: usize, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        let mut frame_ns_by_len = [0; 9];
        for (len, t) in frame_ns_by_len.iter_mut().enumerate() {
            *t = frame_ns(bitrate, len as u8, stuffing);
        }
        Self {
            bitrate,
            stuffing,
            frame_ns: frame_ns_by_len,
            nodes: (0..nodes.max(1))
                .map(|_| Node {
                    queue: VecDeque::with_capacity(capacity),
                    capacity,
                    order: TxOrder::ById,
                    last_submit_ns: 0,
                    stats: NodeStats::default(),
                })
                .collect(),
            idle_from_ns: 0,
            horizon_ns: 0,
            seq: 0,
            busy_ns: 0,
        }
    }

    /// Sets which of `node`'s pending frames compete (see [`TxOrder`]).
    pub fn set_tx_order(&mut self, node: usize, order: TxOrder) -> Result<(), WireError> {
        self.node_mut(node)?.order = order;
        Ok(())
    }

    /// The bus.
    pub fn bitrate(&self) -> Bitrate {
        self.bitrate
    }

    /// The stuffing assumption of the frame times.
    pub fn stuffing(&self) -> Stuffing {
        self.stuffing
    }

    /// Number of nodes.
    pub fn nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Transmit queue capacity per node \[frames\].
    pub fn capacity(&self) -> usize {
        self.nodes[0].capacity
    }

    /// Time a frame of `len` bytes (clamped to 8) occupies the wire \[ns\].
    pub fn frame_time_ns(&self, len: u8) -> u64 {
        self.frame_ns[usize::from(len.min(8))]
    }

    fn node_mut(&mut self, node: usize) -> Result<&mut Node, WireError> {
        let nodes = self.nodes.len();
        self.nodes
            .get_mut(node)
            .ok_or(WireError::NoSuchNode { node, nodes })
    }

    /// Queues `frame` from `node`, submitted at `t_ns` (see the module
    /// documentation for the clamping); returns the submission time used.
    pub fn submit(&mut self, node: usize, t_ns: u64, frame: Frame) -> Result<u64, WireError> {
        let horizon = self.horizon_ns;
        let seq = self.seq;
        let n = self.node_mut(node)?;
        if n.queue.len() >= n.capacity {
            n.stats.refused += 1;
            return Err(WireError::TxFull {
                node,
                capacity: n.capacity,
            });
        }
        let submit_ns = t_ns.max(horizon).max(n.last_submit_ns);
        n.last_submit_ns = submit_ns;
        n.queue.push_back(Pending {
            frame,
            submit_ns,
            seq,
        });
        n.stats.queued += 1;
        n.stats.max_pending = n.stats.max_pending.max(n.queue.len());
        self.seq += 1;
        Ok(submit_ns)
    }

    /// Frames pending in `node`'s transmit queue (0 for no such node).
    pub fn pending(&self, node: usize) -> usize {
        self.nodes.get(node).map_or(0, |n| n.queue.len())
    }

    /// Frames pending on all nodes.
    pub fn pending_total(&self) -> usize {
        self.nodes.iter().map(|n| n.queue.len()).sum()
    }

    /// The next arbitration instant if nothing else is submitted before it:
    /// the later of the end of the last frame and the earliest pending
    /// submission; `None` when no frame is pending.
    pub fn next_start_ns(&self) -> Option<u64> {
        self.nodes
            .iter()
            .filter_map(|n| n.queue.front().map(|p| p.submit_ns))
            .min()
            .map(|t| t.max(self.idle_from_ns))
    }

    /// The end of the last frame started (the wire is idle from then) \[ns\].
    pub fn idle_from_ns(&self) -> u64 {
        self.idle_from_ns
    }

    /// Time has reached `now_ns`: the next frame whose arbitration instant is
    /// at or before it, or `None`. Call until `None` to decide everything up
    /// to `now_ns`.
    pub fn poll(&mut self, now_ns: u64) -> Option<Transmission> {
        self.horizon_ns = self.horizon_ns.max(now_ns);
        let at = self.next_start_ns()?;
        if at > now_ns {
            return None;
        }
        // The winner: lowest (id, seq) among the frames submitted by `at`.
        let mut best: Option<(u16, u64, usize, usize)> = None;
        for (ni, n) in self.nodes.iter().enumerate() {
            let take = match n.order {
                TxOrder::ById => n.queue.len(),
                TxOrder::Fifo => 1,
            };
            // A node's submission times are non-decreasing: stop at the first later one.
            for (qi, p) in n.queue.iter().take(take).enumerate() {
                if p.submit_ns > at {
                    break;
                }
                let key = (p.frame.id, p.seq);
                if best.is_none_or(|(id, seq, _, _)| key < (id, seq)) {
                    best = Some((key.0, key.1, ni, qi));
                }
            }
        }
        let (_, _, ni, qi) = best?;
        let n = &mut self.nodes[ni];
        let p = n.queue.remove(qi)?;
        let dur = self.frame_ns[usize::from(p.frame.len.min(8))];
        let t = Transmission {
            node: ni,
            frame: p.frame,
            submit_ns: p.submit_ns,
            start_ns: at,
            end_ns: at + dur,
        };
        n.stats.transmitted += 1;
        n.stats.max_queue_delay_ns = n.stats.max_queue_delay_ns.max(t.queue_delay_ns());
        self.idle_from_ns = t.end_ns;
        self.busy_ns += dur;
        Some(t)
    }

    /// Counters of `node` (default for no such node).
    pub fn node_stats(&self, node: usize) -> NodeStats {
        self.nodes
            .get(node)
            .map_or_else(NodeStats::default, |n| n.stats)
    }

    /// Total time frames occupied the wire \[ns\].
    pub fn busy_ns(&self) -> u64 {
        self.busy_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsc_proto::busload::frame_time_s;

    const CLASSIC_1M: Bitrate = Bitrate::Classic { bps: 1_000_000 };
    const FD_1_5: Bitrate = Bitrate::Fd {
        nominal_bps: 1_000_000,
        data_bps: 5_000_000,
    };
    const US: u64 = 1_000;
    /// Samples and Duty ids at the default base 0x100.
    const SAMPLES: u16 = 0x100;
    const DUTY: u16 = 0x101;

    fn frame(id: u16, b: u8) -> Frame {
        Frame {
            id,
            len: 8,
            data: [b; 8],
        }
    }

    fn drain(w: &mut Wire, now: u64) -> Vec<Transmission> {
        std::iter::from_fn(|| w.poll(now)).collect()
    }

    #[test]
    fn an_8_byte_classic_frame_at_1_mbit_takes_135_us_worst_case() {
        let mut w = Wire::new(CLASSIC_1M, Stuffing::WorstCase);
        assert_eq!(w.frame_time_ns(8), 135 * US);
        // 0 bytes: 44 + floor(33 / 4) + 3 = 55 bits.
        assert_eq!(w.frame_time_ns(0), 55 * US);
        assert_eq!(
            Wire::new(CLASSIC_1M, Stuffing::None).frame_time_ns(8),
            111 * US
        );
        w.submit(0, 1_000 * US, frame(SAMPLES, 1)).expect("room");
        assert_eq!(w.poll(1_000 * US - 1), None, "not before its submission");
        let t = w.poll(1_000 * US).expect("starts at once on an idle wire");
        assert_eq!((t.start_ns, t.end_ns), (1_000 * US, 1_135 * US));
        assert_eq!(w.poll(u64::MAX), None);
        // The same figures as the budget's, for every length and bus.
        for len in 0..=8 {
            for (b, s) in [
                (CLASSIC_1M, Stuffing::WorstCase),
                (Bitrate::Classic { bps: 125_000 }, Stuffing::None),
                (FD_1_5, Stuffing::WorstCase),
                (FD_1_5, Stuffing::None),
            ] {
                let want = frame_time_s(b, len, s) * 1e9;
                let got = frame_ns(b, len, s) as f64;
                assert!((got - want).abs() < 1.0, "{b:?} {len} B: {got} vs {want}");
            }
        }
    }

    #[test]
    fn frames_submitted_at_once_leave_in_id_order() {
        let mut w = Wire::new(CLASSIC_1M, Stuffing::WorstCase);
        w.submit(0, 0, frame(DUTY, 0)).expect("room");
        w.submit(1, 0, frame(SAMPLES, 1)).expect("room");
        let got = drain(&mut w, u64::MAX);
        let order: Vec<_> = got
            .iter()
            .map(|t| (t.frame.id, t.node, t.start_ns, t.end_ns))
            .collect();
        assert_eq!(
            order,
            [(SAMPLES, 1, 0, 135 * US), (DUTY, 0, 135 * US, 270 * US)]
        );
        assert_eq!(w.node_stats(0).max_queue_delay_ns, 135 * US);
        assert_eq!(w.busy_ns(), 270 * US);
    }

    #[test]
    fn arbitration_takes_what_is_pending_when_the_wire_goes_idle() {
        let mut w = Wire::new(CLASSIC_1M, Stuffing::WorstCase);
        w.submit(0, 0, frame(0x105, 0)).expect("room");
        assert_eq!(w.poll(0).map(|t| t.end_ns), Some(135 * US));
        // While 0x105 is on the wire: 0x103 early, 0x101 just before the end.
        w.submit(0, 10 * US, frame(0x103, 1)).expect("room");
        w.submit(1, 134 * US, frame(0x101, 2)).expect("room");
        assert_eq!(w.next_start_ns(), Some(135 * US));
        assert_eq!(w.poll(134 * US), None, "the wire is busy");
        let t = w.poll(135 * US).expect("arbitration at the idle instant");
        assert_eq!((t.frame.id, t.start_ns), (0x101, 135 * US));
        // 0x100 comes after that arbitration: it cannot pre-empt 0x101 but
        // beats 0x103 at the next one.
        w.submit(1, 136 * US, frame(0x100, 3)).expect("room");
        let rest: Vec<_> = drain(&mut w, u64::MAX)
            .iter()
            .map(|t| (t.frame.id, t.start_ns, t.queue_delay_ns()))
            .collect();
        assert_eq!(
            rest,
            [(0x100, 270 * US, 134 * US), (0x103, 405 * US, 395 * US)]
        );
    }

    #[test]
    fn equal_ids_leave_in_submission_order_and_fifo_nodes_keep_their_order() {
        let mut w = Wire::new(CLASSIC_1M, Stuffing::WorstCase);
        for (node, b) in [(1, 0), (0, 1), (1, 2)] {
            w.submit(node, 0, frame(0x110, b)).expect("room");
        }
        let got: Vec<_> = drain(&mut w, u64::MAX)
            .iter()
            .map(|t| t.frame.data[0])
            .collect();
        assert_eq!(got, [0, 1, 2]);

        // ById: a node's later, lower id overtakes its own earlier frame;
        // Fifo: it waits behind it (and the other node goes first).
        for (order, want) in [
            (TxOrder::ById, [0x101, 0x103, 0x105]),
            (TxOrder::Fifo, [0x103, 0x105, 0x101]),
        ] {
            let mut w = Wire::new(CLASSIC_1M, Stuffing::WorstCase);
            w.set_tx_order(0, order).expect("node 0");
            w.submit(0, 0, frame(0x105, 0)).expect("room");
            w.submit(0, 0, frame(0x101, 0)).expect("room");
            w.submit(1, 0, frame(0x103, 0)).expect("room");
            let ids: Vec<_> = drain(&mut w, u64::MAX).iter().map(|t| t.frame.id).collect();
            assert_eq!(ids, want, "{order:?}");
        }
    }

    #[test]
    fn a_full_queue_refuses_and_counts() {
        let mut w = Wire::with_nodes(CLASSIC_1M, Stuffing::WorstCase, 2, 3);
        for i in 0..3 {
            w.submit(0, 0, frame(0x100, i)).expect("room for 3");
        }
        assert_eq!(
            w.submit(0, 0, frame(0x100, 3)),
            Err(WireError::TxFull {
                node: 0,
                capacity: 3
            })
        );
        assert_eq!(
            w.submit(2, 0, frame(0x100, 3)),
            Err(WireError::NoSuchNode { node: 2, nodes: 2 })
        );
        let s = w.node_stats(0);
        assert_eq!((s.queued, s.refused, s.max_pending), (3, 1, 3));
        // The first frame leaves at 0: room for one more.
        assert!(w.poll(0).is_some());
        w.submit(0, 0, frame(0x100, 4)).expect("room again");
    }

    #[test]
    fn late_submissions_are_clamped_to_the_time_already_decided() {
        let mut w = Wire::new(CLASSIC_1M, Stuffing::WorstCase);
        w.submit(0, 0, frame(0x105, 0)).expect("room");
        assert!(w.poll(500 * US).is_some());
        // Submitted "at 100 us" after time 500 us was polled: taken at 500 us.
        assert_eq!(w.submit(1, 100 * US, frame(0x100, 1)), Ok(500 * US));
        // And a node's times never go backwards.
        assert_eq!(w.submit(1, 600 * US, frame(0x100, 2)), Ok(600 * US));
        assert_eq!(w.submit(1, 550 * US, frame(0x100, 3)), Ok(600 * US));
        let starts: Vec<_> = drain(&mut w, u64::MAX).iter().map(|t| t.start_ns).collect();
        assert_eq!(starts, [500 * US, 635 * US, 770 * US]);
    }

    /// Samples from node 0 and Duty from node 1 at every period boundary;
    /// the pending frames at each boundary, after it is polled.
    fn stream(w: &mut Wire, period_ns: u64, periods: u64) -> Vec<usize> {
        let mut pending = Vec::new();
        for k in 0..periods {
            let t = k * period_ns;
            w.submit(0, t, frame(SAMPLES, k as u8)).expect("room");
            w.submit(1, t, frame(DUTY, k as u8)).expect("room");
            while w.poll(t).is_some() {}
            pending.push(w.pending_total());
        }
        pending
    }

    #[test]
    fn a_20_khz_loop_at_1_mbit_builds_an_unbounded_backlog() {
        const N: u64 = 100;
        let mut w = Wire::with_nodes(CLASSIC_1M, Stuffing::WorstCase, 2, 256);
        let pending = stream(&mut w, 50 * US, N);
        // 270 us of frames per 50 us period; the wire is busy from 0, so
        // by boundary k (k * 50 us) floor(k * 50 / 135) + 1 frames started.
        for (k, &p) in pending.iter().enumerate() {
            let k = k as u64;
            let started = k * 50 / 135 + 1;
            assert_eq!(p as u64, 2 * (k + 1) - started, "boundary {k}");
        }
        assert!(
            pending.windows(2).all(|w| w[1] > w[0]),
            "grows every period"
        );
        assert_eq!(pending[99], 200 - 37);
        // Samples win every arbitration: Duty has not left once.
        assert_eq!(w.node_stats(1).transmitted, 0);
        assert_eq!(w.node_stats(0).transmitted, 37);
        // The 37th Samples (submitted at 36 * 50 us) started at 36 * 135 us.
        assert_eq!(w.node_stats(0).max_queue_delay_ns, 36 * (135 - 50) * US);
    }

    #[test]
    fn a_2_khz_loop_at_1_mbit_drains_every_period() {
        let mut w = Wire::with_nodes(CLASSIC_1M, Stuffing::WorstCase, 2, 256);
        let pending = stream(&mut w, 500 * US, 100);
        // At each boundary Samples starts at once and Duty waits behind it;
        // both are gone 270 us later, long before the next boundary.
        assert!(pending.iter().all(|&p| p == 1), "{pending:?}");
        assert_eq!(w.node_stats(1).max_queue_delay_ns, 135 * US);
        assert_eq!(w.node_stats(0).max_queue_delay_ns, 0);
        while w.poll(u64::MAX).is_some() {}
        assert_eq!(w.busy_ns(), 100 * 270 * US);
        assert_eq!(w.idle_from_ns(), 99 * 500 * US + 270 * US);
    }

    #[test]
    fn the_fd_data_phase_shortens_the_frame_as_busload_says() {
        let w = Wire::new(FD_1_5, Stuffing::WorstCase);
        // 34 nominal bits at 1 Mbit/s + 113 data bits at 5 Mbit/s.
        assert_eq!(w.frame_time_ns(8), 34 * US + 22_600);
        // Without dynamic stuffing: 30 + 96 bits.
        assert_eq!(
            Wire::new(FD_1_5, Stuffing::None).frame_time_ns(8),
            30 * US + 19_200
        );
        // Still two frames of 56.6 us per 50 us period at 20 kHz: a backlog.
        let mut w = Wire::with_nodes(FD_1_5, Stuffing::WorstCase, 2, 256);
        let pending = stream(&mut w, 50 * US, 50);
        assert!(pending.windows(2).all(|w| w[1] > w[0]), "{pending:?}");
        // 7 kHz (the budget's FD limit is about 7.1 kHz at 80 %) drains:
        // 113.2 us of frames per 142.9 us.
        let mut w = Wire::with_nodes(FD_1_5, Stuffing::WorstCase, 2, 256);
        assert!(stream(&mut w, 142_857, 100).iter().all(|&p| p == 1));
    }

    #[test]
    fn a_virtual_wire_takes_no_time_but_keeps_the_order() {
        let mut w = Wire::new(Bitrate::Virtual, Stuffing::WorstCase);
        w.submit(0, 7, frame(0x102, 0)).expect("room");
        w.submit(1, 7, frame(0x101, 0)).expect("room");
        let got: Vec<_> = drain(&mut w, 7)
            .iter()
            .map(|t| (t.frame.id, t.start_ns, t.end_ns))
            .collect();
        assert_eq!(got, [(0x101, 7, 7), (0x102, 7, 7)]);
    }
}
