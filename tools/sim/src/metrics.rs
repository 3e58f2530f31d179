//! Figures of a run, computed from uniformly sampled waveforms.
//!
//! Definitions (the README's reproduction tables use exactly these):
//! - the bus voltage is judged on its trailing moving average over half a grid
//!   cycle (10 ms at 50 Hz), which removes the double-line-frequency ripple the
//!   way the paper's average V_o does;
//! - deviation of a load step = max |avg(v_o) - Vo_ref| from the step until
//!   the next load step (or the end);
//! - settling time = from the step until the average last leaves
//!   Vo_ref +- `band` (0.5 %); `None` if it is still outside at the window's end;
//! - harmonics: `vsc_control::spectrum` (the one analyser) of the line
//!   current over a whole number of grid cycles; %I_h = 100 |I_h| / |I_1|,
//!   THD over orders 2..=40.

use serde::Serialize;
use vsc_control::spectrum::Spectrum;

/// Trailing moving average over `window` samples (shorter at the start).
///
/// Once the window is full the sum is scaled by `1 / window` (one rounding
/// more than dividing, a relative 1.1e-16 at most, instead of a division per
/// sample).
pub fn moving_average(x: &[f64], window: usize) -> Vec<f64> {
    let w = window.max(1);
    let mut out = Vec::with_capacity(x.len());
    let mut acc = 0.0;
    let (head, tail) = x.split_at(w.min(x.len()));
    for (i, &v) in head.iter().enumerate() {
        acc += v;
        out.push(acc / (i + 1) as f64);
    }
    let inv_w = 1.0 / w as f64;
    for (&v, &old) in tail.iter().zip(x) {
        acc += v;
        acc -= old;
        out.push(acc * inv_w);
    }
    out
}

/// [`moving_average`] one sample at a time, keeping the last `window`
/// samples: the same sums in the same order, so the same values bit for bit
/// (tested). For runs that do not keep the whole waveform.
#[derive(Clone, Debug)]
pub struct MovingAverage {
    ring: Vec<f64>,
    next: usize,
    count: usize,
    acc: f64,
    inv_w: f64,
}

impl MovingAverage {
    /// An empty average over `window` samples (at least 1).
    pub fn new(window: usize) -> Self {
        let w = window.max(1);
        MovingAverage {
            ring: vec![0.0; w],
            next: 0,
            count: 0,
            acc: 0.0,
            inv_w: 1.0 / w as f64,
        }
    }

    /// Samples in the window.
    pub fn window(&self) -> usize {
        self.ring.len()
    }

    /// Takes the next sample and returns the average up to it.
    #[inline]
    pub fn push(&mut self, v: f64) -> f64 {
        let w = self.ring.len();
        self.acc += v;
        let slot = &mut self.ring[self.next];
        let out = if self.count < w {
            self.count += 1;
            self.acc / self.count as f64
        } else {
            self.acc -= *slot;
            self.acc * self.inv_w
        };
        *slot = v;
        self.next = if self.next + 1 == w { 0 } else { self.next + 1 };
        out
    }
}

/// [`step_metrics`] one sample at a time, from the step on: push the
/// averaged bus voltage of each sample index `from, from + 1, ...`, then
/// [`StepTracker::finish`] at the end of the interval. The same comparisons
/// as [`step_metrics`], which is written with it.
#[derive(Clone, Copy, Debug)]
pub struct StepTracker {
    from: usize,
    vo_ref: f64,
    band: f64,
    extreme: f64,
    last_out: Option<usize>,
}

impl StepTracker {
    /// A step at sample index `from` towards `vo_ref`, band `band_fraction`
    /// of it.
    pub fn new(from: usize, vo_ref: f64, band_fraction: f64) -> Self {
        StepTracker {
            from,
            vo_ref,
            band: band_fraction * vo_ref,
            extreme: 0.0,
            last_out: None,
        }
    }

    /// The average `v` of sample index `i` (pushed in order).
    #[inline]
    pub fn push(&mut self, i: usize, v: f64) {
        let e = v - self.vo_ref;
        if e.abs() > self.extreme.abs() {
            self.extreme = e;
        }
        if e.abs() > self.band {
            self.last_out = Some(i);
        }
    }

    /// The figures of the interval `[from, to)`, every index of it pushed.
    pub fn finish(&self, to: usize, dt: f64) -> StepMetrics {
        let settling_s = match self.last_out {
            None => Some(0.0),
            Some(i) if i + 1 >= to => None,
            Some(i) => Some((i + 1 - self.from) as f64 * dt),
        };
        StepMetrics {
            t_s: self.from as f64 * dt,
            deviation_v: self.extreme.abs(),
            extreme_v: self.extreme,
            settling_s,
        }
    }
}

/// Deviation and settling of the averaged bus voltage after one load step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StepMetrics {
    /// Time of the step \[s\].
    pub t_s: f64,
    /// max |avg(v_o) - Vo_ref| after the step \[V\].
    pub deviation_v: f64,
    /// Signed extreme of avg(v_o) - Vo_ref \[V\] (positive: overshoot).
    pub extreme_v: f64,
    /// Time from the step until avg(v_o) stays within the band \[s\].
    pub settling_s: Option<f64>,
}

/// Measure one load step on the averaged bus voltage `avg`, sampled every
/// `dt`, between sample indices `from` (the step) and `to` (exclusive).
pub fn step_metrics(
    avg: &[f64],
    dt: f64,
    from: usize,
    to: usize,
    vo_ref: f64,
    band_fraction: f64,
) -> StepMetrics {
    let to = to.min(avg.len());
    let mut t = StepTracker::new(from, vo_ref, band_fraction);
    for (i, &v) in avg.iter().enumerate().take(to).skip(from) {
        t.push(i, v);
    }
    t.finish(to, dt)
}

/// The harmonic figures of a line current, as every report gives them
/// (the `vsc sim` report, the daemon's end-of-run summary, `vsc mon`,
/// `vsc log`): one type, one set of JSON names.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HarmonicFigures {
    /// Grid cycles analysed.
    pub cycles: usize,
    /// Peak of the fundamental \[A\].
    pub i1_peak_a: f64,
    /// %I3.
    pub i3_percent: f64,
    /// %I5.
    pub i5_percent: f64,
    /// %I7.
    pub i7_percent: f64,
    /// %I9.
    pub i9_percent: f64,
    /// THD over orders 2..=40 \[%\].
    pub thd_percent: f64,
    /// %I_h of every order 0..=40 (index = order; 1 is 100), for a
    /// compliance verdict with other options.
    pub percent: Vec<f64>,
}

impl HarmonicFigures {
    /// `%I3 a  %I5 b  %I7 c  %I9 d  THD e %` to `decimals` places: how every
    /// report prints them.
    pub fn orders_text(&self, decimals: usize) -> String {
        format!(
            "%I3 {:.d$}  %I5 {:.d$}  %I7 {:.d$}  %I9 {:.d$}  THD {:.d$} %",
            self.i3_percent,
            self.i5_percent,
            self.i7_percent,
            self.i9_percent,
            self.thd_percent,
            d = decimals
        )
    }
}

impl From<&Spectrum> for HarmonicFigures {
    fn from(h: &Spectrum) -> Self {
        Self {
            cycles: h.cycles,
            i1_peak_a: h.fundamental_peak,
            i3_percent: h.pct(3),
            i5_percent: h.pct(5),
            i7_percent: h.pct(7),
            i9_percent: h.pct(9),
            thd_percent: h.thd_percent(),
            percent: h.percent.to_vec(),
        }
    }
}

/// Mean of a slice (0 if empty).
pub fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        0.0
    } else {
        x.iter().sum::<f64>() / x.len() as f64
    }
}

/// Peak-to-peak of a slice (0 if empty).
pub fn peak_to_peak(x: &[f64]) -> f64 {
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if x.is_empty() { 0.0 } else { hi - lo }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_removes_the_ripple_it_spans() {
        // 100 Hz ripple sampled at 20 kHz: a 200-sample window spans one period.
        let x: Vec<f64> = (0..2000)
            .map(|i| 400.0 + 3.0 * (core::f64::consts::TAU * 100.0 * i as f64 / 20_000.0).sin())
            .collect();
        let a = moving_average(&x, 200);
        for v in &a[200..] {
            assert!((v - 400.0).abs() < 1e-9, "{v}");
        }
    }

    #[test]
    fn online_average_equals_the_batch_one() {
        // Irregular samples, windows shorter and longer than the series.
        let x: Vec<f64> = (0..700)
            .map(|i| 400.0 + 3.0 * (0.37 * i as f64).sin() + 1e-3 * (i % 7) as f64)
            .collect();
        for w in [1, 2, 199, 200, 701, 1000] {
            let batch = moving_average(&x, w);
            let mut ma = MovingAverage::new(w);
            for (i, &v) in x.iter().enumerate() {
                assert_eq!(ma.push(v).to_bits(), batch[i].to_bits(), "w {w}, i {i}");
            }
        }
    }

    #[test]
    fn settling_of_a_decaying_error() {
        // e(t) = 10 exp(-t/0.1): leaves the 2 V band at t = 0.1 ln 5 = 0.1609 s.
        let dt = 1e-4;
        let avg: Vec<f64> = (0..10_000)
            .map(|i| 400.0 + 10.0 * (-(i as f64) * dt / 0.1).exp())
            .collect();
        let m = step_metrics(&avg, dt, 0, avg.len(), 400.0, 0.005);
        assert!((m.deviation_v - 10.0).abs() < 1e-9);
        assert!((m.settling_s.unwrap() - 0.1 * 5f64.ln()).abs() < 2e-4);
        // A window that ends outside the band never settled.
        let m = step_metrics(&avg, dt, 0, 1000, 400.0, 0.005);
        assert_eq!(m.settling_s, None);
    }
}
