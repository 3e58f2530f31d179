//! Transfer-function analysis of the DC-bus voltage loop (paper section 3,
//! eqs. 11, 14, 19, and section 5, eqs. 26, 29-32, Figs 6-10).
//!
//! Every quantity is computed from the designed gains (Kp, Ti, Tf) and the
//! plant's process gain `k V1 / (2 Vo_ref Co)`, so the same code evaluates the
//! nominal design and a plant whose line voltage moved by a factor `k`
//! (Fig. 10). With `N(s) = g (Ti s + 1)`, `g = Kp k V1 / (2 Vo_ref Co)`, the
//! closed loop is `G_vl = N / P` and the power-step disturbance path is
//! `G_dp = -(1/(Vo_ref Co)) Ti s (Tf s + 1) / P`, where
//! `P(s) = Ti Tf s^3 + Ti s^2 + g Ti s + g` (degree 2 when Tf = 0).
//!
//! Invariants: no allocation, no I/O; the time responses are closed forms
//! (poles of `P` by a bracketed Newton + deflation, then residues), never a
//! time-stepping simulation. Near-repeated poles (where residues lose
//! precision) switch to the exact matrix exponential of the companion form.

mod expm;
mod roots;
mod step;

use crate::design::{DcBusDesign, DcBusPlant};
use expm::expm3;
use roots::monic_roots;
#[cfg(test)]
use step::gauss5;
pub(crate) use step::golden_section_min;
pub use step::{Peak, PowerStep, StepMethod};
use thiserror::Error;

/// Integration horizon T of the ITAE criterion used by the paper \[s\] (eq. 32).
pub const ITAE_HORIZON_S: f64 = 5.0;

/// Relative pole separation below which residues are replaced by the matrix
/// exponential: with separation `d`, residue cancellation costs about
/// `eps / d^2` of relative accuracy (1e-10 at this threshold).
const REPEATED_POLE_REL: f64 = 1e-3;

/// Complex arithmetic of the transfer functions: num-complex's (its
/// division is the textbook formula, not Smith's scaled one, which the
/// crate's own type used: every `vsc repro` figure was compared, see the
/// changelog).
pub type Complex = num_complex::Complex64;

/// A real number as a complex one.
const fn real(re: f64) -> Complex {
    Complex::new(re, 0.0)
}

/// `j w`, a point on the imaginary axis.
const fn jw(w: f64) -> Complex {
    Complex::new(0.0, w)
}

/// Why an analysis could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum AnalysisError {
    /// A parameter of the analysis (or of a hand-made design) is out of range.
    #[error("{name} = {value} is out of range: accepted {range}")]
    OutOfRange {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Accepted range.
        range: &'static str,
    },
    /// The closed loop has a pole with a non-negative real part, so a step
    /// response has no finite maximum.
    #[error("closed loop is not stable: a pole has real part {max_real_part} rad/s >= 0")]
    Unstable {
        /// Largest real part of the closed-loop poles \[rad/s\].
        max_real_part: f64,
    },
    /// The ITAE quadrature did not reach its relative tolerance.
    #[error("ITAE quadrature did not converge (last estimate {estimate})")]
    NoConvergence {
        /// Last estimate.
        estimate: f64,
    },
}

/// Process gain `V1 / (2 Vo_ref Co)` of the DC-bus plant (Fig. 2b), \[V/(A s)\]
/// times s: the plant is this gain over `s`.
pub fn process_gain(plant: &DcBusPlant) -> f64 {
    plant.v1_peak / (2.0 * plant.vo_ref * plant.co)
}

/// Grid angular frequency omega_s \[rad/s\].
pub fn omega_s(plant: &DcBusPlant) -> f64 {
    crate::TAU * plant.grid_freq_hz
}

/// Normalised closed loop of the conventional scheme, eq. 11, at
/// `s = j x omega_n`.
pub fn g_vl_conventional(xi: f64, x: f64) -> Complex {
    let num = Complex::new(1.0, 2.0 * xi * x);
    let den = Complex::new(1.0 - x * x, 2.0 * xi * x);
    num / den
}

/// Normalised closed loop of the improved scheme, eq. 26, at
/// `s = j x omega_n`.
pub fn g_vl_improved(beta: f64, x: f64) -> Complex {
    let sb = beta.sqrt();
    let num = Complex::new(1.0, sb * x);
    // (jx)^3 + sb (jx)^2 + sb (jx) + 1
    let den = Complex::new(1.0 - sb * x * x, sb * x - x * x * x);
    num / den
}

fn check_design(design: &DcBusDesign, k: f64) -> Result<(), AnalysisError> {
    let p = &design.plant;
    let checks: [(&'static str, f64, bool, &'static str); 7] = [
        ("kp", design.kp, design.kp.is_finite(), "finite"),
        (
            "ti",
            design.ti,
            design.ti > 0.0 && design.ti.is_finite(),
            "> 0 s, finite",
        ),
        (
            "tf",
            design.tf,
            design.tf >= 0.0 && design.tf.is_finite(),
            ">= 0 s, finite",
        ),
        ("plant.co_f", p.co, p.co > 0.0 && p.co.is_finite(), "> 0 F"),
        (
            "plant.v1_peak",
            p.v1_peak,
            p.v1_peak > 0.0 && p.v1_peak.is_finite(),
            "> 0 V",
        ),
        (
            "control.vo_ref_v",
            p.vo_ref,
            p.vo_ref > 0.0 && p.vo_ref.is_finite(),
            "> 0 V",
        ),
        ("process gain factor k", k, k > 0.0 && k.is_finite(), "> 0"),
    ];
    for (name, value, ok, range) in checks {
        if !ok {
            return Err(AnalysisError::OutOfRange { name, value, range });
        }
    }
    Ok(())
}

/// The cubic closed forms do not describe the notch scheme's fourth-order
/// loop: its analysis is [`crate::notch_design`].
fn not_notch(design: &DcBusDesign) -> Result<(), AnalysisError> {
    if design.scheme == crate::Scheme::Notch {
        return Err(AnalysisError::OutOfRange {
            name: "scheme",
            value: f64::NAN,
            range: "conventional or improved (the notch scheme's loop is analysed by notch_design)",
        });
    }
    Ok(())
}

/// Open-loop transfer function `L(jw) = C(jw) k V1 / (2 Vo_ref Co jw)` (eq. 21)
/// with the designed gains and the process gain scaled by `k` (Fig. 10: the
/// line voltage is `k V1` while the controller keeps its nominal gains).
pub fn open_loop(design: &DcBusDesign, k: f64, w: f64) -> Complex {
    if design.scheme == crate::Scheme::Notch {
        return crate::notch_design::open_loop(design, k, w);
    }
    let g = design.kp * k * process_gain(&design.plant);
    let s = jw(w);
    let pi = Complex::new(1.0, w * design.ti) / Complex::new(0.0, w * design.ti);
    let lpf = real(1.0) / Complex::new(1.0, w * design.tf);
    pi * lpf * real(g) / s
}

/// Unwrapped open-loop phase \[deg\]: `-180 + atan(w Ti) - atan(w Tf)`
/// (two integrators, the PI zero and the LPF pole), for `Kp > 0`.
pub fn open_loop_phase_deg(design: &DcBusDesign, w: f64) -> f64 {
    if design.scheme == crate::Scheme::Notch {
        let n = crate::notch_design::notch_response(
            w,
            crate::notch_design::centre_rad_s(design),
            design.notch_q,
        );
        return -180.0 + (w * design.ti).atan().to_degrees() + n.arg().to_degrees();
    }
    let sign = if design.kp < 0.0 { 180.0 } else { 0.0 };
    -180.0 + (w * design.ti).atan().to_degrees() - (w * design.tf).atan().to_degrees() + sign
}

/// Crossover frequency and phase margin of the open loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopMargins {
    /// Gain crossover |L(j w_c)| = 1 \[rad/s\].
    pub crossover_rad_s: f64,
    /// Phase margin 180 + arg L(j w_c) \[deg\].
    pub phase_margin_deg: f64,
}

/// Crossover and phase margin of the open loop with the process gain scaled
/// by `k`. |L(jw)| is strictly decreasing in w (every factor is), so the
/// crossover is unique and found by bisection on log w.
///
/// The notch scheme: [`crate::notch_design::margins`] (several crossovers).
pub fn margins(design: &DcBusDesign, k: f64) -> Result<LoopMargins, AnalysisError> {
    if design.scheme == crate::Scheme::Notch {
        return crate::notch_design::margins(design, k);
    }
    check_design(design, k)?;
    if design.kp.is_nan() || design.kp <= 0.0 {
        return Err(AnalysisError::OutOfRange {
            name: "kp",
            value: design.kp,
            range: "> 0 A/V",
        });
    }
    let mag = |w: f64| open_loop(design, k, w).norm();
    let (mut lo, mut hi) = (1.0_f64, 1.0_f64);
    while mag(lo) < 1.0 {
        lo *= 0.1;
    }
    while mag(hi) > 1.0 {
        hi *= 10.0;
    }
    for _ in 0..200 {
        let mid = (lo * hi).sqrt();
        if mag(mid) > 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi / lo - 1.0 < 4.0 * f64::EPSILON {
            break;
        }
    }
    let wc = (lo * hi).sqrt();
    Ok(LoopMargins {
        crossover_rad_s: wc,
        phase_margin_deg: 180.0 + open_loop_phase_deg(design, wc),
    })
}

/// Argument of `jw - p` made continuous in w for any pole `p` (no jump at
/// +-180 deg), so sums of these give unwrapped phases.
fn continuous_arg(w: f64, p: Complex) -> f64 {
    let re = -p.re;
    let im = w - p.im;
    if re >= 0.0 {
        im.atan2(re)
    } else {
        core::f64::consts::PI - im.atan2(-re)
    }
}

/// The closed loop `G_vl(s) = N(s)/P(s)` of a design, with its poles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosedLoop {
    g: f64,
    ti: f64,
    tf: f64,
    order: usize,
    poles: [Complex; 3],
}

impl ClosedLoop {
    /// Closed loop of `design` with the process gain scaled by `k` (1 for
    /// the nominal plant).
    pub fn new(design: &DcBusDesign, k: f64) -> Result<Self, AnalysisError> {
        check_design(design, k)?;
        not_notch(design)?;
        let g = design.kp * k * process_gain(&design.plant);
        let (coef, order) = monic_den(g, design.ti, design.tf);
        Ok(Self {
            g,
            ti: design.ti,
            tf: design.tf,
            order,
            poles: monic_roots(coef, order),
        })
    }

    /// Closed-loop poles \[rad/s\] (2 for the conventional, 3 for the improved).
    pub fn poles(&self) -> &[Complex] {
        &self.poles[..self.order]
    }

    /// True when every pole is in the open left half plane.
    pub fn is_stable(&self) -> bool {
        self.poles().iter().all(|p| p.re < 0.0)
    }

    /// `G_vl(jw)`.
    pub fn response(&self, w: f64) -> Complex {
        let s = jw(w);
        let num = Complex::new(self.g, self.g * self.ti * w);
        let den = ((s.scale(self.ti * self.tf) + real(self.ti)) * s + real(self.g * self.ti)) * s
            + real(self.g);
        num / den
    }

    /// `|G_vl(jw)|`.
    pub fn magnitude(&self, w: f64) -> f64 {
        self.response(w).norm()
    }

    /// Unwrapped phase of `G_vl(jw)` \[deg\]: 0 at w = 0, continuous in w
    /// (from the zero and pole factors, not from `atan2` of the ratio).
    pub fn phase_deg(&self, w: f64) -> f64 {
        let zero = (w * self.ti).atan()
            + if self.g < 0.0 {
                core::f64::consts::PI
            } else {
                0.0
            };
        let poles: f64 = self.poles().iter().map(|&p| continuous_arg(w, p)).sum();
        (zero - poles).to_degrees()
    }
}

/// Monic closed-loop denominator `P(s)/lead`, ascending, and its degree.
fn monic_den(g: f64, ti: f64, tf: f64) -> ([f64; 3], usize) {
    if tf > 0.0 {
        ([g / (ti * tf), g / tf, 1.0 / tf], 3)
    } else {
        ([g / ti, g, 0.0], 2)
    }
}

/// `%I3 = 50 |G_vl(j 2 omega_s)|` of a design on its nominal plant (eq. 19).
pub fn i3_percent(design: &DcBusDesign) -> Result<f64, AnalysisError> {
    Ok(50.0 * g2ws(design)?.norm())
}

/// `G_vl(j 2 omega_s)` of a design on its nominal plant.
pub fn g2ws(design: &DcBusDesign) -> Result<Complex, AnalysisError> {
    if design.scheme == crate::Scheme::Notch {
        check_design(design, 1.0)?;
        let w = 2.0 * omega_s(&design.plant);
        return Ok(crate::notch_design::g_vl_at(design, w, w));
    }
    let cl = ClosedLoop::new(design, 1.0)?;
    Ok(cl.response(2.0 * omega_s(&design.plant)))
}

/// Closed-form maximum deviation of the conventional scheme after a power
/// step (from eq. 14): `P/(Vo Co omega_n) exp(-xi/sqrt(1-xi^2) atan(sqrt(1-xi^2)/xi))`,
/// valid for `0 < xi < 1`.
pub fn conventional_max_deviation_closed_form(
    power_w: f64,
    plant: &DcBusPlant,
    omega_n: f64,
    xi: f64,
) -> f64 {
    let wd = (1.0 - xi * xi).sqrt();
    power_w / (plant.vo_ref * plant.co * omega_n) * (-xi / wd * (wd / xi).atan()).exp()
}

/// `max |e_v|` \[V\] after a power step of `power_w` on the design's nominal
/// plant (eq. 30). NaN when the design is invalid or unstable; use
/// [`PowerStep`] for the typed error.
pub fn max_deviation(design: &DcBusDesign, power_w: f64) -> f64 {
    if design.scheme == crate::Scheme::Notch {
        return crate::notch_design::NotchStep::new(design, power_w, 2.0)
            .map_or(f64::NAN, |s| s.max_deviation().0);
    }
    PowerStep::new(design, power_w).map_or(f64::NAN, |s| s.max_deviation().value_v.abs())
}

/// ITAE \[V s^2\] over the paper's horizon [`ITAE_HORIZON_S`] after a power
/// step of `power_w` (eq. 32). NaN when the design is invalid or unstable or
/// the quadrature fails; use [`PowerStep::itae`] for the typed error.
pub fn itae(design: &DcBusDesign, power_w: f64) -> f64 {
    if design.scheme == crate::Scheme::Notch {
        return crate::notch_design::NotchStep::new(design, power_w, ITAE_HORIZON_S)
            .map_or(f64::NAN, |s| s.itae());
    }
    PowerStep::new(design, power_w)
        .and_then(|s| s.itae(ITAE_HORIZON_S))
        .unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300)
    }

    #[test]
    fn cubic_roots_match_factorisation() {
        // (s + 2)(s^2 + 2 s + 5): roots -2, -1 +- 2j.
        let roots = monic_roots([10.0, 9.0, 4.0], 3);
        let mut found = [false; 3];
        let want = [
            real(-2.0),
            Complex::new(-1.0, 2.0),
            Complex::new(-1.0, -2.0),
        ];
        for r in &roots {
            for (k, w) in want.iter().enumerate() {
                if (*r - *w).norm() < 1e-12 {
                    found[k] = true;
                }
            }
        }
        assert_eq!(found, [true; 3], "{roots:?}");
    }

    #[test]
    fn cubic_three_real_roots() {
        // (s+1)(s+10)(s+100) = s^3 + 111 s^2 + 1110 s + 1000
        let roots = monic_roots([1000.0, 1110.0, 111.0], 3);
        let mut re: [f64; 3] = roots.map(|z| z.re);
        re.sort_by(f64::total_cmp);
        assert!(
            close(re[0], -100.0, 1e-12) && close(re[1], -10.0, 1e-12) && close(re[2], -1.0, 1e-12)
        );
        assert!(roots.iter().all(|z| z.im == 0.0));
    }

    #[test]
    fn expm_matches_scalar_exponential() {
        // Companion of s + 3 padded: e^{-3 tau} in the corner.
        let mut m = [[0.0; 3]; 3];
        m[0][0] = -3.0;
        let e = expm3(m, 2.5);
        assert!(close(e[0][0], (-7.5_f64).exp(), 1e-12));
        assert!(close(e[1][1], 1.0, 1e-15));
    }

    #[test]
    fn complex_division_is_inverse_of_multiplication() {
        let a = Complex::new(3.0, -4.0);
        let b = Complex::new(-1e-3, 7.0);
        let q = (a * b) / b;
        assert!((q - a).norm() < 1e-14);
    }

    #[test]
    fn gauss5_is_exact_for_degree_nine() {
        let v = gauss5(|t| t.powi(9), 0.0, 2.0);
        assert!(close(v, 2.0_f64.powi(10) / 10.0, 1e-14));
    }

    fn table1_design(scheme: crate::Scheme, f_n: f64) -> DcBusDesign {
        crate::design::design(&crate::DesignSpec {
            scheme,
            margin: crate::Margin::PhaseMarginDeg(45.0),
            bandwidth: crate::Bandwidth::NaturalFreqHz(f_n),
            plant: DcBusPlant {
                v1_peak: 230.0 * core::f64::consts::SQRT_2,
                vo_ref: 400.0,
                co: 1.1e-3,
                grid_freq_hz: 50.0,
            },
        })
        .unwrap()
    }

    #[test]
    fn itae_matches_brute_force_on_the_closed_form_response() {
        // Conventional: e_v = -(P/VoCo) e^{-xi wn t} sin(wd t)/wd (eq. 14).
        let d = table1_design(crate::Scheme::Conventional, 4.75);
        let (wn, xi) = (d.omega_n, d.xi);
        let wd = wn * (1.0 - xi * xi).sqrt();
        let k = 1000.0 / (400.0 * 1.1e-3);
        let n = 2_000_000;
        let h = ITAE_HORIZON_S / n as f64;
        let f = |t: f64| t * (k * (-xi * wn * t).exp() * (wd * t).sin() / wd).abs();
        // Composite Simpson, independent of the Gauss-Legendre code path.
        let mut acc = f(0.0) + f(ITAE_HORIZON_S);
        for i in 1..n {
            acc += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        let brute = acc * h / 3.0;
        let got = itae(&d, 1000.0);
        assert!(close(got, brute, 1e-8), "{got} vs {brute}");
        for t in [0.01, 0.05, 0.2] {
            let want = -k * (-xi * wn * t).exp() * (wd * t).sin() / wd;
            let s = PowerStep::new(&d, 1000.0).unwrap();
            assert!(close(s.eval(t), want, 1e-11), "{t}");
        }
    }

    #[test]
    fn unstable_or_invalid_designs_are_rejected() {
        let mut d = table1_design(crate::Scheme::Improved, 12.93);
        d.kp = -d.kp;
        assert!(matches!(
            PowerStep::new(&d, 960.0),
            Err(AnalysisError::Unstable { .. })
        ));
        assert!(max_deviation(&d, 960.0).is_nan());
        assert!(!ClosedLoop::new(&d, 1.0).unwrap().is_stable());
        let mut d = table1_design(crate::Scheme::Improved, 12.93);
        d.ti = 0.0;
        assert!(matches!(
            ClosedLoop::new(&d, 1.0),
            Err(AnalysisError::OutOfRange { name: "ti", .. })
        ));
        let d = table1_design(crate::Scheme::Improved, 12.93);
        assert!(matches!(
            margins(&d, 0.0),
            Err(AnalysisError::OutOfRange { .. })
        ));
        assert!(PowerStep::new(&d, 960.0).unwrap().itae(-1.0).is_err());
    }

    #[test]
    fn extended_so_margin_is_symmetric_in_log_gain() {
        // With x = w/omega_n the extended-SO loop satisfies |L(1/x)| = 1/|L(x)|
        // and arg L(1/x) = arg L(x) (Fig. 5), so the gains k and 1/k have
        // crossovers w_k w_{1/k} = omega_n^2 and the same phase margin, which
        // is maximal at k = 1.
        let d = table1_design(crate::Scheme::Improved, 12.93);
        let m = |k: f64| margins(&d, k).unwrap();
        for k in [0.5, 0.7, 0.8, 0.95] {
            let (a, b) = (m(k), m(1.0 / k));
            assert!(close(a.phase_margin_deg, b.phase_margin_deg, 1e-10), "{k}");
            assert!(close(
                a.crossover_rad_s * b.crossover_rad_s,
                d.omega_n * d.omega_n,
                1e-10
            ));
            assert!(a.phase_margin_deg < m(1.0).phase_margin_deg);
        }
    }

    #[test]
    fn continuous_arg_does_not_wrap() {
        let p = Complex::new(1.0, 0.0); // right-half-plane pole
        let a1 = continuous_arg(-1e-9, p);
        let a2 = continuous_arg(1e-9, p);
        assert!((a1 - a2).abs() < 1e-6);
    }
}
