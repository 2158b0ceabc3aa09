//! The Runge–Kutta tables and the lane integrator against problems with known answers.

use std::sync::Arc;

use robustiol_core::integrate::DEFAULT_MAX_STEPS;
use robustiol_core::tableau::{self, Tableau, BS32, DOPRI5, RK4, TSIT5};
use robustiol_core::{run_lanes, Control, LaneProblem, Outcome, SolveOptions, Status, StepView};

// ---------------------------------------------------------------------------------------------
// Tableau invariants

/// Σ v rounded once (Knuth's TwoSum keeps every rounding error; the errors are small enough
/// to add naively for four terms).
fn exact_sum(v: &[f64]) -> f64 {
    let (mut s, mut err) = (0.0f64, 0.0f64);
    for &x in v {
        let t = s + x;
        let bp = t - s;
        err += (s - (t - bp)) + (x - bp);
        s = t;
    }
    s + err
}

#[test]
fn every_tableau_is_consistent() {
    assert!(!tableau::ALL.is_empty());
    for tab in tableau::ALL {
        let s = tab.stages();
        let name = tab.name;
        assert!(s >= 1, "{name}");
        assert_eq!(tab.a.len(), s, "{name}: a has S rows");
        assert_eq!(tab.b.len(), s, "{name}: b has S entries");
        assert_eq!(tab.p.len(), s + 1, "{name}: p has S + 1 rows");
        assert_eq!(tab.c[0], 0.0, "{name}: c0 = 0 (first stage is the FSAL evaluation)");
        assert_eq!(tab.check(), Ok(()), "{name}");
        let found = tableau::by_name(name).expect("by_name finds every tableau of ALL");
        assert_eq!((found.name, found.b, found.order), (name, tab.b, tab.order));
        // Σb = 1.
        let sb: f64 = tab.b.iter().sum();
        assert!((sb - 1.0).abs() <= 1e-15, "{name}: Σb = {sb}");
        // Row sums of a equal c; the matrix is strictly lower triangular.
        for (i, row) in tab.a.iter().enumerate() {
            assert_eq!(row.len(), i, "{name}: row {i} of a has {i} entries");
            let rs: f64 = row.iter().sum();
            assert!((rs - tab.c[i]).abs() <= 1e-15, "{name}: Σa[{i}] = {rs} vs c = {}", tab.c[i]);
        }
        if tab.adaptive() {
            assert_eq!(tab.e.len(), s + 1, "{name}: e has S + 1 entries");
            let se: f64 = tab.e.iter().sum();
            assert!(se.abs() <= 1e-15, "{name}: Σe = {se}");
            assert!(tab.error_order >= 1 && tab.error_order < tab.order, "{name}");
        } else {
            assert!(tab.e.is_empty());
        }
        // Σ b_j c_j^(q-1) = 1/q for q = 1..=order (quadrature order conditions).
        for q in 1..=tab.order as i32 {
            let v: f64 = tab.b.iter().zip(tab.c).map(|(b, c)| b * c.powi(q - 1)).sum();
            assert!((v - 1.0 / q as f64).abs() <= 1e-14, "{name}: Σ b c^{} = {v}", q - 1);
        }
        // The continuous extension starts at y (all weights 0) and ends at y_new (weights b,
        // and 0 for k_S).
        let mut w = vec![f64::NAN; s + 1];
        tab.dense_weights(0.0, &mut w);
        assert!(w.iter().all(|&v| v == 0.0), "{name}: dense_weights(0) = {w:?}");
        let mut w = vec![f64::NAN; s + 1];
        tab.dense_weights(1.0, &mut w);
        for j in 0..=s {
            let want = if j < s { tab.b[j] } else { 0.0 };
            // Two separate facts. (i) The stored row sums to b_j: its exact sum (error-free
            // transformations) differs from b_j only by the rounding of the stored coefficients,
            // ≤ ½ε per coefficient (and of b_j itself). (ii) dense_weights(1) is that sum up to
            // the rounding of a 4-term sum, ≤ 3ε Σ|p| (Higham, Accuracy and Stability, §4.2);
            // that matters where coefficients are large (Tsit5's reach 88).
            let size: f64 = tab.p[j].iter().map(|v| v.abs()).sum();
            let exact = exact_sum(&tab.p[j]);
            assert!(
                (exact - want).abs() <= 0.5 * f64::EPSILON * (size + want.abs()),
                "{name}: row {j} of p sums to {exact:e}, not b_j = {want:e}"
            );
            assert!(
                (w[j] - exact).abs() <= 3.0 * f64::EPSILON * size,
                "{name}: dense_weights(1)[{j}] = {} vs the row's sum {exact}",
                w[j]
            );
        }
        // Σ_j b_j(θ) = θ for all θ (consistency of the interpolant).
        for i in 0..=16 {
            let th = i as f64 / 16.0;
            tab.dense_weights(th, &mut w);
            let sw: f64 = w.iter().sum();
            assert!((sw - th).abs() <= 1e-14, "{name}: Σ b_j({th}) = {sw}");
        }
    }
}

/// The residuals Σ_i w_i Φ_t(i) − θ^ρ(t)/γ(t) of the 17 rooted trees t of order ρ ≤ 5, as
/// (ρ, residual), for weights `w` over the stages of the strictly lower triangular `a` with
/// nodes `c` (Hairer, Nørsett & Wanner I, §II.2, Table 2.2). θ = 1 gives the order conditions
/// of a method, θ ∈ (0, 1) those of a continuous extension.
fn tree_residuals(a: &[Vec<f64>], c: &[f64], w: &[f64], theta: f64) -> Vec<(u32, f64)> {
    let s = w.len();
    let mul = |v: &dyn Fn(usize) -> f64| -> Vec<f64> { (0..s).map(|i| (0..i).map(|j| a[i][j] * v(j)).sum()).collect() };
    let ac = mul(&|j| c[j]);
    let ac2 = mul(&|j| c[j] * c[j]);
    let ac3 = mul(&|j| c[j] * c[j] * c[j]);
    let aac = mul(&|j| ac[j]);
    let acac = mul(&|j| c[j] * ac[j]);
    let aac2 = mul(&|j| ac2[j]);
    let aaac = mul(&|j| aac[j]);
    let sum = |f: &dyn Fn(usize) -> f64| -> f64 { (0..s).map(|i| w[i] * f(i)).sum() };
    let trees: [(u32, f64, f64); 17] = [
        (1, sum(&|_| 1.0), 1.0),
        (2, sum(&|i| c[i]), 2.0),
        (3, sum(&|i| c[i] * c[i]), 3.0),
        (3, sum(&|i| ac[i]), 6.0),
        (4, sum(&|i| c[i].powi(3)), 4.0),
        (4, sum(&|i| c[i] * ac[i]), 8.0),
        (4, sum(&|i| ac2[i]), 12.0),
        (4, sum(&|i| aac[i]), 24.0),
        (5, sum(&|i| c[i].powi(4)), 5.0),
        (5, sum(&|i| c[i] * c[i] * ac[i]), 10.0),
        (5, sum(&|i| c[i] * ac2[i]), 15.0),
        (5, sum(&|i| c[i] * aac[i]), 30.0),
        (5, sum(&|i| ac[i] * ac[i]), 20.0),
        (5, sum(&|i| ac3[i]), 20.0),
        (5, sum(&|i| acac[i]), 40.0),
        (5, sum(&|i| aac2[i]), 60.0),
        (5, sum(&|i| aaac[i]), 120.0),
    ];
    trees.iter().map(|&(rho, v, gamma)| (rho, v - theta.powi(rho as i32) / gamma)).collect()
}

#[test]
fn every_tableau_satisfies_its_order_conditions() {
    // Order of each dense output (the tables carry the orders of b and b̂ only).
    let dense_order = |name: &str| match name {
        "dopri5" | "tsit5" => 4,
        "rk4" | "bs32" => 3,
        other => panic!("dense output order of {other} unknown to this test"),
    };
    for tab in tableau::ALL {
        let (s, name) = (tab.stages(), tab.name);
        // The S + 1 evaluations: the stages, then k_S = f(t + h, y_new), whose row of a is b.
        let mut a: Vec<Vec<f64>> = tab.a.iter().map(|r| r.to_vec()).collect();
        a.push(tab.b.to_vec());
        for row in a.iter_mut() {
            row.resize(s + 1, 0.0);
        }
        let mut c = tab.c.to_vec();
        c.push(1.0);
        let mut b = tab.b.to_vec();
        b.push(0.0);
        let worst = |w: &[f64], theta: f64, upto: u32| {
            tree_residuals(&a, &c, w, theta).iter().filter(|r| r.0 <= upto).map(|r| r.1.abs()).fold(0.0, f64::max)
        };
        let at_order = |w: &[f64], rho: u32| {
            tree_residuals(&a, &c, w, 1.0).iter().filter(|r| r.0 == rho).map(|r| r.1.abs()).fold(0.0, f64::max)
        };
        assert!(worst(&b, 1.0, tab.order) <= 1e-14, "{name}: b is not of order {}", tab.order);
        if tab.order < 5 {
            assert!(at_order(&b, tab.order + 1) > 1e-6, "{name}: b is of order > {}", tab.order);
        }
        if tab.adaptive() {
            let bhat: Vec<f64> = b.iter().zip(tab.e).map(|(b, e)| b + e).collect();
            let q = tab.error_order;
            assert!(worst(&bhat, 1.0, q) <= 1e-14, "{name}: b̂ = b + e is not of order {q}");
            assert!(at_order(&bhat, q + 1) > 1e-6, "{name}: b̂ is of order > {q}: e estimates nothing");
        }
        let q = dense_order(name);
        let mut w = vec![0.0; s + 1];
        for k in 1..16 {
            let theta = k as f64 / 16.0;
            tab.dense_weights(theta, &mut w);
            let r = worst(&w, theta, q);
            assert!(r <= 1e-13, "{name}: dense output not of order {q} at θ = {theta}: residual {r:e}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// A generic test problem: a right-hand side for one lane, gathered/scattered over L lanes.

/// `rhs(t, y, params, dy)`; returning a status marks the lane's evaluation as failed.
type Rhs = fn(f64, &[f64], &[f64], &mut [f64]) -> Option<Status>;

/// An accepted step: t, h, the interpolant at t and at t + h.
type Step = (f64, f64, Vec<f64>, Vec<f64>);

struct Ode<const L: usize> {
    dim: usize,
    rhs: Rhs,
    /// Per sample: initial state and parameters.
    y0: Vec<Vec<f64>>,
    params: Vec<Vec<f64>>,
    lane_sample: [usize; L],
    /// Per sample: outcome and final state, set by `finish`.
    result: Vec<Option<(Outcome, Vec<f64>)>>,
    finished: Vec<u32>,
    skipped: Vec<u32>,
    /// Per sample: accepted steps (t, h), with the interpolant at both ends.
    steps: Vec<Vec<Step>>,
    /// Times at which the dense output is sampled, and what it gave per sample.
    queries: Vec<f64>,
    dense: Vec<Vec<(f64, Vec<f64>)>>,
    eval_calls: u64,
    /// Cancel this control once this many samples have finished.
    cancel_after: Option<(usize, Arc<Control>)>,
    /// `observe` ends a trajectory as diverged when |y0| exceeds this; every call is recorded.
    observe_limit: Option<f64>,
    observed: Vec<Vec<(f64, f64)>>,
}

impl<const L: usize> Ode<L> {
    fn new(dim: usize, rhs: Rhs, y0: Vec<Vec<f64>>, params: Vec<Vec<f64>>) -> Self {
        let n = y0.len();
        assert_eq!(params.len(), n);
        Ode {
            dim,
            rhs,
            y0,
            params,
            lane_sample: [0; L],
            result: vec![None; n],
            finished: vec![0; n],
            skipped: vec![0; n],
            steps: vec![Vec::new(); n],
            queries: Vec::new(),
            dense: vec![Vec::new(); n],
            eval_calls: 0,
            cancel_after: None,
            observe_limit: None,
            observed: vec![Vec::new(); n],
        }
    }

    /// One sample with parameters `p`.
    fn single(dim: usize, rhs: Rhs, y0: &[f64], p: &[f64]) -> Self {
        Self::new(dim, rhs, vec![y0.to_vec()], vec![p.to_vec()])
    }

    fn run(&mut self, opts: &SolveOptions) -> &mut Self {
        opts.validate(self.dim).expect("valid options");
        let n = self.y0.len();
        run_lanes(self, 0..n, opts, &Control::new());
        self
    }

    fn outcome(&self, sample: usize) -> Outcome {
        self.result[sample].as_ref().expect("sample finished").0
    }

    fn y_end(&self, sample: usize) -> &[f64] {
        &self.result[sample].as_ref().expect("sample finished").1
    }
}

impl<const L: usize> LaneProblem<L> for Ode<L> {
    fn dim(&self) -> usize {
        self.dim
    }
    fn load(&mut self, lane: usize, sample: usize, y0: &mut [f64]) {
        assert!(y0.iter().all(|&v| v == 0.0), "y0 is zeroed before load");
        self.lane_sample[lane] = sample;
        y0.copy_from_slice(&self.y0[sample]);
    }
    fn eval(&mut self, t: &[f64; L], y: &[[f64; L]], dy: &mut [[f64; L]], fail: &mut [Option<Status>; L]) {
        self.eval_calls += 1;
        let mut yl = vec![0.0; self.dim];
        let mut dl = vec![0.0; self.dim];
        for l in 0..L {
            for i in 0..self.dim {
                yl[i] = y[i][l];
            }
            if let Some(st) = (self.rhs)(t[l], &yl, &self.params[self.lane_sample[l]], &mut dl) {
                fail[l] = Some(st);
            }
            for i in 0..self.dim {
                dy[i][l] = dl[i];
            }
        }
    }
    fn observe(&mut self, lane: usize, t: f64, y: &[[f64; L]]) -> Option<Status> {
        let y0 = y[0][lane];
        self.observed[self.lane_sample[lane]].push((t, y0));
        match self.observe_limit {
            Some(lim) if y0.abs() > lim => Some(Status::Diverged),
            _ => None,
        }
    }
    fn finish(&mut self, lane: usize, sample: usize, outcome: &Outcome, y: &[[f64; L]]) {
        assert_eq!(self.lane_sample[lane], sample);
        self.finished[sample] += 1;
        let yl: Vec<f64> = (0..self.dim).map(|i| y[i][lane]).collect();
        self.result[sample] = Some((*outcome, yl));
        if let Some((n, ctl)) = &self.cancel_after {
            if self.finished.iter().sum::<u32>() as usize >= *n {
                ctl.cancel();
            }
        }
    }
    fn skip(&mut self, sample: usize) {
        self.skipped[sample] += 1;
    }
    fn accepted(&mut self, step: &StepView<'_, L>) {
        let sample = self.lane_sample[step.lane];
        let mut a = vec![0.0; self.dim];
        let mut b = vec![0.0; self.dim];
        step.interpolate(step.t, &mut a);
        step.interpolate(step.t + step.h, &mut b);
        self.steps[sample].push((step.t, step.h, a, b));
        for &q in &self.queries {
            if q >= step.t && q < step.t + step.h {
                let mut v = vec![0.0; self.dim];
                step.interpolate(q, &mut v);
                self.dense[sample].push((q, v));
            }
        }
    }
}

fn fixed(tab: &'static Tableau, t0: f64, t1: f64, dt: f64) -> SolveOptions {
    SolveOptions {
        tableau: tab,
        dt: Some(dt),
        ..SolveOptions::rk4(t0, t1, dt)
    }
}

/// Dormand–Prince with its error estimator removed: a fixed-step fifth-order method.
static DOPRI5_FIXED: Tableau = Tableau {
    name: "dopri5-fixed",
    e: &[],
    error_order: 0,
    ..DOPRI5
};

fn decay(_t: f64, y: &[f64], p: &[f64], dy: &mut [f64]) -> Option<Status> {
    dy[0] = p[0] * y[0];
    None
}

fn fmt_e(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.3e}")).collect::<Vec<_>>().join(", ")
}

/// Observed order log2(e(h)/e(h/2)) for each halving.
fn observed_orders(errors: &[f64]) -> Vec<f64> {
    errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect()
}

#[test]
fn rk4_is_fourth_order_on_exponential_decay() {
    let mut errors = Vec::new();
    for k in 0..5 {
        let dt = 0.1 / 2f64.powi(k);
        let mut p = Ode::<1>::single(1, decay, &[1.0], &[-1.0]);
        p.run(&fixed(&RK4, 0.0, 1.0, dt));
        let o = p.outcome(0);
        assert_eq!(o.status, Status::Ok);
        assert_eq!(o.t_end, 1.0);
        assert_eq!(o.steps, 10 << k, "dt = {dt}");
        assert_eq!(o.rejected, 0);
        assert_eq!(o.nfev, 1 + 4 * o.steps);
        assert_eq!(p.eval_calls, o.nfev);
        errors.push((p.y_end(0)[0] - (-1.0f64).exp()).abs());
    }
    let orders = observed_orders(&errors);
    println!("rk4 y' = -y errors {}, observed orders {orders:.4?}", fmt_e(&errors));
    for q in orders {
        assert!((3.8..=4.2).contains(&q), "observed order {q}");
    }
}

#[test]
fn dopri5_propagates_a_fifth_order_solution() {
    // h = 1/4 … 1/32 on [0, 4]: errors from ~1e-7 to ~3e-12, well above roundoff (1e-16).
    let mut errors = Vec::new();
    for k in 2..=5 {
        let dt = 1.0 / 2f64.powi(k);
        let mut p = Ode::<4>::single(1, decay, &[1.0], &[-1.0]);
        p.run(&fixed(&DOPRI5_FIXED, 0.0, 4.0, dt));
        let o = p.outcome(0);
        assert_eq!(o.status, Status::Ok);
        assert_eq!(o.steps, 4 << k);
        errors.push((p.y_end(0)[0] - (-4.0f64).exp()).abs());
    }
    let orders = observed_orders(&errors);
    println!("dopri5 (fixed step) y' = -y errors {}, observed orders {orders:.4?}", fmt_e(&errors));
    for q in orders {
        assert!((4.7..=5.3).contains(&q), "observed order {q}");
    }
}

// ---------------------------------------------------------------------------------------------
// SciPy's rational test problem (scipy/integrate/_ivp/tests/test_ivp.py).
//
// Exact solution y1 = t/(t+10), y2 = 10t/(t+10)². The system is
//   y1' = y2 / t,
//   y2' = y2 (y1 + 2 y2 − 1) / (t (y1 − 1)).
// Check by substitution: y1' = 10/(t+10)² = y2/t. y2' = 10/(t+10)² − 20t/(t+10)³
// = −10(t − 10)/(t+10)³. On the right: y1 + 2y2 − 1 = (t(t+10) + 20t − (t+10)²)/(t+10)²
// = 10(t − 10)/(t+10)², y1 − 1 = −10/(t+10), so y2 (y1 + 2y2 − 1)/(t(y1 − 1))
// = [10t · 10(t−10)/(t+10)⁴] / [−10t/(t+10)] = −10(t − 10)/(t+10)³. ✓
// (The form y2 (y1 − 2y2)/(t(1 − y1)) gives t(t − 10)/(t+10)³ instead: not this solution.)

fn rational(t: f64, y: &[f64], _p: &[f64], dy: &mut [f64]) -> Option<Status> {
    dy[0] = y[1] / t;
    dy[1] = y[1] * (y[0] + 2.0 * y[1] - 1.0) / (t * (y[0] - 1.0));
    None
}

fn rational_exact(t: f64) -> [f64; 2] {
    [t / (t + 10.0), 10.0 * t / ((t + 10.0) * (t + 10.0))]
}

fn rational_exact_derivative(t: f64) -> [f64; 2] {
    let s = t + 10.0;
    [10.0 / (s * s), -10.0 * (t - 10.0) / (s * s * s)]
}

#[test]
fn rational_problem_right_hand_side_matches_the_exact_solution() {
    for i in 0..=40 {
        let t = 5.0 + 0.1 * i as f64;
        let y = rational_exact(t);
        let mut dy = [0.0; 2];
        rational(t, &y, &[], &mut dy);
        let want = rational_exact_derivative(t);
        // Central difference of the exact solution as an independent check of the derivative.
        let h = 1e-5;
        let (yp, ym) = (rational_exact(t + h), rational_exact(t - h));
        for j in 0..2 {
            assert!((dy[j] - want[j]).abs() <= 1e-14, "t = {t}, j = {j}: {} vs {}", dy[j], want[j]);
            let fd = (yp[j] - ym[j]) / (2.0 * h);
            assert!((fd - want[j]).abs() <= 1e-9, "t = {t}, j = {j}: fd {fd} vs {}", want[j]);
        }
    }
}

#[test]
fn dopri5_solves_the_rational_problem_with_dense_output() {
    let (rtol, atol) = (1e-8, 1e-10);
    let mut p = Ode::<4>::single(2, rational, &[1.0 / 3.0, 2.0 / 9.0], &[]);
    p.queries = (0..50).map(|i| 5.0 + 4.0 * (i as f64 + 0.5) / 50.0).collect();
    p.run(&SolveOptions::dopri5(5.0, 9.0, rtol, atol));
    let o = p.outcome(0);
    assert_eq!(o.status, Status::Ok);
    assert_eq!(o.t_end, 9.0);
    assert_eq!(o.nfev, 2 + 6 * (o.steps + o.rejected), "initial eval + Hairer trial + 6 per attempt");
    let exact = rational_exact(9.0);
    let y = p.y_end(0);
    let mut worst = 0.0f64;
    for j in 0..2 {
        let e = (y[j] - exact[j]).abs() / (atol + rtol * exact[j].abs());
        worst = worst.max(e);
    }
    println!("rational: {o:?}, final error {worst:.3} × (atol + rtol|y|)");
    assert!(o.steps > 5 && o.steps < 200, "{o:?}");
    assert!(worst < 5.0, "final error {worst} × tolerance");

    // SciPy 1.17.1, solve_ivp(fun_rational, [5, 9], [1/3, 2/9], method='RK45', rtol=1e-8,
    // atol=1e-10) takes the same steps: nfev = 44, t = these. (Not bitwise: the error estimate
    // Σ e_j k_j ≈ 4e-12 cancels k_j ≈ 1e-2, so its summation order shows at 1e-8 relative in
    // the step-size factors, and the step times agree to about 1e-10.)
    const SCIPY_T: [f64; 8] = [
        5.0, 5.01578483222686, 5.173633154495459, 5.93961379505376, 6.7389573443825554,
        7.5796754777805475, 8.462869875544438, 9.0,
    ];
    assert_eq!(o.nfev, 44);
    let ts: Vec<f64> = p.steps[0].iter().map(|s| s.0).chain([o.t_end]).collect();
    assert_eq!(ts.len(), SCIPY_T.len());
    for (a, b) in ts.iter().zip(SCIPY_T) {
        assert!((a - b).abs() <= 1e-9 * b, "step times {ts:?} vs SciPy {SCIPY_T:?}");
    }
    for (a, b) in y.iter().zip([0.4736842107937028, 0.24930747961981567]) {
        assert!((a - b).abs() <= 1e-15, "y(9) = {y:?} vs SciPy");
    }

    // Steps tile [5, 9] without gaps, and the interpolant is continuous across them.
    let steps = &p.steps[0];
    assert_eq!(steps.len() as u64, o.steps);
    assert_eq!(steps[0].0, 5.0);
    for w in steps.windows(2) {
        let (t0, h0, _, end0) = &w[0];
        let (t1, _, start1, _) = &w[1];
        assert_eq!(t0 + h0, *t1, "steps must be contiguous");
        for j in 0..2 {
            assert!((end0[j] - start1[j]).abs() <= 4.0 * f64::EPSILON * start1[j].abs(), "{end0:?} vs {start1:?}");
        }
    }
    let (tl, hl, _, endl) = steps.last().unwrap();
    assert!((tl + hl - 9.0).abs() <= 1e-12);
    for j in 0..2 {
        assert!((endl[j] - y[j]).abs() <= 4.0 * f64::EPSILON * y[j].abs());
    }
    // Every step's interpolant at θ = 0 is exactly the step's starting state.
    for (t, _, start, _) in steps.iter().skip(1) {
        let ex = rational_exact(*t);
        for j in 0..2 {
            assert!((start[j] - ex[j]).abs() <= 10.0 * (atol + rtol * ex[j].abs()));
        }
    }

    // Dense output at 50 points strictly inside steps.
    let dense = &p.dense[0];
    assert_eq!(dense.len(), 50, "every query falls in exactly one step");
    let mut worst_dense = 0.0f64;
    for (q, v) in dense {
        let ex = rational_exact(*q);
        for j in 0..2 {
            let e = (v[j] - ex[j]).abs() / (atol + rtol * ex[j].abs());
            worst_dense = worst_dense.max(e);
        }
    }
    println!("rational: dense output error {worst_dense:.3} × (atol + rtol|y|)");
    assert!(worst_dense < 10.0, "dense output error {worst_dense} × tolerance");
}

#[test]
fn rk4_is_fourth_order_on_the_rational_problem() {
    let mut errors = Vec::new();
    for k in 0..4 {
        let dt = 0.4 / 2f64.powi(k);
        let mut p = Ode::<2>::single(2, rational, &[1.0 / 3.0, 2.0 / 9.0], &[]);
        p.run(&fixed(&RK4, 5.0, 9.0, dt));
        assert_eq!(p.outcome(0).status, Status::Ok);
        let ex = rational_exact(9.0);
        let y = p.y_end(0);
        errors.push((y[0] - ex[0]).abs().max((y[1] - ex[1]).abs()));
    }
    let orders = observed_orders(&errors);
    println!("rk4 rational errors {}, observed orders {orders:.4?}", fmt_e(&errors));
    for q in orders {
        assert!((3.8..=4.2).contains(&q), "observed order {q}");
    }
}

/// y' = f(t) for a polynomial f (coefficients in p, lowest degree first).
fn quadrature(t: f64, _y: &[f64], p: &[f64], dy: &mut [f64]) -> Option<Status> {
    dy[0] = p.iter().rev().fold(0.0, |acc, c| acc * t + c);
    None
}

#[test]
fn dense_output_reproduces_polynomials_of_its_order() {
    // DOPRI5's continuous extension has order 4: exact for y' = cubic. RK4's Hermite cubic is
    // exact for y' = quadratic (y cubic); its steps (Simpson's rule) for cubics.
    let cases: [(&'static Tableau, Vec<f64>, SolveOptions); 2] = [
        (&DOPRI5, vec![-1.0, 2.0, -3.0, 4.0], SolveOptions::dopri5(0.0, 2.0, 1e-3, 1e-3)),
        (&RK4, vec![1.0, -2.0, 3.0], fixed(&RK4, 0.0, 2.0, 0.3)),
    ];
    for (tab, coef, opts) in cases {
        let mut p = Ode::<4>::single(1, quadrature, &[0.0], &coef);
        p.queries = (0..97).map(|i| 2.0 * i as f64 / 97.0).collect();
        p.run(&opts);
        let o = p.outcome(0);
        assert_eq!(o.status, Status::Ok, "{}", tab.name);
        let exact = |t: f64| coef.iter().enumerate().map(|(k, c)| c * t.powi(k as i32 + 1) / (k + 1) as f64).sum::<f64>();
        assert!((p.y_end(0)[0] - exact(2.0)).abs() <= 1e-13, "{}: {}", tab.name, p.y_end(0)[0]);
        assert_eq!(p.dense[0].len(), 97);
        for (q, v) in &p.dense[0] {
            assert!((v[0] - exact(*q)).abs() <= 1e-13, "{} at {q}: {} vs {}", tab.name, v[0], exact(*q));
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The Arenstorf orbit (Hairer, Nørsett & Wanner I, §II.0, eq. (0.1)).

const MU: f64 = 0.012277471;
// The digits of Hairer, Nørsett & Wanner, beyond double precision.
#[allow(clippy::excessive_precision)]
const ARENSTORF_T: f64 = 17.065_216_560_157_962_558_891_720_624_9;
#[allow(clippy::excessive_precision)]
const ARENSTORF_Y0: [f64; 4] = [0.994, 0.0, 0.0, -2.001_585_106_379_082_522_405_378_622_24];

/// State (y1, y2, y1', y2').
fn arenstorf(_t: f64, y: &[f64], _p: &[f64], dy: &mut [f64]) -> Option<Status> {
    let mup = 1.0 - MU;
    let (y1, y2, v1, v2) = (y[0], y[1], y[2], y[3]);
    let d1 = ((y1 + MU).powi(2) + y2 * y2).powf(1.5);
    let d2 = ((y1 - mup).powi(2) + y2 * y2).powf(1.5);
    dy[0] = v1;
    dy[1] = v2;
    dy[2] = y1 + 2.0 * v2 - mup * (y1 + MU) / d1 - MU * (y1 - mup) / d2;
    dy[3] = y2 - 2.0 * v1 - mup * y2 / d1 - MU * y2 / d2;
    None
}

fn closure_error(y: &[f64]) -> f64 {
    y.iter().zip(ARENSTORF_Y0).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
}

#[test]
fn dopri5_closes_the_arenstorf_orbit() {
    let mut p = Ode::<4>::single(4, arenstorf, &ARENSTORF_Y0, &[]);
    p.queries = vec![ARENSTORF_T / 2.0];
    p.run(&SolveOptions::dopri5(0.0, ARENSTORF_T, 1e-10, 1e-10));
    let o = p.outcome(0);
    assert_eq!(o.status, Status::Ok);
    let err = closure_error(p.y_end(0));
    println!("arenstorf dopri5 rtol = atol = 1e-10: |y(T) − y0| = {err:.3e}, {o:?}");
    assert!(err < 1e-5, "closure error {err:e}");
    // SciPy 1.17.1's RK45 with the same tolerances: 794 steps, nfev = 4772, closure error
    // 3.48696e-6. The same controller gives the same steps.
    assert_eq!((o.steps, o.nfev), (794, 4772), "{o:?}");
    assert!((err - 3.48696e-6).abs() < 1e-3 * err, "closure error {err:e}");
    // The orbit is symmetric about the y1 axis: half way round it crosses the axis at a right
    // angle, y2 = y1' = 0 (on the far loop, y1 < −1). Checked with the dense output at T/2.
    let min_y1 = p.steps[0].iter().map(|s| s.2[0]).fold(f64::INFINITY, f64::min);
    assert!(min_y1 < -1.0, "min y1 = {min_y1}");
    assert_eq!(p.dense[0].len(), 1);
    let half = &p.dense[0][0].1;
    println!("arenstorf dopri5 at T/2: y = {half:?}");
    assert!(half[1].abs() < 1e-7 && half[2].abs() < 1e-7, "y(T/2) = {half:?}");
    assert!(half[0] < -1.0);
}

#[test]
fn rk4_closes_the_arenstorf_orbit_with_a_fine_fixed_step() {
    // The close approaches to the moon dominate the error; with 50 000 to 200 000 steps RK4 is
    // in its asymptotic range, and the closure error falls 16-fold per halving.
    let mut errors = Vec::new();
    for n in [50_000.0, 100_000.0, 200_000.0] {
        let mut p = Ode::<1>::single(4, arenstorf, &ARENSTORF_Y0, &[]);
        p.run(&SolveOptions { max_steps: 1_000_000, ..fixed(&RK4, 0.0, ARENSTORF_T, ARENSTORF_T / n) });
        let o = p.outcome(0);
        assert_eq!(o.status, Status::Ok);
        assert!((o.steps as f64 - n).abs() <= 1.0, "{o:?}");
        errors.push(closure_error(p.y_end(0)));
    }
    let orders = observed_orders(&errors);
    println!("arenstorf rk4 dt = T/5e4, T/1e5, T/2e5: |y(T) − y0| = {}, observed orders {orders:.4?}", fmt_e(&errors));
    assert!(errors[1] < 1e-3, "closure error {:e} with dt = T/1e5", errors[1]);
    for q in orders {
        assert!((3.8..=4.2).contains(&q), "observed order {q}");
    }
}

// ---------------------------------------------------------------------------------------------
// Lanes are independent

/// Van der Pol, μ = p[0]: y1' = y2, y2' = μ(1 − y1²)y2 − y1.
fn van_der_pol(_t: f64, y: &[f64], p: &[f64], dy: &mut [f64]) -> Option<Status> {
    dy[0] = y[1];
    dy[1] = p[0] * (1.0 - y[0] * y[0]) * y[1] - y[0];
    None
}

type Record = (Outcome, Vec<u64>, Vec<(u64, u64)>);

fn records<const L: usize>(p: &Ode<L>, samples: std::ops::Range<usize>) -> Vec<Record> {
    samples
        .map(|s| {
            assert_eq!(p.finished[s], 1, "sample {s} finished once");
            let (o, y) = p.result[s].clone().unwrap();
            let steps = p.steps[s].iter().map(|(t, h, _, _)| (t.to_bits(), h.to_bits())).collect();
            (o, y.iter().map(|v| v.to_bits()).collect(), steps)
        })
        .collect()
}

fn vdp_samples() -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    // μ from 0.1 to 1000; the stiff ones run into the step limit, so lanes finish at very
    // different times and are reloaded out of step with each other.
    let mus = [0.1, 1.0, 1000.0, 2.0, 0.5, 5000.0, 5.0, 0.0, 3.0];
    let y0 = (0..mus.len()).map(|i| vec![2.0 - 0.1 * i as f64, 0.3 * i as f64 - 1.0]).collect();
    let params = mus.iter().map(|&m| vec![m]).collect();
    (y0, params)
}

fn independence_for(opts: &SolveOptions) -> Vec<Status> {
    let (y0, params) = vdp_samples();
    let n = y0.len();
    let mut four = Ode::<4>::new(2, van_der_pol, y0.clone(), params.clone());
    run_lanes(&mut four, 0..n, opts, &Control::new());
    let reference = records(&four, 0..n);

    let mut one = Ode::<1>::new(2, van_der_pol, y0.clone(), params.clone());
    run_lanes(&mut one, 0..n, opts, &Control::new());
    assert_eq!(records(&one, 0..n), reference, "1 lane vs 4 lanes");

    let mut eight = Ode::<8>::new(2, van_der_pol, y0.clone(), params.clone());
    run_lanes(&mut eight, 3..n, opts, &Control::new());
    assert_eq!(records(&eight, 3..n), reference[3..], "8 lanes on samples 3.. vs 4 lanes");
    assert!(eight.finished[..3].iter().all(|&c| c == 0));

    for s in 0..n {
        let mut alone = Ode::<4>::new(2, van_der_pol, y0.clone(), params.clone());
        run_lanes(&mut alone, s..s + 1, opts, &Control::new());
        assert_eq!(records(&alone, s..s + 1)[0], reference[s], "sample {s} alone on 4 lanes");
        let mut alone1 = Ode::<1>::new(2, van_der_pol, y0.clone(), params.clone());
        run_lanes(&mut alone1, s..s + 1, opts, &Control::new());
        assert_eq!(records(&alone1, s..s + 1)[0], reference[s], "sample {s} alone on 1 lane");
        // On a single lane with a single sample, every call of eval is charged to it.
        assert_eq!(alone1.eval_calls, reference[s].0.nfev, "sample {s}");
    }
    reference.iter().map(|r| r.0.status).collect()
}

#[test]
fn lanes_do_not_influence_each_other_adaptive() {
    let opts = SolveOptions {
        max_steps: 3000,
        ..SolveOptions::dopri5(0.0, 20.0, 1e-7, 1e-9)
    };
    let status = independence_for(&opts);
    // μ = 1000 and 5000 are stiff: an explicit method needs far more than 3000 steps.
    assert_eq!(status[2], Status::StepLimit);
    assert_eq!(status[5], Status::StepLimit);
    for s in [0, 1, 3, 4, 6, 7, 8] {
        assert_eq!(status[s], Status::Ok, "sample {s}");
    }
}

#[test]
fn lanes_do_not_influence_each_other_fixed_step() {
    // dt = 0.01 is unstable for μ = 1000 and 5000: those diverge, the others finish.
    let opts = fixed(&RK4, 0.0, 5.0, 0.01);
    let status = independence_for(&opts);
    assert_eq!(status[2], Status::Diverged);
    assert_eq!(status[5], Status::Diverged);
    for s in [0, 1, 3, 4, 6, 7, 8] {
        assert_eq!(status[s], Status::Ok, "sample {s}");
    }
}

#[test]
fn linear_decay_per_lane_parameters() {
    // y' = λ y with λ from −3 to 3: each lane must see its own λ.
    let lambdas: Vec<f64> = (0..9).map(|i| -3.0 + 0.75 * i as f64).collect();
    let mut p = Ode::<4>::new(
        1,
        decay,
        vec![vec![1.0]; 9],
        lambdas.iter().map(|&l| vec![l]).collect(),
    );
    p.run(&SolveOptions::dopri5(0.0, 1.0, 1e-10, 1e-12));
    for (s, &l) in lambdas.iter().enumerate() {
        assert_eq!(p.outcome(s).status, Status::Ok);
        let e = (p.y_end(s)[0] - l.exp()).abs() / l.exp();
        assert!(e < 1e-8, "λ = {l}: rel. error {e:e}");
    }
}

// ---------------------------------------------------------------------------------------------
// How trajectories end

fn blow_up(_t: f64, y: &[f64], _p: &[f64], dy: &mut [f64]) -> Option<Status> {
    dy[0] = y[0] * y[0];
    None
}

/// Accepted steps of `p`'s sample `s` shorter than the documented floor max(min_step,
/// 10 ulp(t)), and those that did not advance t at all.
fn steps_below_floor<const L: usize>(p: &Ode<L>, s: usize, min_step: f64) -> (usize, usize) {
    let floor = |t: f64| min_step.max(10.0 * (f64::from_bits(t.abs().to_bits() + 1) - t.abs()));
    let st = &p.steps[s];
    let below = st.iter().filter(|(t, h, _, _)| *h < floor(*t)).count();
    let stuck = st.iter().filter(|(t, h, _, _)| t + h == *t).count();
    (below, stuck)
}

#[test]
fn finite_time_blow_up_ends_the_trajectory_near_the_singularity() {
    // y' = y², y(0) = 1: y = 1/(1 − t), singular at t = 1. A relative error δ in y moves the
    // singularity of the computed solution, 1/(c − t) with c = t + 1/y, by about δ, so the
    // computed blow-up time is within a small multiple of rtol of 1 (on either side).
    let rtol = 1e-6;
    let mut p = Ode::<4>::single(1, blow_up, &[1.0], &[]);
    p.run(&SolveOptions::dopri5(0.0, 2.0, rtol, 1e-9));
    let o = p.outcome(0);
    let y = p.y_end(0)[0];
    println!("y' = y², rtol = {rtol:e}: {o:?}, y_end = {y:e}, t_end − 1 = {:e}", o.t_end - 1.0);
    assert!((o.t_end - 1.0).abs() < 1e-3, "{o:?}");
    assert!((o.t_end - 1.0).abs() < 10.0 * rtol, "{o:?}");
    // The state stays finite: the error norm is relative to |y|, so steps keep being accepted
    // as y grows, until the step falls below 10 ulp of t. The singularity of the computed
    // solution is then 1/y away.
    assert!(y.is_finite() && y > 1e10, "y_end = {y:e}");
    assert!(o.rejected > 0);
    assert_eq!(o.status, BLOW_UP_STATUS, "{o:?}");
    assert_eq!(steps_below_floor(&p, 0, 0.0), (0, 0));
    // SciPy 1.17.1's RK45 stops the same way ("Required step size is less than spacing between
    // numbers") at t = 1.0000002858952541 after 213 steps and 2552 evaluations.
    assert_eq!((o.steps, o.nfev), (213, 2552), "{o:?}");
    assert!((o.t_end - 1.0000002858952541).abs() < 1e-15, "{o:?}");
}

/// What the engine reports for y' = y² (see the test above): the error norm stays finite
/// (y ≈ 1e14 at the end, far from overflow), so the rejections that end the trajectory are
/// ordinary ones and the cause is the step underflow, not a non-finite state.
const BLOW_UP_STATUS: Status = Status::StepUnderflow;

#[test]
fn accepted_steps_never_fall_below_the_step_floor() {
    // SolveOptions::min_step: "Smallest step before a trajectory ends with StepUnderflow;
    // the floor is always 10 ulp of t." SciPy's RK45 checks it before every attempt: for
    // rtol = 1e-10 it stops after 1306 steps at t = 0.9999999999839899, y = 2.3e13
    // ("Required step size is less than spacing between numbers").
    let mut problems = Vec::new();
    for (rtol, atol, min_step) in [(1e-6, 1e-9, 0.0), (1e-10, 1e-12, 0.0), (1e-12, 1e-14, 0.0), (1e-8, 1e-10, 1e-4)] {
        let mut p = Ode::<4>::single(1, blow_up, &[1.0], &[]);
        p.run(&SolveOptions { min_step, ..SolveOptions::dopri5(0.0, 2.0, rtol, atol) });
        let o = p.outcome(0);
        let y = p.y_end(0)[0];
        let (below, stuck) = steps_below_floor(&p, 0, min_step);
        let case = format!(
            "rtol = {rtol:e}, min_step = {min_step:e}: {o:?}, y_end = {y:e}, {below} accepted steps \
             below the floor, {stuck} with t + h == t"
        );
        println!("y' = y², {case}");
        // t cannot come closer to the singularity than about the last step: y ≲ 1/floor. The
        // step is a fraction (≈ rtol^(1/5)) of the distance to the singularity, so a user
        // floor of 1e-4 stops a few 1e-3 before it.
        let t_tol = if min_step > 0.0 { 0.05 } else { 10.0 * rtol };
        let ok = below == 0
            && stuck == 0
            && o.status == Status::StepUnderflow
            && y.is_finite()
            && y < 1e17
            && (o.t_end - 1.0).abs() < t_tol;
        if !ok {
            problems.push(case);
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}

#[test]
fn step_limit_counts_attempted_steps() {
    let mut p = Ode::<4>::single(2, van_der_pol, &[2.0, 0.0], &[1.0]);
    p.run(&SolveOptions {
        max_steps: 5,
        ..SolveOptions::dopri5(0.0, 100.0, 1e-8, 1e-10)
    });
    let o = p.outcome(0);
    assert_eq!(o.status, Status::StepLimit);
    assert_eq!(o.steps + o.rejected, 5, "{o:?}");
    assert!(o.t_end > 0.0 && o.t_end < 100.0);
    // Fixed step: exactly 5 steps.
    let mut p = Ode::<2>::single(2, van_der_pol, &[2.0, 0.0], &[1.0]);
    p.run(&SolveOptions { max_steps: 5, ..fixed(&RK4, 0.0, 100.0, 0.125) });
    let o = p.outcome(0);
    assert_eq!(o.status, Status::StepLimit);
    assert_eq!(o.steps, 5);
    assert_eq!(o.t_end, 0.625);
    // A limit that is not reached changes nothing.
    let mut p = Ode::<2>::single(2, van_der_pol, &[2.0, 0.0], &[1.0]);
    p.run(&SolveOptions { max_steps: 800, ..fixed(&RK4, 0.0, 100.0, 0.125) });
    assert_eq!(p.outcome(0).status, Status::Ok);
    assert_eq!(p.outcome(0).steps, 800);
    assert_eq!(DEFAULT_MAX_STEPS, SolveOptions::dopri5(0.0, 1.0, 1e-6, 1e-6).max_steps);
}

/// y' = 1 (y = t); the evaluation fails with a singular β once y exceeds p[0].
fn ramp_with_singularity(_t: f64, y: &[f64], p: &[f64], dy: &mut [f64]) -> Option<Status> {
    dy[0] = 1.0;
    if y[0] > p[0] {
        Some(Status::SingularBeta)
    } else {
        None
    }
}

#[test]
fn a_failed_evaluation_ends_only_its_own_lane() {
    let thresholds = [0.55, 10.0, 10.0, 0.3, 10.0, 10.0, 0.8];
    let mk = || {
        Ode::<4>::new(
            1,
            ramp_with_singularity,
            vec![vec![0.0]; thresholds.len()],
            thresholds.iter().map(|&t| vec![t]).collect(),
        )
    };
    // Adaptive: steps into the failing region are rejected and shrink until they underflow;
    // the trajectory ends with the cause of the rejections, right at the threshold.
    let mut p = mk();
    p.run(&SolveOptions::dopri5(0.0, 1.0, 1e-6, 1e-9));
    for (s, &thr) in thresholds.iter().enumerate() {
        let o = p.outcome(s);
        if thr < 1.0 {
            assert_eq!(o.status, Status::SingularBeta, "sample {s}: {o:?}");
            assert!(o.t_end <= thr && thr - o.t_end < 1e-12, "sample {s}: {o:?}");
            assert!(p.y_end(s)[0] <= thr);
            assert!(o.rejected > 0);
        } else {
            assert_eq!(o.status, Status::Ok, "sample {s}: {o:?}");
            assert_eq!(o.t_end, 1.0);
            assert!((p.y_end(s)[0] - 1.0).abs() < 1e-14);
        }
    }
    // Fixed step: the first failing step ends the trajectory at its start.
    let mut p = mk();
    p.run(&fixed(&RK4, 0.0, 1.0, 0.125));
    for (s, &thr) in thresholds.iter().enumerate() {
        let o = p.outcome(s);
        if thr < 1.0 {
            assert_eq!(o.status, Status::SingularBeta, "sample {s}: {o:?}");
            // The step from t fails when t + h > thr (its last stages reach y = t + h): the
            // trajectory stops at the first multiple of h above thr − h.
            let want = (thr / 0.125).floor() * 0.125;
            assert_eq!(o.t_end, want, "sample {s}: {o:?}");
            assert!((p.y_end(s)[0] - want).abs() <= 1e-15, "sample {s}: y = {}", p.y_end(s)[0]);
        } else {
            assert_eq!(o.status, Status::Ok, "sample {s}: {o:?}");
        }
    }
}

fn nan_above(_t: f64, y: &[f64], p: &[f64], dy: &mut [f64]) -> Option<Status> {
    dy[0] = if y[0] > p[0] { f64::NAN } else { 1.0 };
    None
}

#[test]
fn non_finite_values_end_a_trajectory_as_diverged() {
    // Adaptive: a NaN derivative makes the error norm NaN: rejected as diverged until the
    // step underflows.
    let mut p = Ode::<4>::new(1, nan_above, vec![vec![0.0]; 2], vec![vec![0.5], vec![10.0]]);
    p.run(&SolveOptions::dopri5(0.0, 1.0, 1e-6, 1e-9));
    let o = p.outcome(0);
    assert_eq!(o.status, Status::Diverged, "{o:?}");
    assert!(o.t_end <= 0.5 && 0.5 - o.t_end < 1e-12, "{o:?}");
    assert!(p.y_end(0)[0].is_finite());
    assert_eq!(p.outcome(1).status, Status::Ok);
    // A non-finite initial state ends at once, after the one initial evaluation.
    let mut p = Ode::<4>::new(1, decay, vec![vec![f64::NAN], vec![1.0], vec![f64::INFINITY]], vec![vec![-1.0]; 3]);
    p.run(&SolveOptions::dopri5(0.0, 1.0, 1e-6, 1e-9));
    for s in [0, 2] {
        let o = p.outcome(s);
        assert_eq!(o.status, Status::Diverged);
        assert_eq!((o.t_end, o.steps, o.rejected, o.nfev), (0.0, 0, 0, 1));
    }
    assert_eq!(p.outcome(1).status, Status::Ok);
    // Fixed step: nothing rejects a step, so the step from 0.25 (whose stages reach y > 0.3)
    // is taken, and its non-finite result ends the trajectory at the step's end, t = 0.375.
    let mut p = Ode::<1>::single(1, nan_above, &[0.0], &[0.3]);
    p.run(&fixed(&RK4, 0.0, 1.0, 0.125));
    let o = p.outcome(0);
    assert_eq!(o.status, Status::Diverged, "{o:?}");
    assert_eq!((o.t_end, o.steps), (0.375, 3), "{o:?}");
    assert!(p.y_end(0)[0].is_nan());
}

#[test]
fn observe_sees_every_accepted_point_and_can_end_a_trajectory() {
    // y' = y from y0 = 1, 30 and 2: observation stops the first when y > 10 (at the first
    // accepted point past ln 10), the second at once, and lets the third (λ = −1) finish.
    let mut p = Ode::<4>::new(1, decay, vec![vec![1.0], vec![30.0], vec![2.0]], vec![vec![1.0], vec![1.0], vec![-1.0]]);
    p.observe_limit = Some(10.0);
    p.run(&fixed(&RK4, 0.0, 5.0, 0.125));
    let o = p.outcome(0);
    assert_eq!(o.status, Status::Diverged, "{o:?}");
    // e^t > 10 first at t = 2.375 (e^2.25 = 9.49, e^2.375 = 10.75).
    assert_eq!((o.t_end, o.steps), (2.375, 19), "{o:?}");
    assert!(p.y_end(0)[0] > 10.0);
    let obs = &p.observed[0];
    assert_eq!(obs.len(), 20, "the initial point and every accepted point");
    for (k, (t, y)) in obs.iter().enumerate() {
        assert_eq!(*t, 0.125 * k as f64);
        assert!((y - t.exp()).abs() < 1e-5 * t.exp(), "{t}: {y}");
    }
    let o = p.outcome(1);
    assert_eq!((o.status, o.t_end, o.steps, o.nfev), (Status::Diverged, 0.0, 0, 1));
    assert_eq!(p.observed[1], vec![(0.0, 30.0)]);
    let o = p.outcome(2);
    assert_eq!((o.status, o.t_end, o.steps), (Status::Ok, 5.0, 40));
    assert_eq!(p.observed[2].len(), 41);
}

#[test]
fn first_step_and_max_step_are_honoured() {
    let opts = SolveOptions { first_step: Some(1e-3), max_step: 0.01, ..SolveOptions::dopri5(0.0, 1.0, 1e-6, 1e-9) };
    let mut p = Ode::<4>::single(1, decay, &[1.0], &[-1.0]);
    p.run(&opts);
    let o = p.outcome(0);
    assert_eq!(o.status, Status::Ok);
    assert_eq!(o.rejected, 0, "{o:?}");
    let steps = &p.steps[0];
    assert_eq!(steps[0].1, 1e-3, "the first step is first_step");
    assert!(steps.iter().all(|s| s.1 <= 0.01), "no step above max_step");
    assert!(o.steps >= 100);
    // No starting-step heuristic: one initial evaluation and 6 per attempted step.
    assert_eq!(o.nfev, 1 + 6 * o.steps);
    assert!((p.y_end(0)[0] - (-1.0f64).exp()).abs() < 1e-7);
}

#[test]
fn cancelled_before_the_run_every_sample_is_reported_once() {
    let (y0, params) = vdp_samples();
    let n = y0.len();
    let ctl = Control::new();
    ctl.cancel();
    let mut p = Ode::<4>::new(2, van_der_pol, y0, params);
    run_lanes(&mut p, 0..n, &SolveOptions::dopri5(0.0, 1.0, 1e-6, 1e-9), &ctl);
    // Nothing finished: every sample, loaded on a lane or not, is skipped (NaN metrics in a
    // sweep), never reported with partial integrals.
    for s in 0..n {
        assert_eq!((p.finished[s], p.skipped[s]), (0, 1), "sample {s}");
    }
    assert_eq!(ctl.done(), n);
    assert_eq!(p.steps.iter().map(Vec::len).sum::<usize>(), 0, "no step was taken");
}

#[test]
fn cancelled_during_the_run_unfinished_samples_are_cancelled() {
    let (y0, params) = vdp_samples();
    let n = y0.len();
    let ctl = Arc::new(Control::new());
    let mut p = Ode::<4>::new(2, van_der_pol, y0.clone(), params.clone());
    p.cancel_after = Some((2, ctl.clone()));
    let opts = SolveOptions { max_steps: 3000, ..SolveOptions::dopri5(0.0, 20.0, 1e-7, 1e-9) };
    run_lanes(&mut p, 0..n, &opts, &ctl);
    assert!(ctl.is_cancelled());
    assert_eq!(ctl.done(), n);
    let mut full = Ode::<4>::new(2, van_der_pol, y0, params);
    full.run(&opts);
    let mut done = 0;
    for s in 0..n {
        assert_eq!(p.finished[s] + p.skipped[s], 1, "sample {s}");
        if p.finished[s] == 1 {
            // Finished before the cancellation: the same result as without it.
            done += 1;
            let o = p.outcome(s);
            assert_ne!(o.status, Status::Cancelled);
            assert_eq!(o, full.outcome(s));
            assert_eq!(p.y_end(s), full.y_end(s));
        }
    }
    // At least the two that triggered the cancel finished normally (lanes finishing later in
    // the same pass may too); the lanes still running and the samples never started are
    // skipped, so that no partial integral is reported as a result.
    assert!(done >= 2, "{done} finished");
    assert!(p.skipped.iter().sum::<u32>() as usize >= n - done, "unfinished samples are skipped");
    assert!(done < n, "the cancel stopped the run early");
}

// ---------------------------------------------------------------------------------------------
// Option validation

#[test]
fn validate_rejects_bad_options() {
    let good = SolveOptions::dopri5(0.0, 1.0, 1e-6, 1e-9);
    assert!(good.validate(3).is_ok());
    assert!(SolveOptions::rk4(0.0, 1.0, 0.1).validate(3).is_ok());
    assert!(SolveOptions { rtol: vec![1e-6; 3], atol: vec![1e-9; 3], ..good.clone() }.validate(3).is_ok());

    let bad: Vec<(&str, SolveOptions)> = vec![
        ("t_final = t0", SolveOptions { t_final: 0.0, ..good.clone() }),
        ("t_final < t0", SolveOptions { t_final: -1.0, ..good.clone() }),
        ("t0 NaN", SolveOptions { t0: f64::NAN, ..good.clone() }),
        ("t_final NaN", SolveOptions { t_final: f64::NAN, ..good.clone() }),
        ("t_final inf", SolveOptions { t_final: f64::INFINITY, ..good.clone() }),
        ("rtol 0", SolveOptions { rtol: vec![0.0], ..good.clone() }),
        ("rtol < 0", SolveOptions { rtol: vec![-1e-6], ..good.clone() }),
        ("rtol NaN", SolveOptions { rtol: vec![f64::NAN], ..good.clone() }),
        ("atol 0", SolveOptions { atol: vec![0.0], ..good.clone() }),
        ("atol < 0", SolveOptions { atol: vec![-1e-9], ..good.clone() }),
        ("atol NaN", SolveOptions { atol: vec![f64::NAN], ..good.clone() }),
        ("atol inf", SolveOptions { atol: vec![f64::INFINITY], ..good.clone() }),
        ("one bad entry", SolveOptions { atol: vec![1e-9, 0.0, 1e-9], ..good.clone() }),
        ("rtol length 2", SolveOptions { rtol: vec![1e-6; 2], ..good.clone() }),
        ("atol length 4", SolveOptions { atol: vec![1e-9; 4], ..good.clone() }),
        ("rtol empty", SolveOptions { rtol: vec![], ..good.clone() }),
        ("first_step 0", SolveOptions { first_step: Some(0.0), ..good.clone() }),
        ("first_step NaN", SolveOptions { first_step: Some(f64::NAN), ..good.clone() }),
        ("rk4 without dt", SolveOptions { dt: None, ..SolveOptions::rk4(0.0, 1.0, 0.1) }),
        ("rk4 dt 0", SolveOptions { dt: Some(0.0), ..SolveOptions::rk4(0.0, 1.0, 0.1) }),
        ("rk4 dt NaN", SolveOptions { dt: Some(f64::NAN), ..SolveOptions::rk4(0.0, 1.0, 0.1) }),
        ("rk4 dt < 0", SolveOptions { dt: Some(-0.1), ..SolveOptions::rk4(0.0, 1.0, 0.1) }),
        ("min_step < 0", SolveOptions { min_step: -1.0, ..good.clone() }),
        ("min_step NaN", SolveOptions { min_step: f64::NAN, ..good.clone() }),
        ("max_step 0", SolveOptions { max_step: 0.0, ..good.clone() }),
        ("max_step NaN", SolveOptions { max_step: f64::NAN, ..good.clone() }),
        ("max_steps 0", SolveOptions { max_steps: 0, ..good.clone() }),
        ("rk4 max_steps 0", SolveOptions { max_steps: 0, ..SolveOptions::rk4(0.0, 1.0, 0.1) }),
    ];
    for (what, o) in bad {
        match o.validate(3) {
            Err(robustiol_core::Error::Input(msg)) => assert!(!msg.is_empty(), "{what}"),
            other => panic!("{what}: expected an input error, got {other:?}"),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Tableaus of any size

const B4H: [f64; 4] = [1.0 / 12.0, 1.0 / 6.0, 1.0 / 6.0, 1.0 / 12.0];

/// Two RK4 steps of h/2 written as one 8-stage method of step h (more stages than the engine
/// once allowed): the second half's stages start from y + (h/2) Σ b_j k_j.
static RK4_TWICE: Tableau = Tableau {
    name: "rk4-twice",
    reference: "two half steps of Kutta (1901)",
    c: &[0.0, 0.25, 0.25, 0.5, 0.5, 0.75, 0.75, 1.0],
    a: &[
        &[],
        &[0.25],
        &[0.0, 0.25],
        &[0.0, 0.0, 0.5],
        &B4H,
        &[B4H[0], B4H[1], B4H[2], B4H[3], 0.25],
        &[B4H[0], B4H[1], B4H[2], B4H[3], 0.0, 0.25],
        &[B4H[0], B4H[1], B4H[2], B4H[3], 0.0, 0.0, 0.5],
    ],
    b: &[B4H[0], B4H[1], B4H[2], B4H[3], B4H[0], B4H[1], B4H[2], B4H[3]],
    e: &[],
    // The cubic Hermite interpolant, as RK4's: row j = b_j (3θ² − 2θ³) + [j = 0](θ − 2θ² + θ³).
    p: &[
        [1.0, -2.0 + 3.0 * B4H[0], 1.0 - 2.0 * B4H[0], 0.0],
        [0.0, 3.0 * B4H[1], -2.0 * B4H[1], 0.0],
        [0.0, 3.0 * B4H[2], -2.0 * B4H[2], 0.0],
        [0.0, 3.0 * B4H[3], -2.0 * B4H[3], 0.0],
        [0.0, 3.0 * B4H[0], -2.0 * B4H[0], 0.0],
        [0.0, 3.0 * B4H[1], -2.0 * B4H[1], 0.0],
        [0.0, 3.0 * B4H[2], -2.0 * B4H[2], 0.0],
        [0.0, 3.0 * B4H[3], -2.0 * B4H[3], 0.0],
        [0.0, -1.0, 1.0, 0.0],
    ],
    order: 4,
    error_order: 0,
};

#[test]
fn a_tableau_of_eight_stages_integrates_as_its_parts() {
    assert_eq!(RK4_TWICE.check(), Ok(()));
    assert_eq!(RK4_TWICE.stages(), 8);
    for (i, row) in RK4_TWICE.a.iter().enumerate() {
        assert!((row.iter().sum::<f64>() - RK4_TWICE.c[i]).abs() <= 1e-15, "row {i}");
    }
    let mut w = [0.0; 9];
    RK4_TWICE.dense_weights(1.0, &mut w);
    assert!(w.iter().zip(RK4_TWICE.b.iter().chain([&0.0])).all(|(a, b)| (a - b).abs() <= 1e-15), "{w:?}");
    // The rational problem with step h against RK4 with h/2: the same arithmetic up to the
    // order of the sums.
    for dt in [0.4, 0.2] {
        let mut big = Ode::<4>::single(2, rational, &[1.0 / 3.0, 2.0 / 9.0], &[]);
        big.queries = vec![5.0 + 0.5 * dt, 7.0 + 0.25 * dt];
        big.run(&fixed(&RK4_TWICE, 5.0, 9.0, dt));
        let mut halves = Ode::<4>::single(2, rational, &[1.0 / 3.0, 2.0 / 9.0], &[]);
        halves.run(&fixed(&RK4, 5.0, 9.0, dt / 2.0));
        let (ob, oh) = (big.outcome(0), halves.outcome(0));
        assert_eq!((ob.status, oh.status), (Status::Ok, Status::Ok));
        assert_eq!(2 * ob.steps, oh.steps);
        assert_eq!(ob.nfev, 1 + 8 * ob.steps);
        for j in 0..2 {
            let (a, b) = (big.y_end(0)[j], halves.y_end(0)[j]);
            assert!((a - b).abs() <= 1e-14, "dt = {dt}: {a} vs {b}");
        }
        // Dense output works for S + 1 = 9 evaluations: within the Hermite cubic's accuracy.
        assert_eq!(big.dense[0].len(), 2);
        for (q, v) in &big.dense[0] {
            let ex = rational_exact(*q);
            for j in 0..2 {
                assert!((v[j] - ex[j]).abs() <= 1e-5, "dense at {q}: {v:?} vs {ex:?}");
            }
        }
    }
}

#[test]
fn validate_rejects_malformed_tableaus() {
    static SHORT_P: Tableau = Tableau { name: "short-p", p: RK4.p.split_at(4).0, ..RK4 };
    static BAD_E: Tableau = Tableau { name: "bad-e", e: &[0.1, -0.1], error_order: 2, ..RK4 };
    static NO_ORDER: Tableau = Tableau { name: "no-order", error_order: 0, ..DOPRI5 };
    static RAGGED: Tableau = Tableau { name: "ragged", a: &[&[], &[0.5], &[0.5], &[0.0, 0.0, 1.0]], ..RK4 };
    for (tab, want) in [(&SHORT_P, "p has 4 rows"), (&BAD_E, "e has 2 entries"), (&NO_ORDER, "error_order"), (&RAGGED, "row 2 of a")] {
        let opts = SolveOptions { tableau: tab, ..SolveOptions::rk4(0.0, 1.0, 0.1) };
        match opts.validate(1) {
            Err(robustiol_core::Error::Input(msg)) => {
                assert!(msg.contains(tab.name) && msg.contains(want), "{msg}")
            }
            other => panic!("{}: {other:?}", tab.name),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Bogacki–Shampine 3(2) and Tsitouras 5(4)

/// Bogacki–Shampine and Tsitouras with their error estimators removed: fixed-step methods.
static BS32_FIXED: Tableau = Tableau {
    name: "bs32-fixed",
    e: &[],
    error_order: 0,
    ..BS32
};
static TSIT5_FIXED: Tableau = Tableau {
    name: "tsit5-fixed",
    e: &[],
    error_order: 0,
    ..TSIT5
};

/// Errors at the end of fixed steps dt = dt0 / 2^k of `tab` on y' = −y over [0, t1] and on the
/// rational problem over [5, 9].
fn fixed_step_errors(tab: &'static Tableau, dt0: [f64; 2], halvings: i32) -> [Vec<f64>; 2] {
    let (mut decay_err, mut rational_err) = (Vec::new(), Vec::new());
    for k in 0..halvings {
        let dt = dt0[0] / 2f64.powi(k);
        let mut p = Ode::<2>::single(1, decay, &[1.0], &[-1.0]);
        p.run(&fixed(tab, 0.0, 2.0, dt));
        assert_eq!(p.outcome(0).status, Status::Ok);
        assert_eq!(p.outcome(0).nfev, 1 + tab.stages() as u64 * p.outcome(0).steps);
        decay_err.push((p.y_end(0)[0] - (-2.0f64).exp()).abs());
        let dt = dt0[1] / 2f64.powi(k);
        let mut p = Ode::<2>::single(2, rational, &[1.0 / 3.0, 2.0 / 9.0], &[]);
        p.run(&fixed(tab, 5.0, 9.0, dt));
        assert_eq!(p.outcome(0).status, Status::Ok);
        let (y, ex) = (p.y_end(0), rational_exact(9.0));
        rational_err.push((y[0] - ex[0]).abs().max((y[1] - ex[1]).abs()));
    }
    [decay_err, rational_err]
}

#[test]
fn bs32_is_third_order() {
    let [d, r] = fixed_step_errors(&BS32_FIXED, [0.2, 0.5], 5);
    for (what, errors) in [("y' = -y", d), ("rational", r)] {
        let orders = observed_orders(&errors);
        println!("bs32 (fixed step) {what}: errors {}, observed orders {orders:.4?}", fmt_e(&errors));
        for q in orders {
            assert!((2.8..=3.2).contains(&q), "{what}: observed order {q}");
        }
    }
}

#[test]
fn tsit5_is_fifth_order() {
    // Steps 1/8 … 1/32 (y' = −y) and 1/2 … 1/8 (rational): errors well above roundoff.
    // Tsitouras chose the pair for small principal error coefficients, so the sixth-order terms
    // still show at larger steps and the observed order approaches 5 from above (5.6 at
    // h = 1/4 on y' = −y, at h = 1 on the rational problem).
    let [d, r] = fixed_step_errors(&TSIT5_FIXED, [0.125, 0.5], 3);
    for (what, errors) in [("y' = -y", d), ("rational", r)] {
        let orders = observed_orders(&errors);
        println!("tsit5 (fixed step) {what}: errors {}, observed orders {orders:.4?}", fmt_e(&errors));
        for q in orders {
            assert!((4.7..=5.5).contains(&q), "{what}: observed order {q}");
        }
    }
}

/// The error of the dense output at the middle of one step of size h of y' = −y from y(0) = 1,
/// for h = h0 / 2^k: the local error of the interpolant, O(h^(q+1)) for an interpolant of
/// order q.
fn mid_step_errors(tab: &'static Tableau, h0: f64, halvings: i32) -> Vec<f64> {
    (0..halvings)
        .map(|k| {
            let h = h0 / 2f64.powi(k);
            let mut p = Ode::<1>::single(1, decay, &[1.0], &[-1.0]);
            p.queries = vec![0.5 * h];
            p.run(&fixed(tab, 0.0, h, h));
            assert_eq!(p.outcome(0).steps, 1);
            let (q, v) = &p.dense[0][0];
            (v[0] - (-q).exp()).abs()
        })
        .collect()
}

#[test]
fn dense_output_local_order_at_mid_step() {
    // bs32: the cubic Hermite interpolant, locally O(h⁴); tsit5: the fourth-order continuous
    // extension, locally O(h⁵). (dopri5's, of order 4 as well, for comparison.)
    // (tsit5 from h = 1/8: as its steps, its interpolant approaches order 5 from above, 5.7 at
    // h = 1/2.)
    for (tab, h0, halvings, want) in [(&BS32_FIXED, 0.5, 5, 4.0), (&TSIT5_FIXED, 0.125, 4, 5.0), (&DOPRI5_FIXED, 0.5, 4, 5.0)] {
        let errors = mid_step_errors(tab, h0, halvings);
        let orders = observed_orders(&errors);
        println!("{} dense output at mid-step: errors {}, local orders {orders:.4?}", tab.name, fmt_e(&errors));
        for q in orders {
            assert!((want - 0.3..=want + 0.5).contains(&q), "{}: local order {q}", tab.name);
        }
    }
}

#[test]
fn bs32_and_tsit5_solve_the_rational_problem_adaptively() {
    // Both end within a few tolerance units; the dense output too.
    for (tab, rtol, atol) in [(&BS32, 1e-6, 1e-9), (&TSIT5, 1e-8, 1e-10)] {
        let mut p = Ode::<4>::single(2, rational, &[1.0 / 3.0, 2.0 / 9.0], &[]);
        p.queries = (0..50).map(|i| 5.0 + 4.0 * (i as f64 + 0.5) / 50.0).collect();
        p.run(&SolveOptions { tableau: tab, ..SolveOptions::dopri5(5.0, 9.0, rtol, atol) });
        let o = p.outcome(0);
        assert_eq!(o.status, Status::Ok, "{}", tab.name);
        let s = tab.stages() as u64;
        assert_eq!(o.nfev, 2 + s * (o.steps + o.rejected), "{}: initial eval + Hairer trial + S per attempt", tab.name);
        let tol_units = |v: &[f64], t: f64| {
            let ex = rational_exact(t);
            (0..2).map(|j| (v[j] - ex[j]).abs() / (atol + rtol * ex[j].abs())).fold(0.0, f64::max)
        };
        let worst = tol_units(p.y_end(0), 9.0);
        let worst_dense = p.dense[0].iter().map(|(q, v)| tol_units(v, *q)).fold(0.0, f64::max);
        println!("{}: rational {o:?}, final error {worst:.3}, dense {worst_dense:.3} × (atol + rtol|y|)", tab.name);
        assert_eq!(p.dense[0].len(), 50);
        assert!(worst < 5.0 && worst_dense < 10.0, "{}: {worst} / {worst_dense}", tab.name);
    }
}

#[test]
fn tsit5_closes_the_arenstorf_orbit() {
    let mut p = Ode::<4>::single(4, arenstorf, &ARENSTORF_Y0, &[]);
    p.queries = vec![ARENSTORF_T / 2.0];
    p.run(&SolveOptions { tableau: &TSIT5, ..SolveOptions::dopri5(0.0, ARENSTORF_T, 1e-10, 1e-10) });
    let o = p.outcome(0);
    assert_eq!(o.status, Status::Ok);
    let err = closure_error(p.y_end(0));
    println!("arenstorf tsit5 rtol = atol = 1e-10: |y(T) − y0| = {err:.3e}, {o:?}");
    // SciPy has no Tsit5 to compare with; dopri5 with the same tolerances closes to 3.5e-6.
    assert!(err < 1e-6, "closure error {err:e}");
    // Far fewer steps than RK4's 100 000, and the symmetry at T/2.
    assert!(o.steps < 2000, "{o:?}");
    let half = &p.dense[0][0].1;
    assert!(half[1].abs() < 1e-6 && half[2].abs() < 1e-6 && half[0] < -1.0, "y(T/2) = {half:?}");
}

#[test]
fn bs32_and_tsit5_reproduce_polynomials_of_their_order() {
    // bs32 is exact for y' = quadratic (order 3), and so is its Hermite cubic; tsit5's
    // continuous extension of order 4 for y' = cubic, up to the roundoff of its coefficients,
    // which reach 88 where dopri5's stay below 11.
    let cases: [(&'static Tableau, Vec<f64>, f64); 2] =
        [(&BS32, vec![1.0, -2.0, 3.0], 1e-13), (&TSIT5, vec![-1.0, 2.0, -3.0, 4.0], 1e-12)];
    for (tab, coef, tol) in cases {
        let mut p = Ode::<4>::single(1, quadrature, &[0.0], &coef);
        p.queries = (0..97).map(|i| 2.0 * i as f64 / 97.0).collect();
        p.run(&SolveOptions { tableau: tab, ..SolveOptions::dopri5(0.0, 2.0, 1e-3, 1e-3) });
        assert_eq!(p.outcome(0).status, Status::Ok, "{}", tab.name);
        let exact = |t: f64| coef.iter().enumerate().map(|(k, c)| c * t.powi(k as i32 + 1) / (k + 1) as f64).sum::<f64>();
        assert!((p.y_end(0)[0] - exact(2.0)).abs() <= 1e-13, "{}: {}", tab.name, p.y_end(0)[0]);
        assert_eq!(p.dense[0].len(), 97);
        let worst = p.dense[0].iter().map(|(q, v)| (v[0] - exact(*q)).abs()).fold(0.0, f64::max);
        println!("{}: y' = polynomial, dense output error {worst:.3e}", tab.name);
        assert!(worst <= tol, "{}: dense output error {worst:e}", tab.name);
    }
}

#[test]
fn new_methods_keep_lanes_independent() {
    for tab in [&BS32, &TSIT5] {
        let st = independence_for(&SolveOptions { tableau: tab, ..SolveOptions::dopri5(0.0, 6.0, 1e-6, 1e-8) });
        assert!(st.iter().all(|&s| s == Status::Ok), "{}: {st:?}", tab.name);
    }
}
