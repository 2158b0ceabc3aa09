//! Known answers: bitwise digests of the engine's results on the CSTR fixture.
//!
//! Each test runs [`robustiol_core::sweep`] (or [`ClosedLoop::simulate`]) in one configuration
//! and hashes the exact bits of every result — `f64::to_bits` of every metric and trajectory
//! entry, and the status bytes — with 64-bit FNV-1a. The digests were recorded at commit
//! f6a7db9, before the core was reorganized into its current modules; a refactor that is not
//! bitwise neutral changes them. Together the configurations reach every path of the
//! integrator and the closed loop: adaptive and fixed step, Hairer's starting step and a given
//! first step, max_step, per-state tolerances, integral action, active input limits, a state
//! box, subsets of the quadratures, every trajectory status (cancelled: a run cancelled before
//! it starts), per-sample initial states, and the dense output of `simulate`.
//!
//! Later changes added metrics (their columns come after the recorded ones) and split "left the
//! state box" off "diverged" (status `left_box`); the digests cover what was recorded: the
//! columns of the metrics of then (the first [`RECORDED_METRICS`] of the table) and the
//! statuses of then (`left_box` hashed as `diverged`). The new columns and statuses have tests
//! of their own.
//!
//! Floating-point results do not depend on the optimization level (Rust never contracts to
//! FMA) or on the SIMD level (`tests/simd.rs`), so the digests hold for `cargo test` and
//! `cargo test --release` alike. To see the digests: `cargo test --test known_answers --
//! --nocapture`.

#[path = "../benches/native/mod.rs"]
mod native;

use native::{a2_samples, Fixture, SEED};
use robustiol_core::{sweep, ClosedLoop, ClosedLoopSpec, Control, Program, Quadratures, SolveOptions, Status};

/// Samples per sweep configuration.
const N: usize = 300;

/// The metrics of the table when the digests were recorded (ise … nfev).
const RECORDED_METRICS: usize = 11;

/// Width of the recorded metrics' columns for m outputs.
fn recorded_width(m: usize) -> usize {
    robustiol_core::METRICS[..RECORDED_METRICS].iter().map(|d| d.width(0, m)).sum()
}

/// The status codes of then: `left_box` was reported as `diverged`.
fn recorded_status(s: u8) -> u8 {
    if s == Status::LeftBox as u8 {
        Status::Diverged as u8
    } else {
        s
    }
}

/// 64-bit FNV-1a (Fowler, Noll, Vo).
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
    fn usize(&mut self, v: usize) {
        self.bytes(&(v as u64).to_le_bytes());
    }
}

/// The fixture's spec, for changing before building the closed loop.
fn spec(fx: &Fixture) -> ClosedLoopSpec {
    let mut s = ClosedLoopSpec::new(fx.n, fx.m, fx.p, fx.constants.clone(), fx.r, fx.k.clone());
    s.z_ref = fx.y_ref.clone();
    s.y_ref = fx.y_ref.clone();
    s.u_ref = fx.u_ref.clone();
    s
}

fn build(spec: ClosedLoopSpec) -> ClosedLoop {
    ClosedLoop::new(Program::from_bytes(native::TAPE).expect("cstr.tape loads"), spec).expect("valid spec")
}

/// Integral action, input limits that are active early on, and a state box: a lower bound on
/// C_B that the undershoot of some samples crosses (they end as diverged), and an upper bound
/// on T that none reaches.
fn limited(fx: &Fixture) -> ClosedLoopSpec {
    let mut s = spec(fx);
    s.ki = Some(vec![-2.0, 0.0, 0.0, -2.0]);
    s.u_min = vec![0.0, 0.0];
    s.u_max = vec![0.105, 250.0];
    s.x_min = vec![f64::NEG_INFINITY, 0.69828, f64::NEG_INFINITY];
    s.x_max = vec![f64::INFINITY, f64::INFINITY, 400.0];
    s.settle_abs = vec![1e-3, 0.05];
    s.settle_rel = 0.05;
    s
}

/// Status counts (in [`Status::ALL`] order) and the digest of a sweep's results.
fn sweep_digest(cl: &ClosedLoop, theta: &[f64], x0: &[f64], n: usize, opts: &SolveOptions, ctl: &Control) -> ([usize; 6], u64) {
    let out = sweep(cl, theta, x0, n, opts, Some(2), ctl).expect("sweep");
    let w = recorded_width(cl.spec().m);
    assert!(robustiol_core::METRICS[..RECORDED_METRICS].iter().all(|d| d.columns() != robustiol_core::metrics::Columns::State));
    let mut h = Fnv::new();
    h.usize(w);
    let status: Vec<u8> = out.status.iter().map(|&s| recorded_status(s)).collect();
    h.bytes(&status);
    for row in out.metrics.chunks_exact(out.width) {
        h.f64s(&row[..w]);
    }
    let mut counts = [0; 6];
    for &s in &status {
        counts[s as usize] += 1;
    }
    (counts, h.0)
}

fn check(name: &str, (counts, digest): ([usize; 6], u64), want: u64) {
    let named: Vec<String> = Status::ALL
        .iter()
        .zip(counts)
        .filter(|(_, c)| *c > 0)
        .map(|(s, c)| format!("{} {c}", s.name()))
        .collect();
    println!("{name}: digest {digest:#018x}; statuses: {}", named.join(", "));
    assert_eq!(digest, want, "{name}: digest {digest:#018x}, recorded {want:#018x}");
}

fn a2(fx: &Fixture) -> Vec<f64> {
    a2_samples(N, fx.a2_range, SEED)
}

fn x0(fx: &Fixture) -> Vec<f64> {
    fx.x0.clone()
}

#[test]
fn dopri5_default_tolerances() {
    let fx = Fixture::load();
    let cl = fx.closed_loop();
    let r = sweep_digest(&cl, &a2(&fx), &x0(&fx), N, &fx.options(), &Control::new());
    assert_eq!(r.0[Status::Ok as usize], N);
    check("dopri5 default tolerances", r, 0x4b3bac2602302b7a);
}

#[test]
fn rk4_fixed_step() {
    let fx = Fixture::load();
    let cl = fx.closed_loop();
    let opts = SolveOptions::rk4(0.0, fx.t_final, 0.02);
    let r = sweep_digest(&cl, &a2(&fx), &x0(&fx), N, &opts, &Control::new());
    check("rk4 dt = 0.02", r, 0x490dc2e9ab5c63b6);
}

#[test]
fn integral_action_limits_and_state_box() {
    let fx = Fixture::load();
    let cl = build(limited(&fx));
    let r = sweep_digest(&cl, &a2(&fx), &x0(&fx), N, &fx.options(), &Control::new());
    assert!(r.0[Status::Diverged as usize] > 0 && r.0[Status::Ok as usize] > 0, "{:?}", r.0);
    check("integral action, limits, state box", r, 0x12f00ecab6b2b0a2);
    // Those samples left the state box (a lower bound on C_B): that is what they report now,
    // and no sample blew up.
    let out = sweep(&cl, &a2(&fx), &x0(&fx), N, &fx.options(), Some(2), &Control::new()).unwrap();
    let left = out.status.iter().filter(|&&s| s == Status::LeftBox as u8).count();
    assert_eq!(left, r.0[Status::Diverged as usize]);
    assert!(out.status.iter().all(|&s| s != Status::Diverged as u8));
    // The state extremes say where: each of them went below the bound on C_B and stopped there.
    let (cols, w) = (cl.layout(), cl.width());
    let k = robustiol_core::metrics::index_of("min_x").unwrap();
    for (row, &s) in out.metrics.chunks_exact(w).zip(&out.status) {
        let min_cb = row[cols.column(k) + 1];
        if s == Status::LeftBox as u8 {
            assert!(min_cb < 0.69828, "{min_cb}");
        } else {
            assert!(min_cb >= 0.69828, "{min_cb}");
        }
    }
}

#[test]
fn per_state_tolerances_first_step_and_max_step() {
    let fx = Fixture::load();
    let cl = fx.closed_loop();
    let opts = SolveOptions {
        rtol: vec![1e-7, 1e-6, 1e-8],
        atol: vec![1e-10, 1e-9, 1e-7],
        first_step: Some(1e-3),
        max_step: 0.4,
        ..fx.options()
    };
    let r = sweep_digest(&cl, &a2(&fx), &x0(&fx), N, &opts, &Control::new());
    check("per-state tolerances, first_step, max_step", r, 0x0283992b20f15c43);
}

/// The quadratures carried as extra states: ISE, IAE, effort.
fn quadratures(ise: bool, iae: bool, effort: bool) -> Quadratures {
    let names = [("ise", ise), ("iae", iae), ("effort", effort)];
    let on: Vec<&str> = names.iter().filter(|n| n.1).map(|n| n.0).collect();
    Quadratures::from_names(&on).expect("known names")
}

#[test]
fn quadrature_subsets() {
    let fx = Fixture::load();
    let subsets = [
        ("ise", quadratures(true, false, false), 0x6da7d74e60dacc88),
        ("iae, effort", quadratures(false, true, true), 0xbfd3df9d1b8d92a4),
        ("none", quadratures(false, false, false), 0xfbcfb6dfaa4eba58),
    ];
    for (name, q, want) in subsets {
        let mut s = limited(&fx);
        s.quadratures = q;
        let cl = build(s);
        let r = sweep_digest(&cl, &a2(&fx), &x0(&fx), N, &fx.options(), &Control::new());
        check(&format!("quadratures: {name}"), r, want);
    }
}

#[test]
fn step_limit_and_step_underflow() {
    let fx = Fixture::load();
    let cl = fx.closed_loop();
    let opts = SolveOptions { max_steps: 25, ..fx.options() };
    let r = sweep_digest(&cl, &a2(&fx), &x0(&fx), N, &opts, &Control::new());
    assert!(r.0[Status::StepLimit as usize] > 0, "{:?}", r.0);
    check("max_steps = 25", r, 0xbfbd976fcc426706);
    let limited = build(limited(&fx));
    let opts = SolveOptions { max_steps: 80, ..fx.options() };
    let r = sweep_digest(&limited, &a2(&fx), &x0(&fx), N, &opts, &Control::new());
    assert!(r.0[Status::StepLimit as usize] > 0 && r.0[Status::Ok as usize] > 0, "{:?}", r.0);
    check("limited, max_steps = 80", r, 0x8c0ed070224bc859);
    let opts = SolveOptions { min_step: 0.05, ..SolveOptions::dopri5(0.0, fx.t_final, 1e-10, 1e-12) };
    let r = sweep_digest(&cl, &a2(&fx), &x0(&fx), N, &opts, &Control::new());
    assert!(r.0[Status::StepUnderflow as usize] > 0, "{:?}", r.0);
    check("min_step = 0.05, rtol 1e-10", r, 0x4281e0e15c7b03c4);
}

#[test]
fn per_sample_initial_states_singular_beta_and_cancel() {
    let fx = Fixture::load();
    let cl = build(limited(&fx));
    let theta = a2(&fx);
    // Initial states spread around the fixture's; every 7th has C_B = 0, where β_o(x) is
    // singular, and every 13th starts far from the operating point.
    let x0: Vec<f64> = (0..N)
        .flat_map(|i| {
            let f = (i % 11) as f64 / 10.0;
            let cb = if i % 7 == 3 { 0.0 } else { 0.4 + 0.6 * f };
            let t = if i % 13 == 5 { 300.0 + 400.0 * f } else { 385.0 + 8.0 * f };
            [0.1 + 0.2 * f, cb, t]
        })
        .collect();
    let r = sweep_digest(&cl, &theta, &x0, N, &fx.options(), &Control::new());
    assert!(r.0[Status::SingularBeta as usize] > 0, "{:?}", r.0);
    check("per-sample x0", r, 0x7abea8863d96faaa);
    let r = sweep_digest(&cl, &theta, &x0, N, &SolveOptions::rk4(0.0, fx.t_final, 0.05), &Control::new());
    check("per-sample x0, rk4", r, 0xb0011853fd965876);
    let ctl = Control::new();
    ctl.cancel();
    let r = sweep_digest(&cl, &theta, &x0, N, &fx.options(), &ctl);
    assert_eq!(r.0[Status::Cancelled as usize], N);
    check("cancelled", r, 0x83637627352f7208);
}

/// Digest of a trajectory: every array, the status and the metrics row (its recorded columns).
fn traj_digest(h: &mut Fnv, t: &robustiol_core::Trajectory) {
    let w = recorded_width(t.y.len() / t.t.len());
    for v in [&t.t[..], &t.x, &t.xi, &t.y, &t.u, &t.v, &t.z, &t.metrics[..w]] {
        h.usize(v.len());
        h.f64s(v);
    }
    h.bytes(&[recorded_status(t.status as u8)]);
}

#[test]
fn simulate_on_a_grid() {
    let fx = Fixture::load();
    let grid: Vec<f64> = (0..=200).map(|i| fx.t_final * i as f64 / 200.0).collect();
    let plain = fx.closed_loop();
    let limited = build(limited(&fx));
    let cases: [(&str, &ClosedLoop, SolveOptions, u64); 4] = [
        ("simulate dopri5", &plain, fx.options(),  0xf422044e26578a5d),
        ("simulate rk4", &plain, SolveOptions::rk4(0.0, fx.t_final, 0.05),  0xc410f31f3198f1cd),
        ("simulate limited", &limited, fx.options(),  0x29b4872157aad9eb),
        ("simulate limited, tight", &limited, SolveOptions::dopri5(0.0, fx.t_final, 1e-9, 1e-11),  0x4519bd1049400bbd),
    ];
    for (name, cl, opts, want) in cases {
        let mut h = Fnv::new();
        let mut statuses = [0usize; 6];
        for &a in a2_samples(16, fx.a2_range, SEED + 7).iter() {
            let t = cl.simulate(&fx.x0, &[a], &grid, &opts).expect("simulate");
            statuses[recorded_status(t.status as u8) as usize] += 1;
            traj_digest(&mut h, &t);
        }
        check(name, (statuses, h.0), want);
    }
}
