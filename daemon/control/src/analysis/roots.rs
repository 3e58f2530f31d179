//! The poles of the closed loop's denominator: the monic cubic's (or
//! quadratic's) roots by a bracketed Newton iteration and deflation,
//! polished on the full cubic.

use super::*;

/// Roots of a monic polynomial of degree 2 or 3, `coef` ascending
/// (`s^n + coef[n-1] s^(n-1) + ... + coef[0]`).
pub(super) fn monic_roots(coef: [f64; 3], n: usize) -> [Complex; 3] {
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
pub(super) fn polish_cubic(coef: [f64; 3], z0: Complex) -> Complex {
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
pub(super) fn quadratic_roots(b: f64, c: f64) -> (Complex, Complex) {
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
