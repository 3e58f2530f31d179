//! The emulated power stage and a controller over a real vcan interface, in
//! lockstep: `vsc-emu`'s [`Emulator`] on one `SocketCanBus`, design example
//! 2's tick (the daemon's controller and supervisor) on another, 0.5 s of plant time with the paper's 960 W
//! load connected at 0.25 s by an `EmuCommand` frame.
//!
//! Checks: every `Samples` frame equals, bit for bit, the bus-free
//! reference loop's (so the kernel path changes nothing); the bus voltage is
//! regulated to 400 V +- 2 % under load; the emulator thread allocates
//! nothing after its first periods (SocketCAN send/recv included); the kernel
//! receive timestamps keep the frame order and are the arrival time, not the
//! read time. Prints the lockstep rate (periods/s).
//!
//! Needs vcan: built only with `--features vcan`; run by `cargo xtask vcan`.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::thread;

use vsc_bus::{SocketCanBus, SocketCanOptions, monotonic_ns};
use vsc_emu::alloc_count::{CountingAlloc, allocations_on_this_thread};
use vsc_emu::testing::{PeerConfig, PeerEvent, reference_frames, run_controller_peer};
use vsc_emu::{EmuClock, EmuConfig, Emulator};
use vsc_plant::{Fidelity, PAPER_LOAD_OHM};
use vsc_proto::{CanBase, EmuCommand, MsgKind};
use vsc_vcan_tests::iface;

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Plant time simulated \[s\].
const DURATION_S: f64 = 0.5;
/// Load connection time \[s\].
const CONNECT_S: f64 = 0.25;

fn example2() -> vsc_config::SimConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/example2.toml");
    let mut cfg = vsc_config::load_file(&path).unwrap_or_else(|e| panic!("{e}"));
    cfg.plant.fidelity = Fidelity::Switched;
    cfg
}

fn open(base: CanBase, kinds: &[MsgKind]) -> SocketCanBus {
    let opts = SocketCanOptions {
        accept_ids: kinds.iter().map(|&k| base.id(k)).collect(),
        ..SocketCanOptions::default()
    };
    SocketCanBus::open(&iface(), &opts).unwrap_or_else(|e| panic!("opening {}: {e}", iface()))
}

#[test]
fn emulator_and_controller_regulate_in_lockstep_over_vcan() {
    // Away from the ids the other vcan tests use.
    let base = CanBase::new(0x400).expect("valid base");
    let cfg = example2();
    let ts = cfg.plant.sampling_period_s();
    let n = (DURATION_S / ts).round() as u64;
    let events = vec![PeerEvent {
        at_sample: (CONNECT_S / ts).round() as u64,
        cmd: EmuCommand {
            load_connect: true,
            load_resistance: PAPER_LOAD_OHM,
            ..EmuCommand::default()
        },
    }];

    let mut emu_bus = open(
        base,
        &[MsgKind::Duty, MsgKind::DaemonStatus, MsgKind::EmuCommand],
    );
    let mut peer_bus = open(base, &[MsgKind::Samples, MsgKind::StageStatus]);
    println!(
        "vcan lockstep on {}: rcvbuf {} B",
        iface(),
        emu_bus.stats().rcvbuf_bytes
    );

    let mut peer_cfg = PeerConfig::new(base, n);
    peer_cfg.events = events.clone();
    let mut ctl = cfg.tick().expect("valid controller");
    let peer = thread::spawn(move || {
        let log = run_controller_peer(&mut peer_bus, &mut ctl, &peer_cfg);
        (log, peer_bus.stats())
    });

    let mut ecfg = EmuConfig::new(cfg.plant);
    ecfg.vo0_v = cfg.scenario.as_ref().map_or(ecfg.vo0_v, |s| s.vo_init_v);
    ecfg.base = base;
    ecfg.clock = EmuClock::Lockstep;
    // TCG can stall for many milliseconds: lockstep must not time out.
    ecfg.pwm_timeout_ns = 5_000_000_000;
    let mut emu = Emulator::new(&ecfg).expect("valid emulator");
    let stop = AtomicBool::new(false);
    let run = |emu: &mut Emulator, bus: &mut SocketCanBus, periods| {
        emu.run_periods(bus, &stop, periods)
            .unwrap_or_else(|e| panic!("emulator on {}: {e}", iface()))
    };
    run(&mut emu, &mut emu_bus, 10);
    let before = allocations_on_this_thread();
    let stats = run(&mut emu, &mut emu_bus, n - 10);
    let allocations = allocations_on_this_thread() - before;
    let (log, peer_stats) = peer.join().expect("peer thread");
    let log = log.unwrap_or_else(|e| panic!("peer on {}: {e}", iface()));

    let wall_s = stats.wall_ns as f64 * 1e-9;
    println!(
        "vcan lockstep: {} periods in {wall_s:.2} s = {:.0} periods/s ({:.1} us/period); \
         emu {stats:?}; emu bus {:?}; peer bus {peer_stats:?}",
        stats.periods,
        stats.periods as f64 / wall_s,
        wall_s * 1e6 / stats.periods as f64,
        emu_bus.stats()
    );
    assert!(
        log.completed,
        "peer saw {} of {n} samples",
        log.frames.len()
    );
    assert_eq!(allocations, 0, "the emulator thread allocated during run");
    assert_eq!((stats.periods, stats.samples_sent), (n, n));
    assert_eq!((stats.duty_ok, stats.duty_bad, stats.stale_duty), (n, 0, 0));
    assert_eq!(stats.pwm_timeouts, 0);
    assert_eq!(stats.commands_applied, 1);
    // StageStatus at 100 Hz reached the peer too.
    assert_eq!(log.other_frames, stats.status_sent);
    assert_eq!(emu_bus.stats().error_frames, 0);

    // Bit-exact against the bus-free reference.
    let vo0 = ecfg.vo0_v;
    let mut ref_ctl = cfg.tick().expect("valid controller");
    let reference =
        reference_frames(&cfg.plant, vo0, base, &mut ref_ctl, &events, n).expect("valid plant");
    let first_diff = log.frames.iter().zip(&reference).position(|(a, b)| a != b);
    assert_eq!(
        first_diff, None,
        "vcan lockstep diverges from the reference"
    );

    // Regulation under the 960 W load.
    let i = |t: f64| (t / ts).round() as usize;
    let w = &log.v_o[i(0.4)..i(0.5)];
    let mean = w.iter().sum::<f64>() / w.len() as f64;
    let dip = 400.0
        - log.v_o[i(CONNECT_S)..i(0.4)]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
    println!("vcan lockstep: mean v_o under load {mean:.2} V, dip after the step {dip:.1} V");
    assert!(
        (mean - 400.0).abs() < 8.0,
        "mean v_o {mean} V outside 400 V +- 2 %"
    );
    assert!(dip > 5.0, "the load step must show: dip {dip} V");

    // Kernel timestamps converted to CLOCK_MONOTONIC keep the frame order
    // (frames here are >= 15 us apart; the conversion error is ~1 us).
    let worst = log
        .t_rx_ns
        .windows(2)
        .map(|p| p[0].saturating_sub(p[1]))
        .max()
        .unwrap_or(0);
    println!("vcan lockstep: worst t_rx inversion {worst} ns");
    assert!(
        worst < 10_000,
        "receive timestamps out of order by {worst} ns"
    );
}

/// The receive time is the kernel's arrival stamp, not the time of the read:
/// with the read held back 2 ms it still lies just after the send.
#[test]
fn receive_timestamps_are_the_kernel_arrival_time() {
    const N: usize = 200;
    const HOLD_NS: u64 = 2_000_000;
    let base = CanBase::new(0x400).expect("valid base");
    let mut tx = open(base, &[MsgKind::DaemonStatus]);
    let mut rx = open(base, &[MsgKind::Duty]);
    let frame =
        vsc_proto::encode(&vsc_proto::Duty::default(), vsc_proto::Counter::ZERO, base).frame;
    let (mut after_send, mut before_read) = (Vec::with_capacity(N), Vec::with_capacity(N));
    for _ in 0..N {
        let t_send = monotonic_ns();
        vsc_bus::Bus::send(&mut tx, &frame).expect("send");
        std::thread::sleep(std::time::Duration::from_nanos(HOLD_NS));
        let got = vsc_bus::Bus::recv_until(&mut rx, t_send + 2_000_000_000)
            .expect("recv")
            .expect("frame within 2 s");
        let t_read = monotonic_ns();
        assert_eq!(got.frame, frame);
        assert!(got.t_rx_ns <= t_read, "timestamp after the read");
        after_send.push(got.t_rx_ns as i64 - t_send as i64);
        before_read.push(t_read as i64 - got.t_rx_ns as i64);
    }
    after_send.sort_unstable();
    before_read.sort_unstable();
    let (a_med, b_med) = (after_send[N / 2], before_read[N / 2]);
    println!(
        "rx timestamps: t_rx - t_send min {} median {a_med} max {} ns; \
         t_read - t_rx min {} median {b_med} ns",
        after_send[0],
        after_send[N - 1],
        before_read[0]
    );
    // vcan delivers inside the send call: the stamp is taken then.
    assert!(after_send[0] > -10_000, "stamped before the send");
    assert!(a_med < 1_000_000, "median stamp {a_med} ns after the send");
    // ... and the read, 2 ms later, does not move it. Not every frame: the
    // emulated guest sometimes runs the delivery (and takes the stamp) a
    // millisecond or more after the send, so judge the bulk, not the minimum.
    let p10 = before_read[N / 10];
    assert!(
        p10 >= HOLD_NS as i64 - 1_000_000,
        "10th percentile {p10} ns"
    );
    assert!(b_med >= HOLD_NS as i64 - 100_000, "median {b_med} ns");
}

/// CAN id base of the two-process test (the `vsc-emu` binary's `--base`).
pub const PROCESS_TEST_BASE: u16 = 0x500;

/// Controller half of the two-process test `cargo xtask vcan` runs against
/// the `vsc-emu` binary (`--clock lockstep --config config/example2.toml
/// --base 0x500`, started after this one): 0.3 s of plant time must be
/// exactly the reference loop's and regulated to 400 V +- 2 %. Ignored in a
/// plain run, which has no emulator process on the bus.
#[test]
#[ignore = "needs a vsc-emu process on the bus; cargo xtask vcan runs it"]
fn controller_process_drives_the_vsc_emu_binary() {
    const N: u64 = 6_000;
    let base = CanBase::new(PROCESS_TEST_BASE).expect("valid base");
    let cfg = example2();
    let mut bus = open(base, &[MsgKind::Samples, MsgKind::StageStatus]);
    let mut ctl = cfg.tick().expect("valid controller");
    let mut pc = PeerConfig::new(base, N);
    // The emulator process starts after this one.
    pc.idle_timeout_ns = 30_000_000_000;
    let t0 = monotonic_ns();
    let log = run_controller_peer(&mut bus, &mut ctl, &pc).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "controller process: {} samples, {} StageStatus, {:.2} s",
        log.frames.len(),
        log.other_frames,
        (monotonic_ns() - t0) as f64 * 1e-9
    );
    assert!(log.completed, "saw {} of {N} samples", log.frames.len());
    let vo0 = cfg.scenario.as_ref().expect("scenario").vo_init_v;
    let mut ref_ctl = cfg.tick().expect("valid controller");
    let reference =
        reference_frames(&cfg.plant, vo0, base, &mut ref_ctl, &[], N).expect("valid plant");
    let first_diff = log.frames.iter().zip(&reference).position(|(a, b)| a != b);
    assert_eq!(
        first_diff, None,
        "the vsc-emu process diverges from the reference"
    );
    let ts = cfg.plant.sampling_period_s();
    let w = &log.v_o[(0.2 / ts) as usize..];
    let mean = w.iter().sum::<f64>() / w.len() as f64;
    println!("controller process: mean v_o over [0.2, 0.3] s {mean:.2} V");
    assert!((mean - 400.0).abs() < 8.0, "mean v_o {mean} V");
}
