//! Encode typed messages into E2E-protected frames and decode them back.
//!
//! `encode` never fails and never panics: values outside a signal's
//! `[min, max]` (or NaN) are saturated and reported in [`Saturation`].
//! `decode` checks, in this order: the id belongs to the message set under the
//! base, the length is the message's, the E2E CRC, the counter nibble (15 is
//! invalid), then every raw value against its range / value table. Reserved
//! bits are sent as 0 and ignored on receipt, so a newer sender may use them.
//!
//! Neither allocates; both are a few shifts per signal plus a 9-byte table CRC.

use crate::crc::e2e_crc;
use crate::frame::{CanBase, Counter, Frame};
use crate::layout::{
    COUNTER, FAULTS_START, MsgKind, SignalDef, daemon_status, duty, emu_command, reference,
    samples, stage_report, stage_status,
};
use crate::msg::{
    DaemonState, DaemonStatus, Duty, EmuCommand, EmuFault, Faults, Message, Reference, Samples,
    StageReport, StageState, StageStatus,
};

/// Which signals were saturated on encode: bit `n` set = the signal that
/// starts at bit `n` of its message was clamped (or was NaN).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Saturation(u64);

impl Saturation {
    /// Nothing saturated.
    pub const NONE: Saturation = Saturation(0);

    /// Some signal was saturated.
    #[inline]
    pub const fn any(self) -> bool {
        self.0 != 0
    }

    /// `signal` (of the encoded message) was saturated.
    #[inline]
    pub const fn contains(self, signal: &SignalDef) -> bool {
        self.0 & (1 << signal.start) != 0
    }

    /// Raw mask, bit = start bit of a saturated signal.
    #[inline]
    pub const fn bits(self) -> u64 {
        self.0
    }

    #[inline]
    fn mark(&mut self, signal: &SignalDef, saturated: bool) {
        self.0 |= u64::from(saturated) << signal.start;
    }
}

/// Result of [`encode`]: the frame and what had to be saturated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Encoded {
    /// The frame to send.
    pub frame: Frame,
    /// Saturated signals (empty in normal operation).
    pub saturated: Saturation,
}

/// Why a frame was not decoded. Small and `Copy` for the real-time path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The id is not one of the message set under this base.
    #[error("CAN id {id:#05x} is not a vsc message under base {base:#05x}")]
    UnknownId {
        /// Received id.
        id: u16,
        /// Configured base.
        base: u16,
    },
    /// The data length is not the message's.
    #[error("{kind} frame has length {len}, expected {expected}")]
    BadLength {
        /// Message kind (from the id).
        kind: MsgKind,
        /// Received length.
        len: u8,
        /// The message's length.
        expected: u8,
    },
    /// The E2E CRC does not match.
    #[error("{kind} frame CRC {received:#04x} does not match computed {computed:#04x}")]
    BadCrc {
        /// Message kind.
        kind: MsgKind,
        /// CRC byte in the frame.
        received: u8,
        /// CRC over the data ID and payload.
        computed: u8,
    },
    /// The alive counter nibble is 15.
    #[error("{kind} frame alive counter {counter} is outside 0..=14")]
    BadCounter {
        /// Message kind.
        kind: MsgKind,
        /// Received counter nibble.
        counter: u8,
    },
    /// A signal's raw value is outside its range or value table.
    #[error("{kind}.{signal} raw value {raw} is out of range")]
    InvalidValue {
        /// Message kind.
        kind: MsgKind,
        /// DBC signal name.
        signal: &'static str,
        /// Raw (sign-extended) value.
        raw: i32,
    },
}

mod sealed {
    pub trait Sealed {}
}

/// A message that [`encode`] accepts: the seven message structs and [`Message`].
pub trait Encode: sealed::Sealed {
    /// The message kind.
    fn kind(&self) -> MsgKind;
    /// Packs the signals (not CRC and counter) into the frame word.
    #[doc(hidden)]
    fn pack(&self, word: &mut u64, sat: &mut Saturation);
}

#[inline]
fn put_phys(word: &mut u64, sat: &mut Saturation, def: &SignalDef, value: f64) {
    let (raw, saturated) = def.raw_from_phys(value);
    def.put_raw(word, raw);
    sat.mark(def, saturated);
}

#[inline]
fn put_bool(word: &mut u64, def: &SignalDef, value: bool) {
    def.put_raw(word, i64::from(value));
}

#[inline]
fn get_checked(kind: MsgKind, word: u64, def: &SignalDef) -> Result<i64, DecodeError> {
    let raw = def.get_raw(word);
    if raw < def.raw_min || raw > def.raw_max {
        return Err(DecodeError::InvalidValue {
            kind,
            signal: def.name,
            // Signals are at most 16 bits wide: the cast is exact.
            raw: raw as i32,
        });
    }
    Ok(raw)
}

#[inline]
fn get_phys(kind: MsgKind, word: u64, def: &SignalDef) -> Result<f64, DecodeError> {
    get_checked(kind, word, def).map(|raw| def.phys_from_raw(raw))
}

#[inline]
fn get_bool(word: u64, def: &SignalDef) -> bool {
    def.get_raw(word) != 0
}

#[inline]
fn get_u16(word: u64, def: &SignalDef) -> u16 {
    // 16-bit unsigned signals: the cast is exact.
    def.get_raw(word) as u16
}

#[inline]
fn invalid(kind: MsgKind, def: &SignalDef, raw: i64) -> DecodeError {
    DecodeError::InvalidValue {
        kind,
        signal: def.name,
        raw: raw as i32,
    }
}

#[inline]
fn put_faults(word: &mut u64, faults: Faults) {
    *word |= u64::from(faults.bits() & Faults::KNOWN) << FAULTS_START;
}

#[inline]
fn get_faults(word: u64) -> Faults {
    // The 16 bits after FAULTS_START; the cast keeps exactly those.
    Faults::from_bits_truncate((word >> FAULTS_START) as u16)
}

impl sealed::Sealed for Samples {}
impl Encode for Samples {
    fn kind(&self) -> MsgKind {
        MsgKind::Samples
    }
    #[inline]
    fn pack(&self, w: &mut u64, sat: &mut Saturation) {
        put_bool(w, &samples::PWM_ACTIVE, self.pwm_active);
        put_bool(w, &samples::STAGE_FAULT, self.stage_fault);
        put_phys(w, sat, &samples::V_S, self.v_s);
        put_phys(w, sat, &samples::I_S, self.i_s);
        put_phys(w, sat, &samples::V_O, self.v_o);
    }
}

impl Samples {
    #[inline]
    fn unpack(w: u64) -> Result<Self, DecodeError> {
        let k = MsgKind::Samples;
        Ok(Samples {
            v_s: get_phys(k, w, &samples::V_S)?,
            i_s: get_phys(k, w, &samples::I_S)?,
            v_o: get_phys(k, w, &samples::V_O)?,
            pwm_active: get_bool(w, &samples::PWM_ACTIVE),
            stage_fault: get_bool(w, &samples::STAGE_FAULT),
        })
    }
}

impl sealed::Sealed for Duty {}
impl Encode for Duty {
    fn kind(&self) -> MsgKind {
        MsgKind::Duty
    }
    #[inline]
    fn pack(&self, w: &mut u64, sat: &mut Saturation) {
        duty::SAMPLE_COUNTER.put_raw(w, i64::from(self.sample_counter.get()));
        put_phys(w, sat, &duty::MODULATION, self.modulation);
        put_bool(w, &duty::PWM_ENABLE, self.pwm_enable);
    }
}

impl Duty {
    #[inline]
    fn unpack(w: u64) -> Result<Self, DecodeError> {
        let k = MsgKind::Duty;
        let echo = get_checked(k, w, &duty::SAMPLE_COUNTER)?;
        Ok(Duty {
            modulation: get_phys(k, w, &duty::MODULATION)?,
            pwm_enable: get_bool(w, &duty::PWM_ENABLE),
            sample_counter: Counter::new(echo as u8)
                .ok_or_else(|| invalid(k, &duty::SAMPLE_COUNTER, echo))?,
        })
    }
}

impl sealed::Sealed for StageStatus {}
impl Encode for StageStatus {
    fn kind(&self) -> MsgKind {
        MsgKind::StageStatus
    }
    #[inline]
    fn pack(&self, w: &mut u64, _sat: &mut Saturation) {
        stage_status::STATE.put_raw(w, i64::from(self.state.raw()));
        put_faults(w, self.faults);
        stage_status::DUTY_RX_ERRORS.put_raw(w, i64::from(self.duty_rx_errors));
        stage_status::STALE_DUTY.put_raw(w, i64::from(self.stale_duty));
    }
}

impl StageStatus {
    #[inline]
    fn unpack(w: u64) -> Result<Self, DecodeError> {
        let k = MsgKind::StageStatus;
        let raw = stage_status::STATE.get_raw(w);
        Ok(StageStatus {
            state: StageState::from_raw(raw as u8)
                .ok_or_else(|| invalid(k, &stage_status::STATE, raw))?,
            faults: get_faults(w),
            duty_rx_errors: get_u16(w, &stage_status::DUTY_RX_ERRORS),
            stale_duty: get_u16(w, &stage_status::STALE_DUTY),
        })
    }
}

impl sealed::Sealed for DaemonStatus {}
impl Encode for DaemonStatus {
    fn kind(&self) -> MsgKind {
        MsgKind::DaemonStatus
    }
    #[inline]
    fn pack(&self, w: &mut u64, _sat: &mut Saturation) {
        daemon_status::STATE.put_raw(w, i64::from(self.state.raw()));
        put_faults(w, self.faults);
        daemon_status::SAMPLE_RX_ERRORS.put_raw(w, i64::from(self.sample_rx_errors));
        daemon_status::DEADLINE_MISSES.put_raw(w, i64::from(self.deadline_misses));
    }
}

impl DaemonStatus {
    #[inline]
    fn unpack(w: u64) -> Result<Self, DecodeError> {
        let k = MsgKind::DaemonStatus;
        let raw = daemon_status::STATE.get_raw(w);
        Ok(DaemonStatus {
            state: DaemonState::from_raw(raw as u8)
                .ok_or_else(|| invalid(k, &daemon_status::STATE, raw))?,
            faults: get_faults(w),
            sample_rx_errors: get_u16(w, &daemon_status::SAMPLE_RX_ERRORS),
            deadline_misses: get_u16(w, &daemon_status::DEADLINE_MISSES),
        })
    }
}

impl sealed::Sealed for EmuCommand {}
impl Encode for EmuCommand {
    fn kind(&self) -> MsgKind {
        MsgKind::EmuCommand
    }
    #[inline]
    fn pack(&self, w: &mut u64, sat: &mut Saturation) {
        emu_command::FAULT_SEL.put_raw(w, i64::from(self.fault.raw()));
        put_phys(w, sat, &emu_command::LOAD_RESISTANCE, self.load_resistance);
        put_bool(w, &emu_command::LOAD_CONNECT, self.load_connect);
        put_phys(w, sat, &emu_command::GRID_SAG, self.grid_sag);
        put_phys(w, sat, &emu_command::FREQ_STEP, self.freq_step);
        emu_command::FAULT_PARAM.put_raw(w, i64::from(self.fault_param));
    }
}

impl EmuCommand {
    #[inline]
    fn unpack(w: u64) -> Result<Self, DecodeError> {
        let k = MsgKind::EmuCommand;
        let raw = emu_command::FAULT_SEL.get_raw(w);
        Ok(EmuCommand {
            fault: EmuFault::from_raw(raw as u8)
                .ok_or_else(|| invalid(k, &emu_command::FAULT_SEL, raw))?,
            load_resistance: get_phys(k, w, &emu_command::LOAD_RESISTANCE)?,
            load_connect: get_bool(w, &emu_command::LOAD_CONNECT),
            grid_sag: get_phys(k, w, &emu_command::GRID_SAG)?,
            freq_step: get_phys(k, w, &emu_command::FREQ_STEP)?,
            fault_param: get_u16(w, &emu_command::FAULT_PARAM),
        })
    }
}

impl sealed::Sealed for StageReport {}
impl Encode for StageReport {
    fn kind(&self) -> MsgKind {
        MsgKind::StageReport
    }
    #[inline]
    fn pack(&self, w: &mut u64, sat: &mut Saturation) {
        put_bool(w, &stage_report::PWM_ACTIVE, self.pwm_active);
        put_bool(w, &stage_report::STAGE_FAULT, self.stage_fault);
        put_bool(w, &stage_report::PLL_LOCKED, self.pll_locked);
        put_bool(w, &stage_report::REF_TIMEOUT, self.ref_timeout);
        put_phys(w, sat, &stage_report::V_O, self.v_o);
        put_phys(w, sat, &stage_report::V1, self.v1);
        put_phys(w, sat, &stage_report::GRID_FREQ, self.grid_freq_hz);
        put_phys(w, sat, &stage_report::IS_PEAK, self.is_peak);
    }
}

impl StageReport {
    #[inline]
    fn unpack(w: u64) -> Result<Self, DecodeError> {
        let k = MsgKind::StageReport;
        Ok(StageReport {
            pwm_active: get_bool(w, &stage_report::PWM_ACTIVE),
            stage_fault: get_bool(w, &stage_report::STAGE_FAULT),
            pll_locked: get_bool(w, &stage_report::PLL_LOCKED),
            ref_timeout: get_bool(w, &stage_report::REF_TIMEOUT),
            v_o: get_phys(k, w, &stage_report::V_O)?,
            v1: get_phys(k, w, &stage_report::V1)?,
            grid_freq_hz: get_phys(k, w, &stage_report::GRID_FREQ)?,
            is_peak: get_phys(k, w, &stage_report::IS_PEAK)?,
        })
    }
}

impl sealed::Sealed for Reference {}
impl Encode for Reference {
    fn kind(&self) -> MsgKind {
        MsgKind::Reference
    }
    #[inline]
    fn pack(&self, w: &mut u64, sat: &mut Saturation) {
        reference::REPORT_COUNTER.put_raw(w, i64::from(self.report_counter.get()));
        put_phys(w, sat, &reference::IP_REF, self.ip_ref);
        put_phys(w, sat, &reference::IQ_REF, self.iq_ref);
        put_bool(w, &reference::ENABLE, self.enable);
    }
}

impl Reference {
    #[inline]
    fn unpack(w: u64) -> Result<Self, DecodeError> {
        let k = MsgKind::Reference;
        let echo = get_checked(k, w, &reference::REPORT_COUNTER)?;
        Ok(Reference {
            report_counter: Counter::new(echo as u8)
                .ok_or_else(|| invalid(k, &reference::REPORT_COUNTER, echo))?,
            ip_ref: get_phys(k, w, &reference::IP_REF)?,
            iq_ref: get_phys(k, w, &reference::IQ_REF)?,
            enable: get_bool(w, &reference::ENABLE),
        })
    }
}

impl Message {
    /// The message kind.
    #[inline]
    pub const fn kind(&self) -> MsgKind {
        match self {
            Message::Samples(_) => MsgKind::Samples,
            Message::Duty(_) => MsgKind::Duty,
            Message::StageStatus(_) => MsgKind::StageStatus,
            Message::DaemonStatus(_) => MsgKind::DaemonStatus,
            Message::EmuCommand(_) => MsgKind::EmuCommand,
            Message::StageReport(_) => MsgKind::StageReport,
            Message::Reference(_) => MsgKind::Reference,
        }
    }
}

impl sealed::Sealed for Message {}
impl Encode for Message {
    fn kind(&self) -> MsgKind {
        Message::kind(self)
    }
    #[inline]
    fn pack(&self, w: &mut u64, sat: &mut Saturation) {
        match self {
            Message::Samples(m) => m.pack(w, sat),
            Message::Duty(m) => m.pack(w, sat),
            Message::StageStatus(m) => m.pack(w, sat),
            Message::DaemonStatus(m) => m.pack(w, sat),
            Message::EmuCommand(m) => m.pack(w, sat),
            Message::StageReport(m) => m.pack(w, sat),
            Message::Reference(m) => m.pack(w, sat),
        }
    }
}

/// Encodes `msg` with alive counter `counter` into a frame with id
/// `base + offset`, CRC in byte 0. Never fails; see [`Encoded::saturated`].
#[inline]
pub fn encode<M: Encode>(msg: &M, counter: Counter, base: CanBase) -> Encoded {
    let kind = msg.kind();
    let def = kind.def();
    let mut word = 0u64;
    let mut saturated = Saturation::NONE;
    msg.pack(&mut word, &mut saturated);
    COUNTER.put_raw(&mut word, i64::from(counter.get()));
    let mut data = word.to_le_bytes();
    let len = usize::from(def.len);
    data[0] = e2e_crc(def.data_id, &data[1..len]);
    Encoded {
        frame: Frame {
            id: base.id(kind),
            len: def.len,
            data,
        },
        saturated,
    }
}

/// Decodes `frame` under `base`, checking length, E2E CRC, counter and ranges.
///
/// Sequence and timeout checks need state across frames: see
/// [`crate::e2e::E2eReceiver`].
#[inline]
pub fn decode(frame: &Frame, base: CanBase) -> Result<Message, DecodeError> {
    let kind = base.kind_of(frame.id).ok_or(DecodeError::UnknownId {
        id: frame.id,
        base: base.get(),
    })?;
    let def = kind.def();
    if frame.len != def.len {
        return Err(DecodeError::BadLength {
            kind,
            len: frame.len,
            expected: def.len,
        });
    }
    let computed = e2e_crc(def.data_id, &frame.data[1..usize::from(def.len)]);
    if computed != frame.data[0] {
        return Err(DecodeError::BadCrc {
            kind,
            received: frame.data[0],
            computed,
        });
    }
    let counter = frame.counter();
    if counter > Counter::MAX {
        return Err(DecodeError::BadCounter { kind, counter });
    }
    let word = u64::from_le_bytes(frame.data);
    match kind {
        MsgKind::Samples => Samples::unpack(word).map(Message::Samples),
        MsgKind::Duty => Duty::unpack(word).map(Message::Duty),
        MsgKind::StageStatus => StageStatus::unpack(word).map(Message::StageStatus),
        MsgKind::DaemonStatus => DaemonStatus::unpack(word).map(Message::DaemonStatus),
        MsgKind::EmuCommand => EmuCommand::unpack(word).map(Message::EmuCommand),
        MsgKind::StageReport => StageReport::unpack(word).map(Message::StageReport),
        MsgKind::Reference => Reference::unpack(word).map(Message::Reference),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-packed frame, independent of the packing helpers.
    #[test]
    fn samples_frame_bytes_by_hand() {
        let s = Samples {
            v_s: 325.0, // raw 16250 = 0x3F7A
            i_s: -9.5,  // raw -4750 = 0xED72
            v_o: 400.0, // raw 20000 = 0x4E20
            pwm_active: true,
            stage_fault: false,
        };
        let c = Counter::new(7).expect("valid");
        let e = encode(&s, c, CanBase::DEFAULT);
        assert_eq!(e.frame.id, 0x100);
        assert_eq!(e.frame.len, 8);
        let want_tail = [0x17, 0x7A, 0x3F, 0x72, 0xED, 0x20, 0x4E];
        assert_eq!(&e.frame.data[1..], &want_tail);
        let mut seq = vec![0x01, 0x1A];
        seq.extend_from_slice(&want_tail);
        assert_eq!(e.frame.data[0], crate::crc::crc8_sae_j1850(&seq));
        assert!(!e.saturated.any());
    }

    #[test]
    fn duty_saturates_and_flags_out_of_range_and_nan() {
        for (m, want) in [(1.5, 32767), (-7.0, -32767), (f64::NAN, 0)] {
            let d = Duty {
                modulation: m,
                pwm_enable: true,
                sample_counter: Counter::ZERO,
            };
            let e = encode(&d, Counter::ZERO, CanBase::DEFAULT);
            assert!(e.saturated.contains(&duty::MODULATION), "{m}");
            assert_eq!(
                duty::MODULATION.get_raw(u64::from_le_bytes(e.frame.data)),
                want
            );
        }
    }

    #[test]
    fn decode_rejects_each_kind_of_bad_frame() {
        let base = CanBase::DEFAULT;
        let good = encode(&Duty::default(), Counter::new(3).expect("valid"), base).frame;
        assert!(decode(&good, base).is_ok());

        let mut f = good;
        f.id = 0x104;
        assert_eq!(
            decode(&f, base),
            Err(DecodeError::UnknownId {
                id: 0x104,
                base: 0x100
            })
        );

        let mut f = good;
        f.len = 7;
        assert!(matches!(
            decode(&f, base),
            Err(DecodeError::BadLength {
                len: 7,
                expected: 8,
                ..
            })
        ));

        let mut f = good;
        f.data[4] ^= 0x01;
        assert!(matches!(decode(&f, base), Err(DecodeError::BadCrc { .. })));

        // Counter 15 with a CRC that matches.
        let mut f = good;
        f.data[1] |= 0x0F;
        f.data[0] = e2e_crc(MsgKind::Duty.def().data_id, &f.data[1..]);
        assert_eq!(
            decode(&f, base),
            Err(DecodeError::BadCounter {
                kind: MsgKind::Duty,
                counter: 15
            })
        );

        // Modulation raw -32768 (outside [-1, 1]) with a matching CRC.
        let mut f = good;
        f.data[2] = 0x00;
        f.data[3] = 0x80;
        f.data[0] = e2e_crc(MsgKind::Duty.def().data_id, &f.data[1..]);
        assert_eq!(
            decode(&f, base),
            Err(DecodeError::InvalidValue {
                kind: MsgKind::Duty,
                signal: "modulation",
                raw: -32768
            })
        );
    }

    #[test]
    fn a_frame_under_the_wrong_base_or_id_fails_the_crc() {
        let samples = encode(&Samples::default(), Counter::ZERO, CanBase::DEFAULT).frame;
        // Same bytes presented as a Duty frame: the data ID differs, so the CRC fails.
        let mut as_duty = samples;
        as_duty.id = CanBase::DEFAULT.id(MsgKind::Duty);
        assert!(matches!(
            decode(&as_duty, CanBase::DEFAULT),
            Err(DecodeError::BadCrc { .. })
        ));
        // Moving the base moves every id; the CRC does not depend on the id.
        let other = CanBase::new(0x300).expect("valid");
        let moved = encode(&Samples::default(), Counter::ZERO, other).frame;
        assert_eq!(moved.id, 0x300);
        assert_eq!(moved.data, samples.data);
    }

    /// Hand-packed split-topology frames, independent of the packing helpers.
    #[test]
    fn stage_report_frame_bytes_by_hand() {
        let r = StageReport {
            pwm_active: true,
            stage_fault: false,
            pll_locked: true,
            ref_timeout: true,
            v_o: 400.0,          // raw 20000 = 0x4E20
            v1: 325.25,          // raw 2602 = 0xA2A
            grid_freq_hz: 50.02, // raw (50.02 - 30) / 0.02 = 1001 = 0x3E9
            is_peak: 9.3,        // raw 93 = 0x05D
        };
        let e = encode(&r, Counter::new(4).expect("valid"), CanBase::DEFAULT);
        assert_eq!(e.frame.id, 0x102);
        assert!(!e.saturated.any());
        // Word bits: 8-11 counter 4, 12-15 flags 0b1101, 16-31 v_o,
        // 32-43 v1, 44-54 grid_freq, 55-63 is_peak.
        let word: u64 =
            4 << 8 | 0b1101 << 12 | 0x4E20 << 16 | 0xA2A << 32 | 0x3E9 << 44 | 0x05D << 55;
        assert_eq!(&e.frame.data[1..], &word.to_le_bytes()[1..]);
        assert_eq!(
            e.frame.data[0],
            e2e_crc(0x1A03, &word.to_le_bytes()[1..]),
            "CRC over data ID 0x1A03"
        );
        let Ok(Message::StageReport(d)) = decode(&e.frame, CanBase::DEFAULT) else {
            panic!("own StageReport frame does not decode")
        };
        assert_eq!((d.v_o, d.v1), (400.0, 325.25));
        assert!((d.is_peak - 9.3).abs() < 1e-9, "{}", d.is_peak);
        assert!((d.grid_freq_hz - 50.02).abs() < 1e-9, "{}", d.grid_freq_hz);
        assert_eq!(
            (d.pwm_active, d.stage_fault, d.pll_locked, d.ref_timeout),
            (true, false, true, true)
        );
    }

    #[test]
    fn reference_frame_bytes_by_hand_and_its_invalid_raws() {
        let r = Reference {
            report_counter: Counter::new(9).expect("valid"),
            ip_ref: 9.25, // raw 9250 = 0x2422
            iq_ref: -1.5, // raw -1500 = 0xFA24
            enable: true,
        };
        let e = encode(&r, Counter::new(1).expect("valid"), CanBase::DEFAULT);
        assert_eq!(e.frame.id, 0x103);
        assert_eq!(
            &e.frame.data[1..],
            &[0x91, 0x22, 0x24, 0x24, 0xFA, 0x01, 0x00]
        );
        assert_eq!(e.frame.data[0], e2e_crc(0x1A04, &e.frame.data[1..]));
        let Ok(Message::Reference(d)) = decode(&e.frame, CanBase::DEFAULT) else {
            panic!("own Reference frame does not decode")
        };
        assert_eq!((d.report_counter, d.enable), (r.report_counter, true));
        assert!((d.ip_ref - 9.25).abs() < 1e-9, "{}", d.ip_ref);
        assert!((d.iq_ref + 1.5).abs() < 1e-9, "{}", d.iq_ref);

        // Saturation: +-40 A clamps to +-32.767 A and is flagged per signal.
        let big = Reference {
            ip_ref: 40.0,
            iq_ref: f64::NEG_INFINITY,
            ..r
        };
        let e = encode(&big, Counter::ZERO, CanBase::DEFAULT);
        assert!(e.saturated.contains(&reference::IP_REF));
        assert!(e.saturated.contains(&reference::IQ_REF));
        assert!(!e.saturated.contains(&reference::REPORT_COUNTER));
        let w = u64::from_le_bytes(e.frame.data);
        assert_eq!(reference::IP_REF.get_raw(w), 32767);
        assert_eq!(reference::IQ_REF.get_raw(w), -32767);

        // Raw -32768 in iq_ref, or report_counter 15, with a matching CRC.
        let mut f = encode(&r, Counter::ZERO, CanBase::DEFAULT).frame;
        f.data[4] = 0x00;
        f.data[5] = 0x80;
        f.data[0] = e2e_crc(0x1A04, &f.data[1..]);
        assert_eq!(
            decode(&f, CanBase::DEFAULT),
            Err(DecodeError::InvalidValue {
                kind: MsgKind::Reference,
                signal: "iq_ref",
                raw: -32768
            })
        );
        let mut f = encode(&r, Counter::ZERO, CanBase::DEFAULT).frame;
        f.data[1] |= 0xF0;
        f.data[0] = e2e_crc(0x1A04, &f.data[1..]);
        assert_eq!(
            decode(&f, CanBase::DEFAULT),
            Err(DecodeError::InvalidValue {
                kind: MsgKind::Reference,
                signal: "report_counter",
                raw: 15
            })
        );
    }

    #[test]
    fn stage_report_saturates_below_the_30_hz_offset() {
        let r = StageReport {
            grid_freq_hz: 12.0,
            v1: 600.0,
            is_peak: -1.0,
            ..StageReport::default()
        };
        let e = encode(&r, Counter::ZERO, CanBase::DEFAULT);
        for s in [
            &stage_report::GRID_FREQ,
            &stage_report::V1,
            &stage_report::IS_PEAK,
        ] {
            assert!(e.saturated.contains(s), "{} not flagged", s.name);
        }
        assert!(!e.saturated.contains(&stage_report::V_O));
        let Ok(Message::StageReport(d)) = decode(&e.frame, CanBase::DEFAULT) else {
            panic!("saturated StageReport does not decode")
        };
        assert_eq!((d.grid_freq_hz, d.v1, d.is_peak), (30.0, 511.875, 0.0));
    }

    #[test]
    fn errors_are_small() {
        assert!(core::mem::size_of::<DecodeError>() <= 32);
        assert!(core::mem::size_of::<Frame>() <= 12);
    }
}
