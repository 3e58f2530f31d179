//! The frames the stage receives: `Duty` (E2E, the answer to the latest
//! `Samples`), `EmuCommand` (counted, then applied to the plant or armed).

use super::*;

impl Emulator {
    pub(crate) fn handle(&mut self, rx: &RxFrame) {
        match self.base.kind_of(rx.frame.id) {
            Some(MsgKind::Duty) if self.stage.is_none() => self.handle_duty(rx),
            Some(MsgKind::Reference) if self.stage.is_some() => self.handle_reference(rx),
            Some(MsgKind::EmuCommand) => self.handle_command(rx),
            Some(MsgKind::DaemonStatus) => {
                if let Some(st) = self.stage.as_mut() {
                    st.on_frame(&rx.frame);
                }
                if let Ok(Message::DaemonStatus(d)) = decode(&rx.frame, self.base)
                    && d.state == DaemonState::Shutdown
                {
                    self.stop_requested = true;
                }
            }
            _ => self.stats.other_frames += 1,
        }
    }

    pub(crate) fn handle_duty(&mut self, rx: &RxFrame) {
        if !self.duty_rx.check(&rx.frame, rx.t_rx_ns).is_usable() {
            self.stats.duty_bad += 1;
            return;
        }
        let Ok(Message::Duty(d)) = decode(&rx.frame, self.base) else {
            self.stats.duty_bad += 1;
            return;
        };
        self.stats.duty_ok += 1;
        let answers = self.expect_answer && d.sample_counter == self.last_sample;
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
                    self.unanswered_ns = 0;
                    self.pending = if self.latched_off || self.tripped {
                        PWM_OFF
                    } else {
                        PlantDuty::from(&d)
                    };
                }
            }
            EmuClock::Realtime => self.newest = Some(d),
        }
    }

    pub(crate) fn handle_command(&mut self, rx: &RxFrame) {
        if !self.cmd_rx.check(&rx.frame, rx.t_rx_ns).is_usable() {
            self.stats.commands_rejected += 1;
            return;
        }
        let Ok(Message::EmuCommand(c)) = decode(&rx.frame, self.base) else {
            self.stats.commands_rejected += 1;
            return;
        };
        let _ = self.count_command(&c);
    }

    pub(crate) fn count_command(&mut self, c: &EmuCommand) -> Result<(), EmuError> {
        if let Some(n) = self
            .stats
            .fault_commands
            .get_mut(usize::from(c.fault.raw()))
        {
            *n += 1;
        }
        let r = self.apply_command(c);
        match r {
            Ok(()) => self.stats.commands_applied += 1,
            Err(_) => self.stats.commands_rejected += 1,
        }
        r
    }

    /// Applies a command; on error nothing has changed.
    pub(crate) fn apply_command(&mut self, c: &EmuCommand) -> Result<(), EmuError> {
        let last = self.last_cmd;
        if c.fault == EmuFault::StuckSensor && c.fault_param > 2 {
            return Err(EmuError::BadFaultParam {
                fault: c.fault,
                param: c.fault_param,
            });
        }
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
            self.grid_scale_cmd = 1.0 - c.grid_sag;
            if self.inj.grid_loss_periods == 0 {
                self.plant.apply(Event::GridScale(self.grid_scale_cmd))?;
            }
        }
        if c.freq_step != last.freq_step {
            self.plant
                .apply(Event::GridFreq(self.f_nominal_hz + c.freq_step))?;
        }
        if (c.fault, c.fault_param) != (last.fault, last.fault_param) {
            self.arm(c.fault, c.fault_param)?;
        }
        self.last_cmd = *c;
        Ok(())
    }
}
