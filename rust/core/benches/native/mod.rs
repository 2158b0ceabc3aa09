//! The CSTR benchmark case, shared by `benches/engine.rs` and `tests/native_baseline.rs`:
//!
//! * [`Fixture`] — the compiled closed-loop tape (`data/cstr.tape`) and its constants
//!   (`data/cstr.json`), as the Python compiler wrote them (`benches/make_fixtures.py`);
//! * [`a2_samples`] — a seeded xorshift64* stream of A₂ ~ U[1.8e5, 2.2e6], so that both
//!   implementations integrate the same samples;
//! * [`Native`] — the same closed loop written by hand in plain scalar Rust: the right-hand
//!   side coded directly (libm `f64::exp`, a 2×2 Cramer solve), its own Dormand–Prince 5(4)
//!   loop with the engine's step control. No tape, no lanes.
//! * [`lanes`] — the limit reference: the same loop by hand over the engine's 8 lanes.
//!
//! The closed loop (paper eqs. 21, 35, 62–68): plant ẋ = f(x, A₂) + g(x) u, inner loop
//! u = β_o(x)⁻¹ (v − α_o(x)) at the nominal A₂, outer loop v = K (z − z_ref) with z = y = (C_B, T).
//! Integrated state: [C_A, C_B, T, ISE (2), IAE (2), effort], ISE' = (y − y_ref)²,
//! IAE' = |y − y_ref|, effort' = ‖u − u_ref‖².
//!
//! Step control (as `robustiol_core::integrate`, SciPy `RK45` style): RMS error norm with scale
//! atol + rtol·max(|y|, |y_new|), accept when < 1, factor SAFETY·err^(−1/5) clamped to
//! [MIN_FACTOR, MAX_FACTOR], no growth right after a rejection, Hairer's starting step, a step
//! never below 10 ulp of t, last step clamped to t_final.

#![allow(dead_code)]

pub mod lanes;

use robustiol_core::tableau::DOPRI5;
use robustiol_core::{ClosedLoop, ClosedLoopSpec, Codegen, Program, SolveOptions, Status};
use serde_json::Value;

/// The compiled CSTR closed loop (plant + controller in one tape).
pub const TAPE: &[u8] = include_bytes!("../data/cstr.tape");
/// Its constants, references, gain, initial state and tolerances.
pub const META: &str = include_str!("../data/cstr.json");

/// Integrated states: x (3), ISE (2), IAE (2), effort (1).
pub const DIM: usize = 8;
/// Width of a metrics row, the columns of `robustiol_core::metric_columns(3, 2)`.
pub const WIDTH: usize = 34;
/// The columns before the estimation-error metrics (NaN: this loop has no estimator).
pub const FULL_STATE_WIDTH: usize = 28;

/// Everything in `cstr.json`, parsed.
#[derive(Debug, Clone)]
pub struct Fixture {
    pub n: usize,
    pub m: usize,
    pub p: usize,
    pub r: usize,
    pub constants: Vec<f64>,
    pub constant_names: Vec<String>,
    /// Outer gain, m×r row-major.
    pub k: Vec<f64>,
    pub z_ref: Vec<f64>,
    pub y_ref: Vec<f64>,
    pub u_ref: Vec<f64>,
    pub x0: Vec<f64>,
    pub a2_range: (f64, f64),
    pub a2_nominal: f64,
    pub t_final: f64,
    pub rtol: f64,
    pub atol: f64,
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

impl Fixture {
    pub fn load() -> Fixture {
        let j: Value = serde_json::from_str(META).expect("cstr.json parses");
        let us = |key: &str| j[key].as_u64().expect(key) as usize;
        let f = |key: &str| j[key].as_f64().expect(key);
        let k: Vec<f64> = j["K"].as_array().expect("K").iter().flat_map(floats).collect();
        let range = floats(&j["a2_range"]);
        Fixture {
            n: us("n"),
            m: us("m"),
            p: us("p"),
            r: us("r"),
            constants: floats(&j["constants"]),
            constant_names: j["constant_names"]
                .as_array()
                .expect("constant_names")
                .iter()
                .map(|s| s.as_str().expect("name").to_owned())
                .collect(),
            k,
            z_ref: floats(&j["z_ref"]),
            y_ref: floats(&j["y_ref"]),
            u_ref: floats(&j["u_ref"]),
            x0: floats(&j["x0"]),
            a2_range: (range[0], range[1]),
            a2_nominal: f("a2_nominal"),
            t_final: f("t_final"),
            rtol: f("rtol"),
            atol: f("atol"),
        }
    }

    /// The value of a run-time constant of the tape, by name.
    pub fn constant(&self, name: &str) -> f64 {
        let i = self
            .constant_names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("constant {name} not in cstr.json"));
        self.constants[i]
    }

    /// The engine's closed loop: the tape plus the spec from the JSON.
    pub fn closed_loop(&self) -> ClosedLoop {
        self.closed_loop_with(Codegen::Native)
    }

    /// The same closed loop with its kernels run by `codegen`.
    pub fn closed_loop_with(&self, codegen: Codegen) -> ClosedLoop {
        let program = Program::from_bytes(TAPE).expect("cstr.tape loads");
        let mut spec = ClosedLoopSpec::new(self.n, self.m, self.p, self.constants.clone(), self.r, self.k.clone());
        spec.z_ref = self.z_ref.clone();
        spec.y_ref = self.y_ref.clone();
        spec.u_ref = self.u_ref.clone();
        spec.codegen = codegen;
        ClosedLoop::new(program, spec).expect("cstr closed loop is valid")
    }

    /// Dormand–Prince 5(4) on [0, t_final] with the fixture's scalar tolerances.
    pub fn options(&self) -> SolveOptions {
        SolveOptions::dopri5(0.0, self.t_final, self.rtol, self.atol)
    }

    pub fn native(&self) -> Native {
        assert_eq!((self.n, self.m, self.r), (3, 2, 2), "the native CSTR is 3 states, 2 inputs");
        let c = |name: &str| self.constant(name);
        let rcp = c("rho") * c("Cp");
        Native {
            a1: c("A1"),
            a3: c("A3"),
            e1: c("E1"),
            e2: c("E2"),
            e3: c("E3"),
            gas_r: c("R"),
            dh1: c("dH1"),
            dh2: c("dH2"),
            dh3: c("dH3"),
            inv_rcp: 1.0 / rcp,
            inv_vrcp: 1.0 / rcp / c("V"),
            t_feed: c("T0"),
            ca_feed: c("CA0"),
            heat_sign: c("heat_sign"),
            a2_nominal: c("A2_nominal"),
            k: [[self.k[0], self.k[1]], [self.k[2], self.k[3]]],
            z_ref: [self.z_ref[0], self.z_ref[1]],
            y_ref: [self.y_ref[0], self.y_ref[1]],
            u_ref: [self.u_ref[0], self.u_ref[1]],
            t0: 0.0,
            t_final: self.t_final,
            rtol: self.rtol,
            atol: self.atol,
            settle_rel: 0.02,
            max_steps: robustiol_core::integrate::DEFAULT_MAX_STEPS,
        }
    }
}

/// `n` samples of A₂ ~ U[lo, hi) from xorshift64* seeded with `seed`; the first `k` samples
/// of a longer stream are the `k` samples of a shorter one.
pub fn a2_samples(n: usize, (lo, hi): (f64, f64), seed: u64) -> Vec<f64> {
    let mut s = seed ^ 0x9E37_79B9_7F4A_7C15;
    if s == 0 {
        s = 1;
    }
    (0..n)
        .map(|_| {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            let r = s.wrapping_mul(0x2545_F491_4F6C_DD1D);
            let u = (r >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
            lo + (hi - lo) * u
        })
        .collect()
}

/// Seed of the benchmark's samples.
pub const SEED: u64 = 20_240_601;

// Dormand–Prince 5(4), read from the engine's table at compile time.
const A21: f64 = DOPRI5.a[1][0];
const A31: f64 = DOPRI5.a[2][0];
const A32: f64 = DOPRI5.a[2][1];
const A41: f64 = DOPRI5.a[3][0];
const A42: f64 = DOPRI5.a[3][1];
const A43: f64 = DOPRI5.a[3][2];
const A51: f64 = DOPRI5.a[4][0];
const A52: f64 = DOPRI5.a[4][1];
const A53: f64 = DOPRI5.a[4][2];
const A54: f64 = DOPRI5.a[4][3];
const A61: f64 = DOPRI5.a[5][0];
const A62: f64 = DOPRI5.a[5][1];
const A63: f64 = DOPRI5.a[5][2];
const A64: f64 = DOPRI5.a[5][3];
const A65: f64 = DOPRI5.a[5][4];
const B1: f64 = DOPRI5.b[0];
const B3: f64 = DOPRI5.b[2];
const B4: f64 = DOPRI5.b[3];
const B5: f64 = DOPRI5.b[4];
const B6: f64 = DOPRI5.b[5];
const E1: f64 = DOPRI5.e[0];
const E3: f64 = DOPRI5.e[2];
const E4: f64 = DOPRI5.e[3];
const E5: f64 = DOPRI5.e[4];
const E6: f64 = DOPRI5.e[5];
const E7: f64 = DOPRI5.e[6];
/// Error exponent −1/(q + 1) with q = 4.
const ERR_EXP: f64 = -1.0 / 5.0;
const SAFETY: f64 = 0.9;
const MIN_FACTOR: f64 = 0.2;
const MAX_FACTOR: f64 = 10.0;

// The zero entries of the table are skipped below; make sure they are zero.
const _: () = assert!(DOPRI5.b[1] == 0.0 && DOPRI5.e[1] == 0.0 && DOPRI5.b.len() == 6 && DOPRI5.e.len() == 7);

/// The hand-written closed loop and its integrator settings.
#[derive(Debug, Clone)]
pub struct Native {
    a1: f64,
    a3: f64,
    e1: f64,
    e2: f64,
    e3: f64,
    gas_r: f64,
    dh1: f64,
    dh2: f64,
    dh3: f64,
    inv_rcp: f64,
    inv_vrcp: f64,
    t_feed: f64,
    ca_feed: f64,
    heat_sign: f64,
    a2_nominal: f64,
    k: [[f64; 2]; 2],
    z_ref: [f64; 2],
    y_ref: [f64; 2],
    u_ref: [f64; 2],
    pub t0: f64,
    pub t_final: f64,
    pub rtol: f64,
    pub atol: f64,
    pub settle_rel: f64,
    pub max_steps: u64,
}

/// Outputs and inputs of the latest right-hand-side evaluation (for the per-step metrics).
#[derive(Debug, Clone, Copy, Default)]
struct Aux {
    y: [f64; 2],
    u: [f64; 2],
}

/// One trajectory's result.
#[derive(Debug, Clone, Copy)]
pub struct NativeResult {
    pub status: Status,
    pub t_end: f64,
    pub steps: u64,
    pub rejected: u64,
    pub nfev: u64,
    /// Last accepted state (x, ISE, IAE, effort).
    pub y: [f64; DIM],
    pub max_dev: [f64; 2],
    pub final_dev: [f64; 2],
    pub settling_time: [f64; 2],
    pub max_abs_u: [f64; 2],
    pub overshoot: [f64; 2],
    pub min_x: [f64; 3],
    pub max_x: [f64; 3],
    pub final_x: [f64; 3],
}

impl NativeResult {
    /// The row in the layout of `robustiol_core::metric_columns(3, 2)`.
    pub fn metrics(&self) -> [f64; WIDTH] {
        let y = &self.y;
        [
            y[3],
            y[4],
            y[5],
            y[6],
            y[7],
            self.max_dev[0],
            self.max_dev[1],
            self.final_dev[0],
            self.final_dev[1],
            self.settling_time[0],
            self.settling_time[1],
            self.max_abs_u[0],
            self.max_abs_u[1],
            self.t_end,
            self.steps as f64,
            self.rejected as f64,
            self.nfev as f64,
            self.overshoot[0],
            self.overshoot[1],
            self.min_x[0],
            self.min_x[1],
            self.min_x[2],
            self.max_x[0],
            self.max_x[1],
            self.max_x[2],
            self.final_x[0],
            self.final_x[1],
            self.final_x[2],
            // est_ise (3) and final_est_err (3): no estimator.
            f64::NAN,
            f64::NAN,
            f64::NAN,
            f64::NAN,
            f64::NAN,
            f64::NAN,
        ]
    }
}

/// Per-step metrics (max and final deviation, settling time, max |u|), updated at every
/// accepted point.
struct Observer {
    first: bool,
    band: [f64; 2],
    outside: [bool; 2],
    max_dev: [f64; 2],
    final_dev: [f64; 2],
    settle: [f64; 2],
    max_u: [f64; 2],
    dir: [f64; 2],
    overshoot: [f64; 2],
    min_x: [f64; 3],
    max_x: [f64; 3],
    final_x: [f64; 3],
}

impl Observer {
    /// The trajectory's result: how it ended, its counts and last state, and what was observed.
    fn result(&self, status: Status, t_end: f64, steps: u64, rejected: u64, nfev: u64, y: [f64; DIM]) -> NativeResult {
        NativeResult {
            status,
            t_end,
            steps,
            rejected,
            nfev,
            y,
            max_dev: self.max_dev,
            final_dev: self.final_dev,
            settling_time: self.settle,
            max_abs_u: self.max_u,
            overshoot: self.overshoot,
            min_x: self.min_x,
            max_x: self.max_x,
            final_x: self.final_x,
        }
    }

    fn new() -> Self {
        Observer {
            first: true,
            band: [0.0; 2],
            outside: [false; 2],
            max_dev: [f64::NAN; 2],
            final_dev: [f64::NAN; 2],
            settle: [f64::NAN; 2],
            max_u: [f64::NAN; 2],
            dir: [0.0; 2],
            overshoot: [f64::NAN; 2],
            min_x: [f64::NAN; 3],
            max_x: [f64::NAN; 3],
            final_x: [f64::NAN; 3],
        }
    }

    #[inline]
    fn observe(&mut self, t: f64, aux: &Aux, x: &[f64], y_ref: &[f64; 2], settle_rel: f64) {
        for k in 0..3 {
            if self.first {
                self.min_x[k] = x[k];
                self.max_x[k] = x[k];
            } else {
                self.min_x[k] = self.min_x[k].min(x[k]);
                self.max_x[k] = self.max_x[k].max(x[k]);
            }
            self.final_x[k] = x[k];
        }
        for j in 0..2 {
            let es = aux.y[j] - y_ref[j];
            let e = es.abs();
            let ua = aux.u[j].abs();
            if self.first {
                self.band[j] = settle_rel * e;
                self.max_dev[j] = e;
                self.max_u[j] = ua;
                self.settle[j] = t;
                self.dir[j] = if es > 0.0 { 1.0 } else if es < 0.0 { -1.0 } else { 0.0 };
                self.overshoot[j] = (-self.dir[j] * es).max(0.0);
            } else {
                self.max_dev[j] = self.max_dev[j].max(e);
                self.max_u[j] = self.max_u[j].max(ua);
                self.overshoot[j] = self.overshoot[j].max((-self.dir[j] * es).max(0.0));
            }
            if e > self.band[j] {
                self.outside[j] = true;
                self.settle[j] = f64::INFINITY;
            } else if self.outside[j] {
                self.outside[j] = false;
                self.settle[j] = t;
            }
            self.final_dev[j] = e;
        }
        self.first = false;
    }
}

/// The next double above a non-negative finite `x`.
fn next_up(x: f64) -> f64 {
    f64::from_bits(x.to_bits() + 1)
}

#[inline(always)]
fn axpy(y: &[f64; DIM], h: f64, d: impl Fn(usize) -> f64) -> [f64; DIM] {
    let mut out = [0.0; DIM];
    for i in 0..DIM {
        out[i] = y[i] + h * d(i);
    }
    out
}

impl Native {
    /// Closed-loop right-hand side of the augmented state; `None` when β_o(x) is singular.
    #[inline(always)]
    fn rhs(&self, a2: f64, s: &[f64; DIM]) -> Option<([f64; DIM], Aux)> {
        let (ca, cb, temp) = (s[0], s[1], s[2]);
        // Arrhenius rates.
        let inv_rt = 1.0 / (self.gas_r * temp);
        let x1 = (-self.e1 * inv_rt).exp();
        let x2 = (-self.e2 * inv_rt).exp();
        let x3 = (-self.e3 * inv_rt).exp();
        let r1 = self.a1 * ca * x1; // k1 C_A
        let r2 = a2 * (cb * x2); // k2 C_B, true plant
        let r2n = self.a2_nominal * (cb * x2); // k2 C_B, nominal model
        let r3 = self.a3 * (ca * ca) * x3; // k3 C_A²
        let heat_scale = self.inv_rcp * self.heat_sign;
        let heat_13 = self.dh1 * r1 + self.dh3 * r3;
        // Plant drift f and input matrix g (g01 = g11 = 0).
        let f = [-(r1 + r3), r1 - r2, heat_scale * (heat_13 + self.dh2 * r2)];
        let g00 = self.ca_feed - ca;
        let g10 = -cb;
        let g20 = self.inv_rcp * (self.t_feed - temp);
        let g21 = self.inv_vrcp;
        // Inner loop: β_o u = v − α_o, β_o = rows 2, 3 of g, α_o = (f1, f2) at nominal A2.
        let alpha = [r1 - r2n, heat_scale * (heat_13 + self.dh2 * r2n)];
        let y = [cb, temp];
        let dz = [y[0] - self.z_ref[0], y[1] - self.z_ref[1]];
        let v = [
            self.k[0][0] * dz[0] + self.k[0][1] * dz[1],
            self.k[1][0] * dz[0] + self.k[1][1] * dz[1],
        ];
        let (b00, b01, b10, b11) = (g10, 0.0, g20, g21);
        let (q0, q1) = (v[0] - alpha[0], v[1] - alpha[1]);
        let det = b00 * b11 - b01 * b10;
        let scale = (b00 * b11).abs().max((b01 * b10).abs());
        if !(det.abs() > 1e-12 * scale) || !det.is_finite() {
            return None;
        }
        let u = [(q0 * b11 - b01 * q1) / det, (b00 * q1 - b10 * q0) / det];
        let e = [y[0] - self.y_ref[0], y[1] - self.y_ref[1]];
        let du = [u[0] - self.u_ref[0], u[1] - self.u_ref[1]];
        let dy = [
            f[0] + g00 * u[0],
            f[1] + g10 * u[0],
            f[2] + g20 * u[0] + g21 * u[1],
            e[0] * e[0],
            e[1] * e[1],
            e[0].abs(),
            e[1].abs(),
            du[0] * du[0] + du[1] * du[1],
        ];
        Some((dy, Aux { y, u }))
    }

    /// RMS norm of `v` with scale atol + rtol·|y|.
    #[inline(always)]
    fn norm(&self, v: &[f64; DIM], y: &[f64; DIM]) -> f64 {
        let mut acc = 0.0;
        for i in 0..DIM {
            let r = v[i] / (self.atol + self.rtol * y[i].abs());
            acc += r * r;
        }
        (acc / DIM as f64).sqrt()
    }

    /// Integrates one trajectory from plant state `x0` with parameter `a2`.
    pub fn simulate(&self, a2: f64, x0: &[f64; 3]) -> NativeResult {
        let mut y = [0.0; DIM];
        y[..3].copy_from_slice(x0);
        let mut obs = Observer::new();
        let mut t = self.t0;
        let (mut steps, mut rejected, mut attempts, mut nfev) = (0u64, 0u64, 0u64, 0u64);
        let finish = |status: Status, t: f64, y: &[f64; DIM], steps, rejected, nfev, obs: &Observer| {
            obs.result(status, t, steps, rejected, nfev, *y)
        };

        // First evaluation, first observation, Hairer's starting step.
        nfev += 1;
        let Some((mut k1, aux0)) = self.rhs(a2, &y) else {
            return finish(Status::SingularBeta, t, &y, 0, 0, nfev, &obs);
        };
        if y.iter().chain(&k1).any(|v| !v.is_finite()) {
            return finish(Status::Diverged, t, &y, 0, 0, nfev, &obs);
        }
        obs.observe(t, &aux0, &y[..3], &self.y_ref, self.settle_rel);
        let mut h = {
            let d0 = self.norm(&y, &y);
            let d1 = self.norm(&k1, &y);
            let h0 = if d0 < 1e-5 || d1 < 1e-5 { 1e-6 } else { 0.01 * d0 / d1 };
            let h0 = h0.min(self.t_final - t);
            let y1 = axpy(&y, h0, |i| k1[i]);
            nfev += 1;
            match self.rhs(a2, &y1) {
                Some((f1, _)) => {
                    let mut df = [0.0; DIM];
                    for i in 0..DIM {
                        df[i] = (f1[i] - k1[i]) / h0;
                    }
                    let d2 = self.norm(&df, &y);
                    let h1 = if d1 <= 1e-15 && d2 <= 1e-15 {
                        (h0 * 1e-3).max(1e-6)
                    } else {
                        (0.01 / d1.max(d2)).powf(1.0 / 5.0)
                    };
                    let hl = (100.0 * h0).min(h1);
                    if hl.is_finite() && hl > 0.0 {
                        hl
                    } else {
                        h0
                    }
                }
                None => h0,
            }
        };

        let mut after_reject = false;
        loop {
            // Never below the floor of 10 ulp of t (a rejection below it ends the trajectory);
            // the last step lands exactly on t_final.
            let floor = 10.0 * (next_up(t.abs()) - t.abs());
            let hs = h.max(floor);
            let rest = self.t_final - t;
            let last = hs >= rest || rest - hs <= 1e-10 * hs;
            let hs = if last { rest } else { hs };
            attempts += 1;
            nfev += 6;
            let step = (|| {
                let (k2, _) = self.rhs(a2, &axpy(&y, hs, |i| A21 * k1[i]))?;
                let (k3, _) = self.rhs(a2, &axpy(&y, hs, |i| A31 * k1[i] + A32 * k2[i]))?;
                let (k4, _) = self.rhs(a2, &axpy(&y, hs, |i| A41 * k1[i] + A42 * k2[i] + A43 * k3[i]))?;
                let (k5, _) = self.rhs(
                    a2,
                    &axpy(&y, hs, |i| A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]),
                )?;
                let (k6, _) = self.rhs(
                    a2,
                    &axpy(&y, hs, |i| A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]),
                )?;
                let ynew = axpy(&y, hs, |i| B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i]);
                let (k7, aux) = self.rhs(a2, &ynew)?;
                let mut acc = 0.0;
                for i in 0..DIM {
                    let e = E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i];
                    let sc = self.atol + self.rtol * y[i].abs().max(ynew[i].abs());
                    let r = hs * e / sc;
                    acc += r * r;
                }
                Some((ynew, k7, aux, (acc / DIM as f64).sqrt()))
            })();
            let (reject, cause) = match &step {
                None => (Some(MIN_FACTOR), Status::SingularBeta),
                Some((.., err)) if !err.is_finite() => (Some(MIN_FACTOR), Status::Diverged),
                Some((.., err)) if *err >= 1.0 => {
                    (Some((SAFETY * err.powf(ERR_EXP)).max(MIN_FACTOR)), Status::StepUnderflow)
                }
                Some(_) => (None, Status::Ok),
            };
            if let Some(fac) = reject {
                rejected += 1;
                after_reject = true;
                h = hs * fac;
                let floor = 10.0 * (next_up(t.abs()) - t.abs());
                if attempts >= self.max_steps {
                    return finish(Status::StepLimit, t, &y, steps, rejected, nfev, &obs);
                } else if h < floor {
                    return finish(cause, t, &y, steps, rejected, nfev, &obs);
                }
                continue;
            }
            let (ynew, k7, aux, err) = step.unwrap();
            let mut factor = if err == 0.0 { MAX_FACTOR } else { (SAFETY * err.powf(ERR_EXP)).min(MAX_FACTOR) };
            if after_reject {
                factor = factor.min(1.0);
            }
            y = ynew;
            k1 = k7;
            t = if last { self.t_final } else { t + hs };
            steps += 1;
            after_reject = false;
            h = hs * factor;
            if y.iter().any(|v| !v.is_finite()) {
                return finish(Status::Diverged, t, &y, steps, rejected, nfev, &obs);
            }
            obs.observe(t, &aux, &y[..3], &self.y_ref, self.settle_rel);
            if last {
                return finish(Status::Ok, t, &y, steps, rejected, nfev, &obs);
            } else if attempts >= self.max_steps {
                return finish(Status::StepLimit, t, &y, steps, rejected, nfev, &obs);
            }
        }
    }

    /// Runs every sample, writing metrics rows (n × WIDTH) and status codes.
    pub fn run(&self, a2: &[f64], x0: &[f64; 3], metrics: &mut [f64], status: &mut [u8]) {
        for (i, &a) in a2.iter().enumerate() {
            let res = self.simulate(a, x0);
            metrics[i * WIDTH..(i + 1) * WIDTH].copy_from_slice(&res.metrics());
            status[i] = res.status as u8;
        }
    }
}
