//! The matrix exponential of the companion form (3x3, scaling and squaring
//! of a Taylor series), used where near-repeated poles make residues lose
//! precision. Hand-written: the tree has no linear-algebra crate, and this
//! is its one use.

pub(super) type Mat3 = [[f64; 3]; 3];

pub(super) fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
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
pub(super) fn expm3(m: Mat3, tau: f64) -> Mat3 {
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
