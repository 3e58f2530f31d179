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

use crate::design::{DcBusDesign, DcBusPlant};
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

/// Roots of a monic polynomial of degree 2 or 3, `coef` ascending
/// (`s^n + coef[n-1] s^(n-1) + ... + coef[0]`).
fn monic_roots(coef: [f64; 3], n: usize) -> [Complex; 3] {
    let mut roots = [Complex::default(); 3];
    if n == 2 {
        let (r1, r2) = quadratic_roots(coef[1], coef[0]);
        roots[0] = r1;
        roots[1] = r2;
        return roots;
    }
    let [a0, a1, a2] = coef;
    let p = |x: f64| ((x + a2) * x + a1) * x + a0;
    let dp = |x: f64| (3.0 * x + 2.0 * a2) * x + a1;
    // Cauchy bound: every root lies within it, and p(-B) < 0 < p(B).
    let bound = 1.0 + a0.abs().max(a1.abs()).max(a2.abs());
    let (mut lo, mut hi) = (-bound, bound);
    let mut x = 0.0;
    for _ in 0..400 {
        let fx = p(x);
        if fx == 0.0 {
            break;
        }
        if fx < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let d = dp(x);
        let newton = x - fx / d;
        let next = if d != 0.0 && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if (next - x).abs() <= 2.0 * f64::EPSILON * x.abs().max(f64::MIN_POSITIVE) {
            x = next;
            break;
        }
        x = next;
        if hi - lo <= 2.0 * f64::EPSILON * lo.abs().max(hi.abs()) {
            break;
        }
    }
    let r = x;
    // Deflate: p(s) = (s - r)(s^2 + b s + c).
    let b = a2 + r;
    let c = a1 + r * b;
    let (q1, q2) = quadratic_roots(b, c);
    roots[0] = real(r);
    roots[1] = polish_cubic(coef, q1);
    roots[2] = if q2.im != 0.0 && q1.im != 0.0 {
        roots[1].conj()
    } else {
        polish_cubic(coef, q2)
    };
    roots
}

/// Two Newton steps on the full cubic remove the deflation error.
fn polish_cubic(coef: [f64; 3], z0: Complex) -> Complex {
    let [a0, a1, a2] = coef.map(real);
    let mut z = z0;
    for _ in 0..3 {
        let f = ((z + a2) * z + a1) * z + a0;
        let d = (real(3.0) * z + a2.scale(2.0)) * z + a1;
        if d.norm() == 0.0 {
            break;
        }
        let step = f / d;
        // A step larger than the root itself means the root is (nearly)
        // repeated and Newton is ill-conditioned: keep the deflated value.
        if step.norm().is_nan() || step.norm() >= 1e-3 * z.norm().max(1e-300) {
            break;
        }
        z -= step;
    }
    z
}

/// Roots of `s^2 + b s + c`, cancellation-free.
fn quadratic_roots(b: f64, c: f64) -> (Complex, Complex) {
    let disc = b * b - 4.0 * c;
    if disc >= 0.0 {
        let q = -0.5 * (b + b.signum() * disc.sqrt());
        if q == 0.0 {
            (real(0.0), real(-b))
        } else {
            (real(q), real(c / q))
        }
    } else {
        let im = 0.5 * (-disc).sqrt();
        (Complex::new(-0.5 * b, im), Complex::new(-0.5 * b, -im))
    }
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

/// Golden-section search for a minimum of `f` on `[a, b]` (unimodal
/// there): at most `iters` steps, stopping early once the bracket is
/// within `rel_tol` of `|b|`; returns the final bracket. The one search of
/// the crate's peak and best-bandwidth finders.
pub(crate) fn golden_section_min(
    mut f: impl FnMut(f64) -> f64,
    mut a: f64,
    mut b: f64,
    iters: usize,
    rel_tol: f64,
) -> (f64, f64) {
    let r = 0.5 * (5.0_f64.sqrt() - 1.0);
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..iters {
        if b - a <= rel_tol * b.abs() {
            break;
        }
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = f(d);
        }
    }
    (a, b)
}

/// How [`PowerStep::eval`] evaluates the response.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepMethod {
    /// Sum of residues `r_i e^{p_i t}` over distinct poles.
    Residues,
    /// Matrix exponential of the companion form (poles nearly repeated).
    StateSpace,
}

/// Peak of a step response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Peak {
    /// Time of the peak after the step \[s\].
    pub time_s: f64,
    /// Signed value of `e_v` at the peak \[V\]; `|value_v|` is eq. 30.
    pub value_v: f64,
}

/// Exact response of the bus voltage to a power step `P` (eqs. 14, 29, 31):
/// `e_v(t) = L^-1{G_dp(s) P / s}` \[V\], with the paper's sign (`e_v` is the
/// change of `v_o`, negative after a load increase `P > 0`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PowerStep {
    scale: f64,
    order: usize,
    den: [f64; 3],
    num: [f64; 3],
    poles: [Complex; 3],
    residues: [Complex; 3],
    method: StepMethod,
}

impl PowerStep {
    /// Response of `design` on its nominal plant to a step of `power_w` \[W\].
    pub fn new(design: &DcBusDesign, power_w: f64) -> Result<Self, AnalysisError> {
        Self::with_process_gain(design, power_w, 1.0)
    }

    /// As [`PowerStep::new`] with the process gain scaled by `k`.
    pub fn with_process_gain(
        design: &DcBusDesign,
        power_w: f64,
        k: f64,
    ) -> Result<Self, AnalysisError> {
        check_design(design, k)?;
        not_notch(design)?;
        if !power_w.is_finite() {
            return Err(AnalysisError::OutOfRange {
                name: "power step",
                value: power_w,
                range: "finite W",
            });
        }
        let p = &design.plant;
        let g = design.kp * k * process_gain(p);
        let (den, order) = monic_den(g, design.ti, design.tf);
        // G_dp P / s = -(P/(Vo Co)) Ti (Tf s + 1) / P(s); monic scaling.
        let num = if order == 3 {
            [1.0 / design.tf, 1.0, 0.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        let poles = monic_roots(den, order);
        let max_re = poles[..order]
            .iter()
            .map(|z| z.re)
            .fold(f64::NEG_INFINITY, f64::max);
        if max_re.is_nan() || max_re >= 0.0 {
            return Err(AnalysisError::Unstable {
                max_real_part: max_re,
            });
        }
        let scale_p = poles[..order].iter().map(|z| z.norm()).fold(0.0, f64::max);
        let mut min_sep = f64::INFINITY;
        for i in 0..order {
            for j in (i + 1)..order {
                min_sep = min_sep.min((poles[i] - poles[j]).norm());
            }
        }
        let method = if min_sep < REPEATED_POLE_REL * scale_p {
            StepMethod::StateSpace
        } else {
            StepMethod::Residues
        };
        let mut residues = [Complex::default(); 3];
        if method == StepMethod::Residues {
            for i in 0..order {
                let pi = poles[i];
                let n = (real(num[2]) * pi + real(num[1])) * pi + real(num[0]);
                let mut d = real(1.0);
                for (j, &pj) in poles[..order].iter().enumerate() {
                    if j != i {
                        d *= pi - pj;
                    }
                }
                residues[i] = n / d;
            }
        }
        Ok(Self {
            scale: -power_w / (p.vo_ref * p.co),
            order,
            den,
            num,
            poles,
            residues,
            method,
        })
    }

    /// Poles of the response \[rad/s\].
    pub fn poles(&self) -> &[Complex] {
        &self.poles[..self.order]
    }

    /// Evaluation method chosen for these poles.
    pub fn method(&self) -> StepMethod {
        self.method
    }

    /// `e_v(t)` \[V\]; 0 for `t <= 0`.
    pub fn eval(&self, t: f64) -> f64 {
        match self.method {
            StepMethod::Residues => self.eval_residues(t),
            StepMethod::StateSpace => self.eval_state_space(t),
        }
    }

    /// `e_v(t)` by the residue sum, whatever [`PowerStep::method`] says
    /// (inaccurate for nearly repeated poles).
    pub fn eval_residues(&self, t: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        let h: f64 = self.poles[..self.order]
            .iter()
            .zip(&self.residues[..self.order])
            .map(|(&p, &r)| (r * p.scale(t).exp()).re)
            .sum();
        self.scale * h
    }

    /// `e_v(t)` by the matrix exponential of the companion realisation, an
    /// independent evaluation valid for any pole configuration.
    pub fn eval_state_space(&self, t: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        let n = self.order;
        // Balance with D = diag(1, w0, w0^2) and time scale tau = w0 t so the
        // companion matrix has O(1) entries.
        let w0 = self.poles().iter().map(|z| z.norm()).fold(0.0, f64::max);
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate().take(n - 1) {
            row[i + 1] = 1.0;
        }
        for (j, (x, a)) in m[n - 1].iter_mut().zip(&self.den).enumerate().take(n) {
            *x = -a / w0.powi((n - j) as i32);
        }
        let e = expm3(m, w0 * t);
        let h: f64 = (0..n)
            .map(|j| self.num[j] * w0.powi(j as i32) * e[j][n - 1])
            .sum();
        self.scale * h / w0.powi(n as i32 - 1)
    }

    /// Largest |e_v| over all t > 0 (eq. 30): dense scan over 30 time
    /// constants of the slowest pole, then golden-section refinement.
    pub fn max_deviation(&self) -> Peak {
        let poles = self.poles();
        let sigma_min = poles.iter().map(|z| -z.re).fold(f64::INFINITY, f64::min);
        let w_max = poles.iter().map(|z| z.norm()).fold(0.0, f64::max);
        let im_max = poles.iter().map(|z| z.im.abs()).fold(0.0, f64::max);
        let t_end = 30.0 / sigma_min;
        let mut step = (t_end / 4000.0).min(0.25 / w_max);
        if im_max > 0.0 {
            step = step.min(core::f64::consts::PI / (16.0 * im_max));
        }
        let n = ((t_end / step).ceil() as usize).clamp(2, 400_000);
        let step = t_end / n as f64;
        let (mut best_i, mut best) = (0usize, 0.0_f64);
        for i in 1..=n {
            let v = self.eval(i as f64 * step).abs();
            if v > best {
                best = v;
                best_i = i;
            }
        }
        let (a, b) = ((best_i as f64 - 1.0) * step, (best_i as f64 + 1.0) * step);
        // Largest |e_v|: the least of its negative.
        let (a, b) = golden_section_min(|t| -self.eval(t).abs(), a, b, 200, 1e-14);
        let t = 0.5 * (a + b);
        let v = self.eval(t);
        if v.abs() >= best {
            Peak {
                time_s: t,
                value_v: v,
            }
        } else {
            let t = best_i as f64 * step;
            Peak {
                time_s: t,
                value_v: self.eval(t),
            }
        }
    }

    /// `ITAE = int_0^T t |e_v(t)| dt` \[V s^2\] (eq. 32). Composite 5-point
    /// Gauss-Legendre on panels split at the zero crossings of e_v (so every
    /// piece is smooth), doubled until two estimates agree to 1e-10.
    pub fn itae(&self, horizon_s: f64) -> Result<f64, AnalysisError> {
        if !(horizon_s > 0.0 && horizon_s.is_finite()) {
            return Err(AnalysisError::OutOfRange {
                name: "ITAE horizon",
                value: horizon_s,
                range: "> 0 s, finite",
            });
        }
        let poles = self.poles();
        let w_max = poles.iter().map(|z| z.norm()).fold(0.0, f64::max);
        let im_max = poles.iter().map(|z| z.im.abs()).fold(0.0, f64::max);
        let mut h = (horizon_s / 512.0).min(0.5 / w_max);
        if im_max > 0.0 {
            h = h.min(core::f64::consts::PI / (8.0 * im_max));
        }
        let mut n = ((horizon_s / h).ceil() as usize).clamp(16, 1 << 20);
        let mut prev = self.itae_panels(horizon_s, n);
        for _ in 0..5 {
            n *= 2;
            let cur = self.itae_panels(horizon_s, n);
            if (cur - prev).abs() <= 1e-10 * cur.abs() + f64::MIN_POSITIVE {
                return Ok(cur);
            }
            prev = cur;
        }
        Err(AnalysisError::NoConvergence { estimate: prev })
    }

    fn itae_panels(&self, horizon_s: f64, n: usize) -> f64 {
        let h = horizon_s / n as f64;
        let mut total = 0.0;
        let mut a = 0.0;
        let mut fa = self.eval(a);
        for i in 1..=n {
            let b = i as f64 * h;
            let fb = self.eval(b);
            if fa * fb < 0.0 {
                let r = self.zero_crossing(a, b, fa);
                total += gauss5(|t| t * self.eval(t).abs(), a, r);
                total += gauss5(|t| t * self.eval(t).abs(), r, b);
            } else {
                total += gauss5(|t| t * self.eval(t).abs(), a, b);
            }
            a = b;
            fa = fb;
        }
        total
    }

    /// Bisection for the sign change of e_v in (a, b).
    fn zero_crossing(&self, mut a: f64, mut b: f64, fa: f64) -> f64 {
        let sa = fa.signum();
        for _ in 0..100 {
            let m = 0.5 * (a + b);
            if m <= a || m >= b {
                break;
            }
            if self.eval(m).signum() == sa {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    }
}

/// 5-point Gauss-Legendre rule on [a, b] (exact to degree 9).
fn gauss5(f: impl Fn(f64) -> f64, a: f64, b: f64) -> f64 {
    let s = (10.0_f64 / 7.0).sqrt();
    let x1 = (5.0 - 2.0 * s).sqrt() / 3.0;
    let x2 = (5.0 + 2.0 * s).sqrt() / 3.0;
    let r70 = 70.0_f64.sqrt();
    let w0 = 128.0 / 225.0;
    let w1 = (322.0 + 13.0 * r70) / 900.0;
    let w2 = (322.0 - 13.0 * r70) / 900.0;
    let c = 0.5 * (a + b);
    let hw = 0.5 * (b - a);
    hw * (w0 * f(c)
        + w1 * (f(c - hw * x1) + f(c + hw * x1))
        + w2 * (f(c - hw * x2) + f(c + hw * x2)))
}

type Mat3 = [[f64; 3]; 3];

fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, cij) in row.iter_mut().enumerate() {
            *cij = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// `e^{M tau}` by scaling and squaring with a degree-20 Taylor polynomial
/// (the scaled norm is <= 1/4, so the truncation error is below 1e-30).
fn expm3(m: Mat3, tau: f64) -> Mat3 {
    let norm = m
        .iter()
        .map(|r| r.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
        * tau;
    let mut squarings = 0u32;
    let mut scale = tau;
    if norm > 0.25 {
        squarings = (norm / 0.25).log2().ceil() as u32;
        scale = tau / 2.0_f64.powi(squarings as i32);
    }
    let mut a = m;
    for row in a.iter_mut() {
        for x in row.iter_mut() {
            *x *= scale;
        }
    }
    let mut result = [[0.0; 3]; 3];
    let mut term = [[0.0; 3]; 3];
    for i in 0..3 {
        result[i][i] = 1.0;
        term[i][i] = 1.0;
    }
    for k in 1..=20 {
        term = mat_mul(&term, &a);
        for row in term.iter_mut() {
            for x in row.iter_mut() {
                *x /= k as f64;
            }
        }
        for (r, t) in result.iter_mut().zip(&term) {
            for (x, y) in r.iter_mut().zip(t) {
                *x += y;
            }
        }
    }
    for _ in 0..squarings {
        result = mat_mul(&result, &result);
    }
    result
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
