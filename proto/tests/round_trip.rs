//! Codec round trip over the full physical ranges, saturation, and decoder
//! robustness on arbitrary input.

use proptest::prelude::*;
use vsc_proto::layout::{
    SignalDef, daemon_status, duty, emu_command, reference, samples, stage_report, stage_status,
};
use vsc_proto::{
    CanBase, Counter, DaemonState, DaemonStatus, DecodeError, Duty, EmuCommand, EmuFault, Faults,
    Frame, Message, MsgKind, Reference, Samples, StageReport, StageState, StageStatus,
    crc::e2e_crc, decode, encode,
};

fn range(s: &SignalDef) -> std::ops::RangeInclusive<f64> {
    s.min..=s.max
}

fn close(s: &SignalDef, got: f64, want: f64) -> bool {
    // Half a step, plus float noise of the scale multiplication.
    (got - want).abs() <= s.half_step() * (1.0 + 1e-9)
}

fn counter() -> impl Strategy<Value = Counter> {
    (0u8..=14).prop_map(|c| Counter::new(c).unwrap_or_default())
}

fn base() -> impl Strategy<Value = CanBase> {
    (0u16..=0x7DF).prop_map(|b| CanBase::new(b).unwrap_or_default())
}

fn select<T: Copy + std::fmt::Debug + 'static>(all: &'static [T]) -> impl Strategy<Value = T> {
    proptest::sample::select(all)
}

fn decoded(f: &Frame, base: CanBase) -> Message {
    match decode(f, base) {
        Ok(m) => m,
        Err(e) => panic!("own frame does not decode: {e}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn samples_round_trip(
        v_s in range(&samples::V_S), i_s in range(&samples::I_S), v_o in range(&samples::V_O),
        pwm_active: bool, stage_fault: bool, c in counter(), b in base(),
    ) {
        let s = Samples { v_s, i_s, v_o, pwm_active, stage_fault };
        let e = encode(&s, c, b);
        prop_assert!(!e.saturated.any());
        prop_assert_eq!(e.frame.id, b.get());
        prop_assert_eq!(e.frame.counter(), c.get());
        let Message::Samples(d) = decoded(&e.frame, b) else { panic!("kind") };
        prop_assert!(close(&samples::V_S, d.v_s, v_s), "v_s {} -> {}", v_s, d.v_s);
        prop_assert!(close(&samples::I_S, d.i_s, i_s), "i_s {} -> {}", i_s, d.i_s);
        prop_assert!(close(&samples::V_O, d.v_o, v_o), "v_o {} -> {}", v_o, d.v_o);
        prop_assert_eq!((d.pwm_active, d.stage_fault), (pwm_active, stage_fault));
    }

    #[test]
    fn duty_round_trip(m in range(&duty::MODULATION), pwm_enable: bool, echo in counter(), c in counter(), b in base()) {
        let d = Duty { modulation: m, pwm_enable, sample_counter: echo };
        let e = encode(&d, c, b);
        prop_assert!(!e.saturated.any());
        let Message::Duty(got) = decoded(&e.frame, b) else { panic!("kind") };
        prop_assert!(close(&duty::MODULATION, got.modulation, m), "{} -> {}", m, got.modulation);
        prop_assert!(got.modulation.abs() <= 1.0 + 1e-12);
        prop_assert_eq!((got.pwm_enable, got.sample_counter), (pwm_enable, echo));
    }

    #[test]
    fn status_round_trip_is_exact(
        ss in select(StageState::ALL), ds in select(DaemonState::ALL),
        bits: u16, a: u16, z: u16, c in counter(), b in base(),
    ) {
        let faults = Faults::from_bits_truncate(bits);
        let st = StageStatus { state: ss, faults, duty_rx_errors: a, stale_duty: z };
        prop_assert_eq!(decoded(&encode(&st, c, b).frame, b), Message::StageStatus(st));
        let dm = DaemonStatus { state: ds, faults, sample_rx_errors: a, deadline_misses: z };
        prop_assert_eq!(decoded(&encode(&dm, c, b).frame, b), Message::DaemonStatus(dm));
    }

    #[test]
    fn emu_command_round_trip(
        load_connect: bool, r in range(&emu_command::LOAD_RESISTANCE),
        sag in range(&emu_command::GRID_SAG), df in range(&emu_command::FREQ_STEP),
        fault in select(EmuFault::ALL), fault_param: u16, c in counter(), b in base(),
    ) {
        let m = EmuCommand { load_connect, load_resistance: r, grid_sag: sag, freq_step: df, fault, fault_param };
        let e = encode(&m, c, b);
        prop_assert!(!e.saturated.any());
        let Message::EmuCommand(d) = decoded(&e.frame, b) else { panic!("kind") };
        prop_assert!(close(&emu_command::LOAD_RESISTANCE, d.load_resistance, r));
        prop_assert!(close(&emu_command::GRID_SAG, d.grid_sag, sag));
        prop_assert!(close(&emu_command::FREQ_STEP, d.freq_step, df));
        prop_assert_eq!((d.load_connect, d.fault, d.fault_param), (load_connect, fault, fault_param));
    }

    #[test]
    fn stage_report_round_trip(
        pwm_active: bool, stage_fault: bool, pll_locked: bool, ref_timeout: bool,
        v_o in range(&stage_report::V_O), v1 in range(&stage_report::V1),
        f in range(&stage_report::GRID_FREQ), ip in range(&stage_report::IS_PEAK),
        c in counter(), b in base(),
    ) {
        let r = StageReport { pwm_active, stage_fault, pll_locked, ref_timeout, v_o, v1, grid_freq_hz: f, is_peak: ip };
        let e = encode(&r, c, b);
        prop_assert!(!e.saturated.any());
        prop_assert_eq!(e.frame.id, b.get() + 0x02);
        prop_assert_eq!(e.frame.counter(), c.get());
        let Message::StageReport(d) = decoded(&e.frame, b) else { panic!("kind") };
        prop_assert!(close(&stage_report::V_O, d.v_o, v_o), "v_o {} -> {}", v_o, d.v_o);
        prop_assert!(close(&stage_report::V1, d.v1, v1), "v1 {} -> {}", v1, d.v1);
        prop_assert!(close(&stage_report::GRID_FREQ, d.grid_freq_hz, f), "grid_freq {} -> {}", f, d.grid_freq_hz);
        prop_assert!(close(&stage_report::IS_PEAK, d.is_peak, ip), "is_peak {} -> {}", ip, d.is_peak);
        prop_assert_eq!(
            (d.pwm_active, d.stage_fault, d.pll_locked, d.ref_timeout),
            (pwm_active, stage_fault, pll_locked, ref_timeout)
        );
    }

    #[test]
    fn reference_round_trip(
        ip in range(&reference::IP_REF), iq in range(&reference::IQ_REF), enable: bool,
        echo in counter(), c in counter(), b in base(),
    ) {
        let r = Reference { report_counter: echo, ip_ref: ip, iq_ref: iq, enable };
        let e = encode(&r, c, b);
        prop_assert!(!e.saturated.any());
        prop_assert_eq!(e.frame.id, b.get() + 0x03);
        let Message::Reference(d) = decoded(&e.frame, b) else { panic!("kind") };
        prop_assert!(close(&reference::IP_REF, d.ip_ref, ip), "ip_ref {} -> {}", ip, d.ip_ref);
        prop_assert!(close(&reference::IQ_REF, d.iq_ref, iq), "iq_ref {} -> {}", iq, d.iq_ref);
        prop_assert_eq!((d.report_counter, d.enable), (echo, enable));
    }

    /// Out-of-range and NaN inputs saturate to the nearest limit and are flagged.
    #[test]
    fn out_of_range_saturates_and_is_flagged(
        over in 1e-6f64..1e9, side: bool, nan: bool,
    ) {
        let s = samples::V_O;
        let value = if nan { f64::NAN } else if side { s.max + over } else { s.min - over };
        let e = encode(&Samples { v_o: value, ..Samples::default() }, Counter::ZERO, CanBase::DEFAULT);
        prop_assert!(e.saturated.contains(&samples::V_O));
        prop_assert!(!e.saturated.contains(&samples::V_S));
        let Message::Samples(d) = decoded(&e.frame, CanBase::DEFAULT) else { panic!("kind") };
        let want = if nan { 0.0 } else if side { s.max } else { s.min };
        prop_assert!(close(&s, d.v_o, want), "{} -> {}", value, d.v_o);

        let m = if nan { f64::NAN } else if side { 1.0 + over } else { -1.0 - over };
        let e = encode(&Duty { modulation: m, ..Duty::default() }, Counter::ZERO, CanBase::DEFAULT);
        prop_assert!(e.saturated.contains(&duty::MODULATION));
        let Message::Duty(d) = decoded(&e.frame, CanBase::DEFAULT) else { panic!("kind") };
        let want = if nan { 0.0 } else if side { 1.0 } else { -1.0 };
        prop_assert!(close(&duty::MODULATION, d.modulation, want));

        // A signal with an offset: NaN goes to its minimum (30 Hz, nearest 0).
        let g = stage_report::GRID_FREQ;
        let hz = if nan { f64::NAN } else if side { g.max + over } else { g.min - over };
        let e = encode(&StageReport { grid_freq_hz: hz, ..StageReport::default() }, Counter::ZERO, CanBase::DEFAULT);
        prop_assert!(e.saturated.contains(&g));
        prop_assert!(!e.saturated.contains(&stage_report::IS_PEAK));
        let Message::StageReport(d) = decoded(&e.frame, CanBase::DEFAULT) else { panic!("kind") };
        let want = if side && !nan { g.max } else { g.min };
        prop_assert!(close(&g, d.grid_freq_hz, want), "{} -> {}", hz, d.grid_freq_hz);
    }

    /// Arbitrary ids, lengths and bytes: decode returns, never panics.
    #[test]
    fn decode_never_panics(id: u16, len: u8, data: [u8; 8], b in base()) {
        let _ = decode(&Frame { id, len, data }, b);
    }

    /// Arbitrary payloads made CRC-valid: decode either accepts them or names a
    /// bad value; and whatever it accepts re-encodes to the very same frame.
    #[test]
    fn valid_crc_payloads_decode_and_re_encode_bit_exactly(
        k in select(&MsgKind::ALL), data: [u8; 8], c in counter(), b in base(),
    ) {
        let def = k.def();
        let mut word = u64::from_le_bytes(data) & !def.reserved_mask();
        word = (word & !0xF00) | (u64::from(c.get()) << 8);
        let mut bytes = word.to_le_bytes();
        bytes[0] = e2e_crc(def.data_id, &bytes[1..]);
        let f = Frame { id: b.id(k), len: def.len, data: bytes };
        match decode(&f, b) {
            Ok(m) => {
                prop_assert_eq!(m.kind(), k);
                let again = encode(&m, c, b);
                prop_assert!(!again.saturated.any());
                prop_assert_eq!(again.frame, f);
            }
            Err(DecodeError::InvalidValue { kind, signal, raw }) => {
                prop_assert_eq!(kind, k);
                let s = def.signal(signal).expect("named signal exists");
                prop_assert!(i64::from(raw) < s.raw_min || i64::from(raw) > s.raw_max
                    || (!s.values.is_empty() && !s.values.iter().any(|v| i64::from(v.0) == i64::from(raw))));
            }
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }
}

#[test]
fn the_paper_operating_point_round_trips() {
    // 230 V rms grid peak, 1.5 kVA line current peak, 400 V bus (paper Table 1).
    let s = Samples {
        v_s: 325.27,
        i_s: 9.22,
        v_o: 400.0,
        pwm_active: true,
        stage_fault: false,
    };
    let f = encode(&s, Counter::ZERO, CanBase::DEFAULT).frame;
    let Message::Samples(d) = decoded(&f, CanBase::DEFAULT) else {
        panic!("kind")
    };
    assert!((d.v_s - 325.27).abs() <= 0.01 + 1e-9);
    assert!((d.i_s - 9.22).abs() <= 0.001 + 1e-9);
    assert_eq!(d.v_o, 400.0);
    // And the heartbeats' state survive.
    let st = StageStatus {
        state: StageState::Running,
        ..StageStatus::default()
    };
    let f = encode(&st, Counter::ZERO, CanBase::DEFAULT).frame;
    assert_eq!(decoded(&f, CanBase::DEFAULT), Message::StageStatus(st));
    assert_eq!(stage_status::STATE.get_raw(u64::from_le_bytes(f.data)), 3);
    assert_eq!(daemon_status::STATE.start, 12);
}
