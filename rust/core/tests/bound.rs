//! Branch and bound for certified maxima (`robustiol_core::bound::maximize`) on functions
//! whose maximum is known, and against dense random sampling.
//!
//! * a narrow peak θ·exp(−((x − 0.31372)/10⁻⁶)²): upper ≥ 1 (the true maximum) always, within
//!   the tolerance when converged, argmax at the peak; with and without the gradient;
//! * interior maxima with known values (sin x cos y, a Rosenbrock valley, exp(x) − 1 − x with
//!   its cancelling first-order part), every objective (max, min, abs), fixed slots;
//! * a spent budget returns `converged = false` with a bound still above the maximum;
//! * possibly undefined boxes (a pole), spurious ones that splitting resolves;
//! * the bound is above the best of 10⁵ random samples (property test), and the search is
//!   deterministic;
//! * bad arguments are `Error::Input`.

use proptest::prelude::*;
use robustiol_core::bound::{maximize, MaximizeOptions, Objective};
use robustiol_core::{Error, Op, Program};

mod common;
use common::{Builder, Rng};


const PEAK: f64 = 0.31372;
const WIDTH: f64 = 1e-6;

/// Outputs: f = θ·exp(−((x − PEAK)/WIDTH)²), ∂f/∂x, ∂f/∂θ; slots x, θ.
fn narrow_peak() -> Program {
    let mut b = Builder::default();
    let x = b.load(0);
    let th = b.load(1);
    let c = b.c(PEAK);
    let w = b.c(WIDTH);
    let d = b.bin(Op::Sub, x, c);
    let u = b.bin(Op::Div, d, w);
    let u2 = b.powi(u, 2);
    let nu2 = b.un(Op::Neg, u2);
    let e = b.un(Op::Exp, nu2);
    let f = b.bin(Op::Mul, th, e);
    // ∂f/∂x = f · (−2 u / WIDTH)
    let m2 = b.c(-2.0);
    let t = b.bin(Op::Mul, m2, u);
    let t = b.bin(Op::Div, t, w);
    let fx = b.bin(Op::Mul, f, t);
    b.build(2, vec![f, fx, e])
}

fn opts(objective: Objective, gradient: Vec<(usize, usize)>) -> MaximizeOptions {
    MaximizeOptions {
        objective,
        gradient,
        ..MaximizeOptions::default()
    }
}

#[test]
fn narrow_peak_is_found_and_never_underestimated() {
    let p = narrow_peak();
    for gradient in [vec![], vec![(0, 1), (1, 2)]] {
        let with = !gradient.is_empty();
        let r = maximize(&p, 0, &[-1.0, 0.0], &[1.0, 1.0], &opts(Objective::Max, gradient)).unwrap();
        println!("narrow peak, gradient {with}: {r:?}");
        assert!(r.converged && !r.undefined);
        assert!(r.upper >= 1.0, "upper {} below the true maximum 1", r.upper);
        assert!(
            r.upper - 1.0 <= 1e-3 + 1e-12,
            "upper {} not within the tolerance",
            r.upper
        );
        assert!(r.lower <= 1.0 && r.upper - r.lower <= 1e-3 * r.lower.abs());
        assert!((r.argmax[0] - PEAK).abs() < 0.05 * WIDTH, "argmax {:?}", r.argmax);
        assert!(r.argmax[1] > 0.998, "argmax {:?}", r.argmax);
        // The value at argmax is at least `lower` (lower is certified).
        let mut out = [0.0; 3];
        p.eval_point(&r.argmax, &mut out).unwrap();
        assert!(out[0] >= r.lower);
        // |f| and the tighter tolerance.
        let t = MaximizeOptions {
            rel_tol: 1e-9,
            ..opts(Objective::Abs, if with { vec![(0, 1), (1, 2)] } else { vec![] })
        };
        let r = maximize(&p, 0, &[-1.0, 0.0], &[1.0, 1.0], &t).unwrap();
        assert!(r.converged && r.upper >= 1.0 && r.upper - 1.0 <= 1e-9 + 1e-15, "{r:?}");
    }
}

#[test]
fn a_spent_budget_still_bounds_the_maximum() {
    let p = narrow_peak();
    for max_boxes in [1, 2, 10, 50] {
        let o = MaximizeOptions {
            max_boxes,
            ..opts(Objective::Max, vec![])
        };
        let r = maximize(&p, 0, &[-1.0, 0.0], &[1.0, 1.0], &o).unwrap();
        assert!(!r.converged && !r.undefined, "{r:?}");
        assert!(r.upper >= 1.0 && r.lower <= 1.0, "{r:?}");
        assert!(r.boxes <= max_boxes.max(1), "{r:?}");
    }
}

/// sin x · cos y, and its gradient (cos x cos y, −sin x sin y).
fn sin_cos() -> Program {
    let mut b = Builder::default();
    let x = b.load(0);
    let y = b.load(1);
    let sx = b.un(Op::Sin, x);
    let cx = b.un(Op::Cos, x);
    let sy = b.un(Op::Sin, y);
    let cy = b.un(Op::Cos, y);
    let f = b.bin(Op::Mul, sx, cy);
    let fx = b.bin(Op::Mul, cx, cy);
    let t = b.bin(Op::Mul, sx, sy);
    let fy = b.un(Op::Neg, t);
    b.build(2, vec![f, fx, fy])
}

#[test]
fn interior_maximum_of_sin_cos() {
    let p = sin_cos();
    let (lo, hi) = ([0.0, -1.0], [3.0, 1.0]);
    for g in [vec![], vec![(0, 1), (1, 2)]] {
        // max f = 1 at (π/2, 0); min f = 0 at x = 0 (so max −f = 0); max |f| = 1.
        let r = maximize(&p, 0, &lo, &hi, &opts(Objective::Max, g.clone())).unwrap();
        assert!(
            r.converged && r.upper >= 1.0 && r.upper <= 1.001 && r.lower <= 1.0,
            "{r:?}"
        );
        assert!((r.argmax[0] - std::f64::consts::FRAC_PI_2).abs() < 0.05 && r.argmax[1].abs() < 0.05);
        let r = maximize(&p, 0, &lo, &hi, &opts(Objective::Abs, g.clone())).unwrap();
        assert!(r.converged && r.upper >= 1.0 && r.upper <= 1.001, "{r:?}");
        let o = MaximizeOptions {
            abs_tol: 1e-9,
            ..opts(Objective::Min, g)
        };
        let r = maximize(&p, 0, &lo, &hi, &o).unwrap();
        assert!(
            r.converged && r.upper >= 0.0 && r.upper <= 1e-9 && r.lower <= 0.0,
            "{r:?}"
        );
        assert!(r.argmax[0] < 1e-6, "{r:?}");
    }
}

#[test]
fn rosenbrock_valley() {
    // f = −(1 − x)² − 100 (y − x²)², max 0 at (1, 1); ∂f/∂x = 2(1 − x) + 400 x (y − x²),
    // ∂f/∂y = −200 (y − x²).
    let mut b = Builder::default();
    let x = b.load(0);
    let y = b.load(1);
    let one = b.c(1.0);
    let a = b.bin(Op::Sub, one, x);
    let a2 = b.powi(a, 2);
    let x2 = b.powi(x, 2);
    let v = b.bin(Op::Sub, y, x2);
    let v2 = b.powi(v, 2);
    let h = b.c(100.0);
    let t = b.bin(Op::Mul, h, v2);
    let s = b.bin(Op::Add, a2, t);
    let f = b.un(Op::Neg, s);
    let two = b.c(2.0);
    let g1 = b.bin(Op::Mul, two, a);
    let c400 = b.c(400.0);
    let xv = b.bin(Op::Mul, x, v);
    let g2 = b.bin(Op::Mul, c400, xv);
    let fx = b.bin(Op::Add, g1, g2);
    let cm200 = b.c(-200.0);
    let fy = b.bin(Op::Mul, cm200, v);
    let p = b.build(2, vec![f, fx, fy]);
    for g in [vec![], vec![(0, 1), (1, 2)]] {
        let o = MaximizeOptions {
            abs_tol: 1e-6,
            ..opts(Objective::Max, g.clone())
        };
        // (1, 1) is not the centre of the box; f ≤ 0 is plain to the interval extension, so this
        // is the search for an incumbent within 1e-6 along the curved valley.
        let r = maximize(&p, 0, &[-1.5, -0.7], &[2.0, 3.0], &o).unwrap();
        println!("rosenbrock, gradient {}: {r:?}", !g.is_empty());
        assert!(
            r.converged && r.upper >= 0.0 && r.upper <= 1e-6 && r.lower <= 0.0,
            "{r:?}"
        );
        assert!(
            (r.argmax[0] - 1.0).abs() < 0.01 && (r.argmax[1] - 1.0).abs() < 0.02,
            "{r:?}"
        );
    }
}

/// d(x, θ) = θ·(exp(x) − 1 − x): a rest whose first-order part cancels at 0; ∂d/∂x =
/// θ(exp(x) − 1), ∂d/∂θ = exp(x) − 1 − x. Slot 2 is a fixed scale s multiplying everything.
fn rest() -> Program {
    let mut b = Builder::default();
    let x = b.load(0);
    let th = b.load(1);
    let s = b.load(2);
    let e = b.un(Op::Exp, x);
    let one = b.c(1.0);
    let em1 = b.bin(Op::Sub, e, one);
    let r0 = b.bin(Op::Sub, em1, x);
    let d = b.bin(Op::Mul, th, r0);
    let d = b.bin(Op::Mul, s, d);
    let dx = b.bin(Op::Mul, th, em1);
    let dx = b.bin(Op::Mul, s, dx);
    let dth = b.bin(Op::Mul, s, r0);
    b.build(3, vec![d, dx, dth])
}

#[test]
fn cancelling_rest_with_a_fixed_slot() {
    let p = rest();
    // max over x ∈ [−0.1, 0.1], θ ∈ [−1, 2], s = 3 of |d|: at x = 0.1, θ = 2:
    // 3·2·(e^0.1 − 1.1); the side x = −0.1 gives e^−0.1 − 0.9 = 0.004837… < e^0.1 − 1.1.
    let want = 6.0 * (0.1f64.exp_m1() - 0.1);
    let (lo, hi) = ([-0.1, -1.0, 3.0], [0.1, 2.0, 3.0]);
    for g in [vec![], vec![(0, 1), (1, 2)]] {
        let o = MaximizeOptions {
            rel_tol: 1e-6,
            ..opts(Objective::Abs, g.clone())
        };
        let r = maximize(&p, 0, &lo, &hi, &o).unwrap();
        println!("rest, gradient {}: {r:?}", !g.is_empty());
        assert!(r.converged, "{r:?}");
        assert!(
            r.upper >= want * (1.0 - 1e-15) && r.upper <= want * (1.0 + 2e-6),
            "{r:?} vs {want}"
        );
        assert_eq!(r.argmax[2], 3.0, "the fixed slot stays fixed");
        assert!(
            (r.argmax[0] - 0.1).abs() < 1e-3 && (r.argmax[1] - 2.0).abs() < 1e-3,
            "{r:?}"
        );
    }
    // With the gradient, monotonicity pins both slots at once: few boxes.
    let o = MaximizeOptions {
        rel_tol: 1e-6,
        ..opts(Objective::Abs, vec![(0, 1), (1, 2), (2, 0)])
    };
    let r = maximize(&p, 0, &lo, &hi, &o).unwrap();
    assert!(r.converged && r.boxes < 1000, "{r:?}");
}

#[test]
fn undefined_boxes() {
    // 1/x over [−1, 1]: a pole, unbounded and possibly undefined.
    let mut b = Builder::default();
    let x = b.load(0);
    let one = b.c(1.0);
    let q = b.bin(Op::Div, one, x);
    let p = b.build(1, vec![q]);
    let o = MaximizeOptions {
        max_boxes: 2000,
        ..MaximizeOptions::default()
    };
    let r = maximize(&p, 0, &[-1.0], &[1.0], &o).unwrap();
    assert!(r.undefined && !r.converged && r.upper == f64::INFINITY, "{r:?}");
    // Away from the pole: max |1/x| over [0.5, 2] = 2.
    let r = maximize(&p, 0, &[0.5], &[2.0], &o).unwrap();
    assert!(
        r.converged && !r.undefined && r.upper >= 2.0 && r.upper <= 2.002,
        "{r:?}"
    );
    // 1/(x·x − x + 0.5) on [0, 1]: the natural enclosure of the denominator, [−0.5, 1.5],
    // contains 0, but the denominator is ≥ 1/4: splitting resolves it, max 4 at x = 1/2.
    let mut b = Builder::default();
    let x = b.load(0);
    let xx = b.bin(Op::Mul, x, x);
    let d = b.bin(Op::Sub, xx, x);
    let h = b.c(0.5);
    let d = b.bin(Op::Add, d, h);
    let one = b.c(1.0);
    let q = b.bin(Op::Div, one, d);
    let p = b.build(1, vec![q]);
    let r = maximize(&p, 0, &[0.0], &[1.0], &opts(Objective::Max, vec![])).unwrap();
    assert!(
        r.converged && !r.undefined && r.upper >= 4.0 && r.upper <= 4.004,
        "{r:?}"
    );
    // sqrt(x) on [−1, 1]: undefined for x < 0 however far one splits; the budget ends it.
    let mut b = Builder::default();
    let x = b.load(0);
    let s = b.un(Op::Sqrt, x);
    let p = b.build(1, vec![s]);
    let r = maximize(&p, 0, &[-1.0], &[1.0], &o).unwrap();
    assert!(r.undefined && r.upper == f64::INFINITY && r.lower >= 0.99, "{r:?}");
    // the corner x = 1
}

#[test]
fn degenerate_box_and_determinism() {
    let p = sin_cos();
    let r = maximize(&p, 0, &[0.5, 0.25], &[0.5, 0.25], &MaximizeOptions::default()).unwrap();
    let v = 0.5f64.sin() * 0.25f64.cos();
    assert!(
        r.converged && r.upper >= v && r.lower <= v && r.upper - r.lower < 1e-14,
        "{r:?}"
    );
    assert_eq!(r.argmax, vec![0.5, 0.25]);
    let a = maximize(
        &narrow_peak(),
        0,
        &[-1.0, 0.0],
        &[1.0, 1.0],
        &MaximizeOptions::default(),
    )
    .unwrap();
    let b = maximize(
        &narrow_peak(),
        0,
        &[-1.0, 0.0],
        &[1.0, 1.0],
        &MaximizeOptions::default(),
    )
    .unwrap();
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
    assert_eq!(a.upper.to_bits(), b.upper.to_bits());
}

#[test]
fn bad_arguments_are_input_errors() {
    let p = narrow_peak();
    let d = MaximizeOptions::default();
    let err = |r: Result<_, Error>| match r {
        Err(Error::Input(m)) => m,
        other => panic!("expected an input error, got {other:?}"),
    };
    let m = err(maximize(&p, 0, &[0.0], &[1.0], &d));
    assert!(m.contains("2 slots"), "{m}");
    let m = err(maximize(&p, 0, &[0.0, 1.0], &[1.0, 0.5], &d));
    assert!(m.contains("lo") && m.contains("slot 1"), "{m}");
    let m = err(maximize(&p, 0, &[0.0, f64::NAN], &[1.0, 1.0], &d));
    assert!(m.contains("finite"), "{m}");
    let m = err(maximize(&p, 0, &[0.0, 0.0], &[f64::INFINITY, 1.0], &d));
    assert!(m.contains("finite"), "{m}");
    let m = err(maximize(&p, 3, &[0.0, 0.0], &[1.0, 1.0], &d));
    assert!(m.contains("output index 3"), "{m}");
    let m = err(maximize(
        &p,
        0,
        &[0.0, 0.0],
        &[1.0, 1.0],
        &opts(Objective::Max, vec![(0, 1)]),
    ));
    assert!(m.contains("no entry for slot 1"), "{m}");
    let m = err(maximize(
        &p,
        0,
        &[0.0, 0.0],
        &[1.0, 1.0],
        &opts(Objective::Max, vec![(0, 1), (5, 2)]),
    ));
    assert!(m.contains("slot 5"), "{m}");
    let m = err(maximize(
        &p,
        0,
        &[0.0, 0.0],
        &[1.0, 1.0],
        &opts(Objective::Max, vec![(0, 1), (1, 9)]),
    ));
    assert!(m.contains("output 9"), "{m}");
    let m = err(maximize(
        &p,
        0,
        &[0.0, 0.0],
        &[1.0, 1.0],
        &opts(Objective::Max, vec![(0, 1), (0, 2)]),
    ));
    assert!(m.contains("twice"), "{m}");
    for (rel_tol, abs_tol) in [(-1.0, 0.0), (0.0, f64::NAN)] {
        let o = MaximizeOptions {
            rel_tol,
            abs_tol,
            ..d.clone()
        };
        assert!(err(maximize(&p, 0, &[0.0, 0.0], &[1.0, 1.0], &o)).contains("tol"));
    }
    let o = MaximizeOptions {
        max_boxes: 0,
        ..d.clone()
    };
    assert!(err(maximize(&p, 0, &[0.0, 0.0], &[1.0, 1.0], &o)).contains("max_boxes"));
    // A gradient entry for a fixed slot is not required.
    let r = maximize(&p, 0, &[0.0, 1.0], &[1.0, 1.0], &opts(Objective::Max, vec![(0, 1)])).unwrap();
    assert!(r.converged && r.upper >= 1.0);
    assert_eq!(Objective::from_name("abs"), Some(Objective::Abs));
    assert_eq!(Objective::from_name("sup"), None);
}

// ---------------------------------------------------------------------------------------------
// Against sampling


/// f = a·sin(b·x + c·y) + d·exp(−e·(x − g)²) + h·x·y + k·y³ on two slots, coefficients from
/// `coef`.
fn family(coef: &[f64; 9]) -> Program {
    let mut bl = Builder::default();
    let x = bl.load(0);
    let y = bl.load(1);
    let k: Vec<u32> = coef.iter().map(|&v| bl.c(v)).collect();
    let bx = bl.bin(Op::Mul, k[1], x);
    let cy = bl.bin(Op::Mul, k[2], y);
    let arg = bl.bin(Op::Add, bx, cy);
    let s = bl.un(Op::Sin, arg);
    let t1 = bl.bin(Op::Mul, k[0], s);
    let xg = bl.bin(Op::Sub, x, k[6]);
    let xg2 = bl.powi(xg, 2);
    let ex = bl.bin(Op::Mul, k[4], xg2);
    let ex = bl.un(Op::Neg, ex);
    let ex = bl.un(Op::Exp, ex);
    let t2 = bl.bin(Op::Mul, k[3], ex);
    let xy = bl.bin(Op::Mul, x, y);
    let t3 = bl.bin(Op::Mul, k[7], xy);
    let y3 = bl.powi(y, 3);
    let t4 = bl.bin(Op::Mul, k[8], y3);
    let f = bl.bin(Op::Add, t1, t2);
    let f = bl.bin(Op::Add, f, t3);
    let f = bl.bin(Op::Add, f, t4);
    bl.build(2, vec![f])
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, failure_persistence: None, ..ProptestConfig::default() })]

    /// The certified upper bound is above every one of 10⁵ sampled values (the engine's own
    /// point values), and `lower` is reached at `argmax`.
    #[test]
    fn upper_bound_is_above_the_best_of_many_samples(
        coef in prop::array::uniform9(-3.0..3.0f64),
        e in 1.0..1e4f64,
        seed in any::<u64>(),
        mode in 0usize..3,
    ) {
        let mut coef = coef;
        coef[4] = e;
        let p = family(&coef);
        let (lo, hi) = ([-1.0, -1.5], [1.5, 1.0]);
        let objective = [Objective::Max, Objective::Min, Objective::Abs][mode];
        let o = MaximizeOptions { objective, rel_tol: 1e-3, abs_tol: 1e-9, max_boxes: 20_000, gradient: vec![] };
        let r = maximize(&p, 0, &lo, &hi, &o).unwrap();
        prop_assert!(!r.undefined);
        let n = 100_000;
        let mut rng = Rng(seed | 1);
        let mut pts = Vec::with_capacity(2 * n);
        for _ in 0..n {
            pts.push(lo[0] + (hi[0] - lo[0]) * rng.unit());
            pts.push(lo[1] + (hi[1] - lo[1]) * rng.unit());
        }
        let mut vals = vec![0.0; n];
        p.eval_batch(&pts, n, &mut vals).unwrap();
        let g = |v: f64| match objective { Objective::Max => v, Objective::Min => -v, Objective::Abs => v.abs() };
        let best = vals.iter().map(|&v| g(v)).fold(f64::NEG_INFINITY, f64::max);
        prop_assert!(r.upper >= best, "upper {} < sampled {best} ({r:?})", r.upper);
        prop_assert!(r.lower <= r.upper);
        if r.converged {
            prop_assert!(r.upper - r.lower <= (1e-3 * r.lower.abs()).max(1e-9) * (1.0 + 1e-12));
        }
        let mut out = [0.0];
        p.eval_point(&r.argmax, &mut out).unwrap();
        prop_assert!(g(out[0]) >= r.lower, "value {} at argmax below lower {}", g(out[0]), r.lower);
    }
}
