//! The small m×m solve of the inner loop, u = β_o(x)⁻¹ (v − α_o(x)) (paper eq. 21), for all
//! lanes at once.
//!
//! A batched solve in structure-of-arrays form: every operation is applied to the `L` lanes
//! together and row exchanges are selects, so the loop compiles to SIMD code and the lanes
//! never branch apart. (A per-lane call into a general LU, nalgebra's, took a third of the
//! engine's time on the CSTR; the tests check this solver against nalgebra.) No allocation:
//! the caller owns the scratch.
//!
//! β_o is equilibrated (rows, then columns, by exact powers of two to a max-norm in [1, 2))
//! so that the singularity test does not depend on the units of the outputs and inputs;
//! Gaussian elimination with threshold partial pivoting then flags a lane singular when a
//! pivot falls below [`SINGULAR_PIVOT`].

/// After equilibration, a pivot at or below this marks β_o as singular.
pub const SINGULAR_PIVOT: f64 = 1e-12;

/// Solves `a · x = b` on every lane: `a` holds the m×m matrix row-major (`a[i*m + j][lane]`),
/// `b` the right-hand side, which becomes x. `col` is scratch of length 2m. On return `ok[l]`
/// is false for the lanes whose matrix was singular or not finite (their `b` is unspecified).
#[inline(always)]
pub fn solve_lanes<const L: usize>(
    m: usize,
    a: &mut [[f64; L]],
    b: &mut [[f64; L]],
    col: &mut [[f64; L]],
    ok: &mut [bool; L],
) {
    assert!(a.len() >= m * m && b.len() >= m && col.len() >= 2 * m, "solve_lanes: scratch too small");
    // Fixed sizes where they pay: with m known at compile time the loops unroll and the
    // bounds checks go away. Larger systems take the same code with m at run time.
    match m {
        1 => solve_fixed::<L, 1, 1>(a, b, ok),
        2 => solve_2x2(a, b, ok),
        3 => solve_fixed::<L, 3, 9>(a, b, ok),
        4 => solve_fixed::<L, 4, 16>(a, b, ok),
        _ => solve_core(m, a, b, col, ok),
    }
}

/// m = 2, the common case (two outputs, two inputs), by Cramer's rule: one division and no
/// pivoting, no equilibration. The singularity test |det| ≤ SINGULAR_PIVOT·(|a00·a11| +
/// |a01·a10|) is invariant under scaling rows and columns, like the equilibrated pivot test
/// of the general path; for 2×2 systems Cramer's rule is forward stable, as accurate as
/// elimination with pivoting (checked against nalgebra's LU in the tests below).
#[inline(always)]
fn solve_2x2<const L: usize>(a: &mut [[f64; L]], b: &mut [[f64; L]], ok: &mut [bool; L]) {
    let (a00, a01, a10, a11) = (a[0], a[1], a[2], a[3]);
    let (b0, b1) = (b[0], b[1]);
    let mut x0 = [0.0; L];
    let mut x1 = [0.0; L];
    for l in 0..L {
        let p = a00[l] * a11[l];
        let q = a01[l] * a10[l];
        let det = p - q;
        let inv = 1.0 / det;
        x0[l] = (b0[l] * a11[l] - a01[l] * b1[l]) * inv;
        x1[l] = (a00[l] * b1[l] - a10[l] * b0[l]) * inv;
        // NaN anywhere makes the comparison false; x·0 = 0 is false exactly for inf and NaN.
        let fine = det.abs() > SINGULAR_PIVOT * (p.abs() + q.abs());
        ok[l] = fine & (x0[l] * 0.0 == 0.0) & (x1[l] * 0.0 == 0.0);
    }
    b[0] = x0;
    b[1] = x1;
}

#[inline(always)]
fn solve_fixed<const L: usize, const M: usize, const MM: usize>(
    a: &mut [[f64; L]],
    b: &mut [[f64; L]],
    ok: &mut [bool; L],
) {
    let mut la = [[0.0; L]; MM];
    let mut lb = [[0.0; L]; M];
    let mut lc = [[0.0; L]; 8]; // 2M ≤ 8 for the fixed sizes
    la.copy_from_slice(&a[..MM]);
    lb.copy_from_slice(&b[..M]);
    solve_core(M, &mut la, &mut lb, &mut lc, ok);
    b[..M].copy_from_slice(&lb);
}

/// 2^−e for s = 2^e·(1.x): the power of two that brings s into [1, 2). Zero and subnormal s
/// give 2^1023 (a zero row stays zero, its pivot is caught); inf and NaN give NaN.
#[inline(always)]
fn inv_pow2(s: f64) -> f64 {
    let e = (s.to_bits() >> 52) & 0x7ff;
    let p = f64::from_bits((2046u64.wrapping_sub(e) & 0x7ff) << 52);
    if e == 0x7ff {
        f64::NAN
    } else {
        p
    }
}

#[inline(always)]
fn solve_core<const L: usize>(
    m: usize,
    a: &mut [[f64; L]],
    b: &mut [[f64; L]],
    col: &mut [[f64; L]],
    ok: &mut [bool; L],
) {
    // Scaling by powers of two is exact: equilibration adds no rounding. Non-finite or zero
    // rows need no test of their own: they make a pivot or the result non-finite or zero,
    // which the checks at the end catch.
    // Row equilibration.
    for i in 0..m {
        let mut s = [0.0f64; L];
        for j in 0..m {
            for l in 0..L {
                s[l] = s[l].max(a[i * m + j][l].abs());
            }
        }
        for l in 0..L {
            let inv = inv_pow2(s[l]);
            for j in 0..m {
                a[i * m + j][l] *= inv;
            }
            b[i][l] *= inv;
        }
    }
    // Column equilibration: a = A'·C, solve A' w = b, x = C⁻¹ w.
    for j in 0..m {
        let mut s = [0.0f64; L];
        for i in 0..m {
            for l in 0..L {
                s[l] = s[l].max(a[i * m + j][l].abs());
            }
        }
        for l in 0..L {
            let inv = inv_pow2(s[l]);
            col[j][l] = inv;
            for i in 0..m {
                a[i * m + j][l] *= inv;
            }
        }
    }
    // Elimination with threshold partial pivoting (u = 1/2): compare-and-swap, lane by lane
    // as selects, moves row i up only when |a[i][k]| > 2·|a[k][k]|. The factor 2 is the
    // slack of power-of-two equilibration (row maxima lie in [1, 2)): near-ties are decided
    // as exact equilibration would decide them, and keep the natural row (on the CSTR,
    // u₁ = F/V from −C_B·u₁ = rhs₁ instead of a cancellation in the energy row). Growth
    // stays bounded by 3^(m−1). `small` tracks the smallest pivot magnitude.
    let mut small = [f64::INFINITY; L];
    for k in 0..m {
        for i in k + 1..m {
            for l in 0..L {
                let swap = a[i * m + k][l].abs() > 2.0 * a[k * m + k][l].abs();
                for j in k..m {
                    let (p, q) = (a[k * m + j][l], a[i * m + j][l]);
                    a[k * m + j][l] = if swap { q } else { p };
                    a[i * m + j][l] = if swap { p } else { q };
                }
                let (p, q) = (b[k][l], b[i][l]);
                b[k][l] = if swap { q } else { p };
                b[i][l] = if swap { p } else { q };
            }
        }
        for l in 0..L {
            let p = a[k * m + k][l].abs();
            small[l] = if p > small[l] { small[l] } else { p }; // NaN pivots stick
            // Keep 1/pivot: one division per pivot, multiplications after.
            col[m + k][l] = 1.0 / a[k * m + k][l];
        }
        for i in k + 1..m {
            for l in 0..L {
                let f = a[i * m + k][l] * col[m + k][l];
                for j in k + 1..m {
                    a[i * m + j][l] -= f * a[k * m + j][l];
                }
                b[i][l] -= f * b[k][l];
            }
        }
    }
    // Back substitution and unscaling (x_j = w_j / c_j).
    for k in (0..m).rev() {
        for l in 0..L {
            let mut x = b[k][l];
            for j in k + 1..m {
                x -= a[k * m + j][l] * b[j][l];
            }
            b[k][l] = x * col[m + k][l];
        }
    }
    // A lane is fine when every pivot was large enough and the solution is finite
    // (x·0 = 0 is false exactly for inf and NaN).
    let mut bad = [0.0f64; L];
    for j in 0..m {
        for l in 0..L {
            b[j][l] *= col[j][l];
            bad[l] += b[j][l] * 0.0;
        }
    }
    for l in 0..L {
        ok[l] = small[l] > SINGULAR_PIVOT && bad[l] == 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    /// Solves a batch of 4 systems (lane l: `mats[l]`) and compares each with nalgebra's LU.
    fn check(m: usize, mats: &[Vec<f64>; 4], xs: &[Vec<f64>; 4]) {
        let mut a = vec![[0.0; 4]; m * m];
        let mut b = vec![[0.0; 4]; m];
        for l in 0..4 {
            let am = DMatrix::from_row_slice(m, m, &mats[l]);
            let bv = &am * DVector::from_column_slice(&xs[l]);
            for k in 0..m * m {
                a[k][l] = mats[l][k];
            }
            for i in 0..m {
                b[i][l] = bv[i];
            }
        }
        let b_in = b.clone();
        let mut col = vec![[0.0; 4]; 2 * m];
        let mut ok = [false; 4];
        solve_lanes(m, &mut a, &mut b, &mut col, &mut ok);
        for l in 0..4 {
            assert!(ok[l], "lane {l} flagged singular");
            let am = DMatrix::from_row_slice(m, m, &mats[l]);
            let rhs = DVector::from_iterator(m, (0..m).map(|i| b_in[i][l]));
            let reference = am.lu().solve(&rhs).unwrap();
            for i in 0..m {
                let scale = 1.0 + xs[l][i].abs();
                assert!((b[i][l] - xs[l][i]).abs() < 1e-10 * scale, "lane {l}: {} vs {}", b[i][l], xs[l][i]);
                assert!((b[i][l] - reference[i]).abs() < 1e-10 * scale);
            }
        }
    }

    fn scaled(m: usize, seed: usize) -> Vec<f64> {
        (0..m * m)
            .map(|k| {
                let (i, j) = (k / m, k % m);
                let s = 10f64.powi(i as i32 - 2) * 10f64.powi(2 - j as i32);
                let v = ((k * 7 + seed * 13) % 11) as f64 / 11.0 - 0.5;
                s * if i == j { 3.0 + v } else { v }
            })
            .collect()
    }

    #[test]
    fn matches_nalgebra_on_badly_scaled_systems_of_every_size() {
        for m in 1..=6 {
            let mats = [scaled(m, 0), scaled(m, 1), scaled(m, 2), scaled(m, 3)];
            let x = |s: f64| (0..m).map(|j| j as f64 - 1.5 + s).collect::<Vec<_>>();
            check(m, &mats, &[x(0.0), x(1.0), x(-2.0), x(0.25)]);
        }
        // The CSTR's β_o at its steady state, and a permutation that needs pivoting.
        let cstr = vec![-0.6992, 0.0, -0.02005, 1.0 / 42.0];
        let perm = vec![0.0, 1.0, 2.0, 0.0];
        check(2, &[cstr.clone(), perm.clone(), cstr, perm], &[vec![0.1, 331.0], vec![1.0, 2.0], vec![-3.0, 1e4], vec![0.0, 0.5]]);
    }

    #[test]
    fn flags_only_the_singular_lanes() {
        // Lanes: singular (rank 1), zero row, NaN, regular.
        let mats = [[1.0, 2.0, 2.0, 4.0], [0.0, 0.0, 1.0, 1.0], [f64::NAN, 0.0, 1.0, 1.0], [2.0, 1.0, 1.0, 3.0]];
        let mut a = vec![[0.0; 4]; 4];
        for l in 0..4 {
            for k in 0..4 {
                a[k][l] = mats[l][k];
            }
        }
        let mut b = vec![[1.0; 4]; 2];
        let mut col = vec![[0.0; 4]; 4];
        let mut ok = [true; 4];
        solve_lanes(2, &mut a, &mut b, &mut col, &mut ok);
        assert_eq!(ok, [false, false, false, true]);
        assert!((b[0][3] - 0.4).abs() < 1e-15 && (b[1][3] - 0.2).abs() < 1e-15);
    }

    #[test]
    fn singularity_test_does_not_depend_on_units() {
        // The same regular and nearly singular matrices with rows and columns rescaled by
        // powers of ten (other units for outputs and inputs): the verdict must not change.
        for m in [2usize, 3] {
            for (eps, want) in [(1e-3, true), (1e-14, false)] {
                let mut base: Vec<f64> = (0..m * m).map(|k| if k % (m + 1) == 0 { 1.0 } else { 0.3 }).collect();
                // Make the last row (almost) a copy of the first.
                for j in 0..m {
                    base[(m - 1) * m + j] = base[j] * (1.0 + if j == 0 { eps } else { 0.0 });
                }
                for (rs, cs) in [(1.0, 1.0), (1e-80, 1.0), (1.0, 1e60), (1e7, 1e-9)] {
                    let mut a = vec![[0.0; 1]; m * m];
                    for i in 0..m {
                        for j in 0..m {
                            let r = if i == 0 { rs } else { 1.0 };
                            let c = if j == m - 1 { cs } else { 1.0 };
                            a[i * m + j][0] = base[i * m + j] * r * c;
                        }
                    }
                    let mut b = vec![[1.0; 1]; m];
                    let mut col = vec![[0.0; 1]; 2 * m];
                    let mut ok = [!want];
                    solve_lanes(m, &mut a, &mut b, &mut col, &mut ok);
                    assert_eq!(ok[0], want, "m = {m}, eps = {eps}, scales ({rs}, {cs})");
                }
            }
        }
    }

    #[test]
    fn lane_results_do_not_depend_on_neighbours() {
        let m = 3;
        let base = scaled(m, 5);
        let mut a1 = vec![[0.0; 1]; m * m];
        let mut a4 = vec![[0.0; 4]; m * m];
        for k in 0..m * m {
            a1[k][0] = base[k];
            a4[k] = [base[k], 1.0 + k as f64, f64::NAN, 0.0];
            a4[k][2] = base[k] * 3.0;
        }
        let rhs = [1.0, -2.0, 0.5];
        let mut b1: Vec<[f64; 1]> = rhs.iter().map(|&v| [v]).collect();
        let mut b4: Vec<[f64; 4]> = rhs.iter().map(|&v| [v, 0.0, v, 1.0]).collect();
        let (mut c1, mut c4) = (vec![[0.0; 1]; 2 * m], vec![[0.0; 4]; 2 * m]);
        let (mut o1, mut o4) = ([true; 1], [true; 4]);
        solve_lanes(m, &mut a1, &mut b1, &mut c1, &mut o1);
        solve_lanes(m, &mut a4, &mut b4, &mut c4, &mut o4);
        for i in 0..m {
            assert_eq!(b1[i][0].to_bits(), b4[i][0].to_bits());
        }
    }
}
