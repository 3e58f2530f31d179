//! Injected faults: arming (`EmuCommand` / `--inject`), the per-period
//! countdown of the timed ones and clearing.

use super::*;

impl Emulator {
    /// Counts down the timed faults after a period's plant step.
    pub(crate) fn tick(&mut self) {
        let inj = &mut self.inj;
        if inj.bus_off_periods > 0 {
            inj.bus_off_periods -= 1;
        }
        if inj.pwm_stuck_periods > 0 {
            inj.pwm_stuck_periods -= 1;
            self.stats.pwm_stuck_periods += 1;
        }
        if inj.grid_loss_periods > 0 {
            inj.grid_loss_periods -= 1;
            self.stats.grid_loss_periods += 1;
            if inj.grid_loss_periods == 0 {
                self.set_grid_scale(self.grid_scale_cmd);
            }
        }
    }

    pub(crate) fn set_grid_scale(&mut self, k: f64) {
        // In [0, 2] by construction (1 - grid_sag with the wire's range, or
        // 0), so the plant cannot refuse it.
        let _ = self.plant.apply(Event::GridScale(k));
    }

    /// Periods of `ms` milliseconds, rounded up.
    pub(crate) fn ms_periods(&self, ms: u16) -> u64 {
        (u64::from(ms) * 1_000_000).div_ceil(self.ts_ns)
    }

    /// Arms `fault` (see the crate documentation).
    pub(crate) fn arm(&mut self, fault: EmuFault, param: u16) -> Result<(), EmuError> {
        match fault {
            EmuFault::None => {
                self.clear_faults();
                return Ok(());
            }
            EmuFault::DropSamples => self.inj.drop_samples = u32::from(param),
            EmuFault::CorruptCrc => self.inj.corrupt_crc = u32::from(param),
            EmuFault::FreezeCounter => self.inj.freeze_counter = u32::from(param),
            EmuFault::DelaySamples => self.inj.delay_ns = u64::from(param) * 1_000,
            EmuFault::BusOff => {
                self.inj.bus_off_periods = self.ms_periods(param);
                self.faults.insert(Faults::BUS_OFF);
            }
            EmuFault::OvervoltageTrip => {
                self.tripped = true;
                self.inj.overvoltage_trip = true;
                self.faults.insert(Faults::OVERVOLTAGE);
                self.pending = PWM_OFF;
            }
            EmuFault::PwmStuck => {
                if self.inj.pwm_stuck_periods == 0 {
                    self.stuck_duty = self.pending;
                }
                self.inj.pwm_stuck_periods = self.ms_periods(param);
            }
            EmuFault::GridLoss => {
                self.inj.grid_loss_periods = self.ms_periods(param);
                if self.inj.grid_loss_periods > 0 {
                    self.set_grid_scale(0.0);
                }
            }
            EmuFault::StuckSensor => {
                let s = self.plant.sample();
                let (slot, v) = match param {
                    0 => (0, s.v_s),
                    1 => (1, s.i_s),
                    2 => (2, s.v_o),
                    _ => return Err(EmuError::BadFaultParam { fault, param }),
                };
                self.inj.stuck_sensor[slot] = Some(v);
            }
            EmuFault::ShortCircuit => {
                self.plant.apply(Event::BridgeShort(true))?;
                self.inj.short_circuit = true;
            }
        }
        self.faults.insert(Faults::EMU_INJECTED);
        Ok(())
    }

    pub(crate) fn clear_faults(&mut self) {
        let was = self.inj;
        self.inj = InjectedFaults::default();
        self.tripped = false;
        self.faults
            .remove(Faults::OVERVOLTAGE | Faults::EMU_INJECTED | Faults::BUS_OFF);
        if was.grid_loss_periods > 0 {
            self.set_grid_scale(self.grid_scale_cmd);
        }
        if was.short_circuit {
            // BridgeShort has no parameter to refuse.
            let _ = self.plant.apply(Event::BridgeShort(false));
        }
    }
}
