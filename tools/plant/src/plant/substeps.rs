//! The substep kinds of [`Plant::step`]: a whole sampling period at a fixed
//! switching function in closed form ([`AffineTs`], `affine_ts`), a part
//! period at a fixed `q`, the diode bridge with its commutations located
//! (turn-on by interpolation, turn-off by regula falsi), and the blocked
//! bridge.

use super::*;

/// Constants of RK4's one-step map over `h = Ts` for a linear load, in the
/// closed form of [`Plant::affine_ts`]. With `M = h J`, `J = [[-a, -q/Ls],
/// [q/Co, -d]]`: `alpha = h a`, `delta = h d`, `beta = h / Ls`,
/// `gamma = h / Co`; `t = tr M = -(alpha + delta)` does not depend on `q`,
/// `det M = alpha delta + beta gamma q^2`.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct AffineTs {
    pub(super) alpha: f64,
    pub(super) delta: f64,
    pub(super) beta: f64,
    pub(super) gamma: f64,
    /// `alpha delta` and `beta gamma`: `det M = d0 + bg q^2`.
    pub(super) d0: f64,
    pub(super) bg: f64,
    /// `P(M) = (1 + sm) I + tau M`: `sm = det (s1 + det / 24)`,
    /// `tau = tc0 + tc1 det`.
    pub(super) s1: f64,
    pub(super) tc0: f64,
    pub(super) tc1: f64,
    /// `Q0(M) e1`: `tau0 = t0c - det / 4`, `sigma0 = 1 + s0 det`.
    pub(super) t0c: f64,
    pub(super) s0: f64,
    /// `Q1(M) e1`: `tau1` (constant), `sigma1 - tau1 alpha = w1c - det / 2`.
    pub(super) tau1: f64,
    pub(super) w1c: f64,
    /// `h / (6 Ls)` and `h gamma / (6 Ls)`.
    pub(super) kf: f64,
    pub(super) kfg: f64,
}

impl AffineTs {
    /// The constants for step `h`, line `rs`, `1/Ls`, `1/Co` and load
    /// conductance `g` (0 when open).
    pub(super) fn new(h: f64, rs: f64, inv_ls: f64, inv_co: f64, g: f64) -> AffineTs {
        let (alpha, delta) = (h * rs * inv_ls, h * g * inv_co);
        let (beta, gamma) = (h * inv_ls, h * inv_co);
        let t = -(alpha + delta);
        let tau1 = 2.0 + 0.5 * t;
        let kf = h * inv_ls * (1.0 / 6.0);
        AffineTs {
            alpha,
            delta,
            beta,
            gamma,
            d0: alpha * delta,
            bg: beta * gamma,
            s1: -(0.5 + t / 6.0 + t * t / 24.0),
            tc0: 1.0 + t / 2.0 + t * t / 6.0 + t * t * t / 24.0,
            tc1: -(1.0 / 6.0 + t / 12.0),
            t0c: 1.0 + t / 2.0 + t * t / 4.0,
            s0: -(0.5 + t / 4.0),
            tau1,
            w1c: 4.0 - tau1 * alpha,
            kf,
            kfg: kf * gamma,
        }
    }
}

impl Plant {
    #[inline(always)]
    pub(super) fn substep_q(&mut self, h: f64, q: f64) {
        if h == self.ts && !matches!(self.load_model, LoadModel::ConstantPower { .. }) {
            // The same substep as the averaged fast path takes.
            self.substep_q_ts(q);
            return;
        }
        self.grid.prepare(h);
        let (vs1, vs2) = self.grid.v_ahead_cached();
        self.x = self.rk4(h, q, self.vs, vs1, vs2);
        self.grid.advance_cached(h);
        self.vs = vs2;
    }

    /// [`Plant::substep_q`] for `h = Ts` and a linear load (open or
    /// conductance): RK4's step in the closed form of [`Plant::affine_ts`].
    #[inline(always)]
    pub(super) fn substep_q_ts(&mut self, q: f64) {
        if !self.energy {
            self.substep_q_ts_state(q);
            return;
        }
        let h = self.ts;
        let (vs1, vs2) = self.grid.step_ts();
        let (i, v) = self.affine_ts(q, self.vs, vs1, vs2);
        // The energy integrals from RK4's stages; the state from the closed
        // form either way, so it does not depend on the flag.
        let g = match self.load_model {
            LoadModel::Conductance(g) => g,
            _ => 0.0,
        };
        self.x = X {
            i,
            v,
            ..self.rk4_linear(h, q, g, self.vs, vs1, vs2)
        };
        self.vs = vs2;
    }

    /// [`Plant::substep_q_ts`] without the energy integrals: the state only
    /// (the averaged model's fast path).
    #[inline(always)]
    pub(super) fn substep_q_ts_state(&mut self, q: f64) {
        let (vs1, vs2) = self.grid.step_ts();
        (self.x.i, self.x.v) = self.affine_ts(q, self.vs, vs1, vs2);
        self.vs = vs2;
    }

    /// Classical RK4's step over `h = Ts` for a linear load, as one affine
    /// map evaluated in closed form (see the module documentation): the
    /// state `(i_s, v_o)` after the step from `self.x` with the bridge at
    /// `q` and the grid at `vs0`, `vs1`, `vs2` at the start, middle and end.
    ///
    /// For `x' = J x + u(t)`, `J` constant, `u = [v_s / Ls, 0]`, RK4's step is
    /// `x1 = P(M) x0 + (h/6) (Q0(M) u0 + Q1(M) u1 + u2)` with `M = h J`,
    /// `P = I + M + M^2/2 + M^3/6 + M^4/24`, `Q0 = I + M + M^2/2 + M^3/4`,
    /// `Q1 = 4 I + 2 M + M^2/2`. By Cayley-Hamilton (`M^2 = t M - det I`)
    /// each is `sigma I + tau M` with `sigma`, `tau` polynomials in `det`
    /// whose coefficients depend on `t = tr M` only; `t` does not depend on
    /// the duty, `det = d0 + bg q^2` does. So a step costs `q^2`, two short
    /// polynomials in `det`, one product `M x0` and the sums ([`AffineTs`]
    /// holds the constants).
    #[inline(always)]
    pub(super) fn affine_ts(&self, q: f64, vs0: f64, vs1: f64, vs2: f64) -> (f64, f64) {
        let c = &self.aff;
        let x = self.x;
        let det = c.d0 + c.bg * (q * q);
        // P(M) - I = sm I + tau M.
        let sm = det * (c.s1 + det * (1.0 / 24.0));
        let tau = c.tc0 + c.tc1 * det;
        let (bq, gq) = (c.beta * q, c.gamma * q);
        let mi = -(c.alpha * x.i) - bq * x.v;
        let mv = gq * x.i - c.delta * x.v;
        let tau0 = c.t0c - 0.25 * det;
        // First components of Q0 e1, Q1 e1; the second ones are tau0 gamma
        // q and tau1 gamma q.
        let w0 = (1.0 + c.s0 * det) - tau0 * c.alpha;
        let w1 = c.w1c - 0.5 * det;
        let fi = c.kf * ((vs0 * w0 + vs1 * w1) + vs2);
        let fv = (c.kfg * q) * (tau0 * vs0 + c.tau1 * vs1);
        let i = x.i + ((sm * x.i + tau * mi) + fi);
        let v = x.v + ((sm * x.v + tau * mv) + fv);
        (i, v)
    }

    pub(super) fn substep_diode(&mut self, h: f64) {
        let i0 = self.x.i;
        let s = if i0 > 0.0 {
            1.0
        } else if i0 < 0.0 {
            -1.0
        } else if self.vs.abs() > self.x.v {
            self.vs.signum()
        } else {
            0.0
        };
        self.grid.prepare(h);
        let (vs1, vs2) = self.grid.v_ahead_cached();
        if s == 0.0 {
            let x = self.rk4_blocked(h);
            let g0 = self.vs.abs() - self.x.v;
            let g1 = vs2.abs() - x.v;
            if g1 > 0.0 {
                // Conduction starts inside: split at the linearly
                // interpolated instant where |v_s| reaches v_o.
                let t_on = (h * (-g0) / (g1 - g0)).clamp(0.0, h);
                self.blocked_uncached(t_on);
                self.conduct_uncached(h - t_on);
                return;
            }
            self.x = x;
            self.grid.advance_cached(h);
            self.vs = vs2;
            return;
        }
        let x = self.rk4(h, s, self.vs, vs1, vs2);
        if s * x.i > 0.0 {
            self.x = x;
            self.grid.advance_cached(h);
            self.vs = vs2;
        } else if i0 == 0.0 {
            // A conduction too brief to resolve within one substep.
            self.x = self.rk4_blocked(h);
            self.grid.advance_cached(h);
            self.vs = vs2;
        } else {
            self.turn_off(h, s, x.i);
        }
    }

    /// Conducting substep of length `h` whose end current has the wrong
    /// sign: integrate to the zero crossing, clamp, stay blocked after.
    pub(super) fn turn_off(&mut self, h: f64, s: f64, i_end: f64) {
        let (mut a, mut fa, mut b, mut fb) = (0.0, self.x.i, h, i_end);
        let mut side = 0i8;
        let mut t_off = h;
        let mut best = None;
        for _ in 0..60 {
            let c = ((a * fb - b * fa) / (fb - fa)).clamp(a, b);
            let r = self.grid.rotations(c);
            let (vs1, vs2) = self.grid.v_ahead(&r);
            let x = self.rk4(c, s, self.vs, vs1, vs2);
            t_off = c;
            best = Some((x, r, vs2));
            if x.i.abs() <= TURN_OFF_TOL_A || b - a <= self.eps_t * 1e-3 {
                break;
            }
            if x.i * fb > 0.0 {
                b = c;
                fb = x.i;
                if side == -1 {
                    fa *= 0.5;
                }
                side = -1;
            } else {
                a = c;
                fa = x.i;
                if side == 1 {
                    fb *= 0.5;
                }
                side = 1;
            }
        }
        if let Some((x, r, vs2)) = best {
            self.x = X { i: 0.0, ..x };
            self.grid.advance(t_off, &r);
            self.vs = vs2;
        }
        self.blocked_uncached(h - t_off);
    }

    pub(super) fn blocked_uncached(&mut self, h: f64) {
        if h <= 0.0 {
            return;
        }
        let r = self.grid.rotations(h);
        let (_, vs2) = self.grid.v_ahead(&r);
        self.x = self.rk4_blocked(h);
        self.grid.advance(h, &r);
        self.vs = vs2;
    }

    /// Conducting from i_s = 0 in the direction of v_s, for `h`.
    pub(super) fn conduct_uncached(&mut self, h: f64) {
        if h <= 0.0 {
            return;
        }
        let s = self.vs.signum();
        let r = self.grid.rotations(h);
        let (vs1, vs2) = self.grid.v_ahead(&r);
        let x = self.rk4(h, s, self.vs, vs1, vs2);
        // If even this fails to build current in the direction of v_s the
        // interval was too short to matter: stay blocked.
        self.x = if s * x.i > 0.0 {
            x
        } else {
            self.rk4_blocked(h)
        };
        self.grid.advance(h, &r);
        self.vs = vs2;
    }
}
