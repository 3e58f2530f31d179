//! A minimal controller peer and a bus-free reference loop, for the
//! lockstep tests of this crate and the vcan smoke test.
//!
//! Not the daemon's loop, but its tick: [`run_controller_peer`] answers each
//! `Samples` frame with the `Duty` a [`vsc_tick::tick::Tick`] computes (the
//! daemon's controller and supervisor: WaitGrid, Ramp, Run, protections;
//! `vsc_config::SimConfig::tick` builds the one `vsc sim` runs; or, for
//! the stage's own recovery paths, an [`Unlatched`] controller), sends
//! scheduled `EmuCommand`s, and records what it saw, including each `Samples` frame's E2E classification (and,
//! with [`PeerConfig::e2e_discard`], it ignores unusable frames as the
//! daemon does). [`reference_frames`] runs the same controller against the
//! same plant in one thread, with the samples and the modulation passed
//! through the codec exactly as the bus carries them: an emulator in
//! lockstep over any bus must produce exactly these `Samples` frames.
//!
//! [`run_outer_peer`] is the split topology's counterpart: it answers each
//! `StageReport` with the `Reference` the daemon's split tick computes
//! from the report, echoing the report's alive counter.
//!
//! These allocate (logs); they are test tools, not RT code.

use vsc_bus::{Bus, BusError, Frame, monotonic_ns};
use vsc_control::{CurrentRefs, Duty as PlantDuty};
use vsc_plant::{Event, Load, Plant, PlantError, PlantParams, Schedule};
use vsc_proto::{
    CanBase, Counter, E2eConfig, E2eCounters, E2eReceiver, E2eStatus, EmuCommand, Message, MsgKind,
    Reference, Samples, StageReport, decode, encode,
};
use vsc_tick::tick::{Answer, Input, Tick};

/// An `EmuCommand` to send so that it acts before `Samples` number `at_sample`
/// (0-based) is taken: it goes out just before the `Duty` answering
/// `Samples` `at_sample - 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeerEvent {
    /// Index of the first `Samples` taken after the command (>= 1).
    pub at_sample: u64,
    /// The command.
    pub cmd: EmuCommand,
}

/// Behaviour of [`run_controller_peer`].
#[derive(Clone, Debug, PartialEq)]
pub struct PeerConfig {
    /// CAN id base.
    pub base: CanBase,
    /// Commands, in `at_sample` order.
    pub events: Vec<PeerEvent>,
    /// Answer `Samples` with index < this (`u64::MAX`: always). Samples
    /// from `resume_at` on are answered again.
    pub answer_below: u64,
    /// First index answered again after `answer_below` (`u64::MAX`: never).
    pub resume_at: u64,
    /// Return after this many `Samples`.
    pub max_samples: u64,
    /// Return when no frame arrives for this long \[ns\].
    pub idle_timeout_ns: u64,
    /// Neither run the controller on nor answer `Samples` frames the E2E
    /// check finds unusable (repeated counter, wrong sequence), as the
    /// daemon does; they are still logged. (Frames with a wrong CRC do not
    /// decode and are never answered.)
    pub e2e_discard: bool,
    /// From this `Samples` index on, answer with `pwm_enable = false`
    /// (`u64::MAX`: never).
    pub disable_from: u64,
}

impl PeerConfig {
    /// Answer every one of `max_samples` samples, no commands, 2 s idle timeout.
    pub fn new(base: CanBase, max_samples: u64) -> Self {
        Self {
            base,
            events: Vec::new(),
            answer_below: u64::MAX,
            resume_at: u64::MAX,
            max_samples,
            idle_timeout_ns: 2_000_000_000,
            e2e_discard: false,
            disable_from: u64::MAX,
        }
    }
}

/// What the peer saw.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PeerLog {
    /// Every `Samples` frame received, in order.
    pub frames: Vec<Frame>,
    /// Their decoded bus voltage \[V\].
    pub v_o: Vec<f64>,
    /// Their decoded grid voltage \[V\].
    pub v_s: Vec<f64>,
    /// Their decoded line current \[A\].
    pub i_s: Vec<f64>,
    /// E2E class of every frame received under the `Samples` id, in order
    /// (corrupted ones included, which are not in `frames`).
    pub e2e_status: Vec<E2eStatus>,
    /// The E2E receiver's counters (max counter jump 14, no timeout).
    pub e2e: E2eCounters,
    /// Their `pwm_active` flags.
    pub pwm_active: Vec<bool>,
    /// Their receive times \[ns, CLOCK_MONOTONIC\].
    pub t_rx_ns: Vec<u64>,
    /// `Duty` frames sent.
    pub duty_sent: u64,
    /// Frames other than `Samples` received (e.g. `StageStatus`).
    pub other_frames: u64,
    /// Why the peer returned: `true` = `max_samples` reached, `false` = idle.
    pub completed: bool,
}

/// What a peer answers each sample with.
pub trait PeerLaw {
    /// The duty for the decoded samples `s`.
    fn duty(&mut self, s: &Samples) -> PlantDuty;
}

/// The daemon's tick (full topology): its controller behind its
/// supervisor, which latches the stage's faults.
impl PeerLaw for Tick {
    fn duty(&mut self, s: &Samples) -> PlantDuty {
        match self.step(&Input::Samples(*s), 0).answer {
            Answer::Duty(d) => d,
            Answer::Reference { .. } => unreachable!("the peer runs the full topology"),
        }
    }
}

/// A bare controller enabled once its PLL locks, that latches nothing: for
/// the tests of the stage's own recovery (after its PWM watchdog fired, the
/// next enabled `Duty` re-enables it), which the daemon would not send
/// before a fault reset.
#[derive(Clone, Debug)]
pub struct Unlatched(pub vsc_control::Controller);

impl PeerLaw for Unlatched {
    fn duty(&mut self, s: &Samples) -> PlantDuty {
        let d = self.0.step(&s.into());
        let st = self.0.internals();
        if !st.enabled && st.locked {
            self.0.set_enabled(true);
        }
        d
    }
}

/// Answers `Samples` on `bus` with `law`'s duty (see the module
/// documentation).
pub fn run_controller_peer<B: Bus, L: PeerLaw>(
    bus: &mut B,
    ctl: &mut L,
    cfg: &PeerConfig,
) -> Result<PeerLog, BusError> {
    let cap = usize::try_from(cfg.max_samples.min(1 << 22)).unwrap_or(0);
    let mut log = PeerLog {
        frames: Vec::with_capacity(cap),
        v_o: Vec::with_capacity(cap),
        v_s: Vec::with_capacity(cap),
        i_s: Vec::with_capacity(cap),
        pwm_active: Vec::with_capacity(cap),
        t_rx_ns: Vec::with_capacity(cap),
        e2e_status: Vec::with_capacity(cap),
        ..PeerLog::default()
    };
    // Accept any counter jump (the fault tests drop frames) and never time out.
    let e2e_cfg = E2eConfig::new(Counter::MAX, u64::MAX).map_err(|_| BusError::Io(0))?;
    let mut e2e = E2eReceiver::new(MsgKind::Samples, e2e_cfg, 0);
    let mut duty_counter = Counter::ZERO;
    let mut cmd_counter = Counter::ZERO;
    let mut next_event = 0;
    while (log.frames.len() as u64) < cfg.max_samples {
        let Some(rx) = bus.recv_until(monotonic_ns() + cfg.idle_timeout_ns)? else {
            return Ok(log);
        };
        if cfg.base.kind_of(rx.frame.id) != Some(MsgKind::Samples) {
            log.other_frames += 1;
            continue;
        }
        let status = e2e.check(&rx.frame, rx.t_rx_ns);
        log.e2e_status.push(status);
        log.e2e = *e2e.counters();
        let Ok(Message::Samples(s)) = decode(&rx.frame, cfg.base) else {
            log.other_frames += 1;
            continue;
        };
        let k = log.frames.len() as u64;
        log.frames.push(rx.frame);
        log.v_o.push(s.v_o);
        log.v_s.push(s.v_s);
        log.i_s.push(s.i_s);
        log.pwm_active.push(s.pwm_active);
        log.t_rx_ns.push(rx.t_rx_ns);
        while let Some(ev) = cfg.events.get(next_event) {
            if ev.at_sample > k + 1 {
                break;
            }
            if ev.at_sample == k + 1 {
                bus.send(&encode(&ev.cmd, cmd_counter, cfg.base).frame)?;
                cmd_counter = cmd_counter.next();
            }
            next_event += 1;
        }
        if cfg.e2e_discard && !status.is_usable() {
            continue;
        }
        let mut d = ctl.duty(&s);
        if k >= cfg.disable_from {
            d = PlantDuty {
                m: 0.0,
                enable: false,
            };
        }
        if k < cfg.answer_below || k >= cfg.resume_at {
            let counter = Counter::new(rx.frame.counter()).unwrap_or(Counter::ZERO);
            bus.send(&encode(&d.to_wire(counter), duty_counter, cfg.base).frame)?;
            duty_counter = duty_counter.next();
            log.duty_sent += 1;
        }
    }
    log.completed = true;
    Ok(log)
}

/// The `Samples` frames an emulator in lockstep sends when `law` answers
/// every one of `n` samples and the load commands of `events` are applied
/// as [`PeerEvent`]s say (grid commands are not modelled here):
/// the plant stepped with the duty of the previous sample, samples and
/// modulation quantised by the codec, commands decoded from their frames.
pub fn reference_frames(
    plant: &PlantParams,
    vo0_v: f64,
    base: CanBase,
    law: &mut impl PeerLaw,
    events: &[PeerEvent],
    n: u64,
) -> Result<Vec<Frame>, PlantError> {
    let mut p = Plant::new(plant, vo0_v, Load::Open, Schedule::empty())?;
    let ts = plant.sampling_period_s();
    let mut pending = PlantDuty::default();
    let mut counter = Counter::ZERO;
    let mut out = Vec::with_capacity(usize::try_from(n).unwrap_or(0));
    let mut last = EmuCommand::default();
    for k in 0..n {
        for ev in events.iter().filter(|e| e.at_sample == k && k > 0) {
            // As the emulator: the command as decoded from its frame.
            let f = encode(&ev.cmd, Counter::ZERO, base).frame;
            if let Ok(Message::EmuCommand(c)) = decode(&f, base) {
                if c.load_connect != last.load_connect || c.load_resistance != last.load_resistance
                {
                    p.apply(Event::SetLoad(if c.load_connect {
                        Load::Resistor {
                            ohm: c.load_resistance,
                        }
                    } else {
                        Load::Open
                    }))?;
                }
                last = c;
            }
        }
        let s = p.sample();
        let msg = s.to_wire(pending.enable, false);
        let frame = encode(&msg, counter, base).frame;
        out.push(frame);
        let seen = match decode(&frame, base) {
            Ok(Message::Samples(q)) => q,
            _ => msg,
        };
        let d = law.duty(&seen);
        let df = encode(&d.to_wire(counter), Counter::ZERO, base).frame;
        let next = match decode(&df, base) {
            Ok(Message::Duty(q)) => PlantDuty::from(&q),
            _ => PlantDuty::default(),
        };
        p.step(pending, ts);
        pending = next;
        counter = counter.next();
    }
    Ok(out)
}

/// Behaviour of [`run_outer_peer`].
#[derive(Clone, Debug, PartialEq)]
pub struct OuterPeerConfig {
    /// CAN id base.
    pub base: CanBase,
    /// Return after this many `StageReport`s.
    pub max_reports: u64,
    /// Answer reports with index < this (`u64::MAX`: always).
    pub answer_below: u64,
    /// Return when no frame arrives for this long \[ns\].
    pub idle_timeout_ns: u64,
}

impl OuterPeerConfig {
    /// Answer every one of `max_reports` reports, 2 s idle timeout.
    pub fn new(base: CanBase, max_reports: u64) -> Self {
        Self {
            base,
            max_reports,
            answer_below: u64::MAX,
            idle_timeout_ns: 2_000_000_000,
        }
    }
}

/// What [`run_outer_peer`] saw.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OuterLog {
    /// Every `StageReport` decoded, in order.
    pub reports: Vec<StageReport>,
    /// E2E class of every frame under the `StageReport` id.
    pub e2e_status: Vec<E2eStatus>,
    /// The references sent, in order.
    pub refs: Vec<CurrentRefs>,
    /// `Reference` frames sent.
    pub refs_sent: u64,
    /// Frames other than `StageReport` (e.g. `StageStatus`).
    pub other_frames: u64,
    /// Index of the first report answered with PWM enabled.
    pub enabled_at: Option<u64>,
    /// `true` = `max_reports` reached, `false` = idle.
    pub completed: bool,
}

/// Answers `StageReport`s on `bus` with the references of `tick`, the
/// daemon's tick in the split topology (`vsc_config::SimConfig::tick` with
/// `topology = Split`: its DC-bus loop behind its supervisor, which
/// enables once the stage's PLL locks with the grid in its window and the
/// bus precharged, then ramps Vo_ref).
pub fn run_outer_peer<B: Bus>(
    bus: &mut B,
    tick: &mut Tick,
    cfg: &OuterPeerConfig,
) -> Result<OuterLog, BusError> {
    let cap = usize::try_from(cfg.max_reports.min(1 << 20)).unwrap_or(0);
    let mut log = OuterLog {
        reports: Vec::with_capacity(cap),
        e2e_status: Vec::with_capacity(cap),
        refs: Vec::with_capacity(cap),
        ..OuterLog::default()
    };
    let e2e_cfg = E2eConfig::new(Counter::MAX, u64::MAX).map_err(|_| BusError::Io(0))?;
    let mut e2e = E2eReceiver::new(MsgKind::StageReport, e2e_cfg, 0);
    let mut counter = Counter::ZERO;
    while (log.reports.len() as u64) < cfg.max_reports {
        let Some(rx) = bus.recv_until(monotonic_ns() + cfg.idle_timeout_ns)? else {
            return Ok(log);
        };
        if cfg.base.kind_of(rx.frame.id) != Some(MsgKind::StageReport) {
            log.other_frames += 1;
            continue;
        }
        let status = e2e.check(&rx.frame, rx.t_rx_ns);
        log.e2e_status.push(status);
        let Ok(Message::StageReport(r)) = decode(&rx.frame, cfg.base) else {
            continue;
        };
        let k = log.reports.len() as u64;
        log.reports.push(r);
        if !status.is_usable() {
            continue;
        }
        let Answer::Reference {
            ip_ref,
            iq_ref,
            enable,
        } = tick.step(&Input::Report(r), 0).answer
        else {
            unreachable!("the outer peer runs the split topology")
        };
        if enable && log.enabled_at.is_none() {
            log.enabled_at = Some(k);
        }
        log.refs.push(CurrentRefs { ip_ref, iq_ref });
        if k < cfg.answer_below {
            let msg = Reference {
                report_counter: Counter::new(rx.frame.counter()).unwrap_or(Counter::ZERO),
                ip_ref,
                iq_ref,
                enable,
            };
            bus.send(&encode(&msg, counter, cfg.base).frame)?;
            counter = counter.next();
            log.refs_sent += 1;
        }
    }
    log.completed = true;
    Ok(log)
}
