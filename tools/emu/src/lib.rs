//! vsc-emu: the emulated power stage on a CAN bus.
//!
//! An [`Emulator`] owns a [`vsc_plant::Plant`] and speaks the vsc wire format
//! over any [`vsc_bus::Bus`]: it sends `Samples` every sampling period
//! (`Ts = 1/(2 f_sw)`), applies the `Duty` frames the controller answers
//! with, sends `StageStatus` every `status_period_ns`, and obeys
//! `EmuCommand` frames (load, grid sag, frequency step).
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
//!   or after `pwm_timeout_ns` of wall time without it. Deterministic over
//!   any bus; wall time per period is the round trip.
//! - [`EmuClock::Realtime`]: periods end at absolute CLOCK_MONOTONIC times
//!   `t0 + k Ts` (the receive waits take the absolute deadline, so there is
//!   no drift); the newest valid `Duty` received is used at each boundary,
//!   stale or not. A boundary already passed by more than a period is counted
//!   in [`EmuStats::overruns`] and skipped (never bunched): plant time then
//!   lags wall time.
//!
//! # PWM watchdog
//!
//! When no valid `Duty` has arrived for `pwm_timeout_ns` (lockstep: the
//! answer did not come in time) the stage disables its PWM by itself: the
//! plant sees `enable = false` (diode rectifier), `PWM_WATCHDOG` is set in the
//! fault bits, and this stays latched until a valid `Duty` with
//! `pwm_enable` arrives. Each expiry that switched an enabled PWM off counts
//! once in [`EmuStats::pwm_timeouts`].
//!
//! # E2E and faults
//!
//! `Duty` frames go through a [`vsc_proto::E2eReceiver`] (max counter jump
//! [`DUTY_MAX_DELTA`], timeout `pwm_timeout_ns`); a frame that is not
//! usable, or whose values do not decode, is counted in
//! [`EmuStats::duty_bad`] (per class in [`EmuStats::duty_e2e`]) and ignored.
//! `EmuCommand` fault selectors are counted per selector; of them only
//! `overvoltage_trip` acts for now (PWM off, state `fault`, until a command
//! with `fault = none`). A `DaemonStatus` in state `shutdown` stops [`Emulator::run`].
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

pub mod alloc_count;
pub mod sequence;
pub mod testing;

use std::sync::atomic::{AtomicBool, Ordering};

use vsc_bus::{Bus, BusError, RxFrame, monotonic_ns};
use vsc_control::Duty as PlantDuty;
use vsc_plant::{Event, Load, Plant, PlantError, PlantParams, Schedule};
use vsc_proto::{
    CanBase, Counter, DaemonState, Duty, E2eConfig, E2eCounters, E2eReceiver, EmuCommand, EmuFault,
    Faults, Message, MsgKind, Samples, StageState, StageStatus, decode, encode,
};

/// Largest accepted jump of the `Duty` alive counter (up to 2 lost frames).
pub const DUTY_MAX_DELTA: u8 = 3;

/// Longest single receive wait in lockstep, so `stop` is seen promptly \[ns\].
const STOP_POLL_NS: u64 = 50_000_000;

/// How the emulator's periods are paced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EmuClock {
    /// Real time: a fixed-rate absolute clock at the sampling rate.
    Realtime,
    /// Lockstep: each period waits for the controller's answer.
    #[default]
    Lockstep,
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
    /// PWM watchdog: longest time without a valid `Duty` \[ns\], > 0.
    pub pwm_timeout_ns: u64,
    /// `StageStatus` period \[ns\] of plant time (0 = never sent).
    pub status_period_ns: u64,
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
        }
    }
}

/// What the emulator did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EmuStats {
    /// Sampling periods run (plant steps).
    pub periods: u64,
    /// `Samples` frames sent.
    pub samples_sent: u64,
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
    pub fault_commands: [u64; 9],
    /// Frames of other kinds or unknown ids received.
    pub other_frames: u64,
    /// Sends refused by a full bus queue.
    pub tx_full: u64,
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
    stop_requested: bool,
    stats: EmuStats,
}

const PWM_OFF: PlantDuty = PlantDuty {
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
            stop_requested: false,
            stats: EmuStats {
                max_vo_v: cfg.vo0_v,
                ..EmuStats::default()
            },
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
        s
    }

    /// Active stage fault bits.
    pub fn faults(&self) -> Faults {
        self.faults
    }

    /// Sampling period \[ns\].
    pub fn sampling_period_ns(&self) -> u64 {
        self.ts_ns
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
            if self.clock == EmuClock::Realtime {
                self.choose_realtime_duty(monotonic_ns());
            }
            self.send_samples(bus)?;
            self.plant.step(self.pending, self.ts_s);
            self.stats.periods += 1;
            match self.clock {
                EmuClock::Lockstep => self.wait_answer(bus, stop)?,
                EmuClock::Realtime => {
                    next_boundary += self.ts_ns;
                    while let Some(rx) = bus.recv_until(next_boundary)? {
                        self.handle(&rx);
                    }
                    let now = monotonic_ns();
                    if now >= next_boundary + self.ts_ns {
                        let missed = (now - next_boundary) / self.ts_ns;
                        self.stats.overruns += missed;
                        next_boundary += missed * self.ts_ns;
                    }
                }
            }
        }
        self.stats.wall_ns += monotonic_ns().saturating_sub(t_start);
        Ok(self.stats())
    }

    fn stage_state(&self) -> StageState {
        if self.tripped {
            StageState::Fault
        } else if self.pending.enable {
            StageState::Running
        } else {
            StageState::Standby
        }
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

    fn send_samples<B: Bus>(&mut self, bus: &mut B) -> Result<(), EmuError> {
        let s = self.plant.sample();
        if s.v_o > self.stats.max_vo_v {
            self.stats.max_vo_v = s.v_o;
        }
        let msg = Samples {
            v_s: s.v_s,
            i_s: s.i_s,
            v_o: s.v_o,
            pwm_active: self.pending.enable,
            stage_fault: !self.faults.is_empty(),
        };
        let enc = encode(&msg, self.sample_counter, self.base);
        self.last_sample = self.sample_counter;
        self.sample_counter = self.sample_counter.next();
        self.answered = false;
        self.send(bus, &enc.frame)?;
        self.stats.samples_sent += 1;
        if self.status_every > 0 && self.stats.periods.is_multiple_of(self.status_every) {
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
        Ok(())
    }

    /// Lockstep: receive until the answer to the last `Samples` or the watchdog.
    fn wait_answer<B: Bus>(&mut self, bus: &mut B, stop: &AtomicBool) -> Result<(), EmuError> {
        let deadline = monotonic_ns().saturating_add(self.pwm_timeout_ns);
        loop {
            let now = monotonic_ns();
            if now >= deadline {
                break;
            }
            let slice_end = deadline.min(now.saturating_add(STOP_POLL_NS));
            match bus.recv_until(slice_end)? {
                Some(rx) => {
                    self.handle(&rx);
                    if self.answered || self.stop_requested {
                        return Ok(());
                    }
                }
                None if stop.load(Ordering::Relaxed) => return Ok(()),
                None => {}
            }
        }
        // No answer in time: the watchdog, whatever the E2E timer says.
        self.duty_rx.check_timeout(monotonic_ns());
        self.watchdog_fired();
        Ok(())
    }

    /// Realtime: the duty for the period starting now.
    fn choose_realtime_duty(&mut self, now: u64) {
        let before = self.duty_rx.counters().timeouts;
        self.duty_rx.check_timeout(now);
        if self.duty_rx.counters().timeouts != before {
            self.watchdog_fired();
        }
        self.pending = match self.newest {
            Some(d) if !self.latched_off && !self.tripped => to_plant(d),
            _ => PWM_OFF,
        };
    }

    fn watchdog_fired(&mut self) {
        if self.pending.enable && !self.latched_off {
            self.stats.pwm_timeouts += 1;
        }
        if self.pending.enable || self.newest.is_some_and(|d| d.pwm_enable) {
            self.faults.insert(Faults::PWM_WATCHDOG);
        }
        self.latched_off = true;
        self.newest = None;
        self.pending = PWM_OFF;
    }

    fn handle(&mut self, rx: &RxFrame) {
        match self.base.kind_of(rx.frame.id) {
            Some(MsgKind::Duty) => self.handle_duty(rx),
            Some(MsgKind::EmuCommand) => self.handle_command(rx),
            Some(MsgKind::DaemonStatus) => {
                if let Ok(Message::DaemonStatus(d)) = decode(&rx.frame, self.base)
                    && d.state == DaemonState::Shutdown
                {
                    self.stop_requested = true;
                }
            }
            _ => self.stats.other_frames += 1,
        }
    }

    fn handle_duty(&mut self, rx: &RxFrame) {
        if !self.duty_rx.check(&rx.frame, rx.t_rx_ns).is_usable() {
            self.stats.duty_bad += 1;
            return;
        }
        let Ok(Message::Duty(d)) = decode(&rx.frame, self.base) else {
            self.stats.duty_bad += 1;
            return;
        };
        self.stats.duty_ok += 1;
        let answers = d.sample_counter == self.last_sample;
        if !answers {
            self.stats.stale_duty += 1;
        }
        if d.pwm_enable {
            self.latched_off = false;
            self.faults.remove(Faults::PWM_WATCHDOG);
        }
        match self.clock {
            EmuClock::Lockstep => {
                if answers && !self.answered {
                    self.answered = true;
                    self.pending = if self.latched_off || self.tripped {
                        PWM_OFF
                    } else {
                        to_plant(d)
                    };
                }
            }
            EmuClock::Realtime => self.newest = Some(d),
        }
    }

    fn handle_command(&mut self, rx: &RxFrame) {
        if !self.cmd_rx.check(&rx.frame, rx.t_rx_ns).is_usable() {
            self.stats.commands_rejected += 1;
            return;
        }
        let Ok(Message::EmuCommand(c)) = decode(&rx.frame, self.base) else {
            self.stats.commands_rejected += 1;
            return;
        };
        if let Some(n) = self
            .stats
            .fault_commands
            .get_mut(usize::from(c.fault.raw()))
        {
            *n += 1;
        }
        match self.apply_command(&c) {
            Ok(()) => self.stats.commands_applied += 1,
            Err(_) => self.stats.commands_rejected += 1,
        }
    }

    fn apply_command(&mut self, c: &EmuCommand) -> Result<(), PlantError> {
        let last = self.last_cmd;
        if c.load_connect != last.load_connect || c.load_resistance != last.load_resistance {
            let load = if c.load_connect {
                Load::Resistor {
                    ohm: c.load_resistance,
                }
            } else {
                Load::Open
            };
            self.plant.apply(Event::SetLoad(load))?;
        }
        if c.grid_sag != last.grid_sag {
            self.plant.apply(Event::GridScale(1.0 - c.grid_sag))?;
        }
        if c.freq_step != last.freq_step {
            self.plant
                .apply(Event::GridFreq(self.f_nominal_hz + c.freq_step))?;
        }
        match c.fault {
            EmuFault::OvervoltageTrip => {
                self.tripped = true;
                self.faults
                    .insert(Faults::OVERVOLTAGE | Faults::EMU_INJECTED);
                self.pending = PWM_OFF;
            }
            EmuFault::None => {
                self.tripped = false;
                self.faults
                    .remove(Faults::OVERVOLTAGE | Faults::EMU_INJECTED);
            }
            _ => self.faults.insert(Faults::EMU_INJECTED),
        }
        self.last_cmd = *c;
        Ok(())
    }
}

fn to_plant(d: Duty) -> PlantDuty {
    PlantDuty {
        m: if d.pwm_enable { d.modulation } else { 0.0 },
        enable: d.pwm_enable,
    }
}
