//! RK4 on `(i_s, v_o)` and the energy integrals: the general stage form,
//! the linear-load form the closed-form step is checked against, and the
//! blocked bridge.

use super::*;

impl Plant {
    /// One RK4 step with the bridge at `q` and the grid at `vs0`, `vs1`,
    /// `vs2` at the start, middle and end of the substep.
    #[inline(always)]
    pub(super) fn rk4(&self, h: f64, q: f64, vs0: f64, vs1: f64, vs2: f64) -> X {
        match self.load_model {
            LoadModel::Open => self.rk4_linear(h, q, 0.0, vs0, vs1, vs2),
            LoadModel::Conductance(g) => self.rk4_linear(h, q, g, vs0, vs1, vs2),
            LoadModel::ConstantPower { .. } => {
                self.without_energy(self.rk4_general(h, q, vs0, vs1, vs2))
            }
        }
    }

    /// `x` with the energy integrals of `self.x` when accounting is off.
    #[inline(always)]
    pub(super) fn without_energy(&self, x: X) -> X {
        if self.energy {
            x
        } else {
            X {
                eg: self.x.eg,
                er: self.x.er,
                el: self.x.el,
                ..x
            }
        }
    }

    /// [`Plant::rk4`] for a linear load `i_load = g v` (open: g = 0): the
    /// same classical RK4, arranged for a short dependency chain. With
    /// `x' = J x + u(t)` (J constant over the substep, `u = [v_s / Ls, 0]`)
    /// each stage `k_{j+1} = J (x + c_j k_j) + u_{j+1}` is `J x + u_{j+1}`,
    /// computed up front, plus `c_j J k_j`, with `c_j J` folded into
    /// constants: one multiply-add layer per stage instead of the
    /// state update, the derivative and its scaling in series. The stage
    /// states themselves only feed the energy integrals, off that chain.
    /// Mathematically identical to the general form (rounding aside).
    #[inline(always)]
    pub(super) fn rk4_linear(&self, h: f64, q: f64, g: f64, vs0: f64, vs1: f64, vs2: f64) -> X {
        let (rs, inv_ls, inv_co) = (self.rs, self.inv_ls, self.inv_co);
        // J = [[-a, -b], [c, -d]].
        let (a, b, c, d) = (rs * inv_ls, q * inv_ls, q * inv_co, g * inv_co);
        let hh = 0.5 * h;
        let (ha, hb, hc, hd) = (hh * a, hh * b, hh * c, hh * d);
        let (fa, fb, fc, fd) = (h * a, h * b, h * c, h * d);
        let k = [a, b, c, d, ha, hb, hc, hd, fa, fb, fc, fd];
        self.rk4_linear_with(h, h * (1.0 / 6.0), g, k, vs0, vs1, vs2)
    }

    /// The body of [`Plant::rk4_linear`] given its constants `k = [a, b, c,
    /// d, ha, hb, hc, hd, fa, fb, fc, fd]` and `h6 = h / 6`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn rk4_linear_with(
        &self,
        h: f64,
        h6: f64,
        g: f64,
        k: [f64; 12],
        vs0: f64,
        vs1: f64,
        vs2: f64,
    ) -> X {
        let (rs, inv_ls) = (self.rs, self.inv_ls);
        let [a, b, c, d, ha, hb, hc, hd, fa, fb, fc, fd] = k;
        let x = self.x;
        let hh = 0.5 * h;
        let ji = -(a * x.i) - b * x.v;
        let jv = c * x.i - d * x.v;
        let (u0, u1, u2) = (vs0 * inv_ls, vs1 * inv_ls, vs2 * inv_ls);
        let k1 = (u0 + ji, jv);
        let k2 = (
            (u1 + ji) - (ha * k1.0 + hb * k1.1),
            jv + (hc * k1.0 - hd * k1.1),
        );
        let k3 = (
            (u1 + ji) - (ha * k2.0 + hb * k2.1),
            jv + (hc * k2.0 - hd * k2.1),
        );
        let k4 = (
            (u2 + ji) - (fa * k3.0 + fb * k3.1),
            jv + (fc * k3.0 - fd * k3.1),
        );
        let i = x.i + h6 * (k1.0 + 2.0 * (k2.0 + k3.0) + k4.0);
        let v = x.v + h6 * (k1.1 + 2.0 * (k2.1 + k3.1) + k4.1);
        if !self.energy {
            return X { i, v, ..x };
        }
        // Stage states, for the energy integrands v_s i, Rs i^2, g v^2.
        let (i2, v2) = (x.i + hh * k1.0, x.v + hh * k1.1);
        let (i3, v3) = (x.i + hh * k2.0, x.v + hh * k2.1);
        let (i4, v4) = (x.i + h * k3.0, x.v + h * k3.1);
        X {
            i,
            v,
            eg: x.eg + h6 * (vs0 * x.i + 2.0 * vs1 * (i2 + i3) + vs2 * i4),
            er: x.er + h6 * rs * (x.i * x.i + 2.0 * (i2 * i2 + i3 * i3) + i4 * i4),
            el: x.el + h6 * g * (x.v * x.v + 2.0 * (v2 * v2 + v3 * v3) + v4 * v4),
        }
    }

    /// [`Plant::rk4`] for any load (the constant-power one is nonlinear).
    #[inline(always)]
    pub(super) fn rk4_general(&self, h: f64, q: f64, vs0: f64, vs1: f64, vs2: f64) -> X {
        let (rs, inv_ls, inv_co, load) = (self.rs, self.inv_ls, self.inv_co, self.load_model);
        let f = |i: f64, v: f64, vs: f64| {
            let il = load.current(v);
            (
                (vs - rs * i - q * v) * inv_ls,
                (q * i - il) * inv_co,
                vs * i,
                rs * i * i,
                v * il,
            )
        };
        let x = self.x;
        let hh = 0.5 * h;
        let k1 = f(x.i, x.v, vs0);
        let k2 = f(x.i + hh * k1.0, x.v + hh * k1.1, vs1);
        let k3 = f(x.i + hh * k2.0, x.v + hh * k2.1, vs1);
        let k4 = f(x.i + h * k3.0, x.v + h * k3.1, vs2);
        let h6 = h * (1.0 / 6.0);
        X {
            i: x.i + h6 * (k1.0 + 2.0 * (k2.0 + k3.0) + k4.0),
            v: x.v + h6 * (k1.1 + 2.0 * (k2.1 + k3.1) + k4.1),
            eg: x.eg + h6 * (k1.2 + 2.0 * (k2.2 + k3.2) + k4.2),
            er: x.er + h6 * (k1.3 + 2.0 * (k2.3 + k3.3) + k4.3),
            el: x.el + h6 * (k1.4 + 2.0 * (k2.4 + k3.4) + k4.4),
        }
    }

    /// One RK4 step with the diodes blocking (i_s = 0): only the load
    /// discharges the bus.
    #[inline]
    pub(super) fn rk4_blocked(&self, h: f64) -> X {
        let (inv_co, load) = (self.inv_co, self.load_model);
        let f = |v: f64| {
            let il = load.current(v);
            (-il * inv_co, v * il)
        };
        let x = self.x;
        let hh = 0.5 * h;
        let k1 = f(x.v);
        let k2 = f(x.v + hh * k1.0);
        let k3 = f(x.v + hh * k2.0);
        let k4 = f(x.v + h * k3.0);
        let h6 = h * (1.0 / 6.0);
        self.without_energy(X {
            i: 0.0,
            v: x.v + h6 * (k1.0 + 2.0 * (k2.0 + k3.0) + k4.0),
            el: x.el + h6 * (k1.1 + 2.0 * (k2.1 + k3.1) + k4.1),
            ..x
        })
    }
}
