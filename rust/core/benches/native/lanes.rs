//! The limit reference: the closed loop of [`Native`] written by hand over the engine's lanes —
//! structure of arrays, 8 trajectories per pass, the engine's vectorizable `math::exp` in the
//! right-hand side and `exp(ln(err)/−5)` in the step control, the same Dormand–Prince 5(4) and
//! per-lane step control as the scalar loop, a finished lane taking the next sample. No tape,
//! no dispatch, nothing general: what this machine can do for this problem, with the AVX2
//! build where the CPU has it (no FMA, as the engine). `benches/engine.rs` checks that it
//! takes the scalar loop's steps (up to the roundoff the two exps differ by) and reports the
//! engine against it.

use super::*;
use robustiol_core::math;

/// Lanes per pass (the engine's).
pub const L: usize = robustiol_core::LANES;
type V = [f64; L];

/// One lane's bookkeeping.
#[derive(Clone, Copy)]
struct Lane {
    sample: usize,
    t: f64,
    h: f64,
    after_reject: bool,
    steps: u64,
    rejected: u64,
    attempts: u64,
    nfev: u64,
}

impl Native {
    /// The right-hand side of [`Native::rhs`] on every lane (math::exp instead of libm's):
    /// dy, y and u per lane, and whether β_o was regular.
    #[inline(always)]
    fn rhs_lanes(&self, a2: &V, s: &[V; DIM], dy: &mut [V; DIM], y_out: &mut [V; 2], u_out: &mut [V; 2]) -> [bool; L] {
        let mut ok = [true; L];
        for l in 0..L {
            let (ca, cb, temp) = (s[0][l], s[1][l], s[2][l]);
            let inv_rt = 1.0 / (self.gas_r * temp);
            let x1 = math::exp(-self.e1 * inv_rt);
            let x2 = math::exp(-self.e2 * inv_rt);
            let x3 = math::exp(-self.e3 * inv_rt);
            let r1 = self.a1 * ca * x1;
            let r2 = a2[l] * (cb * x2);
            let r2n = self.a2_nominal * (cb * x2);
            let r3 = self.a3 * (ca * ca) * x3;
            let heat_scale = self.inv_rcp * self.heat_sign;
            let heat_13 = self.dh1 * r1 + self.dh3 * r3;
            let f = [-(r1 + r3), r1 - r2, heat_scale * (heat_13 + self.dh2 * r2)];
            let g00 = self.ca_feed - ca;
            let g10 = -cb;
            let g20 = self.inv_rcp * (self.t_feed - temp);
            let g21 = self.inv_vrcp;
            let alpha = [r1 - r2n, heat_scale * (heat_13 + self.dh2 * r2n)];
            let y = [cb, temp];
            let dz = [y[0] - self.z_ref[0], y[1] - self.z_ref[1]];
            let v = [
                self.k[0][0] * dz[0] + self.k[0][1] * dz[1],
                self.k[1][0] * dz[0] + self.k[1][1] * dz[1],
            ];
            let (b00, b10, b11) = (g10, g20, g21);
            let (q0, q1) = (v[0] - alpha[0], v[1] - alpha[1]);
            let det = b00 * b11;
            ok[l] = det.abs() > 1e-12 * det.abs() && det.is_finite();
            let u = [(q0 * b11) / det, (b00 * q1 - b10 * q0) / det];
            let e = [y[0] - self.y_ref[0], y[1] - self.y_ref[1]];
            let du = [u[0] - self.u_ref[0], u[1] - self.u_ref[1]];
            dy[0][l] = f[0] + g00 * u[0];
            dy[1][l] = f[1] + g10 * u[0];
            dy[2][l] = f[2] + g20 * u[0] + g21 * u[1];
            dy[3][l] = e[0] * e[0];
            dy[4][l] = e[1] * e[1];
            dy[5][l] = e[0].abs();
            dy[6][l] = e[1].abs();
            dy[7][l] = du[0] * du[0] + du[1] * du[1];
            y_out[0][l] = y[0];
            y_out[1][l] = y[1];
            u_out[0][l] = u[0];
            u_out[1][l] = u[1];
        }
        ok
    }

    /// Runs every sample on [`L`] lanes (the AVX2 build where the CPU has it), writing metrics
    /// rows (n × WIDTH) and status codes like [`Native::run`].
    pub fn run_lanes(&self, a2: &[f64], x0: &[f64; 3], metrics: &mut [f64], status: &mut [u8]) {
        #[cfg(target_arch = "x86_64")]
        if robustiol_core::simd::level() == robustiol_core::simd::Level::Avx2 {
            // SAFETY: the CPU has AVX2 (checked at run time by `simd::level`).
            unsafe { self.run_lanes_avx2(a2, x0, metrics, status) };
            return;
        }
        self.run_lanes_impl(a2, x0, metrics, status);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_lanes_avx2(&self, a2: &[f64], x0: &[f64; 3], metrics: &mut [f64], status: &mut [u8]) {
        self.run_lanes_impl(a2, x0, metrics, status);
    }

    #[inline(always)]
    fn run_lanes_impl(&self, a2: &[f64], x0: &[f64; 3], metrics: &mut [f64], status: &mut [u8]) {
        let n = a2.len();
        let mut lane = [Lane { sample: usize::MAX, t: 0.0, h: 0.0, after_reject: false, steps: 0, rejected: 0, attempts: 0, nfev: 0 }; L];
        let mut obs: Vec<Observer> = (0..L).map(|_| Observer::new()).collect();
        let mut theta: V = [a2.first().copied().unwrap_or(0.0); L];
        let (mut y, mut k1) = ([[0.0; L]; DIM], [[0.0; L]; DIM]);
        let mut ks = [[[0.0; L]; DIM]; 6];
        let (mut tmp, mut ynew) = ([[0.0; L]; DIM], [[0.0; L]; DIM]);
        let (mut yo, mut uo) = ([[0.0; L]; 2], [[0.0; L]; 2]);
        let mut next = 0usize;
        let mut active = [false; L];
        let finish = |ln: &Lane, obs: &Observer, y: &[V; DIM], l: usize, st: Status, metrics: &mut [f64], status: &mut [u8]| {
            let mut yl = [0.0; DIM];
            for i in 0..DIM {
                yl[i] = y[i][l];
            }
            let res = obs.result(st, ln.t, ln.steps, ln.rejected, ln.nfev, yl);
            metrics[ln.sample * WIDTH..(ln.sample + 1) * WIDTH].copy_from_slice(&res.metrics());
            status[ln.sample] = st as u8;
        };
        loop {
            // Lanes without a trajectory take the next sample: first evaluation, first
            // observation and Hairer's starting step, on all lanes at once (the others' results
            // are not used).
            let fresh: Vec<usize> = (0..L).filter(|&l| !active[l] && next < n).collect();
            if !fresh.is_empty() {
                for &l in &fresh {
                    lane[l] = Lane { sample: next, t: self.t0, h: 0.0, after_reject: false, steps: 0, rejected: 0, attempts: 0, nfev: 1 };
                    next += 1;
                    theta[l] = a2[lane[l].sample];
                    for i in 0..DIM {
                        y[i][l] = if i < 3 { x0[i] } else { 0.0 };
                    }
                    obs[l] = Observer::new();
                }
                let ok = self.rhs_lanes(&theta, &y, &mut tmp, &mut yo, &mut uo);
                let mut h0 = [0.0; L];
                for &l in &fresh {
                    for i in 0..DIM {
                        k1[i][l] = tmp[i][l];
                    }
                    let col = |v: &[V; DIM]| -> [f64; DIM] { std::array::from_fn(|i| v[i][l]) };
                    let (yl, kl) = (col(&y), col(&k1));
                    if !ok[l] {
                        finish(&lane[l], &obs[l], &y, l, Status::SingularBeta, metrics, status);
                        continue;
                    }
                    if yl.iter().chain(&kl).any(|v| !v.is_finite()) {
                        finish(&lane[l], &obs[l], &y, l, Status::Diverged, metrics, status);
                        continue;
                    }
                    active[l] = true;
                    obs[l].observe(lane[l].t, &Aux { y: [yo[0][l], yo[1][l]], u: [uo[0][l], uo[1][l]] }, &yl[..3], &self.y_ref, self.settle_rel);
                    let d0 = self.norm(&yl, &yl);
                    let d1 = self.norm(&kl, &yl);
                    let h = if d0 < 1e-5 || d1 < 1e-5 { 1e-6 } else { 0.01 * d0 / d1 };
                    h0[l] = h.min(self.t_final - lane[l].t);
                    for i in 0..DIM {
                        tmp[i][l] = yl[i] + h0[l] * kl[i];
                    }
                }
                let ok = self.rhs_lanes(&theta, &tmp, &mut ks[0], &mut yo, &mut uo);
                for &l in fresh.iter().filter(|&&l| active[l]) {
                    lane[l].nfev += 1;
                    let yl: [f64; DIM] = std::array::from_fn(|i| y[i][l]);
                    lane[l].h = if ok[l] {
                        let df: [f64; DIM] = std::array::from_fn(|i| (ks[0][i][l] - k1[i][l]) / h0[l]);
                        let d1 = self.norm(&std::array::from_fn(|i| k1[i][l]), &yl);
                        let d2 = self.norm(&df, &yl);
                        let h1 = if d1 <= 1e-15 && d2 <= 1e-15 { (h0[l] * 1e-3).max(1e-6) } else { (0.01 / d1.max(d2)).powf(1.0 / 5.0) };
                        let hl = (100.0 * h0[l]).min(h1);
                        if hl.is_finite() && hl > 0.0 {
                            hl
                        } else {
                            h0[l]
                        }
                    } else {
                        h0[l]
                    };
                }
            }
            if !active.iter().any(|&a| a) {
                break;
            }
            // One Dormand–Prince step on every lane, each with its own h.
            let mut hs = [0.0; L];
            let mut last = [false; L];
            for l in 0..L {
                let ln = &mut lane[l];
                let floor = 10.0 * (next_up(ln.t.abs()) - ln.t.abs());
                let h = ln.h.max(floor);
                let rest = self.t_final - ln.t;
                last[l] = h >= rest || rest - h <= 1e-10 * h;
                hs[l] = if last[l] { rest } else { h };
                ln.attempts += 1;
                ln.nfev += 6;
            }
            let mut ok = [true; L];
            let stages: [&[f64]; 5] = [&[A21], &[A31, A32], &[A41, A42, A43], &[A51, A52, A53, A54], &[A61, A62, A63, A64, A65]];
            for (s, a) in stages.iter().enumerate() {
                for i in 0..DIM {
                    for l in 0..L {
                        let mut acc = a[0] * k1[i][l];
                        for (j, &aj) in a.iter().enumerate().skip(1) {
                            acc += aj * ks[j - 1][i][l];
                        }
                        tmp[i][l] = y[i][l] + hs[l] * acc;
                    }
                }
                let (done, rest) = ks.split_at_mut(s);
                let _ = done;
                let good = self.rhs_lanes(&theta, &tmp, &mut rest[0], &mut yo, &mut uo);
                for l in 0..L {
                    ok[l] &= good[l];
                }
            }
            for i in 0..DIM {
                for l in 0..L {
                    ynew[i][l] = y[i][l] + hs[l] * (B1 * k1[i][l] + B3 * ks[1][i][l] + B4 * ks[2][i][l] + B5 * ks[3][i][l] + B6 * ks[4][i][l]);
                }
            }
            let good = self.rhs_lanes(&theta, &ynew, &mut ks[5], &mut yo, &mut uo);
            let mut acc = [0.0; L];
            for i in 0..DIM {
                for l in 0..L {
                    let e = E1 * k1[i][l] + E3 * ks[1][i][l] + E4 * ks[2][i][l] + E5 * ks[3][i][l] + E6 * ks[4][i][l] + E7 * ks[5][i][l];
                    let sc = self.atol + self.rtol * y[i][l].abs().max(ynew[i][l].abs());
                    let r = hs[l] * e / sc;
                    acc[l] += r * r;
                }
            }
            let mut err = [0.0; L];
            let mut pw = [0.0; L];
            for l in 0..L {
                ok[l] &= good[l];
                err[l] = (acc[l] / DIM as f64).sqrt();
                // err^(−1/5) as the engine takes it, on all lanes at once.
                pw[l] = math::exp(math::ln(err[l]) * ERR_EXP);
            }
            for l in 0..L {
                if !active[l] {
                    continue;
                }
                let ln = &mut lane[l];
                let (reject, cause) = if !ok[l] {
                    (Some(MIN_FACTOR), Status::SingularBeta)
                } else if !err[l].is_finite() {
                    (Some(MIN_FACTOR), Status::Diverged)
                } else if err[l] >= 1.0 {
                    (Some((SAFETY * pw[l]).max(MIN_FACTOR)), Status::StepUnderflow)
                } else {
                    (None, Status::Ok)
                };
                if let Some(fac) = reject {
                    ln.rejected += 1;
                    ln.after_reject = true;
                    ln.h = hs[l] * fac;
                    let floor = 10.0 * (next_up(ln.t.abs()) - ln.t.abs());
                    if ln.attempts >= self.max_steps {
                        active[l] = false;
                        finish(ln, &obs[l], &y, l, Status::StepLimit, metrics, status);
                    } else if ln.h < floor {
                        active[l] = false;
                        finish(ln, &obs[l], &y, l, cause, metrics, status);
                    }
                    continue;
                }
                let mut factor = if err[l] == 0.0 { MAX_FACTOR } else { (SAFETY * pw[l]).min(MAX_FACTOR) };
                if ln.after_reject {
                    factor = factor.min(1.0);
                }
                for i in 0..DIM {
                    y[i][l] = ynew[i][l];
                    k1[i][l] = ks[5][i][l];
                }
                ln.t = if last[l] { self.t_final } else { ln.t + hs[l] };
                ln.steps += 1;
                ln.after_reject = false;
                ln.h = hs[l] * factor;
                let yl: [f64; DIM] = std::array::from_fn(|i| y[i][l]);
                if yl.iter().any(|v| !v.is_finite()) {
                    active[l] = false;
                    finish(ln, &obs[l], &y, l, Status::Diverged, metrics, status);
                    continue;
                }
                obs[l].observe(ln.t, &Aux { y: [yo[0][l], yo[1][l]], u: [uo[0][l], uo[1][l]] }, &yl[..3], &self.y_ref, self.settle_rel);
                if last[l] {
                    active[l] = false;
                    finish(ln, &obs[l], &y, l, Status::Ok, metrics, status);
                } else if ln.attempts >= self.max_steps {
                    active[l] = false;
                    finish(ln, &obs[l], &y, l, Status::StepLimit, metrics, status);
                }
            }
        }
    }
}
