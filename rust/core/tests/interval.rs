//! Interval enclosures of tape programs (`robustiol_core::interval`).
//!
//! * known functions: exp, ln, sin, cos, tan, tanh, powi, pow, sqrt, division, with their
//!   domains ("undefined" flags), infinities from overflow, and the tightness of the bounds;
//! * containment (property tests): for random valid programs and random boxes, the engine's
//!   own point evaluation (`Program::eval_point`, with its polynomial exp/ln and binary
//!   powering) at random points of the box lies inside the box's enclosure, output by output;
//!   for random programs of `+ − × ÷ √ powi`, so does the exact value at those points
//!   (computed in double-double arithmetic, ~2⁻¹⁰⁴ relative), which checks the directed
//!   rounding itself and not only the monotonicity of round-to-nearest.

use proptest::prelude::*;
use robustiol_core::interval::{self, Interval, IntervalEvaluator};
use robustiol_core::{Error, Instr, Op, Program};

mod common;
use common::{Builder, Rng};
use std::f64::consts::{E, FRAC_PI_2, PI};

// ---------------------------------------------------------------------------------------------
// Helpers


/// The one-slot program `op(x)`.
fn unary(op: Op) -> Program {
    let mut b = Builder::default();
    let x = b.load(0);
    let y = b.un(op, x);
    b.build(1, vec![y])
}

/// Enclosure of the one-output program `p` over `[lo, hi]` per slot, with its flag.
fn enclose(p: &Program, box_: &[(f64, f64)]) -> (Interval, bool) {
    let inputs: Vec<Interval> = box_.iter().map(|&(l, h)| Interval::checked(l, h).unwrap()).collect();
    let mut out = vec![Interval::ENTIRE; p.n_outputs()];
    let undef = p.eval_interval(&inputs, &mut out).unwrap();
    (out[0], undef)
}

fn iv(lo: f64, hi: f64) -> Interval {
    Interval::checked(lo, hi).unwrap()
}

// ---------------------------------------------------------------------------------------------
// Known functions

#[test]
fn exp_on_the_unit_interval_is_tight() {
    let (r, u) = enclose(&unary(Op::Exp), &[(0.0, 1.0)]);
    assert!(!u);
    assert!(r.lo <= 1.0 && r.hi >= E, "{r:?}");
    // e is irrational and E its nearest double, below it: the bound must exceed E.
    assert!(r.hi > E);
    // Widened by 4¼·2⁻⁵² relative (libm 1 ulp + the engine's exp 2 ulp from libm + slack).
    assert!(
        1.0 - r.lo < 1.5e-15 && r.hi - E < 4.5e-15,
        "{r:?}: not within a few ulps"
    );
    // The point e^1 is enclosed too, as tightly.
    let one = iv(1.0, 1.0).exp();
    assert!(one.lo < E && one.hi > E && one.hi - one.lo < 8e-15, "{one:?}");
    // exp never goes below 0, even after widening.
    let far = iv(-1e6, -800.0).exp();
    assert_eq!(far.lo, 0.0);
    assert!(far.hi > 0.0 && far.hi < 1e-320, "{far:?}");
}

#[test]
fn exp_overflow_keeps_a_real_enclosure() {
    let r = iv(700.0, 800.0).exp();
    assert_eq!(r.hi, f64::INFINITY);
    assert!(r.lo > 1e304 && r.lo < 700f64.exp(), "{r:?}");
    let big = iv(710.0, 711.0).exp(); // beyond f64::MAX entirely
    assert!(
        big.lo > 1e307 && big.lo.is_finite() && big.hi == f64::INFINITY,
        "{big:?}"
    );
    // ∞ − ∞ at the endpoints is still a (whole-line) enclosure, not undefined.
    let mut b = Builder::default();
    let x = b.load(0);
    let e = b.un(Op::Exp, x);
    let d = b.bin(Op::Sub, e, e);
    let z = b.c(0.0);
    let m = b.bin(Op::Mul, z, e); // 0 · [1e307, ∞] = 0
    let p = b.build(1, vec![d, m]);
    let mut out = [Interval::ENTIRE; 2];
    let mut flags = [true; 2];
    p.eval_interval_flags(&[iv(710.0, 711.0)], &mut out, &mut flags)
        .unwrap();
    assert!(out[0].is_entire() && !flags[0], "{:?}", out[0]);
    assert_eq!(out[1], Interval::point(0.0));
    assert!(!flags[1]);
}

#[test]
fn ln_and_sqrt_and_their_domains() {
    let r = iv(1.0, E).ln().unwrap();
    assert!(
        r.lo <= 0.0 && r.hi >= 1.0 && r.hi - 1.0 < 3e-15 && -r.lo < 1e-300,
        "{r:?}"
    );
    assert_eq!(iv(0.0, 1.0).ln(), None);
    assert_eq!(iv(-1.0, 1.0).ln(), None);
    let s = iv(4.0, 9.0).sqrt().unwrap();
    assert!(
        s.lo <= 2.0 && s.hi >= 3.0 && 2.0 - s.lo < 1e-15 && s.hi - 3.0 < 1e-15,
        "{s:?}"
    );
    assert_eq!(iv(0.0, 4.0).sqrt().unwrap().lo, 0.0);
    assert_eq!(iv(-0.0, 4.0).sqrt().unwrap().lo, 0.0);
    assert_eq!(iv(-1e-300, 4.0).sqrt(), None);
    let (r, u) = enclose(&unary(Op::Log), &[(-1.0, 2.0)]);
    assert!(u && r.is_entire());
    let (r, u) = enclose(&unary(Op::Sqrt), &[(-1.0, 2.0)]);
    assert!(u && r.is_entire());
}

#[test]
fn sin_and_cos_locate_their_extrema() {
    // sin on [0, π] is [0, 1] within a few ulps.
    let s = iv(0.0, PI).sin();
    assert!(s.lo <= 0.0 && s.lo > -1e-300 && s.hi == 1.0, "{s:?}");
    // cos over [−4, 4] reaches −1 (at ±π) and 1 (at 0).
    assert_eq!(iv(-4.0, 4.0).cos(), iv(-1.0, 1.0));
    // Monotone pieces: the endpoint values, tightly.
    let m = iv(0.1, 0.2).sin();
    assert!(m.lo <= 0.1f64.sin() && m.hi >= 0.2f64.sin(), "{m:?}");
    assert!(0.1f64.sin() - m.lo < 2e-16 && m.hi - 0.2f64.sin() < 4e-16, "{m:?}");
    let c = iv(0.5, 1.0).cos();
    assert!(
        c.lo <= 1f64.cos() && c.hi >= 0.5f64.cos() && c.hi < 0.88 && c.lo > 0.54,
        "{c:?}"
    );
    // An extremum just inside / just outside an endpoint.
    assert_eq!(iv(1.0, FRAC_PI_2).sin().hi, 1.0);
    assert_eq!(iv(FRAC_PI_2, 2.0).sin().hi, 1.0);
    assert!(iv(1.0, 1.5).sin().hi < 1.0);
    assert_eq!(iv(3.0, 3.2).cos().lo, -1.0);
    assert_eq!(iv(-3.2, -3.0).sin().hi, iv(-3.2, -3.0).sin().hi.min(1.0));
    assert_eq!(iv(4.0, 5.0).sin().lo, -1.0); // 3π/2 ≈ 4.712
                                             // Far out: a point is still tight, a wide interval is [−1, 1].
    let p = iv(1e10, 1e10).sin();
    assert!(p.contains(1e10f64.sin()) && p.hi - p.lo < 1e-15);
    assert_eq!(iv(1e17, 1e17 + 64.0).cos(), iv(-1.0, 1.0));
    assert_eq!(iv(0.0, 100.0).sin(), iv(-1.0, 1.0));
    // Whole period or infinite endpoints: [−1, 1].
    assert_eq!(iv(f64::NEG_INFINITY, 0.0).cos(), iv(-1.0, 1.0));
    // Never beyond [−1, 1] after widening.
    let one = iv(FRAC_PI_2, FRAC_PI_2).sin();
    assert!(one.hi == 1.0 && one.lo < 1.0);
}

#[test]
fn tan_is_undefined_across_a_pole() {
    assert_eq!(iv(1.5, 1.6).tan(), None);
    assert_eq!(iv(-2.0, -1.0).tan(), None); // −π/2
    assert_eq!(iv(0.0, 4.0).tan(), None);
    let (r, u) = enclose(&unary(Op::Tan), &[(1.0, 2.0)]);
    assert!(u && r.is_entire());
    let t = iv(-1.0, 1.0).tan().unwrap();
    assert!(
        t.lo <= (-1f64).tan() && t.hi >= 1f64.tan() && t.hi - 1f64.tan() < 2e-15,
        "{t:?}"
    );
    // Just below π/2: defined, huge.
    let near = iv(1.5, 1.57).tan().unwrap();
    assert!(near.hi >= 1.57f64.tan() && near.hi < 1e4);
    let t3 = iv(3.0, 3.2).tan().unwrap(); // around π, no pole
    assert!(t3.contains(PI.tan()) && t3.contains(3.0f64.tan()) && t3.contains(3.2f64.tan()));
}

#[test]
fn tanh_and_abs() {
    let t = iv(-30.0, 0.5).tanh();
    assert!(t.lo == -1.0 && t.hi >= 0.5f64.tanh() && t.hi < 0.47);
    assert_eq!(iv(-3.0, 2.0).abs(), iv(0.0, 3.0));
    assert_eq!(iv(-3.0, -2.0).abs(), iv(2.0, 3.0));
    assert_eq!(iv(2.0, 3.0).abs(), iv(2.0, 3.0));
}

#[test]
fn powi_by_parity() {
    // Even powers of intervals containing 0 start at 0.
    let r = iv(-2.0, 3.0).powi(2).unwrap();
    assert!(r.lo == 0.0 && r.hi >= 9.0 && r.hi - 9.0 < 1e-14, "{r:?}");
    let r = iv(-3.0, -2.0).powi(2).unwrap();
    assert!(
        r.lo <= 4.0 && r.hi >= 9.0 && 4.0 - r.lo < 1e-14 && r.hi - 9.0 < 1e-14,
        "{r:?}"
    );
    let r = iv(-3.0, -2.0).powi(4).unwrap();
    assert!(r.lo <= 16.0 && r.hi >= 81.0 && r.lo > 15.99, "{r:?}");
    // Odd powers keep the sign.
    let r = iv(-2.0, 3.0).powi(3).unwrap();
    assert!(
        r.lo <= -8.0 && r.hi >= 27.0 && r.lo > -8.0001 && r.hi < 27.0001,
        "{r:?}"
    );
    let r = iv(-3.0, -2.0).powi(5).unwrap();
    assert!(r.lo <= -243.0 && r.hi >= -32.0 && r.hi < -31.999, "{r:?}");
    // Negative powers through the reciprocal.
    let r = iv(2.0, 4.0).powi(-1).unwrap();
    assert!(r.lo <= 0.25 && r.hi >= 0.5 && r.lo > 0.2499 && r.hi < 0.5001, "{r:?}");
    let r = iv(-4.0, -2.0).powi(-3).unwrap();
    assert!(r.lo <= -0.125 && r.hi >= -1.0 / 64.0 && r.hi < 0.0, "{r:?}");
    let r = iv(-4.0, -2.0).powi(-2).unwrap();
    assert!(r.lo <= 1.0 / 16.0 && r.hi >= 0.25 && r.lo > 0.0, "{r:?}");
    assert_eq!(iv(-1.0, 1.0).powi(-2), None);
    assert_eq!(iv(0.0, 1.0).powi(-1), None);
    assert_eq!(iv(-5.0, 7.0).powi(0), Some(Interval::point(1.0)));
    // Exponents at the ends of i32 do not overflow anything.
    assert!(iv(0.5, 2.0).powi(i32::MAX).unwrap().hi == f64::INFINITY);
    // 0.5^(−2³¹) overflows and 2^(−2³¹) underflows: [0, ∞], defined.
    assert_eq!(iv(0.5, 2.0).powi(i32::MIN), Some(iv(0.0, f64::INFINITY)));
    assert_eq!(iv(-2.0, -0.5).powi(-(1 << 30) - 1), Some(iv(f64::NEG_INFINITY, -0.0)));
    let m1 = iv(-1.0, -1.0).powi(i32::MAX).unwrap();
    assert!(m1.contains(-1.0) && m1.lo > -1.001 && m1.hi < -0.999, "{m1:?}");
    let m1 = iv(-1.0, -1.0).powi(i32::MIN).unwrap();
    assert!(m1.contains(1.0) && m1.lo > 0.999 && m1.hi < 1.001, "{m1:?}");
    // Through a program: the undefined flag.
    let mut b = Builder::default();
    let x = b.load(0);
    let y = b.powi(x, -2);
    let p = b.build(1, vec![y]);
    assert!(enclose(&p, &[(-1.0, 1.0)]).1);
    assert!(!enclose(&p, &[(0.5, 1.0)]).1);
}

#[test]
fn pow_domain_and_corners() {
    let r = iv(2.0, 3.0).pow(iv(-1.0, 2.0)).unwrap();
    assert!(
        r.lo <= 1.0 / 3.0 && r.hi >= 9.0 && r.lo > 0.3333 && r.hi < 9.0001,
        "{r:?}"
    );
    // x < 1: decreasing in y.
    let r = iv(0.25, 0.5).pow(iv(1.0, 2.0)).unwrap();
    assert!(r.lo <= 0.0625 && r.hi >= 0.5 && r.lo > 0.0624, "{r:?}");
    // 0^y = 0 for y > 0.
    let r = iv(0.0, 4.0).pow(iv(0.5, 0.5)).unwrap();
    assert!(r.lo == 0.0 && r.hi >= 2.0 && r.hi < 2.0001, "{r:?}");
    // Outside the domain: x < 0, or x = 0 with y ≤ 0.
    assert_eq!(iv(-1.0, 2.0).pow(iv(0.5, 0.5)), None);
    assert_eq!(iv(0.0, 2.0).pow(iv(-1.0, 1.0)), None);
    assert_eq!(iv(0.0, 2.0).pow(iv(0.0, 1.0)), None);
    let mut b = Builder::default();
    let x = b.load(0);
    let y = b.load(1);
    let z = b.bin(Op::Pow, x, y);
    let p = b.build(2, vec![z]);
    let (r, u) = enclose(&p, &[(-1.0, 2.0), (1.5, 1.5)]);
    assert!(u && r.is_entire());
}

#[test]
fn division_by_an_interval_containing_zero_is_entire_and_undefined() {
    let mut b = Builder::default();
    let x = b.load(0);
    let y = b.load(1);
    let q = b.bin(Op::Div, x, y);
    let z = b.c(0.0);
    let zq = b.bin(Op::Mul, z, q); // 0 · undefined stays undefined
    let s = b.bin(Op::Add, x, y); // not affected
    let p = b.build(2, vec![q, zq, s]);
    let mut out = [Interval::point(0.0); 3];
    let mut flags = [false; 3];
    p.eval_interval_flags(&[iv(1.0, 2.0), iv(-1.0, 1.0)], &mut out, &mut flags)
        .unwrap();
    assert_eq!(flags, [true, true, false]);
    assert!(out[0].is_entire() && out[1].is_entire());
    assert!(out[2].encloses(&iv(0.0, 3.0)) && out[2].hi < 3.0001);
    assert!(p.eval_interval(&[iv(1.0, 2.0), iv(0.0, 1.0)], &mut out).unwrap());
    assert!(!p.eval_interval(&[iv(1.0, 2.0), iv(0.5, 1.0)], &mut out).unwrap());
    let r = out[0];
    assert!(r.lo <= 1.0 && r.hi >= 4.0 && r.lo > 0.9999 && r.hi < 4.0001, "{r:?}");
    // Quotients with infinite endpoints: ∞/∞ corners go through the reciprocal.
    let big = iv(f64::MAX, f64::INFINITY);
    let q = big.checked_div(big).unwrap();
    assert!(q.lo <= 0.0 && q.hi == f64::INFINITY, "{q:?}");
    assert_eq!(iv(0.0, 0.0).checked_div(iv(2.0, 3.0)), Some(Interval::point(0.0)));
    assert_eq!(iv(1.0, 2.0).checked_div(iv(0.0, 3.0)), None);
}

#[test]
fn arithmetic_is_outward_rounded() {
    // 0.1 + 0.2 is not 0.3 in doubles; the enclosure contains the exact sum of the doubles.
    let s = iv(0.1, 0.1) + iv(0.2, 0.2);
    assert!(s.lo < 0.1 + 0.2 && s.hi > 0.1 + 0.2 && s.hi - s.lo < 2e-16);
    let p = iv(1.0 / 3.0, 1.0 / 3.0) * iv(3.0, 3.0);
    assert!(p.contains(1.0) && p.hi - p.lo < 5e-16);
    let m = iv(-2.0, 3.0) * iv(-5.0, 4.0);
    assert!(m.encloses(&iv(-15.0, 12.0)) && m.lo > -15.0001 && m.hi < 12.0001);
    assert_eq!(-iv(1.0, 2.0), iv(-2.0, -1.0));
    let d = iv(1.0, 2.0) - iv(0.5, 3.0);
    assert!(d.encloses(&iv(-2.0, 1.5)));
    // 0 · ∞ endpoints: 0 times any real is 0.
    assert_eq!(iv(0.0, 0.0) * iv(1.0, f64::INFINITY), Interval::point(0.0));
    let w = iv(0.0, 1.0) * iv(1.0, f64::INFINITY);
    assert_eq!((w.lo, w.hi), (0.0, f64::INFINITY));
}

#[test]
fn apply_and_evaluators_agree_with_the_program() {
    let mut b = Builder::default();
    let x = b.load(0);
    let y = b.load(1);
    let e = b.un(Op::Exp, x);
    let s = b.bin(Op::Mul, e, y);
    let t = b.un(Op::Sin, y);
    let p = b.build(2, vec![s, t]);
    let inputs = [iv(0.0, 1.0), iv(2.0, 3.0)];
    let mut out = [Interval::ENTIRE; 2];
    p.eval_interval(&inputs, &mut out).unwrap();
    let mut ev = IntervalEvaluator::for_outputs(&p, &[1]).unwrap();
    ev.eval(&inputs).unwrap();
    assert_eq!(ev.output(1), Some((out[1], false)));
    assert_eq!(ev.output(0), None, "output 0 was not asked for");
    assert_eq!(ev.output(7), None);
    assert_eq!(
        interval::apply(Op::Exp, inputs[0], Interval::ENTIRE, 0),
        Some(inputs[0].exp())
    );
    assert!(IntervalEvaluator::for_outputs(&p, &[2]).is_err());
}

#[test]
fn bad_inputs_are_errors() {
    let p = unary(Op::Exp);
    let mut out = [Interval::ENTIRE; 1];
    let bad = |r: Result<bool, Error>| matches!(r, Err(Error::Input(_)));
    assert!(bad(p.eval_interval(&[], &mut out)));
    assert!(bad(p.eval_interval(&[Interval::new(2.0, 1.0)], &mut out)));
    assert!(bad(p.eval_interval(&[Interval::new(f64::NAN, 1.0)], &mut out)));
    assert!(bad(
        p.eval_interval(&[Interval::new(f64::INFINITY, f64::INFINITY)], &mut out)
    ));
    assert!(bad(p.eval_interval(&[iv(0.0, 1.0)], &mut [])));
    assert!(Interval::checked(1.0, 0.0).is_err());
    // Infinite but valid inputs are fine.
    assert!(!p
        .eval_interval(&[iv(f64::NEG_INFINITY, f64::INFINITY)], &mut out)
        .unwrap());
    assert_eq!(out[0], iv(0.0, f64::INFINITY));
}

// ---------------------------------------------------------------------------------------------
// Containment over random programs

/// Boxes and points for the containment tests (on the shared generator).
impl Rng {
    /// A box endpoint pair: mostly moderate, sometimes degenerate, tiny, wide or huge.
    fn interval(&mut self) -> Interval {
        let c = match self.below(6) {
            0..=2 => 6.0 * self.unit() - 3.0,
            3 => self.below(9) as f64 - 4.0,
            4 => (self.unit() - 0.5) * 10f64.powi(self.below(40) as i32 - 20),
            _ => (self.unit() - 0.5) * 10f64.powi(self.below(600) as i32 - 300),
        };
        let w = match self.below(6) {
            0 => 0.0,
            1 => c.abs() * 1e-12,
            2 => 1e-6,
            3 => self.unit(),
            4 => 4.0 * self.unit(),
            _ => 100.0 * self.unit(),
        };
        let (lo, hi) = ((c - w).max(-f64::MAX), (c + w).min(f64::MAX));
        Interval::checked(lo, hi).unwrap()
    }
    /// A point of `x`: an endpoint, a neighbour of one, or uniform inside.
    fn point_in(&mut self, x: Interval) -> f64 {
        let v = match self.below(8) {
            0 => x.lo,
            1 => x.hi,
            2 => x.lo.next_up(),
            3 => x.hi.next_down(),
            _ => x.lo + (x.hi - x.lo) * self.unit(),
        };
        v.clamp(x.lo, x.hi)
    }
}

/// Random valid programs, as in `tape_fuzz.rs`: every opcode, register reuse, small and
/// arbitrary integer exponents, constants of every size.
fn random_program(rng: &mut Rng) -> Program {
    let n_slots = 1 + rng.below(4) as u32;
    let n_consts = rng.below(4) as usize;
    let consts: Vec<f64> = (0..n_consts)
        .map(|_| match rng.below(4) {
            0 => rng.below(9) as f64 - 4.0,
            1 => 0.5,
            2 => 6.0 * rng.unit() - 3.0,
            _ => (rng.unit() - 0.5) * 10f64.powi(rng.below(60) as i32 - 30),
        })
        .collect();
    let n_instrs = 1 + rng.below(40) as usize;
    let mut defined: Vec<u32> = Vec::new();
    let mut instrs = Vec::new();
    for _ in 0..n_instrs {
        let op = loop {
            let op = Op::ALL[rng.below(Op::ALL.len() as u64) as usize];
            let ok = match op {
                Op::Const => n_consts > 0,
                Op::Load => true,
                _ => !defined.is_empty(),
            };
            if ok {
                break op;
            }
        };
        let pick = |rng: &mut Rng, d: &[u32]| d[rng.below(d.len() as u64) as usize];
        let (a, b) = match op {
            Op::Const => (rng.below(n_consts as u64) as u32, 0),
            Op::Load => (rng.below(n_slots as u64) as u32, 0),
            Op::PowI => {
                let n: i32 = if rng.below(8) == 0 {
                    rng.next_u64() as i32
                } else {
                    rng.below(17) as i32 - 8
                };
                (pick(rng, &defined), n as u32)
            }
            Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Pow => (pick(rng, &defined), pick(rng, &defined)),
            _ => (pick(rng, &defined), 0),
        };
        let dst = if defined.is_empty() || rng.below(3) != 0 {
            let r = defined.len() as u32;
            defined.push(r);
            r
        } else {
            pick(rng, &defined)
        };
        instrs.push(Instr::new(op, dst, a, b));
    }
    let n_out = 1 + rng.below(4) as usize;
    let outputs: Vec<u32> = (0..n_out)
        .map(|_| defined[rng.below(defined.len() as u64) as usize])
        .collect();
    Program::new(n_slots, defined.len() as u32, consts, instrs, outputs).expect("valid")
}

/// For one program and box: the enclosure contains the engine's value at `points` points.
/// Returns (checked values, NaN values skipped).
fn check_containment(p: &Program, rng: &mut Rng, points: usize) -> Result<(u64, u64), TestCaseError> {
    let bx: Vec<Interval> = (0..p.n_slots()).map(|_| rng.interval()).collect();
    let mut enc = vec![Interval::ENTIRE; p.n_outputs()];
    let mut flags = vec![false; p.n_outputs()];
    p.eval_interval_flags(&bx, &mut enc, &mut flags).expect("valid box");
    for (i, e) in enc.iter().enumerate() {
        prop_assert!(!e.lo.is_nan() && !e.hi.is_nan() && e.lo <= e.hi, "output {i}: {e:?}");
        prop_assert!(e.lo < f64::INFINITY && e.hi > f64::NEG_INFINITY, "output {i}: {e:?}");
        if flags[i] {
            prop_assert!(e.is_entire(), "an undefined output is entire: {e:?}");
        }
    }
    let (mut checked, mut nan) = (0, 0);
    let mut x = vec![0.0; p.n_slots()];
    let mut out = vec![0.0; p.n_outputs()];
    for _ in 0..points {
        for (s, b) in bx.iter().enumerate() {
            x[s] = rng.point_in(*b);
        }
        p.eval_point(&x, &mut out).unwrap();
        for (i, &v) in out.iter().enumerate() {
            if v.is_nan() {
                nan += 1;
                continue;
            }
            checked += 1;
            prop_assert!(
                enc[i].contains(v),
                "output {i} = {v:e} at {x:?} outside its enclosure {:?} over {bx:?}\n{p:?}",
                enc[i]
            );
        }
    }
    // The degenerate box at the last point encloses the point value as well.
    let pt: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
    p.eval_interval(&pt, &mut enc).unwrap();
    for (i, &v) in out.iter().enumerate() {
        if !v.is_nan() {
            prop_assert!(
                enc[i].contains(v),
                "degenerate box: output {i} = {v:e} outside {:?}",
                enc[i]
            );
        }
    }
    Ok((checked, nan))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, failure_persistence: None, ..ProptestConfig::default() })]

    /// Every point value the engine computes inside a box lies in the box's enclosure.
    #[test]
    fn point_values_lie_in_the_enclosure(seed in any::<u64>()) {
        let mut rng = Rng::new(seed);
        let p = random_program(&mut rng);
        for _ in 0..4 {
            check_containment(&p, &mut rng, 64)?;
        }
    }

    /// Smooth programs on moderate boxes (no NaN from domain errors): nearly all values are
    /// checked, and the enclosures are finite.
    #[test]
    fn smooth_programs_have_finite_enclosures(seed in any::<u64>(), a in -2.0..2.0f64, w in 0.0..1.0f64) {
        let mut b = Builder::default();
        let x = b.load(0);
        let y = b.load(1);
        let e = b.un(Op::Exp, x);
        let s = b.un(Op::Sin, y);
        let m = b.bin(Op::Mul, e, s);
        let q = b.powi(x, 3);
        let c = b.un(Op::Cos, q);
        let t = b.un(Op::Tanh, m);
        let sq = b.powi(y, 2);
        let one = b.c(1.0);
        let den = b.bin(Op::Add, sq, one);
        let r = b.bin(Op::Div, c, den);
        let l = b.un(Op::Log, den);
        let f = b.bin(Op::Sub, t, r);
        let g = b.bin(Op::Pow, den, x);
        let p = b.build(2, vec![f, l, g]);
        let bx = [iv(a, a + w), iv(-a, -a + 2.0 * w)];
        let mut enc = [Interval::ENTIRE; 3];
        prop_assert!(!p.eval_interval(&bx, &mut enc).unwrap());
        let mut rng = Rng::new(seed);
        for _ in 0..200 {
            let pt = [rng.point_in(bx[0]), rng.point_in(bx[1])];
            let mut out = [0.0; 3];
            p.eval_point(&pt, &mut out).unwrap();
            for i in 0..3 {
                prop_assert!(enc[i].lo.is_finite() && enc[i].hi.is_finite());
                prop_assert!(enc[i].contains(out[i]), "output {i} = {:e} outside {:?}", out[i], enc[i]);
            }
        }
    }
}

#[test]
fn containment_checks_most_values() {
    // Not a tautology: across many random programs most point values are real numbers.
    let (mut checked, mut nan) = (0u64, 0u64);
    for seed in 0..300 {
        let mut rng = Rng::new(seed);
        let p = random_program(&mut rng);
        let (c, n) = check_containment(&p, &mut rng, 32).unwrap();
        checked += c;
        nan += n;
    }
    assert!(checked > 3 * nan, "checked {checked}, NaN {nan}");
}

// ---------------------------------------------------------------------------------------------
// Exact values (double-double reference) for the correctly rounded operations

/// hi + lo with |lo| ≤ ulp(hi)/2.
#[derive(Debug, Clone, Copy)]
struct Dd(f64, f64);

fn two_sum(a: f64, b: f64) -> Dd {
    let s = a + b;
    let bb = s - a;
    Dd(s, (a - (s - bb)) + (b - bb))
}

fn quick(a: f64, b: f64) -> Dd {
    let s = a + b;
    Dd(s, b - (s - a))
}

impl Dd {
    fn of(x: f64) -> Dd {
        Dd(x, 0.0)
    }
    fn add(self, y: Dd) -> Dd {
        let s = two_sum(self.0, y.0);
        let t = two_sum(self.1, y.1);
        let e = s.1 + t.0;
        let u = quick(s.0, e);
        quick(u.0, u.1 + t.1)
    }
    fn neg(self) -> Dd {
        Dd(-self.0, -self.1)
    }
    fn mul(self, y: Dd) -> Dd {
        let p = self.0 * y.0;
        let e = self.0.mul_add(y.0, -p);
        quick(p, e + (self.0 * y.1 + self.1 * y.0))
    }
    fn div(self, y: Dd) -> Dd {
        let q1 = self.0 / y.0;
        let r = self.add(y.mul(Dd::of(q1)).neg());
        let q2 = r.0 / y.0;
        let r = r.add(y.mul(Dd::of(q2)).neg());
        let q3 = r.0 / y.0;
        Dd::of(q1).add(Dd::of(q2)).add(Dd::of(q3))
    }
    fn sqrt(self) -> Dd {
        let s = self.0.sqrt();
        if s == 0.0 {
            return Dd(0.0, 0.0);
        }
        let r = self.add(Dd::of(s).mul(Dd::of(s)).neg());
        Dd::of(s).add(Dd::of(r.0 / (2.0 * s)))
    }
    fn powi(self, n: i32) -> Dd {
        let mut acc = Dd::of(1.0);
        for _ in 0..n.unsigned_abs() {
            acc = acc.mul(self);
        }
        if n < 0 {
            Dd::of(1.0).div(acc)
        } else {
            acc
        }
    }
    /// Whether the value is safely a normal number (no overflow, no underflow of the tail).
    fn tame(self) -> bool {
        self.0.is_finite() && self.1.is_finite() && (self.0 == 0.0 || (1e-200..1e250).contains(&self.0.abs()))
    }
}

/// Whether `x` (a double-double) lies in `e`.
fn dd_in(e: Interval, x: Dd) -> bool {
    let above_lo = e.lo < x.0 || (e.lo == x.0 && x.1 >= 0.0);
    let below_hi = x.0 < e.hi || (x.0 == e.hi && x.1 <= 0.0);
    above_lo && below_hi
}

const ARITH: [Op; 7] = [Op::Add, Op::Sub, Op::Mul, Op::Div, Op::Neg, Op::Sqrt, Op::PowI];

/// Random programs of the correctly rounded operations over moderate constants.
fn arithmetic_program(rng: &mut Rng) -> Program {
    let n_slots = 1 + rng.below(3) as u32;
    let mut b = Builder::default();
    let mut regs: Vec<u32> = (0..n_slots).map(|s| b.load(s)).collect();
    for _ in 0..1 + rng.below(3) {
        let v = (rng.unit() - 0.5) * 10f64.powi(rng.below(5) as i32 - 2);
        regs.push(b.c(v));
    }
    for _ in 0..1 + rng.below(24) {
        let op = ARITH[rng.below(ARITH.len() as u64) as usize];
        let a = regs[rng.below(regs.len() as u64) as usize];
        let c = regs[rng.below(regs.len() as u64) as usize];
        let r = match op {
            Op::Neg | Op::Sqrt => b.un(op, a),
            Op::PowI => b.powi(a, rng.below(9) as i32 - 4),
            _ => b.bin(op, a, c),
        };
        regs.push(r);
    }
    let outs = (0..3)
        .map(|_| regs[n_slots as usize + rng.below(regs.len() as u64 - n_slots as u64) as usize])
        .collect();
    b.build(n_slots, outs)
}

/// The program evaluated exactly (to double-double accuracy); `None` for a domain error or
/// a value that is not tame.
fn exact(p: &Program, x: &[f64]) -> Vec<Option<Dd>> {
    let mut regs: Vec<Option<Dd>> = vec![None; p.n_regs()];
    for ins in p.instrs() {
        let (a, b) = (ins.a as usize, ins.b as usize);
        let v = match ins.op {
            Op::Load => Some(Dd::of(x[a])),
            Op::Const => Some(Dd::of(p.consts()[a])),
            Op::Neg => regs[a].map(Dd::neg),
            Op::Sqrt => regs[a].and_then(|v| (v.0 >= 0.0).then(|| v.sqrt())),
            Op::PowI => regs[a].and_then(|v| (v.0 != 0.0 || (ins.b as i32) >= 0).then(|| v.powi(ins.b as i32))),
            Op::Add => regs[a].zip(regs[b]).map(|(u, v)| u.add(v)),
            Op::Sub => regs[a].zip(regs[b]).map(|(u, v)| u.add(v.neg())),
            Op::Mul => regs[a].zip(regs[b]).map(|(u, v)| u.mul(v)),
            Op::Div => regs[a].zip(regs[b]).and_then(|(u, v)| (v.0 != 0.0).then(|| u.div(v))),
            _ => unreachable!("not generated"),
        };
        regs[ins.dst as usize] = v.filter(|d| d.tame());
    }
    p.outputs().iter().map(|&r| regs[r as usize]).collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, failure_persistence: None, ..ProptestConfig::default() })]

    /// The exact value at points of the box (and on the degenerate box of each point) lies
    /// in the enclosure: this fails if any endpoint is rounded to nearest only.
    #[test]
    fn exact_values_lie_in_the_enclosure(seed in any::<u64>()) {
        let mut rng = Rng::new(seed);
        let p = arithmetic_program(&mut rng);
        let bx: Vec<Interval> = (0..p.n_slots())
            .map(|_| {
                let c = (rng.unit() - 0.5) * 10f64.powi(rng.below(5) as i32 - 2);
                let w = [0.0, 1e-9, 1e-3, 0.5][rng.below(4) as usize] * rng.unit();
                iv(c - w, c + w)
            })
            .collect();
        let mut enc = vec![Interval::ENTIRE; p.n_outputs()];
        p.eval_interval(&bx, &mut enc).unwrap();
        for _ in 0..16 {
            let x: Vec<f64> = bx.iter().map(|&b| rng.point_in(b)).collect();
            let pt: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
            let mut enc_pt = vec![Interval::ENTIRE; p.n_outputs()];
            p.eval_interval(&pt, &mut enc_pt).unwrap();
            for (i, v) in exact(&p, &x).into_iter().enumerate() {
                if let Some(v) = v {
                    prop_assert!(dd_in(enc[i], v), "output {i}: exact {v:?} at {x:?} outside {:?}\n{p:?}", enc[i]);
                    prop_assert!(dd_in(enc_pt[i], v), "output {i}: exact {v:?} outside the point enclosure {:?}\n{p:?}", enc_pt[i]);
                }
            }
        }
    }
}

#[test]
fn exact_value_check_is_not_vacuous() {
    // The sum of two doubles is usually not a double: rounding to nearest alone would miss it.
    let mut b = Builder::default();
    let x = b.load(0);
    let y = b.load(1);
    let s = b.bin(Op::Add, x, y);
    let p = b.build(2, vec![s]);
    let v = exact(&p, &[0.1, 0.2])[0].unwrap();
    assert!(v.1 != 0.0);
    assert!(!dd_in(Interval::point(0.1 + 0.2), v));
    let mut e = [Interval::ENTIRE];
    p.eval_interval(&[Interval::point(0.1), Interval::point(0.2)], &mut e)
        .unwrap();
    assert!(dd_in(e[0], v));
    // Many generated programs have checkable outputs.
    let mut checked = 0;
    for seed in 0..200 {
        let mut rng = Rng::new(seed);
        let p = arithmetic_program(&mut rng);
        let x: Vec<f64> = (0..p.n_slots()).map(|_| rng.unit()).collect();
        checked += exact(&p, &x).iter().filter(|v| v.is_some()).count();
    }
    assert!(checked > 300, "{checked}");
}

#[test]
fn sign_cases_of_the_product_match_the_four_corners() {
    let mut rng = Rng::new(99);
    let special = [
        0.0,
        -0.0,
        1.0,
        -1.0,
        2.5,
        -3.5,
        f64::MAX,
        -f64::MAX,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e-300,
    ];
    let draw = |rng: &mut Rng| {
        let mut v = || {
            if rng.below(3) == 0 {
                special[rng.below(special.len() as u64) as usize]
            } else {
                (rng.unit() - 0.5) * 10f64.powi(rng.below(20) as i32 - 10)
            }
        };
        let (a, b) = (v(), v());
        let (lo, hi) = (a.min(b), a.max(b));
        Interval::checked(lo, hi).ok()
    };
    let mut n = 0;
    while n < 200_000 {
        let (Some(a), Some(b)) = (draw(&mut rng), draw(&mut rng)) else {
            continue;
        };
        n += 1;
        // The same bounds, except where a product underflows to 0 and the corners' min/max
        // picks up its one-number widening (−2⁻¹⁰⁷⁴) that the sign case does not need.
        let (m, c) = (interval::mul(a, b), interval::mul_corners(a, b));
        assert!(c.encloses(&m), "{a:?} × {b:?}: {m:?} not within {c:?}");
        let close = |u: f64, v: f64| u == v || (u - v).abs() <= 1e-320;
        assert!(close(m.lo, c.lo) && close(m.hi, c.hi), "{a:?} × {b:?}: {m:?} vs {c:?}");
    }
}
