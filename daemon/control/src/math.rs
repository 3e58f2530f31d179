//! The floating-point functions the real-time blocks use, for builds without
//! `std` (a stage's microcontroller firmware).
//!
//! With the `std` feature (the default) this module is not used: the
//! inherent `f64` methods (`x.sin()`) resolve first, so host builds compute
//! exactly what they always did. Without `std`, `f64` has no such methods
//! and the trait below supplies them from `libm` (Rust's port of musl's
//! maths library). Results may then differ from the host's in the last
//! ulp; nothing in the controller depends on bit-exact transcendental
//! functions, and the host tests pin the behaviour.
//!
//! Each module that needs these imports the trait only without `std`:
//! `#[cfg(not(feature = "std"))] use crate::math::Float as _;`.

/// The `f64` methods of `std` that `core` lacks, as `libm` calls.
pub trait Float: Sized {
    /// Square root.
    fn sqrt(self) -> Self;
    /// Sine (radians).
    fn sin(self) -> Self;
    /// Cosine (radians).
    fn cos(self) -> Self;
    /// Sine and cosine.
    fn sin_cos(self) -> (Self, Self);
    /// Tangent.
    fn tan(self) -> Self;
    /// Four-quadrant arctangent of `self / x`.
    fn atan2(self, x: Self) -> Self;
    /// e^self.
    fn exp(self) -> Self;
    /// e^self - 1, accurate near 0.
    fn exp_m1(self) -> Self;
    /// sqrt(self^2 + y^2) without overflow.
    fn hypot(self, y: Self) -> Self;
    /// Rounds half away from zero.
    fn round(self) -> Self;
    /// Smallest integer >= self.
    fn ceil(self) -> Self;
    /// Least non-negative remainder of `self` modulo `rhs`.
    fn rem_euclid(self, rhs: Self) -> Self;
}

impl Float for f64 {
    #[inline]
    fn sqrt(self) -> f64 {
        libm::sqrt(self)
    }
    #[inline]
    fn sin(self) -> f64 {
        libm::sin(self)
    }
    #[inline]
    fn cos(self) -> f64 {
        libm::cos(self)
    }
    #[inline]
    fn sin_cos(self) -> (f64, f64) {
        libm::sincos(self)
    }
    #[inline]
    fn tan(self) -> f64 {
        libm::tan(self)
    }
    #[inline]
    fn atan2(self, x: f64) -> f64 {
        libm::atan2(self, x)
    }
    #[inline]
    fn exp(self) -> f64 {
        libm::exp(self)
    }
    #[inline]
    fn exp_m1(self) -> f64 {
        libm::expm1(self)
    }
    #[inline]
    fn hypot(self, y: f64) -> f64 {
        libm::hypot(self, y)
    }
    #[inline]
    fn round(self) -> f64 {
        libm::round(self)
    }
    #[inline]
    fn ceil(self) -> f64 {
        libm::ceil(self)
    }
    #[inline]
    fn rem_euclid(self, rhs: f64) -> f64 {
        let r = libm::fmod(self, rhs);
        if r < 0.0 { r + rhs.abs() } else { r }
    }
}

#[cfg(test)]
mod tests {
    use super::Float;

    /// The libm versions agree with std's to within a few ulp (std's are
    /// the platform's libm; the firmware build uses these).
    #[test]
    fn libm_matches_std_closely() {
        for k in -200..=200 {
            let x = f64::from(k) * 0.0537;
            let close = |a: f64, b: f64| (a - b).abs() <= 4.0 * f64::EPSILON * b.abs().max(1.0);
            assert!(close(Float::sin(x), x.sin()), "sin {x}");
            assert!(close(Float::cos(x), x.cos()), "cos {x}");
            assert!(close(Float::exp(x * 0.1), (x * 0.1).exp()), "exp {x}");
            assert!(close(Float::atan2(x, 1.3), x.atan2(1.3)), "atan2 {x}");
            assert!(close(Float::hypot(x, 2.0), x.hypot(2.0)), "hypot {x}");
            assert!(
                close(Float::exp_m1(x * 1e-3), (x * 1e-3).exp_m1()),
                "expm1 {x}"
            );
            assert_eq!(Float::round(x), x.round());
            assert_eq!(Float::ceil(x), x.ceil());
            assert_eq!(Float::rem_euclid(x, 6.25), x.rem_euclid(6.25), "rem {x}");
            if x >= 0.0 {
                assert_eq!(Float::sqrt(x), x.sqrt());
            }
        }
    }
}
