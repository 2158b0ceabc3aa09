//! The small m×m solve of the inner loop, u = β_o(x)⁻¹ (v − α_o(x)) (paper eq. 21).
//!
//! β_o is equilibrated (rows, then columns, to unit max-norm) so that the singularity test does
//! not depend on the units of outputs and inputs, then factored by nalgebra's LU with partial
//! pivoting — on the stack for m ≤ 4, the sizes of real process models; larger m uses
//! dynamically sized storage.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

/// After equilibration, a pivot below this marks β_o as singular.
pub const SINGULAR_PIVOT: f64 = 1e-12;

/// Solves `a · x = b` in place (`a` is m×m row-major, `b` becomes x). Returns `false`, leaving
/// `b` unspecified, when `a` is singular or not finite.
pub fn solve_in_place(m: usize, a: &mut [f64], b: &mut [f64], col_scale: &mut [f64]) -> bool {
    debug_assert!(a.len() == m * m && b.len() == m && col_scale.len() == m);
    // Row equilibration.
    for i in 0..m {
        let row = &mut a[i * m..(i + 1) * m];
        let s = row.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
        if !(s > 0.0 && s.is_finite()) {
            return false;
        }
        row.iter_mut().for_each(|v| *v /= s);
        b[i] /= s;
    }
    // Column equilibration: a = A' C, solve for w = C⁻¹ x.
    for j in 0..m {
        let s = (0..m).fold(0.0f64, |acc, i| acc.max(a[i * m + j].abs()));
        if !(s > 0.0) {
            return false;
        }
        col_scale[j] = s;
        for i in 0..m {
            a[i * m + j] /= s;
        }
    }
    let ok = match m {
        1 => solve_1(a, b),
        2 => solve_2(a, b),
        3 => solve_3(a, b),
        4 => solve_4(a, b),
        _ => solve_dynamic(m, a, b),
    };
    if !ok {
        return false;
    }
    for j in 0..m {
        b[j] /= col_scale[j];
    }
    b.iter().all(|v| v.is_finite())
}

/// Stack-allocated LU solve for a fixed size (nalgebra needs a concrete `Const<D>` for `lu`).
macro_rules! solve_fixed {
    ($name:ident, $d:literal) => {
        fn $name(a: &[f64], b: &mut [f64]) -> bool {
            let lu = SMatrix::<f64, $d, $d>::from_row_slice(a).lu();
            let u = lu.u();
            if (0..$d).any(|i| !(u[(i, i)].abs() > SINGULAR_PIVOT)) {
                return false;
            }
            match lu.solve(&SVector::<f64, $d>::from_column_slice(b)) {
                Some(x) => {
                    b.copy_from_slice(x.as_slice());
                    true
                }
                None => false,
            }
        }
    };
}
solve_fixed!(solve_1, 1);
solve_fixed!(solve_2, 2);
solve_fixed!(solve_3, 3);
solve_fixed!(solve_4, 4);

fn solve_dynamic(m: usize, a: &[f64], b: &mut [f64]) -> bool {
    let lu = DMatrix::from_row_slice(m, m, a).lu();
    let u = lu.u();
    if (0..m).any(|i| !(u[(i, i)].abs() > SINGULAR_PIVOT)) {
        return false;
    }
    match lu.solve(&DVector::from_column_slice(b)) {
        Some(x) => {
            b.copy_from_slice(x.as_slice());
            true
        }
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(m: usize, a: &[f64], x: &[f64]) {
        let mut b: Vec<f64> = (0..m).map(|i| (0..m).map(|j| a[i * m + j] * x[j]).sum()).collect();
        let mut aa = a.to_vec();
        let mut cs = vec![0.0; m];
        assert!(solve_in_place(m, &mut aa, &mut b, &mut cs));
        for j in 0..m {
            assert!((b[j] - x[j]).abs() < 1e-10 * (1.0 + x[j].abs()), "{b:?} vs {x:?}");
        }
    }

    #[test]
    fn solves_badly_scaled_systems_of_every_size() {
        // The CSTR's β at its steady state: entries from 1e-2 to 1 in different units.
        check(2, &[-0.6992, 0.0, -0.02005, 1.0 / 42.0], &[0.1, 331.0]);
        for m in 1..=6 {
            let a: Vec<f64> = (0..m * m)
                .map(|k| {
                    let (i, j) = (k / m, k % m);
                    let s = 10f64.powi(i as i32 - 2) * 10f64.powi(2 - j as i32);
                    s * if i == j { 3.0 } else { 1.0 / (1.0 + (i + 2 * j) as f64) }
                })
                .collect();
            let x: Vec<f64> = (0..m).map(|j| j as f64 - 1.5).collect();
            check(m, &a, &x);
        }
    }

    #[test]
    fn detects_singular_matrices() {
        let mut cs = [0.0; 2];
        assert!(!solve_in_place(2, &mut [1.0, 2.0, 2.0, 4.0], &mut [1.0, 1.0], &mut cs));
        assert!(!solve_in_place(2, &mut [0.0, 0.0, 1.0, 1.0], &mut [1.0, 1.0], &mut cs));
        assert!(!solve_in_place(2, &mut [f64::NAN, 0.0, 1.0, 1.0], &mut [1.0, 1.0], &mut cs));
        let mut cs5 = [0.0; 5];
        let mut a = vec![0.0; 25];
        for i in 0..5 {
            a[i * 5] = 1.0 + i as f64; // rank 1
        }
        assert!(!solve_in_place(5, &mut a, &mut [1.0; 5], &mut cs5));
    }
}
