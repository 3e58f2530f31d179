//! Design and analysis of the notch scheme ([`Scheme::Notch`]): a PI in
//! series with a notch at `w0 = 2 omega_s`, chosen for a target phase
//! margin at a target crossover with the notch's dynamics in the open loop.
//! The equations are in `docs/notch.md`; in short, with
//! `N(jw) = (w0^2 - w^2) / (w0^2 - w^2 + j w w0 / Q)`, `K = V1/(2 Vo_ref Co)`
//! and the crossover `wc`:
//!
//! ```text
//! L(jw) = Kp (1 + 1/(j w Ti)) N(jw) K / (j w)
//! arg L(j wc) = -180 + atan(wc Ti) + arg N(j wc)        => Ti = tan(PM - arg N(j wc)) / wc
//! |L(j wc)| = 1                                        => Kp = wc sin(PM - arg N(j wc)) / (K |N(j wc)|)
//! ```
//!
//! which needs `PM - arg N(j wc) < 90 deg`: the notch's phase lag below its
//! centre caps the crossover ([`max_crossover_hz`]). The closed loop is of
//! fourth order; its stability is checked with the Hurwitz conditions and
//! the power-step response (eq. 31 with the notch) is computed exactly at
//! the samples of a fine grid from the matrix exponential of its companion
//! form, so dV (eq. 30) and ITAE (eq. 32) are those of the same linear model
//! as the paper's Table 2.
//!
//! Offline only (host, `std`): allocation-free, but not for the RT path.

use crate::analysis::{AnalysisError, Complex, LoopMargins, omega_s, process_gain};
use crate::dc_bus::Scheme;
use crate::design::{DcBusDesign, DcBusPlant, DesignError};
use crate::notch;

/// Default quality factor of the notch: `Q = 1` puts the -3 dB edges at
/// 0.62 and 1.62 times the centre (62 and 162 Hz at 50 Hz), deep enough
/// around 100 Hz for a +-1 Hz grid without tracking, and its lag at a
/// 20 Hz crossover is 14 deg.
pub const Q_DEFAULT: f64 = 1.0;

/// Analog notch response at `w` for centre `w0` and quality factor `q`.
pub fn notch_response(w: f64, w0: f64, q: f64) -> Complex {
    let re = w0 * w0 - w * w;
    Complex::new(re, 0.0) / Complex::new(re, w * w0 / q)
}

/// The notch centre of a design \[rad/s\]: twice the nominal grid frequency.
pub fn centre_rad_s(d: &DcBusDesign) -> f64 {
    2.0 * omega_s(&d.plant)
}

/// `L(jw)` of a notch design with the process gain scaled by `k` and the
/// notch centred at `w0` (the tracked centre; [`centre_rad_s`] nominally).
pub fn open_loop_at(d: &DcBusDesign, k: f64, w: f64, w0: f64) -> Complex {
    let g = d.kp * k * process_gain(&d.plant);
    let pi = Complex::new(1.0, w * d.ti) / Complex::new(0.0, w * d.ti);
    pi * notch_response(w, w0, d.notch_q) * Complex::new(g, 0.0) / Complex::new(0.0, w)
}

/// `L(jw)` with the notch at its nominal centre.
pub fn open_loop(d: &DcBusDesign, k: f64, w: f64) -> Complex {
    open_loop_at(d, k, w, centre_rad_s(d))
}

/// Highest crossover \[Hz\] at which a PI can give phase margin `pm_deg`
/// with the notch of quality `q` at `2 f_grid` in the loop: where
/// `-arg N(j wc) = 90 deg - PM` (Ti infinite). Closed form: with
/// `x = wc / w0` and `c = tan(90 - PM)`, `x / (Q (1 - x^2)) = c`.
pub fn max_crossover_hz(plant: &DcBusPlant, pm_deg: f64, q: f64) -> f64 {
    let c = (90.0 - pm_deg).to_radians().tan();
    // c Q x^2 + x - c Q = 0.
    let a = c * q;
    let x = (-1.0 + (1.0 + 4.0 * a * a).sqrt()) / (2.0 * a);
    x * 2.0 * plant.grid_freq_hz
}

fn oor(name: &'static str, value: f64, range: &'static str) -> DesignError {
    DesignError::OutOfRange { name, value, range }
}

/// Designs the notch scheme for phase margin `pm_deg` at crossover
/// `crossover_hz` with notch quality `q` (equations above). The design's
/// `omega_n` is the crossover `2 pi crossover_hz`.
pub fn design(
    plant: &DcBusPlant,
    pm_deg: f64,
    crossover_hz: f64,
    q: f64,
) -> Result<DcBusDesign, DesignError> {
    if !(plant.co > 0.0 && plant.co.is_finite()) {
        return Err(oor("plant.co_f", plant.co, "> 0 F, finite"));
    }
    if !(plant.v1_peak > 0.0 && plant.v1_peak.is_finite() && plant.vo_ref > plant.v1_peak) {
        return Err(oor(
            "control.vo_ref_v",
            plant.vo_ref,
            "vo_ref must be above the grid peak sqrt(2) * plant.grid_rms_v",
        ));
    }
    if !(plant.grid_freq_hz > 0.0 && plant.grid_freq_hz.is_finite()) {
        return Err(oor(
            "plant.grid_freq_hz",
            plant.grid_freq_hz,
            "> 0 Hz, finite",
        ));
    }
    if !(pm_deg > 0.0 && pm_deg < 90.0) {
        return Err(oor("control.phase_margin_deg", pm_deg, "(0, 90) deg"));
    }
    if !((notch::Q_MIN..=notch::Q_MAX).contains(&q)) {
        return Err(oor("control.notch_q", q, "0.1 ..= 20"));
    }
    let f_max = max_crossover_hz(plant, pm_deg, q);
    if !(crossover_hz > 0.0 && crossover_hz < f_max) {
        return Err(DesignError::Unreachable {
            name: "control.natural_freq_hz",
            value: crossover_hz,
            range: format!(
                "(0, {f_max:.3}) Hz: the crossover of the notch scheme at this phase margin and notch_q (the notch's lag at the crossover must stay below 90 deg - PM)"
            ),
        });
    }
    let wc = crate::TAU * crossover_hz;
    let w0 = 2.0 * omega_s(plant);
    let n = notch_response(wc, w0, q);
    let lead = pm_deg.to_radians() - n.arg();
    let ti = lead.tan() / wc;
    let kp = wc * lead.sin() / (process_gain(plant) * n.norm());
    Ok(DcBusDesign {
        scheme: Scheme::Notch,
        plant: *plant,
        phase_margin_deg: pm_deg,
        beta: f64::NAN,
        xi: f64::NAN,
        omega_n: wc,
        kp,
        ti,
        tf: 0.0,
        notch_q: q,
    })
}

/// Unwrapped phase of `L(jw)` \[deg\]: `-180 + atan(w Ti) + arg N(jw)`
/// (`arg N` is in \[-90, 90\]: its real part is never negative).
fn open_loop_phase_deg(d: &DcBusDesign, w: f64, w0: f64) -> f64 {
    -180.0 + (w * d.ti).atan().to_degrees() + notch_response(w, w0, d.notch_q).arg().to_degrees()
}

/// The closed loop's characteristic polynomial, ascending, with the
/// process gain scaled by `k` and the notch at `w0`:
/// `Ti s^4 + Ti (2 z w0 + g) s^3 + (Ti w0^2 + g) s^2 + g Ti w0^2 s + g w0^2`
/// with `g = Kp k K` and `2 z = 1/Q`.
fn characteristic(d: &DcBusDesign, k: f64, w0: f64) -> [f64; 5] {
    let g = d.kp * k * process_gain(&d.plant);
    let ti = d.ti;
    [
        g * w0 * w0,
        g * ti * w0 * w0,
        ti * w0 * w0 + g,
        ti * (w0 / d.notch_q + g),
        ti,
    ]
}

/// Hurwitz conditions of a quartic `a4 s^4 + ... + a0` (ascending).
fn hurwitz4(a: [f64; 5]) -> bool {
    let [a0, a1, a2, a3, a4] = a;
    a.iter().all(|&c| c > 0.0) && a3 * a2 > a4 * a1 && a3 * a2 * a1 > a4 * a1 * a1 + a3 * a3 * a0
}

/// True when the closed loop is stable with the process gain scaled by `k`.
pub fn is_stable(d: &DcBusDesign, k: f64) -> bool {
    hurwitz4(characteristic(d, k, centre_rad_s(d)))
}

fn check(d: &DcBusDesign, k: f64) -> Result<(), AnalysisError> {
    let bad = |name, value, range| Err(AnalysisError::OutOfRange { name, value, range });
    if d.scheme != Scheme::Notch {
        return bad("scheme (notch analysis)", f64::NAN, "the notch scheme");
    }
    if !(d.kp > 0.0 && d.kp.is_finite()) {
        return bad("kp", d.kp, "> 0 A/V");
    }
    if !(d.ti > 0.0 && d.ti.is_finite()) {
        return bad("ti", d.ti, "> 0 s, finite");
    }
    if !(d.notch_q >= notch::Q_MIN && d.notch_q <= notch::Q_MAX) {
        return bad("notch_q", d.notch_q, "0.1 ..= 20");
    }
    if !(k > 0.0 && k.is_finite()) {
        return bad("process gain factor k", k, "> 0");
    }
    Ok(())
}

/// Crossover and phase margin with the process gain scaled by `k`. |L|
/// is not monotonic here (it dips to 0 at the notch and may cross 1 again
/// above it), so every crossover on a log grid from 1e-4 to 1e3 times the
/// centre is found and the smallest margin is reported with its crossover.
pub fn margins(d: &DcBusDesign, k: f64) -> Result<LoopMargins, AnalysisError> {
    check(d, k)?;
    let w0 = centre_rad_s(d);
    let f = |w: f64| open_loop_at(d, k, w, w0).norm().ln();
    const N: usize = 4000;
    let at = |i: usize| w0 * 1e-4 * 1e7_f64.powf(i as f64 / N as f64);
    let mut best: Option<LoopMargins> = None;
    let mut prev = f(at(0));
    for i in 1..=N {
        let cur = f(at(i));
        if prev.signum() != cur.signum() && prev.is_finite() && cur.is_finite() {
            let (mut lo, mut hi) = (at(i - 1), at(i));
            for _ in 0..100 {
                let mid = (lo * hi).sqrt();
                if f(mid).signum() == prev.signum() {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let wc = (lo * hi).sqrt();
            let pm = 180.0 + open_loop_phase_deg(d, wc, w0);
            if best.is_none_or(|b| pm < b.phase_margin_deg) {
                best = Some(LoopMargins {
                    crossover_rad_s: wc,
                    phase_margin_deg: pm,
                });
            }
        }
        prev = cur;
    }
    best.ok_or(AnalysisError::OutOfRange {
        name: "kp",
        value: d.kp,
        range: "a gain with a crossover between 1e-4 and 1e3 times the notch centre",
    })
}

/// `G_vl(jw) = L / (1 + L)` (the paper's eq. 15 path, ripple power to
/// `i_p,ref` over `2/V1`) with the notch centred at `w0`.
pub fn g_vl_at(d: &DcBusDesign, w: f64, w0: f64) -> Complex {
    let l = open_loop_at(d, 1.0, w, w0);
    l / (Complex::new(1.0, 0.0) + l)
}

/// `%I3 = 50 |G_vl(j 2 omega_s)|` (eq. 19) when the grid runs at
/// `grid_hz` and the notch sits at `notch_centre_hz`: 0 when it is tuned,
/// what a fixed notch lets through when the grid moves.
pub fn i3_percent_detuned(d: &DcBusDesign, grid_hz: f64, notch_centre_hz: f64) -> f64 {
    50.0 * g_vl_at(d, crate::TAU * 2.0 * grid_hz, crate::TAU * notch_centre_hz).norm()
}

/// Exact response of `e_v` to a power step with the notch in the loop
/// (eq. 31): `E(s) = -(P/(Vo Co)) (s^2 + w0 s / Q + w0^2) / (characteristic / Ti)`.
#[derive(Clone, Debug, PartialEq)]
pub struct NotchStep {
    dt: f64,
    samples: Vec<f64>,
}

impl NotchStep {
    /// The response of `d` on its nominal plant to a step of `power_w`,
    /// sampled every `dt` = 20 us for `horizon_s` seconds.
    pub fn new(d: &DcBusDesign, power_w: f64, horizon_s: f64) -> Result<Self, AnalysisError> {
        check(d, 1.0)?;
        if !is_stable(d, 1.0) {
            return Err(AnalysisError::Unstable {
                max_real_part: f64::NAN,
            });
        }
        let w0 = centre_rad_s(d);
        let a = characteristic(d, 1.0, w0);
        let den = [a[0] / a[4], a[1] / a[4], a[2] / a[4], a[3] / a[4]];
        let num = [w0 * w0, w0 / d.notch_q, 1.0, 0.0];
        let scale = -power_w / (d.plant.vo_ref * d.plant.co);
        // Controllable canonical form: x' = A x + B u, y = C x with the
        // impulse response C e^{At} B = num/den.
        let mut am = [[0.0; 4]; 4];
        for (i, row) in am.iter_mut().enumerate().take(3) {
            row[i + 1] = 1.0;
        }
        for (j, x) in am[3].iter_mut().enumerate() {
            *x = -den[j];
        }
        let dt = 20e-6;
        let phi = expm4(am, dt);
        let n = (horizon_s / dt).ceil() as usize;
        let mut x = [0.0, 0.0, 0.0, 1.0];
        let mut samples = Vec::with_capacity(n + 1);
        for _ in 0..=n {
            let y: f64 = (0..4).map(|j| num[j] * x[j]).sum();
            samples.push(scale * y);
            let mut nx = [0.0; 4];
            for (i, v) in nx.iter_mut().enumerate() {
                *v = (0..4).map(|j| phi[i][j] * x[j]).sum();
            }
            x = nx;
        }
        Ok(Self { dt, samples })
    }

    /// `max |e_v|` \[V\] (eq. 30) and the time of the peak \[s\].
    pub fn max_deviation(&self) -> (f64, f64) {
        let (i, v) = self
            .samples
            .iter()
            .enumerate()
            .fold((0, 0.0_f64), |(bi, bv), (i, &v)| {
                if v.abs() > bv { (i, v.abs()) } else { (bi, bv) }
            });
        (v, i as f64 * self.dt)
    }

    /// ITAE \[V s^2\] over the whole horizon (eq. 32), trapezoidal rule on
    /// the 20 us grid.
    pub fn itae(&self) -> f64 {
        let f = |i: usize| i as f64 * self.dt * self.samples[i].abs();
        (1..self.samples.len())
            .map(|i| 0.5 * (f(i - 1) + f(i)) * self.dt)
            .sum()
    }

    /// The last time `|e_v|` is above `band_v` \[s\] (settling into the band).
    pub fn settling_s(&self, band_v: f64) -> f64 {
        self.samples
            .iter()
            .rposition(|v| v.abs() > band_v)
            .map_or(0.0, |i| (i + 1) as f64 * self.dt)
    }
}

/// `exp(M t)` of a 4x4 matrix: scaling and squaring with a degree-18
/// Taylor series (the norm is brought below 0.5 first).
fn expm4(m: [[f64; 4]; 4], t: f64) -> [[f64; 4]; 4] {
    let norm = m
        .iter()
        .map(|r| r.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
        * t;
    let mut s = 0;
    while norm / f64::from(1u32 << s.min(30)) > 0.5 && s < 60 {
        s += 1;
    }
    let h = t / 2f64.powi(s);
    let a: [[f64; 4]; 4] = m.map(|r| r.map(|x| x * h));
    let mul = |x: &[[f64; 4]; 4], y: &[[f64; 4]; 4]| {
        let mut r = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                r[i][j] = (0..4).map(|k| x[i][k] * y[k][j]).sum();
            }
        }
        r
    };
    let mut e = [[0.0; 4]; 4];
    let mut term = [[0.0; 4]; 4];
    for i in 0..4 {
        e[i][i] = 1.0;
        term[i][i] = 1.0;
    }
    for k in 1..=18 {
        term = mul(&term, &a).map(|r| r.map(|x| x / k as f64));
        for i in 0..4 {
            for j in 0..4 {
                e[i][j] += term[i][j];
            }
        }
    }
    for _ in 0..s {
        e = mul(&e, &e);
    }
    e
}

/// The crossover \[Hz\] that minimises the ITAE (eq. 32, 1 s horizon) of a
/// power step at phase margin `pm_deg` and notch quality `q`: the notch
/// scheme's "best bandwidth". Its %I3 is 0 at any crossover when tuned, so
/// the eq. 19 target of the other schemes does not apply, and dV alone
/// keeps falling up to [`max_crossover_hz`], where Ti grows without bound
/// and the bus never returns to its reference: the ITAE weighs both.
/// Golden-section search on (2 %, 98 %) of the cap; the ITAE scales with
/// 1/Co, so the answer does not depend on Co.
pub fn best_crossover_hz(plant: &DcBusPlant, pm_deg: f64, q: f64) -> Result<f64, DesignError> {
    let f_max = max_crossover_hz(plant, pm_deg, q);
    let dv = |f: f64| -> f64 {
        design(plant, pm_deg, f, q)
            .ok()
            .and_then(|d| NotchStep::new(&d, 1000.0, 1.0).ok())
            .map_or(f64::INFINITY, |s| s.itae())
    };
    let (a, b) = crate::analysis::golden_section_min(dv, 0.02 * f_max, 0.98 * f_max, 40, 0.0);
    let f = 0.5 * (a + b);
    design(plant, pm_deg, f, q)?;
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant(co: f64) -> DcBusPlant {
        DcBusPlant {
            v1_peak: 230.0 * core::f64::consts::SQRT_2,
            vo_ref: 400.0,
            co,
            grid_freq_hz: 50.0,
        }
    }

    fn design_at(f: f64, q: f64) -> DcBusDesign {
        design(&plant(1.1e-3), 45.0, f, q).unwrap()
    }

    #[test]
    fn designed_phase_margin_is_met_at_the_designed_crossover() {
        for (f, q) in [
            (10.0, 1.0),
            (25.0, 1.0),
            (40.0, 1.0),
            (30.0, 0.5),
            (60.0, 3.0),
        ] {
            let d = design_at(f, q);
            let m = margins(&d, 1.0).unwrap();
            assert!((m.phase_margin_deg - 45.0).abs() < 1e-6, "{f} {q}: {m:?}");
            assert!(
                (m.crossover_rad_s / crate::TAU - f).abs() < 1e-6 * f,
                "{f} {q}: {m:?}"
            );
            let l = open_loop(&d, 1.0, crate::TAU * f);
            assert!((l.norm() - 1.0).abs() < 1e-12);
            assert!((180.0 + l.arg().to_degrees() - 45.0).abs() < 1e-9);
            assert!(is_stable(&d, 1.0) && is_stable(&d, 0.7) && is_stable(&d, 1.3));
            // Tuned, the notch removes 2 omega_s from i_p,ref entirely (eq. 19).
            assert!(i3_percent_detuned(&d, 50.0, 100.0) < 1e-12);
        }
    }

    #[test]
    fn the_crossover_is_capped_where_the_notch_lag_reaches_90_minus_pm() {
        let p = plant(1.1e-3);
        // Q = 1, PM = 45: x / (1 - x^2) = 1 -> x = (sqrt 5 - 1) / 2.
        let f = max_crossover_hz(&p, 45.0, 1.0);
        assert!((f - 100.0 * (5f64.sqrt() - 1.0) / 2.0).abs() < 1e-9, "{f}");
        let lag = -notch_response(crate::TAU * f, crate::TAU * 100.0, 1.0)
            .arg()
            .to_degrees();
        assert!((lag - 45.0).abs() < 1e-9, "{lag}");
        assert!(matches!(
            design(&p, 45.0, f + 0.01, 1.0),
            Err(DesignError::Unreachable { .. })
        ));
        assert!(matches!(
            design(&p, 45.0, 20.0, 50.0),
            Err(DesignError::OutOfRange {
                name: "control.notch_q",
                ..
            })
        ));
    }

    #[test]
    fn a_narrow_notch_behaves_like_the_conventional_pi_with_the_same_gains() {
        // With Q = 20 the notch is 5 Hz wide at 100 Hz: a 4 Hz-crossover
        // loop hardly sees it, so the exact fourth-order step response
        // must match the conventional loop's closed form (eq. 14) with the
        // same Kp and Ti: an independent check of the matrix exponential.
        let d = design_at(4.0, 20.0);
        let mut c = d;
        c.scheme = Scheme::Conventional;
        c.notch_q = f64::NAN;
        let conv = crate::analysis::PowerStep::new(&c, 960.0).unwrap();
        let ours = NotchStep::new(&d, 960.0, 2.0).unwrap();
        let (dv, t) = ours.max_deviation();
        let peak = conv.max_deviation();
        assert!(
            (dv - peak.value_v.abs()).abs() < 0.005 * dv,
            "{dv} vs {peak:?}"
        );
        assert!((t - peak.time_s).abs() < 0.02 * t, "{t} vs {peak:?}");
        for k in [100, 1000, 10_000, 50_000] {
            let tk = k as f64 * 20e-6;
            let a = ours.samples[k];
            let b = conv.eval(tk);
            assert!((a - b).abs() < 0.01 * dv, "{tk}: {a} vs {b}");
        }
        // Integral action: back to the reference.
        assert!(ours.samples.last().unwrap().abs() < 1e-3);
    }

    #[test]
    fn deviation_scales_with_one_over_co() {
        let a = design(&plant(1.1e-3), 45.0, 30.0, 1.0).unwrap();
        let b = design(&plant(0.55e-3), 45.0, 30.0, 1.0).unwrap();
        let da = NotchStep::new(&a, 960.0, 1.0).unwrap().max_deviation().0;
        let db = NotchStep::new(&b, 960.0, 1.0).unwrap().max_deviation().0;
        assert!((db / da - 2.0).abs() < 1e-6, "{da} {db}");
    }

    #[test]
    fn best_crossover_minimises_itae() {
        let p = plant(1.1e-3);
        let f = best_crossover_hz(&p, 45.0, 1.0).unwrap();
        let itae = |f: f64| {
            NotchStep::new(&design(&p, 45.0, f, 1.0).unwrap(), 1000.0, 1.0)
                .unwrap()
                .itae()
        };
        assert!(itae(f) < itae(0.9 * f) && itae(f) < itae(1.1 * f), "{f}");
        assert!((30.0..55.0).contains(&f), "{f}");
    }
}
