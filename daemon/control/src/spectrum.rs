//! The one harmonic analyser of vsc-hil: the Fourier coefficients of a
//! sampled periodic signal at its fundamental and every order up to
//! [`MAX_ORDER`], over a whole number of cycles.
//!
//! Everything that reports %I_h or THD uses [`spectrum`]: the simulation's
//! report, the daemon's end-of-run summary, the hub's live window (and so
//! `vsc mon`), `vsc log`'s analysis of a recording and the compliance
//! verdicts built on them.
//!
//! The coefficients are evaluated directly at `h * f1` (a DFT at the
//! harmonic frequencies, not an FFT over bins), so the fundamental need not
//! divide the sampling rate (50.5 Hz at 20 kHz is 396.04 samples per cycle):
//! - when the window (`cycles * samples_per_cycle`) is a whole number of
//!   samples, the rectangle rule over exactly those samples: the DFT bin of
//!   order `h * cycles`, exact for a periodic signal;
//! - otherwise the trapezoidal rule on the samples plus a linearly
//!   interpolated fractional last step, so the window is still exactly
//!   `cycles` periods long (for a periodic signal ~1e-7 % of the
//!   fundamental).
//!
//! The window is the newest whole cycles that `x` holds. With whole
//! samples per cycle the cycles are summed sample by sample first (the
//! harmonics repeat every cycle), so the orders cost one cycle's DFT each.

use crate::analysis::Complex;

/// Highest order reported (IEC 61000-3-2 limits orders up to the 40th).
pub const MAX_ORDER: usize = 40;

/// Samples between exact re-evaluations of the rotating phasors (the
/// recurrence's round-off stays ~1e-13 of the fundamental at any length).
const REANCHOR: usize = 1024;

/// The harmonic content of a periodic signal over whole cycles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spectrum {
    /// Fundamental cycles in the window.
    pub cycles: usize,
    /// Index in the analysed slice of the window's first sample.
    pub start: usize,
    /// Window length \[samples\] (`cycles` periods; not an integer when the
    /// fundamental does not divide the sampling rate).
    pub window_samples: f64,
    /// Peak amplitude of the fundamental (the signal's unit).
    pub fundamental_peak: f64,
    /// Phase of the fundamental \[rad\], cosine reference at the window's
    /// first sample.
    pub fundamental_phase: f64,
    /// Peak of each order in percent of the fundamental, index = order
    /// (`[1]` is 100; all 0 when the fundamental is 0; 0 at and above the
    /// Nyquist frequency).
    pub percent: [f64; MAX_ORDER + 1],
}

impl Spectrum {
    /// %I_h of one order (0 above [`MAX_ORDER`]).
    pub fn pct(&self, order: usize) -> f64 {
        self.percent.get(order).copied().unwrap_or(0.0)
    }

    /// Total harmonic distortion over orders 2..=[`MAX_ORDER`] \[%\].
    pub fn thd_percent(&self) -> f64 {
        self.percent[2..].iter().map(|p| p * p).sum::<f64>().sqrt()
    }
}

/// The spectrum of the newest whole cycles of `x`, a signal with
/// `samples_per_cycle` samples per fundamental period (uniformly sampled).
///
/// None when `samples_per_cycle` is not finite and > 1 or `x` holds less
/// than one cycle.
pub fn spectrum(x: &[f64], samples_per_cycle: f64) -> Option<Spectrum> {
    let spc = samples_per_cycle;
    if !(spc.is_finite() && spc > 1.0) {
        return None;
    }
    let n = x.len();
    // Samples a window of c cycles needs: c * spc when that is whole
    // (rectangle rule), else the trapezoid's floor + 1 points and one more
    // to interpolate the fractional last step.
    let layout = |c: f64| -> (usize, f64, usize) {
        let len = c * spc;
        let w = len.round();
        if (len - w).abs() < 1e-6 {
            (w as usize, 0.0, w as usize)
        } else {
            let whole = len.floor();
            (whole as usize, len - whole, whole as usize + 2)
        }
    };
    // A hair of tolerance: a rate estimated from times and the PLL puts an
    // exact window of k cycles at k - 1e-12.
    let mut cycles = (n as f64 / spc + 1e-9).floor();
    while cycles >= 1.0 && layout(cycles).2 > n {
        cycles -= 1.0;
    }
    if cycles < 1.0 {
        return None;
    }
    let (whole, frac, needed) = layout(cycles);
    let start = n - needed;
    let x = &x[start..];
    let len = cycles * spc;

    // With whole samples per cycle too, e^{-j h w1 k} repeats every cycle:
    // the cycles are summed sample by sample first (one pass), and the
    // orders are taken over one cycle of the sum.
    let per = spc.round();
    let folded: Option<Vec<f64>> = (frac == 0.0 && (spc - per).abs() < 1e-9).then(|| {
        let mut y = vec![0.0; per as usize];
        for c in x[..whole].chunks_exact(per as usize) {
            for (a, &v) in y.iter_mut().zip(c) {
                *a += v;
            }
        }
        y
    });
    let (x, whole, w1) = match &folded {
        Some(y) => (&y[..], y.len(), core::f64::consts::TAU / per),
        None => (x, whole, core::f64::consts::TAU / spc),
    };

    // c_h = (2 / len) sum_k wgt_k x_k e^{-j h w1 k} (+ the fractional step).
    let coeff = |h: usize| -> Complex {
        let w = w1 * h as f64;
        let step = Complex::from_polar(1.0, -w);
        let mut acc = Complex::new(0.0, 0.0);
        let mut z = Complex::new(1.0, 0.0);
        let last = if frac > 0.0 { whole } else { whole - 1 };
        for (k, &xk) in x.iter().enumerate().take(last + 1) {
            if k % REANCHOR == 0 {
                z = Complex::from_polar(1.0, -w * k as f64);
            }
            let wgt = if frac > 0.0 && (k == 0 || k == whole) {
                0.5
            } else {
                1.0
            };
            acc += z * (wgt * xk);
            if k == whole && frac > 0.0 {
                // Linear interpolation of g = x e^{-j w u} over
                // [whole, whole + frac].
                let (g0, g1) = (z * xk, z * step * x[k + 1]);
                acc += g0 * frac + (g1 - g0) * (0.5 * frac * frac);
            }
            z *= step;
        }
        acc * (2.0 / len)
    };

    let f1 = coeff(1);
    let a1 = f1.norm();
    let mut percent = [0.0; MAX_ORDER + 1];
    if a1 > 0.0 {
        // Orders at or above the Nyquist frequency are not in the samples.
        let top = MAX_ORDER.min(((spc / 2.0).ceil() as usize).saturating_sub(1));
        for (h, p) in percent.iter_mut().enumerate().take(top + 1) {
            *p = if h == 1 {
                100.0
            } else {
                100.0 * coeff(h).norm() / a1
            };
        }
    }
    Some(Spectrum {
        cycles: cycles as usize,
        start,
        window_samples: len,
        fundamental_peak: a1,
        fundamental_phase: f1.arg(),
        percent,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::TAU;

    /// 5 cos(th + 0.3) + 2 % third + 0.5 % fifth, at `spc` samples per cycle.
    fn signal(n: usize, spc: f64) -> Vec<f64> {
        (0..n)
            .map(|i| {
                let th = TAU * i as f64 / spc;
                5.0 * (th + 0.3).cos() + 0.1 * (3.0 * th).cos() + 0.025 * (5.0 * th - 1.0).sin()
            })
            .collect()
    }

    fn thd() -> f64 {
        (2.0f64.powi(2) + 0.5f64.powi(2)).sqrt()
    }

    #[test]
    fn known_content_over_whole_samples() {
        let s = spectrum(&signal(4000, 400.0), 400.0).unwrap();
        assert_eq!(s.cycles, 10);
        assert_eq!(s.window_samples, 4000.0);
        assert!((s.fundamental_peak - 5.0).abs() < 1e-12);
        assert!((s.fundamental_phase - 0.3).abs() < 1e-12);
        assert!((s.pct(3) - 2.0).abs() < 1e-10);
        assert!((s.pct(5) - 0.5).abs() < 1e-10);
        assert!(s.pct(7) < 1e-10 && s.pct(0) < 1e-10 && s.pct(40) < 1e-10);
        assert_eq!(s.pct(41), 0.0);
        assert!((s.thd_percent() - thd()).abs() < 1e-10);
    }

    #[test]
    fn equals_the_dft_bin_of_an_fft() {
        // A non-periodic signal (a decaying transient on top): the rectangle
        // rule is the DFT bin h * cycles, computed here the textbook way.
        let spc = 200.0;
        let x: Vec<f64> = signal(1600, spc)
            .iter()
            .enumerate()
            .map(|(i, v)| v + 3.0 * (-(i as f64) / 300.0).exp())
            .collect();
        let s = spectrum(&x, spc).unwrap();
        let n = x.len() as f64;
        let bin = |k: usize| {
            let (mut re, mut im) = (0.0, 0.0);
            for (i, v) in x.iter().enumerate() {
                let a = TAU * (k * i) as f64 / n;
                re += v * a.cos();
                im -= v * a.sin();
            }
            2.0 / n * re.hypot(im)
        };
        assert!((s.fundamental_peak - bin(8)).abs() < 1e-11);
        for h in [0, 2, 3, 4, 5, 7, 40] {
            let want = 100.0 * bin(8 * h) / bin(8);
            assert!(
                (s.pct(h) - want).abs() < 1e-9,
                "order {h}: {} {want}",
                s.pct(h)
            );
        }
    }

    #[test]
    fn a_fractional_cycle_length_is_still_exact() {
        // 50.5 Hz at 20 kHz: 396.04 samples per cycle, 12 cycles and a bit.
        let spc = 20_000.0 / 50.5;
        let s = spectrum(&signal(4800, spc), spc).unwrap();
        assert_eq!(s.cycles, 12);
        assert!((s.window_samples - 12.0 * spc).abs() < 1e-9);
        assert!((s.fundamental_peak - 5.0).abs() < 5e-7);
        assert!((s.pct(3) - 2.0).abs() < 1e-5);
        assert!((s.pct(5) - 0.5).abs() < 1e-5);
        assert!((s.thd_percent() - thd()).abs() < 1e-5);
        // The same data taken as 400 samples per cycle leaks visibly.
        let wrong = spectrum(&signal(4800, spc), 400.0).unwrap();
        assert!((wrong.pct(3) - 2.0).abs() > 0.01, "{wrong:?}");
    }

    #[test]
    fn the_newest_whole_cycles_are_used() {
        // 250 samples of something else, then exactly 10 cycles.
        let mut x: Vec<f64> = (0..250).map(|k| 50.0 * (k as f64 * 0.01).sin()).collect();
        x.extend(signal(4000, 400.0));
        let s = spectrum(&x, 400.0).unwrap();
        assert_eq!((s.cycles, s.start), (10, 250));
        assert!((s.pct(3) - 2.0).abs() < 1e-10);
        // A 10.3-cycle tail (fractional window) is cut to its newest 10.
        let s = spectrum(&signal(4120, 400.0), 400.0).unwrap();
        assert_eq!((s.cycles, s.start), (10, 120));
        assert!((s.pct(3) - 2.0).abs() < 1e-10);
    }

    #[test]
    fn long_windows_keep_their_accuracy() {
        // 100 cycles at 400 samples (40 000 samples, well past the phasor
        // re-anchoring) and 39 900 at 396.04 (100.75 cycles: 100 taken).
        for (n, spc) in [(40_000, 400.0), (39_900, 20_000.0 / 50.5)] {
            let s = spectrum(&signal(n, spc), spc).unwrap();
            assert_eq!(s.cycles, 100);
            assert!((s.fundamental_peak - 5.0).abs() < 1e-9, "{spc}: {s:?}");
            assert!((s.pct(3) - 2.0).abs() < 1e-7, "{spc}: {s:?}");
        }
    }

    #[test]
    fn less_than_a_cycle_or_a_bad_rate_is_none() {
        assert!(spectrum(&signal(400, 400.0), 400.0).is_some());
        assert_eq!(spectrum(&signal(399, 400.0), 400.0), None);
        assert_eq!(spectrum(&[], 400.0), None);
        assert_eq!(spectrum(&signal(800, 400.0), 0.0), None);
        assert_eq!(spectrum(&signal(800, 400.0), f64::NAN), None);
        // A fractional cycle needs its interpolation sample too.
        let spc = 396.04;
        assert_eq!(spectrum(&signal(397, spc), spc), None);
        assert_eq!(spectrum(&signal(398, spc), spc).map(|s| s.cycles), Some(1));
    }

    #[test]
    fn silence_has_no_distortion() {
        let s = spectrum(&[0.0; 800], 400.0).unwrap();
        assert_eq!(s.fundamental_peak, 0.0);
        assert_eq!(s.percent, [0.0; MAX_ORDER + 1]);
        assert_eq!(s.thd_percent(), 0.0);
    }
}
