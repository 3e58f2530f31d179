//! Harmonic content of the line current from sample batches: what `vsc mon`
//! (and any other subscriber) shows as %I3 %I5 %I7 %I9 and THD.
//!
//! [`line_current_spectrum`] takes the newest whole grid cycles of a run of
//! [`TickRecord`]s and hands their `i_s` to the one harmonic analyser,
//! [`vsc_control::spectrum`] (a DFT at `h * f_grid`, so the grid frequency
//! need not divide the sampling rate: 50.5 Hz at 20 kHz is 396.04 samples
//! per cycle).
//!
//! [`Window`] keeps the newest contiguous records of one rig (a gap in the
//! sequence numbers starts it afresh, since a DFT across a gap is wrong) and
//! estimates the grid frequency (from the PLL's `omega`) and the sampling
//! period (from `t_ns`) for it: [`Rates`], the one estimator of both.
//!
//! Pure: nothing here does I/O.

use vsc_control::spectrum::{Spectrum, spectrum};
use vsc_payload::TickRecord;

/// Below this fundamental peak \[A\] there is no meaningful line current:
/// [`line_current_spectrum`] returns None.
pub const MIN_FUNDAMENTAL_A: f64 = 0.05;

/// Grid frequency assumed when the records carry no plausible PLL frequency
/// \[Hz\].
pub const NOMINAL_F_GRID_HZ: f64 = 50.0;

/// Sampling period assumed when the records' times are not usable \[s\]
/// (20 kHz).
pub const NOMINAL_DT_S: f64 = 50e-6;

/// Accepted range of a PLL frequency estimate \[Hz\]; outside it the nominal
/// one is used.
pub const F_GRID_RANGE_HZ: (f64, f64) = (40.0, 70.0);

/// Accepted range of a sampling period estimate \[s\]; outside it the
/// nominal one is used.
pub const DT_RANGE_S: (f64, f64) = (5e-6, 1e-3);

/// The [`Spectrum`] of the line current `i_s` over the largest whole number
/// of grid cycles at the end of `records` (the newest ones), for a grid at
/// `f_grid_hz` sampled every `dt_s`; the records must be uniformly spaced
/// (contiguous sequence numbers, see [`Window`]).
///
/// None with less than one grid cycle of records, non-positive or
/// non-finite `f_grid_hz` / `dt_s`, or a fundamental below
/// [`MIN_FUNDAMENTAL_A`].
pub fn line_current_spectrum(
    records: &[TickRecord],
    f_grid_hz: f64,
    dt_s: f64,
) -> Option<Spectrum> {
    if !(f_grid_hz.is_finite() && dt_s.is_finite() && f_grid_hz > 0.0 && dt_s > 0.0) {
        return None;
    }
    let per_cycle = 1.0 / (f_grid_hz * dt_s);
    let i_s: Vec<f64> = records.iter().map(|r| r.i_s).collect();
    spectrum(&i_s, per_cycle).filter(|s| s.fundamental_peak >= MIN_FUNDAMENTAL_A)
}

/// Grid frequency of `records` from the PLL ([`Rates::grid_frequency_hz`]).
pub fn grid_frequency_hz(records: &[TickRecord]) -> f64 {
    Rates::over(records).grid_frequency_hz()
}

/// Sampling period of `records` ([`Rates::sample_period_s`]).
pub fn sample_period_s(records: &[TickRecord]) -> f64 {
    Rates::over(records).sample_period_s()
}

/// The grid frequency of a mean PLL frequency `omega` \[rad/s\]: `omega /
/// 2 pi` \[Hz\], [`NOMINAL_F_GRID_HZ`] outside [`F_GRID_RANGE_HZ`] (PLL not
/// running).
pub fn grid_hz_of_mean_omega(omega: f64) -> f64 {
    let f = omega / core::f64::consts::TAU;
    if f.is_finite() && (F_GRID_RANGE_HZ.0..=F_GRID_RANGE_HZ.1).contains(&f) {
        f
    } else {
        NOMINAL_F_GRID_HZ
    }
}

/// The one estimator of a run's grid frequency and sampling period, fed
/// one record at a time (O(1) state): [`Window`] folds it over its records,
/// `vsc log` streams a whole recording through it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Rates {
    n: u64,
    omega_sum: f64,
    /// Sum of the phase advances between consecutive ticks \[rad\].
    dtheta: f64,
    /// Sum of the PLL frequencies over the same ticks \[rad/s\].
    omega_dtheta: f64,
    /// (seq, t_ns) of the first record.
    first: Option<(u64, u64)>,
    /// The previous record.
    last: Option<TickRecord>,
}

impl Rates {
    /// The estimates over `records`.
    pub fn over(records: &[TickRecord]) -> Self {
        let mut r = Rates::default();
        for x in records {
            r.push(x);
        }
        r
    }

    /// Takes the next record.
    pub fn push(&mut self, r: &TickRecord) {
        if let Some(p) = self.last
            && r.seq == p.seq + 1
            && p.omega > 0.0
        {
            self.dtheta += (r.theta - p.theta).rem_euclid(core::f64::consts::TAU);
            self.omega_dtheta += p.omega;
        }
        self.first.get_or_insert((r.seq, r.t_ns));
        self.last = Some(*r);
        self.n += 1;
        self.omega_sum += r.omega;
    }

    /// Records taken.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// Grid frequency from the PLL: mean `omega / 2 pi` \[Hz\];
    /// [`NOMINAL_F_GRID_HZ`] with no record or outside [`F_GRID_RANGE_HZ`]
    /// (PLL not running).
    pub fn grid_frequency_hz(&self) -> f64 {
        if self.n == 0 {
            return NOMINAL_F_GRID_HZ;
        }
        grid_hz_of_mean_omega(self.omega_sum / self.n as f64)
    }

    /// Sampling period \[s\]: from the PLL when it runs (the phase advance
    /// per tick over the frequency, `sum wrap(theta[k+1] - theta[k]) / sum
    /// omega[k]` over consecutive ticks: the controller's own period, right
    /// under a lockstep emulator too, where the receive times are not the
    /// plant's), else from the receive times and sequence numbers, `(t_last
    /// - t_first) / (seq_last - seq_first)`; [`NOMINAL_DT_S`] with fewer than
    /// two records or outside [`DT_RANGE_S`].
    pub fn sample_period_s(&self) -> f64 {
        let ok = |dt: f64| dt.is_finite() && (DT_RANGE_S.0..=DT_RANGE_S.1).contains(&dt);
        if self.omega_dtheta > 0.0 && ok(self.dtheta / self.omega_dtheta) {
            return self.dtheta / self.omega_dtheta;
        }
        let (Some((seq_a, t_a)), Some(b)) = (self.first, self.last) else {
            return NOMINAL_DT_S;
        };
        if b.seq <= seq_a || b.t_ns <= t_a {
            return NOMINAL_DT_S;
        }
        let dt = (b.t_ns - t_a) as f64 * 1e-9 / (b.seq - seq_a) as f64;
        if ok(dt) { dt } else { NOMINAL_DT_S }
    }
}

/// The newest records of one rig, at most `capacity`, with contiguous
/// sequence numbers: a record whose `seq` is not the previous one's + 1
/// clears the window first (a lost batch, a daemon restart).
#[derive(Clone, Debug)]
pub struct Window {
    capacity: usize,
    buf: Vec<TickRecord>,
    resets: u64,
}

impl Window {
    /// An empty window of at most `capacity` records (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Window {
            capacity,
            buf: Vec::with_capacity(2 * capacity),
            resets: 0,
        }
    }

    /// Capacity \[records\].
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Appends `records` (in order), dropping the oldest beyond the capacity.
    pub fn extend(&mut self, records: &[TickRecord]) {
        for r in records {
            if let Some(last) = self.buf.last()
                && last.seq.checked_add(1) != Some(r.seq)
            {
                self.buf.clear();
                self.resets += 1;
            }
            // Amortised O(1): drain only when twice the capacity is reached.
            if self.buf.len() == 2 * self.capacity {
                self.buf.drain(..self.capacity);
            }
            self.buf.push(*r);
        }
    }

    /// The records, oldest first (at most the capacity).
    pub fn records(&self) -> &[TickRecord] {
        &self.buf[self.buf.len().saturating_sub(self.capacity)..]
    }

    /// Records held.
    pub fn len(&self) -> usize {
        self.records().len()
    }

    /// No record held.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Times a discontinuity in the sequence numbers cleared the window.
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// Empties the window.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// Grid frequency of the held records ([`grid_frequency_hz`]).
    pub fn grid_frequency_hz(&self) -> f64 {
        grid_frequency_hz(self.records())
    }

    /// Sampling period of the held records ([`sample_period_s`]).
    pub fn sample_period_s(&self) -> f64 {
        sample_period_s(self.records())
    }

    /// The line current's [`Spectrum`] over the held records' newest whole
    /// cycles, with the estimated grid frequency and sampling period.
    pub fn spectrum(&self) -> Option<Spectrum> {
        line_current_spectrum(
            self.records(),
            self.grid_frequency_hz(),
            self.sample_period_s(),
        )
    }

    /// Mean v_o \[V\] over the newest whole grid cycles held (which cancels
    /// the double-frequency ripple), or over every record held when under
    /// a cycle; None when empty.
    pub fn vo_mean(&self) -> Option<f64> {
        let r = self.records();
        if r.is_empty() {
            return None;
        }
        let per_cycle = 1.0 / (self.grid_frequency_hz() * self.sample_period_s());
        let cycles = (r.len() as f64 / per_cycle + 1e-9).floor();
        let n = if cycles >= 1.0 {
            ((cycles * per_cycle).round() as usize).clamp(1, r.len())
        } else {
            r.len()
        };
        let r = &r[r.len() - n..];
        Some(r.iter().map(|r| r.v_o).sum::<f64>() / n as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::TAU;

    const DT: f64 = 50e-6;

    /// `n` records of i_s = 6 cos(wt) + 0.12 cos(3wt) + 0.03 cos(5wt + 1) at
    /// `f` Hz, sampled every 50 us from phase `phase0`, with seq from 0 and
    /// t_ns on the 50 us grid.
    fn signal(n: usize, f: f64, phase0: f64) -> Vec<TickRecord> {
        (0..n)
            .map(|k| {
                let th = TAU * f * k as f64 * DT + phase0;
                TickRecord {
                    seq: k as u64,
                    t_ns: 1_000_000_000 + 50_000 * k as u64,
                    i_s: 6.0 * th.cos() + 0.12 * (3.0 * th).cos() + 0.03 * (5.0 * th + 1.0).cos(),
                    v_o: 400.0 + 2.0 * (2.0 * th).sin(),
                    omega: TAU * f,
                    ..TickRecord::default()
                }
            })
            .collect()
    }

    fn thd_expected() -> f64 {
        (2.0f64 * 2.0 + 0.5 * 0.5).sqrt()
    }

    fn assert_content(h: &Spectrum, tol: f64) {
        assert!(
            (h.fundamental_peak - 6.0).abs() < 6.0 * tol / 100.0,
            "{h:?}"
        );
        assert!((h.pct(3) - 2.0).abs() < tol, "{h:?}");
        assert!((h.pct(5) - 0.5).abs() < tol, "{h:?}");
        assert!(h.pct(7) < tol && h.pct(9) < tol, "{h:?}");
        assert!((h.thd_percent() - thd_expected()).abs() < tol, "{h:?}");
    }

    #[test]
    fn known_content_at_50_hz_whole_cycles() {
        // 10 cycles of 400 samples and one more (the newest 4000 are used).
        let r = signal(4001, 50.0, 0.3);
        let h = line_current_spectrum(&r, 50.0, DT).unwrap();
        assert_eq!(h.cycles, 10);
        assert_content(&h, 0.001);
        // Spectrally exact here: far below the tolerance.
        assert!((h.pct(3) - 2.0).abs() < 1e-9, "{h:?}");
        assert!((h.thd_percent() - thd_expected()).abs() < 1e-9, "{h:?}");
    }

    #[test]
    fn a_non_integer_number_of_cycles_is_truncated_to_whole_ones() {
        // 7.37 cycles: the newest 7 are used, the content is unchanged.
        let r = signal(2948, 50.0, 1.1);
        let h = line_current_spectrum(&r, 50.0, DT).unwrap();
        assert_eq!(h.cycles, 7);
        assert_content(&h, 0.001);
        // Without truncation (a DFT over all 2948 samples) the leakage
        // would be visible: %I3 of a 7.37-cycle rectangle is far off.
        let n = r.len() as f64;
        let dft = |h: f64| {
            let (mut re, mut im) = (0.0, 0.0);
            for (k, x) in r.iter().enumerate() {
                let a = TAU * 50.0 * h * k as f64 * DT;
                re += x.i_s * a.cos();
                im -= x.i_s * a.sin();
            }
            2.0 / n * re.hypot(im)
        };
        assert!((100.0 * dft(3.0) / dft(1.0) - 2.0).abs() > 0.05);
    }

    #[test]
    fn a_50_5_hz_grid_is_still_exact() {
        // 396.04 samples per cycle, 12 cycles and a bit.
        let r = signal(4800, 50.5, 0.7);
        let h = line_current_spectrum(&r, 50.5, DT).unwrap();
        assert_eq!(h.cycles, 12);
        assert_content(&h, 0.001);
        // The fractional last step keeps the error at ~1e-7 %.
        assert_content(&h, 1e-5);
        // A 50 Hz assumption on the same data is visibly wrong: leakage.
        let wrong = line_current_spectrum(&r, 50.0, DT).unwrap();
        assert!((wrong.pct(3) - 2.0).abs() > 0.01, "{wrong:?}");
    }

    #[test]
    fn exactly_one_cycle_is_enough_and_less_is_none() {
        let r = signal(400, 50.0, 0.0);
        let h = line_current_spectrum(&r, 50.0, DT).unwrap();
        assert_eq!(h.cycles, 1);
        assert_content(&h, 0.001);
        assert_eq!(line_current_spectrum(&r[..399], 50.0, DT), None);
        assert_eq!(line_current_spectrum(&[], 50.0, DT), None);
        assert_eq!(line_current_spectrum(&r, 0.0, DT), None);
        assert_eq!(line_current_spectrum(&r, 50.0, f64::NAN), None);
    }

    #[test]
    fn silence_and_a_tiny_current_return_none() {
        let mut r = signal(4001, 50.0, 0.0);
        for x in &mut r {
            x.i_s = 0.0;
        }
        assert_eq!(line_current_spectrum(&r, 50.0, DT), None);
        // 0.04 A peak: below the 0.05 A threshold; 0.06 A: measured.
        let scaled = |a: f64| -> Vec<TickRecord> {
            signal(4001, 50.0, 0.0)
                .into_iter()
                .map(|mut x| {
                    x.i_s *= a / 6.0;
                    x
                })
                .collect()
        };
        assert_eq!(line_current_spectrum(&scaled(0.04), 50.0, DT), None);
        let h = line_current_spectrum(&scaled(0.06), 50.0, DT).unwrap();
        assert!((h.fundamental_peak - 0.06).abs() < 1e-12);
        assert!((h.pct(3) - 2.0).abs() < 1e-9);
    }

    #[test]
    fn the_newest_cycles_are_used() {
        // 250 older samples (under a cycle) of a different current, then 10
        // cycles of the distorted one: only the newest 10 cycles count.
        let tail = signal(4001, 50.0, 0.0);
        let mut r: Vec<TickRecord> = (0..250)
            .map(|k| TickRecord {
                seq: k,
                i_s: 50.0 * (k as f64 * 0.01).sin(),
                ..TickRecord::default()
            })
            .collect();
        r.extend(tail.iter().map(|x| TickRecord {
            seq: x.seq + 250,
            ..*x
        }));
        let h = line_current_spectrum(&r, 50.0, DT).unwrap();
        assert_eq!(h.cycles, 10);
        assert_content(&h, 0.001);
        assert!((h.pct(3) - 2.0).abs() < 1e-9, "{h:?}");
        // The oldest 10 cycles (which include the other current) differ.
        let h = line_current_spectrum(&r[..4001], 50.0, DT).unwrap();
        assert!((h.pct(3) - 2.0).abs() > 0.1, "{h:?}");
    }

    #[test]
    fn frequency_and_period_estimates() {
        let r = signal(1000, 50.5, 0.0);
        assert!((grid_frequency_hz(&r) - 50.5).abs() < 1e-9);
        assert!((sample_period_s(&r) - 50e-6).abs() < 1e-15);
        // PLL not running: omega 0 -> nominal 50 Hz.
        let idle: Vec<TickRecord> = r.iter().map(|x| TickRecord { omega: 0.0, ..*x }).collect();
        assert_eq!(grid_frequency_hz(&idle), 50.0);
        assert_eq!(grid_frequency_hz(&[]), 50.0);
        // Times all equal (unusable): nominal 50 us; 100 us spacing: 100 us.
        let flat: Vec<TickRecord> = r.iter().map(|x| TickRecord { t_ns: 5, ..*x }).collect();
        assert_eq!(sample_period_s(&flat), 50e-6);
        let slow: Vec<TickRecord> = r
            .iter()
            .map(|x| TickRecord {
                t_ns: 100_000 * x.seq,
                ..*x
            })
            .collect();
        assert!((sample_period_s(&slow) - 100e-6).abs() < 1e-15);
        assert_eq!(sample_period_s(&r[..1]), 50e-6);
    }

    #[test]
    fn window_keeps_the_newest_and_restarts_on_a_gap() {
        let r = signal(10_000, 50.0, 0.0);
        let mut w = Window::new(4001);
        for batch in r.chunks(100) {
            w.extend(batch);
        }
        assert_eq!(w.len(), 4001);
        assert_eq!(w.records()[0].seq, 10_000 - 4001);
        assert_eq!(w.records().last().unwrap().seq, 9999);
        assert_eq!(w.resets(), 0);
        let h = w.spectrum().unwrap();
        assert_eq!(h.cycles, 10);
        assert_content(&h, 0.001);
        assert!((w.vo_mean().unwrap() - 400.0).abs() < 1e-9);

        // A lost batch: the window starts afresh with the records after it.
        let later: Vec<TickRecord> = signal(300, 50.0, 0.0)
            .into_iter()
            .map(|x| TickRecord {
                seq: x.seq + 10_100,
                ..x
            })
            .collect();
        w.extend(&later);
        assert_eq!(w.resets(), 1);
        assert_eq!(w.len(), 300);
        assert_eq!(w.records()[0].seq, 10_100);
        assert_eq!(w.spectrum(), None); // under one cycle
        w.clear();
        assert!(w.is_empty());
        assert_eq!(w.vo_mean(), None);
    }

    #[test]
    fn the_sample_period_comes_from_the_pll_when_it_runs() {
        // Received 30 us apart (a lockstep emulator), taken 50 us apart.
        let w = TAU * 50.0;
        let recs: Vec<TickRecord> = (0..400u64)
            .map(|k| TickRecord {
                seq: k,
                t_ns: 30_000 * k,
                theta: (w * 50e-6 * k as f64).rem_euclid(TAU),
                omega: w,
                ..TickRecord::default()
            })
            .collect();
        assert!((sample_period_s(&recs) - 50e-6).abs() < 1e-12);
        // Without a PLL: the receive times.
        let bare: Vec<TickRecord> = recs
            .iter()
            .map(|r| TickRecord { omega: 0.0, ..*r })
            .collect();
        assert!((sample_period_s(&bare) - 30e-6).abs() < 1e-12);
    }
}
