//! State estimation in the closed loop: noisy sampled measurements and the continuous-discrete
//! extended Kalman filter whose estimate x̂ the controller runs on.
//!
//! The plant is driven by the true state x; the inner loop u = β_o(x̂)⁻¹(v − α_o(x̂)) and the
//! outer loop v = K(z(x̂) − z_ref) + K_i ξ by the estimate. Between the sampling instants the
//! filter integrates the nominal model and its covariance (continuous-discrete EKF, Jazwinski,
//! *Stochastic Processes and Filtering Theory*, 1970, §8.4; Simon, *Optimal State Estimation*,
//! 2006, §13.2):
//!
//! ```text
//! dx̂/dt = f_o(x̂) + g_o(x̂) u,      dP/dt = F P + P Fᵀ + Q,      F = ∂(f_o + g_o u)/∂x at x̂,
//! ```
//!
//! with u the input the controller applies (held). At each instant t_k (and at t0) it takes the
//! measurement y_k = c(x(t_k)) + σ ⊙ w_k (quantized where a quantum is set, or the sensor's
//! first-order lag state where a time constant is set) and updates, with H = ∂c/∂x at x̂,
//!
//! ```text
//! S = H P Hᵀ + R,   K = P Hᵀ S⁻¹,   x̂ ← x̂ + K (y_k − c(x̂)),
//! P ← (I − K H) P (I − K H)ᵀ + K R Kᵀ            (Joseph form, Bucy & Joseph 1968)
//! ```
//!
//! The noise is counter-based ([`normal`]): the draw of channel j at instant k of sample i is
//! a pure function of (seed, i, k, j), so a study gives bitwise the same numbers on any number
//! of threads, in any split into shards and on any executor. Plant process noise, where set,
//! is held over each sampling interval: ẋ gets w_i with w_i ~ N(0, σ_w,i²/T_s) on
//! [t_k, t_(k+1)), a zero-order-hold approximation of white noise of intensity σ_w,i².
//!
//! The covariance P is carried as integrated states, its upper triangle row by row
//! ([`packed`]), so it stays symmetric by construction.
//!
//! The other estimator is the high-gain observer of a system in normal form with Σr_i = n
//! ([`HighGain`]; Esfandiari & Khalil, *Int. J. Control* 56, 1992; Khalil, *Nonlinear Systems*,
//! 3rd ed., 2002, §14.5): it estimates the normal-form coordinates ẑ = (ŷ_i, ŷ_i', …) of each
//! output chain i from the measured output y_i,
//!
//! ```text
//! dẑ_i,k/dt = ẑ_i,k+1 + (a_i,k / ε^k) (y_i − ẑ_i,1),   k = 1 … r_i − 1,
//! dẑ_i,r/dt = φ_o,i + (a_i,r / ε^r) (y_i − ẑ_i,1),     φ_o = α_o(x̂) + β_o(x̂) u = v + β_o(x̂)(u − û),
//! ```
//!
//! x̂ = T⁻¹(ẑ) (compiled into the tape), with y_i the held sampled measurement in a sampled loop
//! and h_i(x) itself in a continuous one. After a transient of order ε the scaled errors
//! (z_k − ẑ_k)/ε^(r−k) are O(ε): the error of the k-th coordinate is O(ε^(r+1−k)).

use crate::error::{Error, Result};
use crate::math;
use crate::tape::{Lanes, Program};

/// The estimator of a closed loop and the measurement it runs on.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    /// Number of measured signals q.
    pub q: usize,
    /// The sensors: slots x (n), then the tape's constants; outputs c(x) (q), then
    /// H = ∂c/∂x (q×n, row-major).
    pub sensor: Program,
    /// Standard deviation of each measurement's noise, in its units (q; 0 for none).
    pub sigma: Vec<f64>,
    /// Quantization step of each measurement (q; 0 for none): y ← q·round(y/q).
    pub quantum: Vec<f64>,
    /// Sensor time constant of each measurement (q; 0 for none): the measured value is s with
    /// ṡ = (c(x) − s)/τ, s(t0) = c(x0).
    pub tau: Vec<f64>,
    /// The filter's measurement-noise covariance R (q×q, symmetric positive definite).
    pub r_cov: Vec<f64>,
    /// The filter's process-noise intensity Q (n×n, symmetric positive semidefinite).
    pub q_cov: Vec<f64>,
    /// The initial covariance P(t0) (n×n, symmetric positive definite).
    pub p0: Vec<f64>,
    /// The initial estimation error: x̂(t0) = x0 + e0 (n), before the first measurement.
    pub x0_error: Vec<f64>,
    /// A scenario column (index after the p parameters) that scales `x0_error` per sample.
    pub error_column: Option<usize>,
    /// A scenario column that scales the plant's noise (`sigma` and `process_sigma`) per sample.
    pub noise_column: Option<usize>,
    /// Plant process noise per state (n; 0 for none), σ_w,i in x-units per √time.
    pub process_sigma: Vec<f64>,
    /// Seed of the counter-based noise.
    pub seed: u64,
    /// The high-gain observer instead of the EKF (`r_cov`, `q_cov`, `p0` are then unused and
    /// may be empty).
    pub high_gain: Option<HighGain>,
}

/// A high-gain observer's settings (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct HighGain {
    /// The relative degrees r_i of the output chains (Σ r_i = n; chain i's coordinates follow
    /// those of chain i − 1 in z, and measurement i is output i).
    pub chains: Vec<usize>,
    /// a_i,k for every coordinate of z (n): each chain's s^r + a_1 s^(r−1) + … + a_r Hurwitz.
    pub gains: Vec<f64>,
    /// ε > 0.
    pub eps: f64,
    /// A scenario column holding each sample's ε instead (observer tuning as a Monte Carlo
    /// dimension).
    pub eps_column: Option<usize>,
}

impl Estimator {
    /// Number of integrated states the estimator adds: x̂ (n) and P (n(n+1)/2) for the EKF, ẑ
    /// (n) for the high-gain observer, then the sensor lags.
    pub fn n_states(&self, n: usize) -> usize {
        self.n_filter(n) + self.n_lags()
    }

    /// Number of the filter's own integrated states (x̂ and P, or ẑ).
    pub fn n_filter(&self, n: usize) -> usize {
        if self.high_gain.is_some() {
            n
        } else {
            n + n * (n + 1) / 2
        }
    }

    /// Number of sensors with a time constant (each a lag state).
    pub fn n_lags(&self) -> usize {
        self.tau.iter().filter(|&&t| t > 0.0).count()
    }

    /// Number of main-tape outputs the estimator adds after z: c(x) (q), then for the EKF
    /// f_o (n), g_o (n·m), ∂f_o/∂x (n·n), ∂g_o/∂x (n·m·n, entry ((i·m + j)·n + k) =
    /// ∂g_o[i,j]/∂x_k), for the high-gain observer x̂ = T⁻¹(ẑ) (n).
    pub fn n_outputs(&self, n: usize, m: usize) -> usize {
        if self.high_gain.is_some() {
            self.q + n
        } else {
            self.q + n + n * m + n * n + n * m * n
        }
    }

    /// Number of sensor-program outputs: c (q), H (q·n), and z(x) (n) for the high-gain observer.
    pub fn n_sensor_outputs(&self, n: usize) -> usize {
        self.q + self.q * n + if self.high_gain.is_some() { n } else { 0 }
    }

    /// Checks every field for `n` states and `n_const` constants and `n_scenario` scenario
    /// columns.
    pub fn validate(&self, n: usize, n_const: usize, n_scenario: usize) -> Result<()> {
        let q = self.q;
        if q == 0 {
            return Err(Error::input("an estimator needs at least one measurement"));
        }
        if self.sensor.n_slots() != n + n_const {
            return Err(Error::input(format!(
                "the sensor program reads {} slots but x and the constants are {n} + {n_const}",
                self.sensor.n_slots()
            )));
        }
        if self.sensor.n_outputs() != self.n_sensor_outputs(n) {
            return Err(Error::input(format!(
                "the sensor program has {} outputs but c, ∂c/∂x{} need {}",
                self.sensor.n_outputs(),
                if self.high_gain.is_some() { " and z" } else { "" },
                self.n_sensor_outputs(n)
            )));
        }
        for (name, v, want) in [
            ("measurement sigma", &self.sigma, q),
            ("quantum", &self.quantum, q),
            ("time constant", &self.tau, q),
            ("process_sigma", &self.process_sigma, n),
        ] {
            if v.len() != want {
                return Err(Error::input(format!("{name} must have {want} entries, got {}", v.len())));
            }
            if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !(x.is_finite() && **x >= 0.0)) {
                return Err(Error::input(format!("{name}[{i}] must be finite and >= 0, got {x}")));
            }
        }
        if self.x0_error.len() != n || self.x0_error.iter().any(|v| !v.is_finite()) {
            return Err(Error::input(format!("the initial estimation error must be {n} finite numbers")));
        }
        for (name, c) in [("error_column", self.error_column), ("noise_column", self.noise_column)] {
            if let Some(c) = c {
                if c >= n_scenario {
                    return Err(Error::input(format!("{name} {c} is out of range ({n_scenario} scenario values)")));
                }
            }
        }
        if let Some(hg) = &self.high_gain {
            if hg.chains.len() != q || hg.chains.iter().sum::<usize>() != n || hg.chains.contains(&0) {
                return Err(Error::input(format!(
                    "a high-gain observer needs one chain per measured output with Σ r_i = n = {n}, got {:?} for {q} outputs",
                    hg.chains
                )));
            }
            if hg.gains.len() != n || hg.gains.iter().any(|g| !(g.is_finite() && *g > 0.0)) {
                return Err(Error::input(format!("the high-gain observer's gains must be {n} finite numbers > 0")));
            }
            if !(hg.eps.is_finite() && hg.eps > 0.0) {
                return Err(Error::input(format!("the high-gain observer's ε must be finite and > 0, got {}", hg.eps)));
            }
            if let Some(c) = hg.eps_column {
                if c >= n_scenario {
                    return Err(Error::input(format!("eps_column {c} is out of range ({n_scenario} scenario values)")));
                }
            }
            return Ok(());
        }
        check_covariance("R", &self.r_cov, q, true)?;
        check_covariance("Q", &self.q_cov, n, false)?;
        check_covariance("P0", &self.p0, n, true)?;
        Ok(())
    }
}

/// `a` is a `k`×`k` symmetric matrix with finite entries, positive definite if `definite`
/// (else semidefinite: its Cholesky factorization of a + ε·diag may not fail).
fn check_covariance(name: &str, a: &[f64], k: usize, definite: bool) -> Result<()> {
    if a.len() != k * k || a.iter().any(|v| !v.is_finite()) {
        return Err(Error::input(format!("{name} must be {k}×{k} finite numbers")));
    }
    for i in 0..k {
        for j in 0..i {
            let (x, y) = (a[i * k + j], a[j * k + i]);
            if (x - y).abs() > 1e-12 * (x.abs() + y.abs()) {
                return Err(Error::input(format!("{name} must be symmetric: [{i},{j}] = {x} but [{j},{i}] = {y}")));
            }
        }
    }
    let scale = (0..k).map(|i| a[i * k + i].abs()).fold(0.0, f64::max);
    let mut b = a.to_vec();
    if !definite {
        for i in 0..k {
            b[i * k + i] += 1e-12 * scale.max(f64::MIN_POSITIVE);
        }
    }
    if !cholesky(&mut b, k) {
        let what = if definite { "positive definite" } else { "positive semidefinite" };
        return Err(Error::input(format!("{name} must be {what}")));
    }
    Ok(())
}

/// In-place Cholesky factorization of the symmetric `k`×`k` matrix `a` (lower factor in the
/// lower triangle); false if a pivot is not positive.
fn cholesky(a: &mut [f64], k: usize) -> bool {
    for j in 0..k {
        let mut d = a[j * k + j];
        for p in 0..j {
            d -= a[j * k + p] * a[j * k + p];
        }
        if !(d > 0.0) {
            return false;
        }
        let d = d.sqrt();
        a[j * k + j] = d;
        for i in j + 1..k {
            let mut s = a[i * k + j];
            for p in 0..j {
                s -= a[i * k + p] * a[j * k + p];
            }
            a[i * k + j] = s / d;
        }
    }
    true
}

/// Index of P[i, j] (i ≤ j) in the packed upper triangle of an `n`×`n` symmetric matrix,
/// row by row: (0,0), (0,1), …, (0,n−1), (1,1), ….
#[inline(always)]
pub fn packed(n: usize, i: usize, j: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    i * n + j - i - i * i.saturating_sub(1) / 2
}

/// The splitmix64 finalizer (Steele, Lea & Flood, OOPSLA 2014): a bijection of u64 whose
/// output bits each depend on every input bit.
#[inline(always)]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// 64 random bits, a function of the key (seed, sample, step, channel, draw) only.
#[inline(always)]
fn bits(seed: u64, sample: u64, step: u64, channel: u64, draw: u64) -> u64 {
    const GOLDEN: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut h = mix(seed.wrapping_add(GOLDEN));
    for word in [sample, step, channel, draw] {
        h = mix(h ^ word.wrapping_mul(GOLDEN).wrapping_add(GOLDEN));
    }
    h
}

/// A standard normal draw keyed by (seed, sample, step, channel): counter-based (no state),
/// so the same key gives the same number on any thread, shard or machine. Marsaglia's polar
/// method on uniforms in (−1, 1) from [`bits`], with the engine's own `ln` (bitwise the same
/// everywhere) and IEEE `sqrt`.
pub fn normal(seed: u64, sample: u64, step: u64, channel: u64) -> f64 {
    let uniform = |b: u64| ((b >> 11) as f64 + 0.5) * (2.0 / (1u64 << 53) as f64) - 1.0;
    let mut draw = 0u64;
    loop {
        let u = uniform(bits(seed, sample, step, channel, draw));
        let v = uniform(bits(seed, sample, step, channel, draw + 1));
        draw += 2;
        let s = u * u + v * v;
        if s < 1.0 && s > 0.0 {
            return u * (-2.0 * math::ln(s) / s).sqrt();
        }
    }
}

/// `out` (rows × cols, row-major) = init(i, j) + Σ_k a(i, k)·b(k, j), accumulated in k order;
/// `dims` = (rows, cols, inner). The closures index the operands (so transposes are free).
#[inline(always)]
fn product(
    out: &mut [f64],
    dims: (usize, usize, usize),
    init: impl Fn(usize, usize) -> f64,
    a: impl Fn(usize, usize) -> f64,
    b: impl Fn(usize, usize) -> f64,
) {
    let (rows, cols, inner) = dims;
    for i in 0..rows {
        for j in 0..cols {
            let mut acc = init(i, j);
            for k in 0..inner {
                acc += a(i, k) * b(k, j);
            }
            out[i * cols + j] = acc;
        }
    }
}

/// The scratch of the measurement update of one lane (no allocation per update).
#[derive(Debug, Clone)]
pub(crate) struct Update {
    ws: Lanes<1>,
    /// c and H at x̂; then the measurement.
    c_hat: Vec<f64>,
    h: Vec<f64>,
    meas: Vec<f64>,
    /// P (full n×n), P Hᵀ (n×q), S (q×q), K (n×q), I − K H (n×n), and a product.
    p: Vec<f64>,
    pht: Vec<f64>,
    s: Vec<f64>,
    k: Vec<f64>,
    a: Vec<f64>,
    t: Vec<f64>,
}

impl Update {
    pub(crate) fn new(e: &Estimator, n: usize, constants: &[f64]) -> Update {
        let q = e.q;
        let mut ws = e.sensor.lanes::<1>();
        for (c, &v) in constants.iter().enumerate() {
            ws.slots[n + c] = [v];
        }
        Update {
            ws,
            c_hat: vec![0.0; q],
            h: vec![0.0; q * n],
            meas: vec![0.0; q],
            p: vec![0.0; n * n],
            pht: vec![0.0; n * q],
            s: vec![0.0; q * q],
            k: vec![0.0; n * q],
            a: vec![0.0; n * n],
            t: vec![0.0; n * n],
        }
    }

    /// c(x) into `self.meas` (`out_c`) or c into `self.c_hat` and H into `self.h`.
    fn sensors(&mut self, e: &Estimator, x: &[f64], out_c: bool) {
        let n = x.len();
        for (s, &v) in self.ws.slots.iter_mut().zip(x) {
            *s = [v];
        }
        e.sensor.eval(&mut self.ws);
        let outs = e.sensor.outputs();
        for j in 0..e.q {
            let v = self.ws.regs[outs[j] as usize][0];
            if out_c {
                self.meas[j] = v;
            } else {
                self.c_hat[j] = v;
            }
        }
        if !out_c {
            for i in 0..e.q * n {
                self.h[i] = self.ws.regs[outs[e.q + i] as usize][0];
            }
        }
    }

    /// z(x) (n) of the high-gain observer's sensor program into `out`.
    pub(crate) fn normal_form(&mut self, e: &Estimator, x: &[f64], out: &mut [f64]) {
        let n = x.len();
        self.sensors(e, x, true);
        let outs = e.sensor.outputs();
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.ws.regs[outs[e.q + e.q * n + k] as usize][0];
        }
    }

    /// c(x) at the true state (the sensors' lag states where they have one, `lag`).
    pub(crate) fn initial_lags(&mut self, e: &Estimator, x: &[f64], lag: &mut [f64]) {
        self.sensors(e, x, true);
        let mut i = 0;
        for (j, &tau) in e.tau.iter().enumerate() {
            if tau > 0.0 {
                lag[i] = self.meas[j];
                i += 1;
            }
        }
    }

    /// The measurement of one lane at instant `step` of sample `sample` (`x` the true state,
    /// `lag` the sensors' lag states, `scale` multiplying the noise): the values the sensors
    /// report, in [`Self::measured`].
    pub(crate) fn measure(&mut self, e: &Estimator, x: &[f64], lag: &[f64], sample: u64, step: u64, scale: f64) {
        let q = e.q;
        self.sensors(e, x, true);
        let mut li = 0;
        for j in 0..q {
            if e.tau[j] > 0.0 {
                self.meas[j] = lag[li];
                li += 1;
            }
            if e.sigma[j] > 0.0 {
                self.meas[j] += scale * e.sigma[j] * normal(e.seed, sample, step, j as u64);
            }
            if e.quantum[j] > 0.0 {
                self.meas[j] = (self.meas[j] / e.quantum[j]).round() * e.quantum[j];
            }
        }
    }

    /// The last measurement (q).
    pub(crate) fn measured(&self) -> &[f64] {
        &self.meas
    }

    /// The EKF's measurement update of one lane with the measurement just taken
    /// ([`Self::measure`]): `est` = [x̂ (n), P packed] updated in place.
    pub(crate) fn update(&mut self, e: &Estimator, est: &mut [f64], n: usize) {
        let q = e.q;
        let (xh, pk) = est.split_at_mut(n);
        self.sensors(e, xh, false);
        for i in 0..n {
            for j in 0..n {
                self.p[i * n + j] = pk[packed(n, i, j)];
            }
        }
        // P Hᵀ (n×q) and S = H P Hᵀ + R (q×q).
        let (p, h) = (&self.p, &self.h);
        product(&mut self.pht, (n, q, n), |_, _| 0.0, |i, k| p[i * n + k], |k, j| h[j * n + k]);
        let pht = &self.pht;
        product(&mut self.s, (q, q, n), |i, j| e.r_cov[i * q + j], |i, k| h[i * n + k], |k, j| pht[k * q + j]);
        // K = P Hᵀ S⁻¹: S = L Lᵀ (Cholesky), then each row of K solves L Lᵀ kᵀ = (P Hᵀ)ᵀ.
        if !cholesky(&mut self.s, q) {
            // S = H P Hᵀ + R with R positive definite is positive definite unless P has lost
            // it (or gone non-finite): the estimate is lost, and so is the trajectory.
            est.iter_mut().for_each(|v| *v = f64::NAN);
            return;
        }
        for i in 0..n {
            let row = &mut self.k[i * q..(i + 1) * q];
            row.copy_from_slice(&self.pht[i * q..(i + 1) * q]);
            for a in 0..q {
                let mut v = row[a];
                for b in 0..a {
                    v -= self.s[a * q + b] * row[b];
                }
                row[a] = v / self.s[a * q + a];
            }
            for a in (0..q).rev() {
                let mut v = row[a];
                for b in a + 1..q {
                    v -= self.s[b * q + a] * row[b];
                }
                row[a] = v / self.s[a * q + a];
            }
        }
        // x̂ ← x̂ + K (y − c(x̂)).
        for i in 0..n {
            let mut acc = 0.0;
            for j in 0..q {
                acc += self.k[i * q + j] * (self.meas[j] - self.c_hat[j]);
            }
            xh[i] += acc;
        }
        // Joseph form: A = I − K H, P ← A P Aᵀ + K R Kᵀ (only the upper triangle is kept).
        let (kg, h, p) = (&self.k, &self.h, &self.p);
        product(&mut self.a, (n, n, q), |i, j| if i == j { 1.0 } else { 0.0 }, |i, k| -kg[i * q + k], |k, j| h[k * n + j]);
        let a = &self.a;
        product(&mut self.t, (n, n, n), |_, _| 0.0, |i, k| a[i * n + k], |k, j| p[k * n + j]);
        for i in 0..n {
            for j in i..n {
                let mut acc = 0.0;
                for k in 0..n {
                    acc += self.t[i * n + k] * self.a[j * n + k];
                }
                let mut kr = 0.0;
                for a in 0..q {
                    let mut rk = 0.0;
                    for b in 0..q {
                        rk += e.r_cov[a * q + b] * self.k[j * q + b];
                    }
                    kr += self.k[i * q + a] * rk;
                }
                pk[packed(n, i, j)] = acc + kr;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_indices_run_row_by_row_through_the_upper_triangle() {
        for n in 1..6 {
            let mut k = 0;
            for i in 0..n {
                for j in i..n {
                    assert_eq!(packed(n, i, j), k, "n = {n}, ({i}, {j})");
                    assert_eq!(packed(n, j, i), k);
                    k += 1;
                }
            }
            assert_eq!(k, n * (n + 1) / 2);
        }
    }

    #[test]
    fn the_noise_is_a_function_of_its_key() {
        let a = normal(7, 3, 11, 1);
        assert_eq!(a.to_bits(), normal(7, 3, 11, 1).to_bits());
        for other in [normal(8, 3, 11, 1), normal(7, 4, 11, 1), normal(7, 3, 12, 1), normal(7, 3, 11, 2)] {
            assert_ne!(a, other);
        }
        // Moments of 2·10⁵ draws: mean 0 ± 4.5σ/√N, variance 1 ± 4.5·√2/√N, kurtosis 3 ± 0.1.
        let n = 200_000u64;
        let xs: Vec<f64> = (0..n).map(|i| normal(1, i / 100, i % 100, 0)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let kurt = xs.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n as f64 / (var * var);
        let sd = 1.0 / (n as f64).sqrt();
        assert!(mean.abs() < 4.5 * sd, "mean {mean}");
        assert!((var - 1.0).abs() < 4.5 * 2f64.sqrt() * sd, "variance {var}");
        assert!((kurt - 3.0).abs() < 0.1, "kurtosis {kurt}");
    }

    #[test]
    fn covariances_are_checked() {
        assert!(check_covariance("R", &[1.0, 0.5, 0.5, 1.0], 2, true).is_ok());
        assert!(check_covariance("Q", &[0.0, 0.0, 0.0, 0.0], 2, false).is_ok());
        for (a, definite, want) in [
            (vec![1.0, 0.5, 0.4, 1.0], true, "must be symmetric"),
            (vec![1.0, 2.0, 2.0, 1.0], true, "positive definite"),
            (vec![0.0, 0.0, 0.0, 0.0], true, "positive definite"),
            (vec![-1.0, 0.0, 0.0, 0.0], false, "positive semidefinite"),
            (vec![1.0, f64::NAN, 0.0, 1.0], true, "finite"),
        ] {
            match check_covariance("R", &a, 2, definite) {
                Err(Error::Input(msg)) => assert!(msg.contains(want), "{msg}"),
                other => panic!("{a:?}: {other:?}"),
            }
        }
    }
}
