//! `EmuCommand` and `DaemonStatus` handling: load, grid sag and frequency
//! step reach the plant before the next sample; a value the plant refuses is
//! counted and changes nothing; fault selectors are counted, the
//! overvoltage trip gates the PWM and reports `fault`; a `DaemonStatus` in
//! state `shutdown` stops the run. The test thread plays the controller by hand.

mod common;

use std::sync::atomic::AtomicBool;
use std::thread;

use common::*;
use vsc_bus::{Bus, LoopbackBus, monotonic_ns};
use vsc_emu::{EmuClock, EmuError, Emulator};
use vsc_plant::Load;
use vsc_proto::{
    Counter, DaemonState, DaemonStatus, Duty, EmuCommand, EmuFault, Faults, Message, StageState,
    decode, encode,
};

#[test]
fn commands_act_on_the_plant_and_shutdown_stops_the_run() {
    let cfg = example2();
    let mut ecfg = emu_config(&cfg, EmuClock::Lockstep, 1_000_000_000);
    ecfg.status_period_ns = 1_000_000; // every 20 periods
    let mut emu = Emulator::new(&ecfg).expect("valid");
    let (mut emu_bus, mut peer) = LoopbackBus::pair(64);
    let runner = thread::spawn(move || {
        let stats = emu.run_periods(&mut emu_bus, &AtomicBool::new(false), 1_000);
        // Kept open: the answer to the last sample may still be in flight.
        (emu, stats, emu_bus)
    });

    let sag = EmuCommand {
        load_connect: true,
        load_resistance: 100.0,
        grid_sag: 0.2,
        freq_step: 1.0,
        ..EmuCommand::default()
    };
    let script = |k: u64| -> Option<Message> {
        Some(match k {
            9 => Message::EmuCommand(sag),
            19 => Message::EmuCommand(EmuCommand {
                // Zero frames: counted and flagged, the sample stream
                // stays whole (tests/faults.rs covers the drop itself).
                fault: EmuFault::DropSamples,
                fault_param: 0,
                ..sag
            }),
            29 => Message::EmuCommand(EmuCommand {
                load_resistance: 0.5, // below the plant's 1 ohm minimum
                ..sag
            }),
            39 => Message::EmuCommand(EmuCommand {
                fault: EmuFault::OvervoltageTrip,
                ..sag
            }),
            59 => Message::DaemonStatus(DaemonStatus {
                state: DaemonState::Shutdown,
                ..DaemonStatus::default()
            }),
            _ => return None,
        })
    };
    let (mut cmd_counter, mut duty_counter) = (Counter::ZERO, Counter::ZERO);
    let mut samples = Vec::new();
    let mut status = Vec::new();
    while let Some(rx) = peer
        .recv_until(monotonic_ns() + 2_000_000_000)
        .expect("emulator end open")
    {
        match decode(&rx.frame, BASE) {
            Ok(Message::Samples(s)) => {
                let k = samples.len() as u64;
                samples.push(s);
                if let Some(m) = script(k) {
                    peer.send(&encode(&m, cmd_counter, BASE).frame)
                        .expect("room");
                    cmd_counter = cmd_counter.next();
                }
                let d = Duty {
                    modulation: 0.0,
                    pwm_enable: true,
                    sample_counter: Counter::new(rx.frame.counter()).expect("valid counter"),
                };
                peer.send(&encode(&d, duty_counter, BASE).frame)
                    .expect("room");
                duty_counter = duty_counter.next();
            }
            Ok(Message::StageStatus(st)) => status.push((samples.len(), st)),
            other => panic!("unexpected frame from the stage: {other:?}"),
        }
        if samples.len() == 60 {
            break;
        }
    }
    let (emu, stats, _emu_bus) = runner.join().expect("emulator thread");
    let stats = stats.expect("loopback ok");

    // The shutdown sent before the answer to sample 59 ends the run there.
    assert_eq!(stats.periods, 60);
    let st = emu.plant().state();
    assert!(
        (st.grid_scale - 0.8).abs() < 1e-12,
        "grid scale {}",
        st.grid_scale
    );
    assert!((st.f_hz - 51.0).abs() < 1e-9, "grid frequency {}", st.f_hz);
    assert_eq!(st.load, Load::Resistor { ohm: 100.0 });
    assert_eq!(stats.commands_applied, 3);
    assert_eq!(stats.commands_rejected, 1);
    assert_eq!(stats.fault_commands[EmuFault::None.raw() as usize], 2);
    assert_eq!(
        stats.fault_commands[EmuFault::DropSamples.raw() as usize],
        1
    );
    assert_eq!(
        stats.fault_commands[EmuFault::OvervoltageTrip.raw() as usize],
        1
    );
    assert!(
        emu.faults()
            .contains(Faults::OVERVOLTAGE | Faults::EMU_INJECTED)
    );
    // Grid sag visible in the samples: peak |v_s| after the command is 0.8 of before.
    let peak = |r: std::ops::Range<usize>| {
        samples[r]
            .iter()
            .map(|s| s.v_s.abs())
            .fold(0.0f64, f64::max)
    };
    assert!(peak(10..60) < 0.8 * 325.3 + 1.0);
    // PWM on (Duty enable) until the trip, off after it; the fault flag follows.
    assert!(samples[20].pwm_active && samples[39].pwm_active);
    assert!(samples[40..].iter().all(|s| !s.pwm_active && s.stage_fault));
    // An injected test fault is not one the stage detects: only
    // StageStatus's emu_injected says it is active.
    assert!(
        !samples[5].stage_fault && !samples[25].stage_fault,
        "injected fault flag"
    );
    // StageStatus every 20 periods, reporting running, then fault.
    let states: Vec<_> = status.iter().map(|(k, s)| (*k, s.state)).collect();
    assert_eq!(states.first(), Some(&(1, StageState::Standby)));
    assert!(states.contains(&(21, StageState::Running)));
    assert!(states.contains(&(41, StageState::Fault)));
}

#[test]
fn zero_watchdog_timeout_is_refused() {
    let mut ecfg = emu_config(&example2(), EmuClock::Realtime, 0);
    assert_eq!(Emulator::new(&ecfg).err(), Some(EmuError::ZeroPwmTimeout));
    ecfg.pwm_timeout_ns = 1;
    ecfg.vo0_v = -1.0;
    assert!(matches!(Emulator::new(&ecfg), Err(EmuError::Plant(_))));
}
