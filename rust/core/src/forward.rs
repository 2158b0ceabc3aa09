//! Forward-mode automatic differentiation of a tape: values and Jacobians at points.
//!
//! Every register carries its value and its derivatives with respect to the chosen input
//! slots (dual numbers with `k` tangent directions). The values are computed by exactly the
//! operations of [`Program::eval`] (same functions, same order), so they are bitwise the
//! interpreter's; each derivative is the chain rule applied to those operations:
//!
//! ```text
//! d(a ± b) = da ± db           d(a·b) = da·b + a·db          d(a/b) = (da − (a/b)·db)/b
//! d(−a)    = −da               d(aⁿ)  = n·aⁿ⁻¹·da            d(aᵇ)  = aᵇ·(b·da/a + ln a·db)
//! d√a      = da/(2√a)          d eᵃ   = eᵃ·da                d ln a = da/a
//! d sin a  = cos a·da          d cos a = −sin a·da           d tan a = (1 + tan²a)·da
//! d tanh a = (1 − tanh²a)·da   d|a|   = sign(a)·da (0 at a = 0)
//! ```
//!
//! `aᵇ` with a constant exponent (db = 0) uses `b·aᵇ⁻¹·da`, defined at a = 0 for b ≥ 1; the
//! general rule is used only where db ≠ 0. Python's `robustiol.compile.Tape.jacobian` uses this
//! for the numeric Lemma 2 of `robustiol.uncertainty` (A(θ) = F + ∂Δ/∂x · ∂x/∂z at x_s,
//! evaluated without any symbolic expansion).

use crate::math;
use crate::tape::{Arity, Op, Program};

impl Program {
    /// Values and first derivatives at `n_points` points.
    ///
    /// `inputs` is n_points × n_slots (row-major); `wrt` lists the `k` input slots to
    /// differentiate with respect to. On return `values` is n_points × n_outputs and `jac`
    /// n_points × n_outputs × k, `jac[p, i, j] = ∂ output_i / ∂ slot wrt[j]` at point p.
    pub fn jacobian_batch(
        &self,
        inputs: &[f64],
        n_points: usize,
        wrt: &[usize],
        values: &mut [f64],
        jac: &mut [f64],
    ) -> crate::Result<()> {
        let (ns, no, k) = (self.n_slots(), self.n_outputs(), wrt.len());
        if let Some(&bad) = wrt.iter().find(|&&s| s >= ns) {
            return Err(crate::Error::input(format!(
                "wrt slot {bad} is out of range: the program has {ns} input slots"
            )));
        }
        let expect_jac = n_points
            .checked_mul(no)
            .and_then(|v| v.checked_mul(k))
            .ok_or_else(|| crate::Error::input("the Jacobian's size overflows".to_string()))?;
        if inputs.len() != n_points * ns || values.len() != n_points * no || jac.len() != expect_jac {
            return Err(crate::Error::input(format!(
                "inputs must be {n_points} × {ns}, values {n_points} × {no} and jac {n_points} × {no} × {k}, \
                 got {}, {} and {} entries",
                inputs.len(),
                values.len(),
                jac.len()
            )));
        }
        let nr = self.n_regs();
        let mut val = vec![0.0f64; nr];
        let mut der = vec![0.0f64; nr * k];
        let mut seed = vec![0.0f64; ns * k];
        let mut new = vec![0.0f64; k];
        for (j, &s) in wrt.iter().enumerate() {
            seed[s * k + j] = 1.0;
        }
        for p in 0..n_points {
            let x = &inputs[p * ns..(p + 1) * ns];
            for ins in self.instrs() {
                let (d, a, b) = (ins.dst as usize, ins.a as usize, ins.b as usize);
                // Read operands before writing dst (dst may equal a or b).
                let (va, vb) = match ins.op.arity() {
                    Arity::Constant => (self.consts()[a], 0.0),
                    Arity::Slot => (x[a], 0.0),
                    Arity::Unary | Arity::IntPower => (val[a], 0.0),
                    Arity::Binary => (val[a], val[b]),
                };
                let v = match ins.op {
                    Op::Const | Op::Load => va,
                    _ => crate::tape::apply::<1>(ins.op, &[va], &[vb], ins.b)[0],
                };
                // Coefficients of the chain rule: d(dst) = ca·d(a) + cb·d(b).
                let (ca, cb) = match ins.op {
                    Op::Const | Op::Load => (0.0, 0.0),
                    Op::Add => (1.0, 1.0),
                    Op::Sub => (1.0, -1.0),
                    Op::Mul => (vb, va),
                    Op::Div => (1.0 / vb, -(v / vb)),
                    Op::Neg => (-1.0, 0.0),
                    Op::PowI => {
                        let n = ins.b as i32;
                        if n == 0 {
                            (0.0, 0.0)
                        } else {
                            (n as f64 * math::powi(va, n - 1), 0.0)
                        }
                    }
                    Op::Pow => (vb * va.powf(vb - 1.0), v * math::ln(va)),
                    Op::Sqrt => (0.5 / v, 0.0),
                    Op::Exp => (v, 0.0),
                    Op::Log => (1.0 / va, 0.0),
                    Op::Sin => (math::cos(va), 0.0),
                    Op::Cos => (-math::sin(va), 0.0),
                    Op::Tan => (1.0 + v * v, 0.0),
                    Op::Tanh => (1.0 - v * v, 0.0),
                    Op::Abs => (
                        if va > 0.0 {
                            1.0
                        } else if va < 0.0 {
                            -1.0
                        } else {
                            0.0
                        },
                        0.0,
                    ),
                };
                match ins.op.arity() {
                    Arity::Constant => new.fill(0.0),
                    Arity::Slot => new.copy_from_slice(&seed[a * k..(a + 1) * k]),
                    Arity::Unary | Arity::IntPower => {
                        for j in 0..k {
                            new[j] = ca * der[a * k + j];
                        }
                    }
                    Arity::Binary => {
                        for j in 0..k {
                            let (da, db) = (der[a * k + j], der[b * k + j]);
                            // A term with a zero tangent contributes nothing, even where its
                            // coefficient is not finite (pow's ln a at a ≤ 0 with a constant
                            // exponent; ∞·0 would be NaN).
                            let ta = if da == 0.0 { 0.0 } else { ca * da };
                            let tb = if db == 0.0 { 0.0 } else { cb * db };
                            new[j] = ta + tb;
                        }
                    }
                }
                val[d] = v;
                der[d * k..(d + 1) * k].copy_from_slice(&new);
            }
            for (i, &r) in self.outputs().iter().enumerate() {
                let r = r as usize;
                values[p * no + i] = val[r];
                jac[(p * no + i) * k..(p * no + i + 1) * k].copy_from_slice(&der[r * k..(r + 1) * k]);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::tape::{Instr, Op, Program};

    /// out0 = exp(x0)·x1 / (x0² + 1) ; out1 = sin(x1)·|x0| ; out2 = x0^x1 ; out3 = sqrt(x1)·tanh(x0)
    fn sample() -> Program {
        Program::new(
            2,
            8,
            vec![1.0],
            vec![
                Instr::new(Op::Load, 0, 0, 0),
                Instr::new(Op::Load, 1, 1, 0),
                Instr::new(Op::Exp, 2, 0, 0),
                Instr::new(Op::Mul, 2, 2, 1),
                Instr::new(Op::PowI, 3, 0, 2),
                Instr::new(Op::Const, 4, 0, 0),
                Instr::new(Op::Add, 3, 3, 4),
                Instr::new(Op::Div, 2, 2, 3),
                Instr::new(Op::Sin, 3, 1, 0),
                Instr::new(Op::Abs, 4, 0, 0),
                Instr::new(Op::Mul, 3, 3, 4),
                Instr::new(Op::Pow, 4, 0, 1),
                Instr::new(Op::Sqrt, 5, 1, 0),
                Instr::new(Op::Tanh, 6, 0, 0),
                Instr::new(Op::Mul, 5, 5, 6),
            ],
            vec![2, 3, 4, 5],
        )
        .unwrap()
    }

    fn exact(x0: f64, x1: f64) -> ([f64; 4], [[f64; 2]; 4]) {
        let q = x0 * x0 + 1.0;
        let f0 = x0.exp() * x1 / q;
        let th = x0.tanh();
        (
            [f0, x1.sin() * x0.abs(), x0.powf(x1), x1.sqrt() * th],
            [
                [f0 - x0.exp() * x1 * 2.0 * x0 / (q * q), x0.exp() / q],
                [x1.sin() * x0.signum(), x1.cos() * x0.abs()],
                [x1 * x0.powf(x1 - 1.0), x0.powf(x1) * x0.ln()],
                [x1.sqrt() * (1.0 - th * th), th / (2.0 * x1.sqrt())],
            ],
        )
    }

    #[test]
    fn derivatives_match_the_calculus_and_values_match_eval_bitwise() {
        let p = sample();
        let pts = [[0.7, 1.3], [1.9, 0.4], [0.2, 2.5]];
        let inputs: Vec<f64> = pts.iter().flatten().copied().collect();
        let (mut vals, mut jac) = (vec![0.0; 12], vec![0.0; 24]);
        p.jacobian_batch(&inputs, 3, &[0, 1], &mut vals, &mut jac).unwrap();
        let mut plain = vec![0.0; 12];
        p.eval_batch(&inputs, 3, &mut plain).unwrap();
        for (a, b) in vals.iter().zip(&plain) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        for (i, pt) in pts.iter().enumerate() {
            let (_, d) = exact(pt[0], pt[1]);
            for o in 0..4 {
                for j in 0..2 {
                    let got = jac[(i * 4 + o) * 2 + j];
                    assert!((got - d[o][j]).abs() <= 1e-14 * d[o][j].abs().max(1.0), "{i} {o} {j}: {got} vs {}", d[o][j]);
                }
            }
        }
    }

    #[test]
    fn a_subset_of_slots_and_a_constant_exponent_at_zero() {
        // x0^2.0 (pow with a constant exponent) at x0 = 0: derivative 0, not NaN.
        let p = Program::new(
            2,
            3,
            vec![2.0],
            vec![
                Instr::new(Op::Load, 0, 0, 0),
                Instr::new(Op::Const, 1, 0, 0),
                Instr::new(Op::Pow, 2, 0, 1),
                Instr::new(Op::Load, 1, 1, 0),
                Instr::new(Op::Mul, 2, 2, 1),
            ],
            vec![2],
        )
        .unwrap();
        let (mut v, mut j) = (vec![0.0; 1], vec![0.0; 1]);
        p.jacobian_batch(&[0.0, 3.0], 1, &[0], &mut v, &mut j).unwrap();
        assert_eq!((v[0], j[0]), (0.0, 0.0));
        p.jacobian_batch(&[0.5, 3.0], 1, &[1], &mut v, &mut j).unwrap();
        assert_eq!(j[0], 0.25);
        assert!(p.jacobian_batch(&[0.5, 3.0], 1, &[2], &mut v, &mut j).is_err());
        assert!(p.jacobian_batch(&[0.5], 1, &[0], &mut v, &mut j).is_err());
    }
}
