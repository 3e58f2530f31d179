//! vsc-emu: the emulated power stage on a CAN bus.
//!
//! An [`Emulator`] owns a [`vsc_plant::Plant`] and speaks the vsc wire format
//! over any [`vsc_bus::Bus`]: it sends `Samples` every sampling period
//! (`Ts = 1/(2 f_sw)`), applies the `Duty` frames the controller answers
//! with, sends `StageStatus` every `status_period_ns`, and obeys
//! `EmuCommand` frames (load, grid sag or swell, frequency step, fault
//! injection: see below).
//!
//! # Timing of one period k
//!
//! 1. the duty for period k is chosen (below);
//! 2. the plant is sampled at `t_k` and `Samples` k (alive counter k mod 15,
//!    `pwm_active` = the chosen duty's enable) is sent, then `StageStatus`
//!    when due;
//! 3. the plant advances to `t_{k+1}` with the chosen duty;
//! 4. frames are received until the period ends; `EmuCommand`s act on the
//!    plant at once, i.e. at `t_{k+1}`, before `Samples` k+1 is taken.
//!
//! The duty answering `Samples` k is applied during period k + 1: the same
//! one-period computation delay as the offline simulation (`vsc-sim`'s
//! runner: sample k, compute, step the plant with the duty of k - 1), so a
//! controller driven in lockstep over a bus reproduces it, up to the wire
//! quantisation of the samples and the modulation. Step 3 before step 4
//! lets the controller compute while the plant integrates.
//!
//! # Clocks
//!
//! - [`EmuClock::Lockstep`]: the period ends when the `Duty` echoing
//!   `Samples` k's counter arrives (others are counted stale and ignored),
//!   or after the answer wait ([`Emulator::set_answer_wait_ns`], default
//!   `pwm_timeout_ns`) of wall time without it. Deterministic over any bus;
//!   wall time per period is the round trip. When the stage itself withholds
//!   `Samples` k (below), it does not wait for an answer that cannot come:
//!   it only polls the bus once (commands) and ends the period at once.
//! - [`EmuClock::Realtime`]: periods end at absolute CLOCK_MONOTONIC times
//!   `t0 + k Ts` (the receive waits take the absolute deadline, so there is
//!   no drift); the newest valid `Duty` received is used at each boundary,
//!   stale or not. A boundary already passed by more than a period is counted
//!   in [`EmuStats::overruns`] and skipped (never bunched): plant time then
//!   lags wall time.
//!
//! # PWM watchdog
//!
//! When no valid `Duty` has arrived for `pwm_timeout_ns` the stage disables
//! its PWM by itself: the plant sees `enable = false` (diode rectifier),
//! `PWM_WATCHDOG` is set in the fault bits, and this stays latched until a
//! valid `Duty` with `pwm_enable` arrives. Each expiry that switched an
//! enabled PWM off counts once in [`EmuStats::pwm_timeouts`]. Until then a
//! period without an answer keeps the previous duty (a real PWM keeps its
//! last compare value).
//!
//! - Realtime: the `Duty` E2E receiver's timeout on CLOCK_MONOTONIC.
//! - Lockstep: a clock of its own that only runs while answers are missing.
//!   Every consecutive period that ends without its answer adds, to a sum
//!   that a valid answer resets to 0, the longer of the sampling period and
//!   the wall time waited for it: `max(Ts, answer_wait_ns)` when `Samples`
//!   was sent (the controller did not answer, or the frame was corrupted on
//!   the way), `Ts` when the stage withheld it (`drop_samples`, `bus_off`,
//!   `freeze_counter`). The watchdog fires when the sum reaches
//!   `pwm_timeout_ns` (and the E2E receiver is put into its timed-out state
//!   then, so the next good `Duty` is `Initial`). With the default answer
//!   wait one unanswered `Samples` fires it, as after `pwm_timeout_ns` of
//!   wall time; with a short answer wait, unanswered periods count plant
//!   time, and withheld ones always do. Each step is a fixed amount, not a
//!   measured one, so the outcome does not depend on the host's speed.
//!
//! # E2E
//!
//! `Duty` frames go through a [`vsc_proto::E2eReceiver`] (max counter jump
//! [`DUTY_MAX_DELTA`], timeout `pwm_timeout_ns`); a frame that is not
//! usable, or whose values do not decode, is counted in
//! [`EmuStats::duty_bad`] (per class in [`EmuStats::duty_e2e`]) and ignored.
//! A `DaemonStatus` in state `shutdown` stops [`Emulator::run`].
//!
//! # Fault injection (`EmuCommand.fault_sel`, `fault_param`)
//!
//! A selector acts when a command's (`fault`, `fault_param`) differs from
//! the previous accepted command's (the command is the desired state, so
//! repeating it re-arms nothing; [`Emulator::inject`] arms directly,
//! outside the command stream, as `vsc-emu --inject` does). Faults
//! armed by a command received during period k act from period k + 1
//! (`Samples` k + 1 on). Several can be active together; `none` clears them
//! all. `EMU_INJECTED` is reported from the first until `none`. Durations in
//! milliseconds are plant time, rounded up to whole periods.
//!
//! | selector | param | effect |
//! |---|---|---|
//! | `none` | - | clears every fault below (grid back to the commanded sag, short removed) |
//! | `drop_samples` | frames N | the next N `Samples` are not sent; their alive counters are used up (the receiver sees `OkSomeLost` or `WrongSequence`); [`EmuStats::samples_dropped`] |
//! | `corrupt_crc` | frames N | the next N `Samples` are sent with bit 0 of byte 0 (the CRC) flipped; [`EmuStats::samples_corrupted`] |
//! | `freeze_counter` | frames N | the next N `Samples` carry the alive counter of the frame before (E2E `Repeated`); not answerable, so lockstep does not wait for them; [`EmuStats::samples_repeated`] |
//! | `delay_samples` | us | every `Samples` is sent this long after it was taken, until `none`. Lockstep: the stage holds it (receiving meanwhile) and then waits for the answer as usual, so the plant does not move during the hold; realtime: frames queue (up to [`DELAY_QUEUE`], more are dropped and counted in [`EmuStats::delay_overflow`]) and leave in order; [`EmuStats::samples_delayed`] |
//! | `bus_off` | ms | nothing is sent (`Samples`, `StageStatus`); frames are still received. `BUS_OFF` is reported afterwards, until `none`; [`EmuStats::bus_off_frames`] |
//! | `overvoltage_trip` | - | PWM off, state `fault`, `OVERVOLTAGE`, until `none` |
//! | `pwm_stuck` | ms | the duty applied when the command arrives stays applied: `Duty` frames (a disable too, they still end lockstep periods), the watchdog and a trip change nothing until it ends. The stage misbehaving: a controller can only see it (`pwm_active` stays set) and report it |
//! | `grid_loss` | ms | grid voltage 0 (`GridScale(0)`), then back to the commanded `1 - grid_sag` |
//! | `stuck_sensor` | 0 v_s, 1 i_s, 2 v_o | that measurement is sent frozen at its value when the command acts, until `none`, while the plant moves on; another value is refused (command rejected) |
//! | `short_circuit` | - | the bridge's AC terminals shorted ([`vsc_plant::Event::BridgeShort`]) until `none`: bridge voltage 0, the grid drives i_s through Ls, Rs (some 37 A within 1 ms from a grid peak) |
//!
//! `grid_sag` is signed: the grid runs at `1 - grid_sag` of nominal, a
//! negative value is a swell (up to 164 %).
//!
//! # Split topology ([`Topology::Split`])
//!
//! The stage runs the [`vsc_stage::Stage`] crate, exactly what a rig's
//! firmware runs: per period k the plant is sampled at `t_k` (stuck sensors
//! applied), `Stage::tick` runs on the sample, its duty drives the plant in
//! period k + 1 (the same one-period delay as the full topology); on its
//! report ticks (every `report_divider` periods, the first period is one)
//! the `StageReport` is sent, then `StageStatus` when due. Received
//! `Reference` and `DaemonStatus` frames go to `Stage::on_frame` (a
//! Reference applies from the next tick); `Duty` frames are ignored
//! (counted in [`EmuStats::other_frames`]). The PWM watchdog is the
//! stage's own reference watchdog (`ref_timeout_ticks`, on its tick count),
//! the overcurrent trip its own trip on its tick.
//!
//! - Lockstep: after a report period k the emulator waits (answer wait)
//!   for the Reference whose `report_counter` echoes the report's alive
//!   counter and that the stage accepts; the periods between reports do
//!   not wait (one poll of the bus each). An unanswered report counts on
//!   the stage's watchdog as in the full topology: `max(report_divider Ts,
//!   answer_wait)` for that report period (`Stage::elapse_watchdog` adds
//!   the difference); a withheld report counts plant time only.
//! - Realtime: the fixed-rate clock as in the full topology; References
//!   apply from the tick after they arrive.
//!
//! The fault selectors act on the stage's frames: `drop_samples`,
//! `corrupt_crc`, `freeze_counter` (the previous report's counter) and
//! `delay_samples` on the StageReports, `bus_off` on StageReport and
//! StageStatus; `short_circuit` lets the stage's own overcurrent trip act
//! on its tick; `overvoltage_trip` (the emulator's) gates the bridge and
//! sets `stage_fault` in the reports; `pwm_stuck`, `grid_loss`,
//! `stuck_sensor` as in the full topology.
//!
//! # Load sequence
//!
//! [`sequence`] plays timed `EmuCommand`s (the paper's load connection and
//! disconnection) into the emulator's receive stream by its own sample
//! count, so a sequence needs no rig on the bus and is deterministic in
//! lockstep (`vsc-emu --sequence`, `vscd --emulate`).
//!
//! # Real-time path
//!
//! [`Emulator::run`] allocates nothing, takes no lock and logs nothing: the
//! plant step, encode/decode and the bus calls are allocation-free.

#[cfg(feature = "testing")]
pub mod alloc_count;
pub mod inject;
pub mod sequence;
#[cfg(feature = "testing")]
pub mod testing;

mod faults;
mod frames;
mod split;
mod watchdog;

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};

use vsc_bus::{Bus, BusError, Frame, RxFrame, monotonic_ns};
use vsc_control::{Duty as PlantDuty, Samples as CtlSamples};
use vsc_plant::{Event, Load, Plant, PlantError, PlantParams, Schedule};
use vsc_proto::{
    CanBase, Counter, DaemonState, Duty, E2eConfig, E2eCounters, E2eReceiver, EmuCommand, EmuFault,
    Faults, Message, MsgKind, StageState, StageStatus, decode, encode,
};
pub use vsc_stage::{Stage, StageCounters, StageError, StageParams};

/// Largest accepted jump of the `Duty` alive counter (up to 2 lost frames).
pub const DUTY_MAX_DELTA: u8 = 3;

/// Longest single receive wait in lockstep, so `stop` is seen promptly \[ns\].
pub(crate) const STOP_POLL_NS: u64 = 50_000_000;

/// Capacity of the realtime `delay_samples` queue (frames in flight), enough
/// for the longest delay (65.535 ms) at 20 kHz.
pub const DELAY_QUEUE: usize = 2048;

/// Slots of [`EmuStats::fault_commands`]: every 4-bit selector value.
pub const FAULT_SLOTS: usize = 16;

/// How the emulator's periods are paced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EmuClock {
    /// Real time: a fixed-rate absolute clock at the sampling rate.
    Realtime,
    /// Lockstep: each period waits for the controller's answer.
    #[default]
    Lockstep,
}

/// Which side closes which loop (see the crate documentation).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Topology {
    /// `Samples` out every period, `Duty` in: the controller runs every loop.
    #[default]
    Full,
    /// The stage runs [`vsc_stage::Stage`] (PLL, current loop, trips,
    /// reference watchdog): `StageReport` out every `report_divider`
    /// periods, `Reference` in. Its `base` is replaced by
    /// [`EmuConfig::base`]; its `f_sample_hz` must be the plant's sampling
    /// rate.
    Split(StageParams),
}

/// Emulator settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmuConfig {
    /// The plant (its `f_sw` sets the sampling period `1/(2 f_sw)`).
    pub plant: PlantParams,
    /// Initial DC-bus voltage \[V\].
    pub vo0_v: f64,
    /// Initial load.
    pub load: Load,
    /// CAN id base.
    pub base: CanBase,
    /// Pacing.
    pub clock: EmuClock,
    /// PWM watchdog: longest time without a valid `Duty` \[ns\], > 0, and
    /// the default lockstep answer wait. Split topology: the answer wait
    /// only; the stage's watchdog is `StageParams::ref_timeout_ticks`.
    pub pwm_timeout_ns: u64,
    /// `StageStatus` period \[ns\] of plant time (0 = never sent).
    pub status_period_ns: u64,
    /// Full (default) or split topology.
    pub topology: Topology,
}

impl EmuConfig {
    /// `plant` with the defaults: `v_o` at the grid peak, no load, base
    /// 0x100, lockstep, a 1 ms PWM watchdog (20 periods at 20 kHz) and
    /// `StageStatus` at 100 Hz.
    pub fn new(plant: PlantParams) -> Self {
        Self {
            vo0_v: plant.grid.peak_v(),
            plant,
            load: Load::Open,
            base: CanBase::DEFAULT,
            clock: EmuClock::Lockstep,
            pwm_timeout_ns: 1_000_000,
            status_period_ns: 10_000_000,
            topology: Topology::Full,
        }
    }
}

/// What the emulator did.
///
/// Split topology: the `duty_*` and `stale_duty` counters count
/// `Reference` frames (as the stage judged them), `pwm_timeouts` the
/// stage's watchdog expiries, and the `samples_*` fault counters the
/// `StageReport`s the faults acted on; [`EmuStats::stage`] has the stage's
/// own counters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EmuStats {
    /// Sampling periods run (plant steps).
    pub periods: u64,
    /// `Samples` frames sent.
    pub samples_sent: u64,
    /// Split: `StageReport` frames sent.
    pub reports_sent: u64,
    /// Split: the stage's counters (zero in the full topology).
    pub stage: StageCounters,
    /// `StageStatus` frames sent.
    pub status_sent: u64,
    /// Valid `Duty` frames received (E2E usable and decodable).
    pub duty_ok: u64,
    /// `Duty` frames rejected (E2E error or undecodable values).
    pub duty_bad: u64,
    /// E2E classes of the received `Duty` frames.
    pub duty_e2e: E2eCounters,
    /// Valid `Duty` frames that did not answer the latest `Samples`.
    pub stale_duty: u64,
    /// Watchdog expiries that switched the PWM off.
    pub pwm_timeouts: u64,
    /// `EmuCommand`s applied.
    pub commands_applied: u64,
    /// `EmuCommand`s rejected (E2E, decode, or a value the plant refuses).
    pub commands_rejected: u64,
    /// `EmuCommand`s received per fault selector (index = wire value).
    pub fault_commands: [u64; FAULT_SLOTS],
    /// `Samples` withheld by `drop_samples`.
    pub samples_dropped: u64,
    /// `Samples` sent with a corrupted CRC (`corrupt_crc`).
    pub samples_corrupted: u64,
    /// `Samples` sent with a repeated alive counter (`freeze_counter`).
    pub samples_repeated: u64,
    /// `Samples` delayed (`delay_samples`).
    pub samples_delayed: u64,
    /// Realtime: delayed `Samples` dropped because [`DELAY_QUEUE`] was full.
    pub delay_overflow: u64,
    /// Frames (`Samples` and `StageStatus`) not sent while bus-off.
    pub bus_off_frames: u64,
    /// Lockstep: periods that ended without a valid answer (withheld
    /// `Samples` included).
    pub unanswered_periods: u64,
    /// Periods run with the duty stuck (`pwm_stuck`).
    pub pwm_stuck_periods: u64,
    /// Periods run with the grid lost (`grid_loss`).
    pub grid_loss_periods: u64,
    /// Frames of other kinds or unknown ids received.
    pub other_frames: u64,
    /// Sends refused by a full bus queue.
    pub tx_full: u64,
    /// Bus-off error frames the bus reported (counted; the stage carries
    /// on: its socket recovers with the controller, see `rx`).
    pub bus_off_seen: u64,
    /// Realtime: period boundaries missed and skipped.
    pub overruns: u64,
    /// Highest DC-bus voltage sampled \[V\].
    pub max_vo_v: f64,
    /// Plant time \[s\].
    pub plant_time_s: f64,
    /// Wall time spent in [`Emulator::run`] \[ns\].
    pub wall_ns: u64,
}

/// Why the emulator could not be built or stopped with an error.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum EmuError {
    /// The plant rejected its parameters, initial state or load.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The bus failed (other than a full transmit queue, which is counted).
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    /// The PWM watchdog timeout must be positive.
    #[error("pwm_timeout_ns must be > 0")]
    ZeroPwmTimeout,
    /// Split topology: the stage refused its parameters.
    #[error("stage: {name} = {value} is out of range: accepted {range}")]
    Stage {
        /// Parameter name (as in [`StageParams`]).
        name: &'static str,
        /// The value given.
        value: f64,
        /// Accepted range.
        range: &'static str,
    },
    /// Split topology: the stage's base rate is not the plant's sampling rate.
    #[error("stage f_sample_hz {stage_hz} differs from the plant's sampling rate {plant_hz} Hz")]
    StageRate {
        /// The stage's `inner.f_sample_hz`.
        stage_hz: f64,
        /// `1 / plant.sampling_period_s()`.
        plant_hz: f64,
    },
    /// A fault parameter outside the selector's range (`stuck_sensor` > 2).
    #[error("fault_param {param} is not valid for {fault}")]
    BadFaultParam {
        /// The selector.
        fault: EmuFault,
        /// The refused parameter.
        param: u16,
    },
}

/// The injected faults active now (see the crate documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InjectedFaults {
    /// `Samples` still to drop.
    pub drop_samples: u32,
    /// `Samples` still to corrupt.
    pub corrupt_crc: u32,
    /// `Samples` still to send with a repeated counter.
    pub freeze_counter: u32,
    /// Delay of every `Samples` \[ns\] (0 = none).
    pub delay_ns: u64,
    /// Periods of bus-off left.
    pub bus_off_periods: u64,
    /// Overvoltage trip active.
    pub overvoltage_trip: bool,
    /// Periods of stuck duty left.
    pub pwm_stuck_periods: u64,
    /// Periods of grid loss left.
    pub grid_loss_periods: u64,
    /// Frozen measurements `[v_s, i_s, v_o]`, with the value sent.
    pub stuck_sensor: [Option<f64>; 3],
    /// Bridge short active.
    pub short_circuit: bool,
}

/// The emulated power stage (see the crate documentation).
#[derive(Debug)]
pub struct Emulator {
    plant: Plant,
    base: CanBase,
    clock: EmuClock,
    ts_s: f64,
    ts_ns: u64,
    pwm_timeout_ns: u64,
    /// Lockstep: wall time waited for each answer.
    answer_wait_ns: u64,
    /// Lockstep watchdog clock: time without a valid answer \[ns\].
    unanswered_ns: u64,
    /// The last `Samples` may be answered (sent, with a fresh counter).
    expect_answer: bool,
    status_every: u64,
    f_nominal_hz: f64,
    duty_rx: E2eReceiver,
    cmd_rx: E2eReceiver,
    sample_counter: Counter,
    status_counter: Counter,
    /// Counter of the last `Samples` sent.
    last_sample: Counter,
    /// Duty applied in the present period.
    pending: PlantDuty,
    /// Newest valid duty and whether it answered the latest `Samples`.
    newest: Option<Duty>,
    answered: bool,
    latched_off: bool,
    tripped: bool,
    faults: Faults,
    last_cmd: EmuCommand,
    /// Active injected faults.
    inj: InjectedFaults,
    /// Duty applied while `pwm_stuck` lasts.
    stuck_duty: PlantDuty,
    /// Grid amplitude factor the commands ask for (`1 - grid_sag`).
    grid_scale_cmd: f64,
    /// Realtime `delay_samples` queue: frame and release time.
    delayed: VecDeque<(Frame, u64)>,
    stop_requested: bool,
    stats: EmuStats,
    /// Split topology: the stage firmware.
    stage: Option<Stage>,
    /// Split: alive counter of the last `StageReport` sent.
    last_report_sent: Option<Counter>,
}

impl From<StageError> for EmuError {
    fn from(e: StageError) -> EmuError {
        let (name, value, range) = match e {
            StageError::OutOfRange { name, value, range } => (name, value, range),
            StageError::Inner(vsc_control::controller::ControlError::OutOfRange {
                name,
                value,
                range,
            }) => (name, value, range),
        };
        EmuError::Stage { name, value, range }
    }
}

pub(crate) const PWM_OFF: PlantDuty = PlantDuty {
    m: 0.0,
    enable: false,
};

impl Emulator {
    /// Builds the plant and the receivers (all allocation happens here).
    pub fn new(cfg: &EmuConfig) -> Result<Emulator, EmuError> {
        if cfg.pwm_timeout_ns == 0 {
            return Err(EmuError::ZeroPwmTimeout);
        }
        let plant = Plant::new(&cfg.plant, cfg.vo0_v, cfg.load, Schedule::empty())?;
        let ts_s = cfg.plant.sampling_period_s();
        let ts_ns = ((ts_s * 1e9).round() as u64).max(1);
        let now = monotonic_ns();
        let duty_cfg = E2eConfig::new(DUTY_MAX_DELTA, cfg.pwm_timeout_ns)
            .map_err(|_| EmuError::ZeroPwmTimeout)?;
        // Commands come on change: any counter jump is fine and they never time out.
        let cmd_cfg =
            E2eConfig::new(Counter::MAX, u64::MAX).map_err(|_| EmuError::ZeroPwmTimeout)?;
        let stage = match cfg.topology {
            Topology::Full => None,
            Topology::Split(p) => {
                let plant_hz = 1.0 / ts_s;
                let stage_hz = p.inner.f_sample_hz;
                if (stage_hz - plant_hz).abs() > 1e-6 * plant_hz || stage_hz.is_nan() {
                    return Err(EmuError::StageRate { stage_hz, plant_hz });
                }
                Some(Stage::new(&StageParams {
                    base: cfg.base,
                    ..p
                })?)
            }
        };
        let status_every = if cfg.status_period_ns == 0 {
            0
        } else {
            (cfg.status_period_ns as f64 / ts_ns as f64)
                .round()
                .max(1.0) as u64
        };
        Ok(Emulator {
            plant,
            base: cfg.base,
            clock: cfg.clock,
            ts_s,
            ts_ns,
            pwm_timeout_ns: cfg.pwm_timeout_ns,
            answer_wait_ns: cfg.pwm_timeout_ns,
            unanswered_ns: 0,
            expect_answer: false,
            status_every,
            f_nominal_hz: cfg.plant.grid.f_hz,
            duty_rx: E2eReceiver::new(MsgKind::Duty, duty_cfg, now),
            cmd_rx: E2eReceiver::new(MsgKind::EmuCommand, cmd_cfg, now),
            sample_counter: Counter::ZERO,
            status_counter: Counter::ZERO,
            last_sample: Counter::ZERO,
            pending: PWM_OFF,
            newest: None,
            answered: false,
            latched_off: false,
            tripped: false,
            faults: Faults::NONE,
            last_cmd: EmuCommand {
                load_connect: !matches!(cfg.load, Load::Open),
                load_resistance: match cfg.load {
                    Load::Resistor { ohm } => ohm,
                    _ => 0.0,
                },
                ..EmuCommand::default()
            },
            inj: InjectedFaults::default(),
            stuck_duty: PWM_OFF,
            grid_scale_cmd: 1.0,
            delayed: VecDeque::with_capacity(DELAY_QUEUE),
            stop_requested: false,
            stats: EmuStats {
                max_vo_v: cfg.vo0_v,
                ..EmuStats::default()
            },
            stage,
            last_report_sent: None,
        })
    }

    /// The plant (ground truth).
    pub fn plant(&self) -> &vsc_plant::Plant {
        &self.plant
    }

    /// Counters so far.
    pub fn stats(&self) -> EmuStats {
        let mut s = self.stats;
        s.duty_e2e = *self.duty_rx.counters();
        s.plant_time_s = self.plant.time();
        if let Some(st) = &self.stage {
            let c = st.counters();
            s.stage = c;
            s.duty_ok = c.refs_ok;
            s.duty_bad = c.refs_bad;
            s.stale_duty = c.refs_stale;
            s.pwm_timeouts = c.watchdog_expiries;
        }
        s
    }

    /// Active stage fault bits (split: the stage's own and the emulator's).
    pub fn faults(&self) -> Faults {
        match &self.stage {
            Some(st) => self.faults | st.status().faults,
            None => self.faults,
        }
    }

    /// Split topology: the stage (None in the full topology).
    pub fn stage(&self) -> Option<&Stage> {
        self.stage.as_ref()
    }

    /// The duty the bridge gets in the next period (the one chosen so far).
    pub fn next_duty(&self) -> PlantDuty {
        self.applied()
    }

    /// Applies `c` now as if it had been received (outside the command
    /// stream's E2E): acts from the next period, counted in
    /// [`EmuStats::commands_applied`] or `commands_rejected`. For tests
    /// that place commands on exact samples in either topology.
    pub fn command(&mut self, c: &EmuCommand) -> Result<(), EmuError> {
        self.count_command(c)
    }

    /// Sampling period \[ns\].
    pub fn sampling_period_ns(&self) -> u64 {
        self.ts_ns
    }

    /// Lockstep: how long to wait (wall time) for the answer to each sent
    /// `Samples` before the period ends without it (at least 1 ns; default
    /// `pwm_timeout_ns`). See the crate documentation for how unanswered
    /// periods count toward the PWM watchdog.
    pub fn set_answer_wait_ns(&mut self, ns: u64) {
        self.answer_wait_ns = ns.max(1);
    }

    /// Lockstep answer wait \[ns\].
    pub fn answer_wait_ns(&self) -> u64 {
        self.answer_wait_ns
    }

    /// The injected faults active now.
    pub fn injected(&self) -> InjectedFaults {
        self.inj
    }

    /// Arms `fault` with `param` now, as a command carrying it would; acts
    /// from the next period (`Samples` taken after the call). Independent of
    /// the command stream: the last command is not changed, so a later
    /// command clears or re-arms only when its own selector changes.
    /// `none` clears every active fault. On error nothing changes.
    pub fn inject(&mut self, fault: EmuFault, param: u16) -> Result<(), EmuError> {
        self.arm(fault, param)
    }

    /// Runs periods until `stop` is set or a `DaemonStatus` says `shutdown`;
    /// returns the counters. Errors only on a bus failure (a full transmit
    /// queue is counted, not fatal; an in-process peer that is gone is
    /// `EmuError::Bus(BusError::Closed)`); [`Emulator::stats`] still holds the
    /// counters then.
    pub fn run<B: Bus>(&mut self, bus: &mut B, stop: &AtomicBool) -> Result<EmuStats, EmuError> {
        self.run_periods(bus, stop, u64::MAX)
    }

    /// As [`Emulator::run`], but also stops after `max_periods` periods of
    /// this call (a deterministic length for lockstep tests and `--duration-s`).
    pub fn run_periods<B: Bus>(
        &mut self,
        bus: &mut B,
        stop: &AtomicBool,
        max_periods: u64,
    ) -> Result<EmuStats, EmuError> {
        if self.clock == EmuClock::Realtime {
            // Best effort: without it the waits wake up to 50 us late. Only
            // fails on kernels without prctl(PR_SET_TIMERSLACK).
            let _ = vsc_bus::set_min_timer_slack();
        }
        let t_start = monotonic_ns();
        let mut next_boundary = t_start;
        let mut left = max_periods;
        self.stop_requested = false;
        while left > 0 && !stop.load(Ordering::Relaxed) && !self.stop_requested {
            left -= 1;
            if self.stage.is_some() {
                self.split_period(bus, stop, &mut next_boundary)?;
                continue;
            }
            if self.clock == EmuClock::Realtime {
                self.choose_realtime_duty(monotonic_ns());
            }
            let answerable = self.send_samples(bus, stop)?;
            self.plant.step(self.applied(), self.ts_s);
            self.stats.periods += 1;
            self.tick();
            match self.clock {
                EmuClock::Lockstep if answerable => self.wait_answer(bus, stop)?,
                EmuClock::Lockstep => self.skip_answer(bus)?,
                EmuClock::Realtime => self.realtime_boundary(bus, &mut next_boundary)?,
            }
        }
        self.stats.wall_ns += monotonic_ns().saturating_sub(t_start);
        Ok(self.stats())
    }

    /// Realtime: receives until the next period boundary; a boundary passed
    /// by more than a period is counted and skipped.
    fn realtime_boundary<B: Bus>(
        &mut self,
        bus: &mut B,
        next_boundary: &mut u64,
    ) -> Result<(), EmuError> {
        *next_boundary += self.ts_ns;
        self.receive_until(bus, *next_boundary)?;
        let now = monotonic_ns();
        if now >= *next_boundary + self.ts_ns {
            let missed = (now - *next_boundary) / self.ts_ns;
            self.stats.overruns += missed;
            *next_boundary += missed * self.ts_ns;
        }
        Ok(())
    }

    fn send<B: Bus>(&mut self, bus: &mut B, f: &vsc_proto::Frame) -> Result<(), EmuError> {
        match bus.send(f) {
            Ok(()) => Ok(()),
            Err(BusError::TxFull) => {
                self.stats.tx_full += 1;
                Ok(())
            }
            Err(e) => Err(e.into()),
        }
    }

    /// The duty the bridge gets this period: the stuck one while
    /// `pwm_stuck` lasts, else the chosen one.
    #[inline]
    fn applied(&self) -> PlantDuty {
        if self.inj.pwm_stuck_periods > 0 {
            self.stuck_duty
        } else {
            self.pending
        }
    }

    /// Takes and sends `Samples` (and `StageStatus` when due), as the active
    /// faults allow; true when an answer to it can come.
    fn send_samples<B: Bus>(&mut self, bus: &mut B, stop: &AtomicBool) -> Result<bool, EmuError> {
        let s = self.plant.sample();
        if s.v_o > self.stats.max_vo_v {
            self.stats.max_vo_v = s.v_o;
        }
        let [st_vs, st_is, st_vo] = self.inj.stuck_sensor;
        let msg = CtlSamples {
            v_s: st_vs.unwrap_or(s.v_s),
            i_s: st_is.unwrap_or(s.i_s),
            v_o: st_vo.unwrap_or(s.v_o),
        }
        .to_wire(
            self.applied().enable,
            // What the stage itself detects; EMU_INJECTED only says that
            // a test fault is active (StageStatus), which real hardware
            // would not know about.
            !Faults::from_bits_truncate(self.faults.bits() & !Faults::EMU_INJECTED.bits())
                .is_empty(),
        );
        let bus_off = self.inj.bus_off_periods > 0;
        let dropped = !bus_off && self.inj.drop_samples > 0;
        let repeat = !bus_off && !dropped && self.inj.freeze_counter > 0 && self.stats.periods > 0;
        let counter = if repeat {
            self.last_sample
        } else {
            let c = self.sample_counter;
            self.last_sample = c;
            self.sample_counter = c.next();
            c
        };
        self.answered = false;
        self.expect_answer = false;
        let status_due =
            self.status_every > 0 && self.stats.periods.is_multiple_of(self.status_every);
        if bus_off {
            self.stats.bus_off_frames += 1 + u64::from(status_due);
            return Ok(false);
        }
        let mut answerable = true;
        if dropped {
            self.inj.drop_samples -= 1;
            self.stats.samples_dropped += 1;
            answerable = false;
        } else {
            let mut frame = encode(&msg, counter, self.base).frame;
            if self.inj.corrupt_crc > 0 {
                self.inj.corrupt_crc -= 1;
                frame.data[0] ^= 0x01;
                self.stats.samples_corrupted += 1;
            }
            if repeat {
                self.inj.freeze_counter -= 1;
                self.stats.samples_repeated += 1;
                answerable = false;
            }
            if self.inj.delay_ns > 0 {
                self.stats.samples_delayed += 1;
                let due = monotonic_ns().saturating_add(self.inj.delay_ns);
                match self.clock {
                    EmuClock::Lockstep => {
                        self.hold(bus, stop, due)?;
                        self.send(bus, &frame)?;
                        self.stats.samples_sent += 1;
                    }
                    EmuClock::Realtime => {
                        if self.delayed.len() < DELAY_QUEUE {
                            self.delayed.push_back((frame, due));
                        } else {
                            self.stats.delay_overflow += 1;
                        }
                    }
                }
            } else {
                self.send(bus, &frame)?;
                self.stats.samples_sent += 1;
            }
        }
        if status_due {
            let st = StageStatus {
                state: self.stage_state(),
                faults: self.faults,
                duty_rx_errors: self.stats.duty_bad as u16,
                stale_duty: self.stats.stale_duty as u16,
            };
            let enc = encode(&st, self.status_counter, self.base);
            self.status_counter = self.status_counter.next();
            self.send(bus, &enc.frame)?;
            self.stats.status_sent += 1;
        }
        self.expect_answer = answerable;
        Ok(answerable)
    }

    /// Lockstep `delay_samples`: handles received frames until `until`.
    fn hold<B: Bus>(&mut self, bus: &mut B, stop: &AtomicBool, until: u64) -> Result<(), EmuError> {
        loop {
            let now = monotonic_ns();
            if now >= until || stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            if let Some(rx) = self.rx(bus.recv_until(until.min(now.saturating_add(STOP_POLL_NS))))?
            {
                self.handle(&rx);
            }
        }
    }

    /// Realtime: handles frames and releases delayed `Samples` until `deadline`.
    fn receive_until<B: Bus>(&mut self, bus: &mut B, deadline: u64) -> Result<(), EmuError> {
        loop {
            self.release_delayed(bus, monotonic_ns())?;
            let until = self
                .delayed
                .front()
                .map_or(deadline, |&(_, t)| t.min(deadline));
            match self.rx(bus.recv_until(until))? {
                Some(rx) => self.handle(&rx),
                None if until >= deadline => return Ok(()),
                None => {}
            }
        }
    }

    fn release_delayed<B: Bus>(&mut self, bus: &mut B, now: u64) -> Result<(), EmuError> {
        while let Some(&(f, due)) = self.delayed.front() {
            if due > now {
                break;
            }
            self.delayed.pop_front();
            self.send(bus, &f)?;
            self.stats.samples_sent += 1;
        }
        Ok(())
    }
}
