//! The response to a power step in the time domain: its closed form
//! (residues, or the matrix exponential near repeated poles), its largest
//! deviation (golden-section search) and its ITAE (Gauss-Legendre).

use super::*;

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
pub(super) fn gauss5(f: impl Fn(f64) -> f64, a: f64, b: f64) -> f64 {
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
