//! Typed messages in physical units: what the controller, the emulator and
//! the tools exchange, independent of bit positions.
//!
//! Scaled values are `f64` in SI units (V, A, ohm, Hz) or plain fractions;
//! state selectors are enums whose discriminants are the wire values (and the
//! DBC `VAL_` tables); fault sets are a `u16` bit set whose bit `i` is DBC
//! signal start bit `16 + i`. Everything is `Copy`, so messages travel
//! through the real-time queues by value.

use crate::frame::Counter;

macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        $name:ident {
            $(
                $(#[$vmeta:meta])*
                $var:ident = $val:literal => $label:literal
            ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
        #[repr(u8)]
        pub enum $name {
            $( $(#[$vmeta])* $var = $val ),+
        }

        impl $name {
            /// Every value, in wire order.
            pub const ALL: &'static [Self] = &[$(Self::$var),+];
            /// `(wire value, DBC label)` pairs, as in the DBC `VAL_` table.
            pub const TABLE: &'static [(u8, &'static str)] = &[$(($val, $label)),+];

            /// The wire value.
            #[inline]
            pub const fn raw(self) -> u8 {
                self as u8
            }

            /// The value for wire value `raw`, if it is defined.
            #[inline]
            pub const fn from_raw(raw: u8) -> Option<Self> {
                match raw {
                    $( $val => Some(Self::$var), )+
                    _ => None,
                }
            }

            /// The DBC label.
            pub const fn label(self) -> &'static str {
                match self {
                    $( Self::$var => $label, )+
                }
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.label())
            }
        }
    };
}

wire_enum! {
    /// State machine of the power stage, reported in [`StageStatus`].
    StageState {
        /// Booting, not yet ready to take commands.
        #[default]
        Init = 0 => "init",
        /// Ready, PWM gated off.
        Standby = 1 => "standby",
        /// DC bus charging through the precharge path.
        Precharge = 2 => "precharge",
        /// PWM switching under Duty commands.
        Running = 3 => "running",
        /// Tripped; PWM gated off until the fault is cleared.
        Fault = 4 => "fault",
        /// Orderly shutdown in progress.
        Shutdown = 5 => "shutdown",
    }
}

wire_enum! {
    /// State machine of the controller daemon, reported in [`DaemonStatus`].
    DaemonState {
        /// Starting up (configuration, RT setup).
        #[default]
        Init = 0 => "init",
        /// Ready, not commanding PWM.
        Standby = 1 => "standby",
        /// Waiting for the grid: PLL locked and v_o above the precharge
        /// threshold; PWM off.
        WaitGrid = 2 => "wait_grid",
        /// Closed-loop control running.
        Running = 3 => "running",
        /// Tripped; commanding PWM off.
        Fault = 4 => "fault",
        /// Orderly shutdown in progress.
        Shutdown = 5 => "shutdown",
        /// PWM on, Vo_ref ramping from the rectified peak to its setpoint.
        Ramp = 6 => "ramp",
    }
}

wire_enum! {
    /// Fault an emulated stage injects on [`EmuCommand`]; the meaning of
    /// [`EmuCommand::fault_param`] depends on it. A selector acts when a
    /// command's (`fault`, `fault_param`) differs from the previous
    /// command's (a repeated command re-arms nothing); several faults may be
    /// active at once; `none` clears them all. Durations are plant time.
    EmuFault {
        /// No injected fault: clears every active one.
        #[default]
        None = 0 => "none",
        /// Withhold the next `fault_param` Samples frames (their alive
        /// counters are used up, as frames lost on the bus).
        DropSamples = 1 => "drop_samples",
        /// Send the next `fault_param` Samples frames with a wrong CRC.
        CorruptCrc = 2 => "corrupt_crc",
        /// Send the next `fault_param` Samples frames with the alive counter
        /// of the frame before (a receiver's E2E check says `Repeated`).
        FreezeCounter = 3 => "freeze_counter",
        /// Hold every Samples frame `fault_param` microseconds before
        /// sending it, until `none`.
        DelaySamples = 4 => "delay_samples",
        /// Send nothing (Samples, StageStatus) for `fault_param`
        /// milliseconds, as after bus-off.
        BusOff = 5 => "bus_off",
        /// Trip on DC-bus overvoltage now: PWM off, state `fault`, until `none`.
        OvervoltageTrip = 6 => "overvoltage_trip",
        /// Keep applying the present duty for `fault_param` milliseconds,
        /// ignoring Duty frames (a disable too) and the stage's own
        /// watchdog and trip: a stuck gate drive.
        PwmStuck = 7 => "pwm_stuck",
        /// Grid voltage 0 for `fault_param` milliseconds.
        GridLoss = 8 => "grid_loss",
        /// Freeze one measurement at its present value until `none`:
        /// `fault_param` 0 = v_s, 1 = i_s, 2 = v_o (others are refused).
        StuckSensor = 9 => "stuck_sensor",
        /// Short the bridge's AC terminals until `none`: the bridge voltage
        /// is 0 and the grid drives the line current through the reactor.
        ShortCircuit = 10 => "short_circuit",
    }
}

/// Set of fault bits, shared by [`StageStatus`] and [`DaemonStatus`]; each
/// side sets the ones it detects. Bit `i` is DBC signal [`Faults::NAMES`]`[i]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Faults(u16);

impl Faults {
    /// No fault.
    pub const NONE: Faults = Faults(0);
    /// DC-bus voltage above its trip limit.
    pub const OVERVOLTAGE: Faults = Faults(1 << 0);
    /// DC-bus voltage below its limit while running.
    pub const UNDERVOLTAGE: Faults = Faults(1 << 1);
    /// Line current above its trip limit.
    pub const OVERCURRENT: Faults = Faults(1 << 2);
    /// Grid voltage or frequency outside limits, or grid lost.
    pub const GRID_FAULT: Faults = Faults(1 << 3);
    /// Grid synchronisation lost.
    pub const PLL_UNLOCKED: Faults = Faults(1 << 4);
    /// The peer's frames stopped arriving within their E2E timeout.
    pub const CAN_TIMEOUT: Faults = Faults(1 << 5);
    /// E2E errors on received frames above the configured threshold.
    pub const E2E_ERRORS: Faults = Faults(1 << 6);
    /// The real-time loop missed more consecutive deadlines than allowed.
    pub const DEADLINE_OVERRUN: Faults = Faults(1 << 7);
    /// The CAN controller went bus-off.
    pub const BUS_OFF: Faults = Faults(1 << 8);
    /// No fresh Duty in time; PWM gated off by the watchdog.
    pub const PWM_WATCHDOG: Faults = Faults(1 << 9);
    /// A fault injected by an [`EmuCommand`] is active.
    pub const EMU_INJECTED: Faults = Faults(1 << 10);
    /// Temperature above its limit.
    pub const OVERTEMPERATURE: Faults = Faults(1 << 11);
    /// Internal error (configuration mismatch, failed self-check).
    pub const INTERNAL: Faults = Faults(1 << 12);
    /// The power stage reports a fault of its own (`Samples::stage_fault`).
    pub const STAGE_FAULT: Faults = Faults(1 << 13);
    /// A measurement is implausible: frozen while it must move.
    pub const SENSOR_FAULT: Faults = Faults(1 << 14);

    /// DBC signal names of the fault bits; index = bit number.
    pub const NAMES: [&'static str; 15] = [
        "overvoltage",
        "undervoltage",
        "overcurrent",
        "grid_fault",
        "pll_unlocked",
        "can_timeout",
        "e2e_errors",
        "deadline_overrun",
        "bus_off",
        "pwm_watchdog",
        "emu_injected",
        "overtemperature",
        "internal",
        "stage_fault",
        "sensor_fault",
    ];
    /// Mask of the defined bits; the others are reserved (sent 0, ignored).
    pub const KNOWN: u16 = (1 << Self::NAMES.len()) - 1;

    /// The set with the defined bits of `bits`; reserved bits are dropped.
    #[inline]
    pub const fn from_bits_truncate(bits: u16) -> Self {
        Faults(bits & Self::KNOWN)
    }

    /// The bits.
    #[inline]
    pub const fn bits(self) -> u16 {
        self.0
    }

    /// No bit set.
    #[inline]
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Every bit of `other` is set in `self`.
    #[inline]
    pub const fn contains(self, other: Faults) -> bool {
        self.0 & other.0 == other.0
    }

    /// Sets the bits of `other`.
    #[inline]
    pub const fn insert(&mut self, other: Faults) {
        self.0 |= other.0;
    }

    /// Clears the bits of `other`.
    #[inline]
    pub const fn remove(&mut self, other: Faults) {
        self.0 &= !other.0;
    }

    /// DBC names of the set bits, lowest bit first.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        Self::NAMES
            .iter()
            .enumerate()
            .filter(move |(i, _)| self.0 & (1 << i) != 0)
            .map(|(_, n)| *n)
    }
}

impl core::ops::BitOr for Faults {
    type Output = Faults;
    fn bitor(self, rhs: Faults) -> Faults {
        Faults(self.0 | rhs.0)
    }
}

impl core::ops::BitOrAssign for Faults {
    fn bitor_assign(&mut self, rhs: Faults) {
        self.0 |= rhs.0;
    }
}

/// Synchronously sampled measurements (STAGE -> VSCD, every sampling period).
///
/// The frame's alive counter is the sample sequence number; [`Duty`] echoes it.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Samples {
    /// Grid voltage v_s, V (wire: int16 x 0.02 V, +-655.36 V).
    pub v_s: f64,
    /// Line current i_s, A (wire: int16 x 0.002 A, +-65.536 A).
    pub i_s: f64,
    /// DC-bus voltage v_o, V (wire: uint16 x 0.02 V, 0..1310.7 V).
    pub v_o: f64,
    /// PWM outputs switching at the sampling instant.
    pub pwm_active: bool,
    /// At least one stage fault active (details in [`StageStatus`]).
    pub stage_fault: bool,
}

/// Modulation command (VSCD -> STAGE, one per received [`Samples`]).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Duty {
    /// Modulation index in [-1, 1] (wire: int16 / 32767).
    pub modulation: f64,
    /// Switch the PWM outputs; when false the stage gates off.
    pub pwm_enable: bool,
    /// Alive counter of the Samples frame this command answers.
    pub sample_counter: Counter,
}

/// Power stage heartbeat (STAGE -> VSCD, 100 Hz).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct StageStatus {
    /// Stage state machine.
    pub state: StageState,
    /// Active faults.
    pub faults: Faults,
    /// E2E errors on received Duty frames (wrapping).
    pub duty_rx_errors: u16,
    /// Duty frames that did not answer the latest sample (wrapping).
    pub stale_duty: u16,
}

/// Controller daemon heartbeat (VSCD -> STAGE, 100 Hz).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct DaemonStatus {
    /// Daemon state machine.
    pub state: DaemonState,
    /// Active faults.
    pub faults: Faults,
    /// E2E errors on received Samples frames (wrapping).
    pub sample_rx_errors: u16,
    /// Missed real-time loop periods (wrapping).
    pub deadline_misses: u16,
}

/// Test-rig command to an emulated stage (RIG -> STAGE, on change).
///
/// It carries the whole desired emulator state, so a lost frame is healed by
/// the next one.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct EmuCommand {
    /// Connect the resistive DC-bus load.
    pub load_connect: bool,
    /// Load resistance, ohm (wire: uint16 x 0.02 ohm, 0..1310.7 ohm).
    pub load_resistance: f64,
    /// Grid sag depth, fraction of nominal: the grid runs at `1 - grid_sag`
    /// of nominal; negative = swell (wire: signed 7 bits x 0.01,
    /// -0.64..0.63, i.e. 37 % .. 164 % of nominal).
    pub grid_sag: f64,
    /// Grid frequency offset from nominal, Hz (wire: int8 x 0.05 Hz, -6.4..6.35 Hz).
    pub freq_step: f64,
    /// Fault to inject.
    pub fault: EmuFault,
    /// Parameter of `fault` (see [`EmuFault`]).
    pub fault_param: u16,
}

/// Outer-loop report of a stage that runs its own inner loops (split
/// topology; STAGE -> VSCD, once per outer period).
///
/// The frame's alive counter is the report sequence number; [`Reference`]
/// echoes it. The default is the all-zero payload: every flag off, every
/// value at raw 0 (so `grid_freq_hz` is 30 Hz, the wire's offset).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageReport {
    /// PWM outputs switching at the end of the report period.
    pub pwm_active: bool,
    /// A stage trip is latched (details in [`StageStatus`]).
    pub stage_fault: bool,
    /// The stage's PLL is locked to the grid.
    pub pll_locked: bool,
    /// The stage's reference watchdog has fired: no valid [`Reference`] in time.
    pub ref_timeout: bool,
    /// DC-bus voltage v_o, V (wire: uint16 x 0.02 V, 0..1310.7 V).
    pub v_o: f64,
    /// Peak of the grid voltage's fundamental from the stage's PLL, V
    /// (wire: uint12 x 0.125 V, 0..511.875 V).
    pub v1: f64,
    /// Grid frequency from the stage's PLL, Hz (wire: uint11 x 0.02 Hz + 30 Hz,
    /// 30..70.94 Hz).
    pub grid_freq_hz: f64,
    /// Largest |i_s| over the report period, A (wire: uint9 x 0.1 A, 0..51.1 A).
    pub is_peak: f64,
}

impl Default for StageReport {
    fn default() -> Self {
        StageReport {
            pwm_active: false,
            stage_fault: false,
            pll_locked: false,
            ref_timeout: false,
            v_o: 0.0,
            v1: 0.0,
            grid_freq_hz: crate::layout::stage_report::GRID_FREQ.offset,
            is_peak: 0.0,
        }
    }
}

/// Current reference for a stage that runs its own inner loops (split
/// topology; VSCD -> STAGE, one per received [`StageReport`]).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Reference {
    /// Alive counter of the StageReport frame this reference answers.
    pub report_counter: Counter,
    /// Peak of the in-phase (active) line-current reference, A
    /// (wire: int16 x 0.001 A, -32.767..32.767 A; raw -32768 invalid).
    pub ip_ref: f64,
    /// Peak of the quadrature (reactive) line-current reference, A
    /// (wire: int16 x 0.001 A, -32.767..32.767 A; raw -32768 invalid).
    pub iq_ref: f64,
    /// Enable PWM and the stage's current loop; when false the stage gates off.
    pub enable: bool,
}

/// Any vsc message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    /// See [`Samples`].
    Samples(Samples),
    /// See [`Duty`].
    Duty(Duty),
    /// See [`StageStatus`].
    StageStatus(StageStatus),
    /// See [`DaemonStatus`].
    DaemonStatus(DaemonStatus),
    /// See [`EmuCommand`].
    EmuCommand(EmuCommand),
    /// See [`StageReport`].
    StageReport(StageReport),
    /// See [`Reference`].
    Reference(Reference),
}

macro_rules! into_message {
    ($($t:ident),+) => {$(
        impl From<$t> for Message {
            fn from(m: $t) -> Message {
                Message::$t(m)
            }
        }
    )+};
}
into_message!(
    Samples,
    Duty,
    StageStatus,
    DaemonStatus,
    EmuCommand,
    StageReport,
    Reference
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enum_tables_match_the_discriminants() {
        for (i, s) in StageState::ALL.iter().enumerate() {
            assert_eq!(StageState::TABLE[i], (s.raw(), s.label()));
            assert_eq!(StageState::from_raw(s.raw()), Some(*s));
        }
        for (i, s) in DaemonState::ALL.iter().enumerate() {
            assert_eq!(DaemonState::TABLE[i], (s.raw(), s.label()));
            assert_eq!(DaemonState::from_raw(s.raw()), Some(*s));
        }
        for (i, s) in EmuFault::ALL.iter().enumerate() {
            assert_eq!(EmuFault::TABLE[i], (s.raw(), s.label()));
            assert_eq!(EmuFault::from_raw(s.raw()), Some(*s));
        }
        assert_eq!(StageState::from_raw(6), None);
        assert_eq!(EmuFault::from_raw(11), None);
        assert_eq!(EmuFault::from_raw(10), Some(EmuFault::ShortCircuit));
    }

    #[test]
    fn fault_constants_follow_the_name_table() {
        let all = [
            Faults::OVERVOLTAGE,
            Faults::UNDERVOLTAGE,
            Faults::OVERCURRENT,
            Faults::GRID_FAULT,
            Faults::PLL_UNLOCKED,
            Faults::CAN_TIMEOUT,
            Faults::E2E_ERRORS,
            Faults::DEADLINE_OVERRUN,
            Faults::BUS_OFF,
            Faults::PWM_WATCHDOG,
            Faults::EMU_INJECTED,
            Faults::OVERTEMPERATURE,
            Faults::INTERNAL,
            Faults::STAGE_FAULT,
            Faults::SENSOR_FAULT,
        ];
        for (i, f) in all.iter().enumerate() {
            assert_eq!(f.bits(), 1 << i);
            assert_eq!(f.names().collect::<Vec<_>>(), [Faults::NAMES[i]]);
        }
        let mut set = Faults::BUS_OFF | Faults::OVERCURRENT;
        assert!(set.contains(Faults::BUS_OFF));
        set.remove(Faults::BUS_OFF);
        assert_eq!(set, Faults::OVERCURRENT);
        assert_eq!(Faults::from_bits_truncate(0xFFFF).bits(), 0x7FFF);
    }
}
