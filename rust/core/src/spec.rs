//! What a closed loop is besides its tape: [`ClosedLoopSpec`], and its validation.
//!
//! Dimensions (n states, m inputs = outputs, p uncertain parameters, r normal-form
//! coordinates), the outer loop's gains and set-points (paper eqs. 21 and 35,
//! v = K(z − z_ref) + K_i ξ), input limits, the state box, the settling band and the selected
//! metric integrals. [`ClosedLoopSpec::validate`] checks all of it, and that the tape reads
//! and writes what the layout of [`crate::closed_loop`] needs, before
//! [`crate::ClosedLoop::new`] builds anything; the right-hand side itself lives in
//! `closed_loop.rs`.

use crate::codegen::Codegen;
use crate::error::{Error, Result};
use crate::estimate::Estimator;
use crate::metrics::Quadratures;
use crate::signal::Signals;
use crate::tape::Program;

/// Everything the engine needs to know about one closed loop besides the tape.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopSpec {
    /// States.
    pub n: usize,
    /// Inputs = outputs.
    pub m: usize,
    /// Uncertain parameters θ (set per sample).
    pub p: usize,
    /// Run-time constants of the tape.
    pub constants: Vec<f64>,
    /// Length of the normal-form coordinates z = (h_i, L_f h_i, …).
    pub r: usize,
    /// Outer gain K, m×r row-major (v = K(z − z_ref)).
    pub k: Vec<f64>,
    /// Set-point of z, length r.
    pub z_ref: Vec<f64>,
    /// Integral gain K_i, m×m row-major, on ξ̇ = y − y_ref; `None` for no integral action.
    pub ki: Option<Vec<f64>>,
    /// Anti-windup by back-calculation, m×m row-major: ξ̇ = y − y_ref + K_aw (u − û), û the
    /// unsaturated input and u its saturated value (zero while no input is at a limit), so the
    /// integrators track what the actuators deliver instead of winding up. `None`: no anti-windup.
    pub kaw: Option<Vec<f64>>,
    /// Sampled-data control: the controller (inner loop, outer gain, limits) is evaluated at
    /// t0 + k·T_s from the state there and its input held in between (zero-order hold); the
    /// plant (and ξ, the metric integrals) is integrated continuously. `None`: continuous.
    pub sample_time: Option<f64>,
    /// With `sample_time`: one sample of computation delay — the input computed at t_k is
    /// applied from t_(k+1) (the first interval applies the one computed at t0).
    pub delay: bool,
    /// With a sampled controller and integral action: a discrete integrator in the controller,
    /// ξ_(k+1) = ξ_k + T_s (e_k + K_aw (u_k − û_k)) at each sampling instant (forward Euler,
    /// e_k = y(t_k) − y_ref(t_k)), held in between; `false`: ξ̇ = e integrated continuously.
    pub discrete_integral: bool,
    /// Output set-point, length m (metrics and integral action).
    pub y_ref: Vec<f64>,
    /// Steady-state input, length m (control effort ∫‖u − u_ref‖²).
    pub u_ref: Vec<f64>,
    /// Input limits, length m each (±∞ for none).
    pub u_min: Vec<f64>,
    pub u_max: Vec<f64>,
    /// State box, length n each; leaving it ends a trajectory as diverged (±∞ for none).
    pub x_min: Vec<f64>,
    pub x_max: Vec<f64>,
    /// Settling band per output: max(settle_rel·|y_i(t0) − y_ref,i|, settle_abs_i).
    pub settle_rel: f64,
    /// Absolute settling band, length 1 or m.
    pub settle_abs: Vec<f64>,
    /// Which metric integrals are carried as extra states (the others are reported as NaN
    /// and cost nothing).
    pub quadratures: Quadratures,
    /// References, disturbances and drift as functions of time, and the per-sample scenario
    /// values that scale them ([`crate::signal`]); empty by default.
    pub signals: Signals,
    /// Output feedback: the controller runs on the estimate x̂ of a continuous-discrete EKF
    /// fed by noisy sampled measurements ([`crate::estimate`]); needs a sampled controller.
    /// The tape then reads x̂ (n slots after the constants), evaluates α_o, β_o and z at x̂,
    /// and has the estimator's outputs after z ([`Estimator::n_outputs`]). `None`: full state.
    pub estimator: Option<Estimator>,
    /// Which evaluator runs the kernels: machine code ([`Codegen::Native`], the default
    /// unless `ROBUSTIOL_CODEGEN=interpreter`) or the interpreter. Results are bitwise the
    /// same; where code cannot be generated the loop interprets ([`crate::ClosedLoop::codegen`]).
    pub codegen: Codegen,
}

impl ClosedLoopSpec {
    /// A spec with no integral action, no limits, an unbounded state box, a 2 % settling
    /// band, and zero references (set them before use).
    pub fn new(n: usize, m: usize, p: usize, constants: Vec<f64>, r: usize, k: Vec<f64>) -> Self {
        ClosedLoopSpec {
            n,
            m,
            p,
            constants,
            r,
            k,
            z_ref: vec![0.0; r],
            ki: None,
            kaw: None,
            sample_time: None,
            delay: false,
            discrete_integral: false,
            y_ref: vec![0.0; m],
            u_ref: vec![0.0; m],
            u_min: vec![f64::NEG_INFINITY; m],
            u_max: vec![f64::INFINITY; m],
            x_min: vec![f64::NEG_INFINITY; n],
            x_max: vec![f64::INFINITY; n],
            settle_rel: 0.02,
            settle_abs: vec![0.0],
            quadratures: Quadratures::default(),
            signals: Signals::default(),
            estimator: None,
            codegen: Codegen::from_env(),
        }
    }

    /// Number of tape outputs the layout needs: f (n), g (n×m), h (m), α_o (m), β_o (m×m),
    /// z (r), then the estimator's (see [`Estimator::n_outputs`]).
    pub fn n_outputs(&self) -> usize {
        self.z_offset() + self.r + self.estimator.as_ref().map_or(0, |e| e.n_outputs(self.n, self.m))
    }

    /// Number of tape slots: x (n), θ (p), the constants, and x̂ (n) with an estimator.
    pub fn n_slots(&self) -> usize {
        self.n + self.p + self.constants.len() + if self.estimator.is_some() { self.n } else { 0 }
    }

    /// Index of z's first entry among the tape outputs.
    pub fn z_offset(&self) -> usize {
        self.n + self.n * self.m + self.m + self.m + self.m * self.m
    }

    /// Whether the controller is sampled (a fixed T_s or one per sample).
    pub fn sampled(&self) -> bool {
        self.sample_time.is_some() || self.signals.sample_time_column.is_some()
    }

    /// Columns of θ per sample: the p parameters, then the scenario values.
    pub fn theta_width(&self) -> usize {
        self.p + self.signals.n_scenario
    }

    /// Checks every field, and that `program` reads n + p + n_const slots and writes the
    /// outputs of the tape layout. The messages name the offending field (the Python tests
    /// match on them).
    pub fn validate(&self, program: &Program) -> Result<()> {
        let s = self;
        if s.n == 0 || s.m == 0 {
            return Err(Error::input(format!(
                "a closed loop needs n ≥ 1 states and m ≥ 1 inputs, got n = {}, m = {}",
                s.n, s.m
            )));
        }
        let slots = s.n_slots();
        if program.n_slots() != slots {
            return Err(Error::input(format!(
                "the program reads {} slots but the closed loop supplies n + p + n_const{} = {} + {} + {}{} = {slots}",
                program.n_slots(),
                if s.estimator.is_some() { " + n (x̂)" } else { "" },
                s.n,
                s.p,
                s.constants.len(),
                if s.estimator.is_some() { format!(" + {}", s.n) } else { String::new() },
            )));
        }
        let outs = s.n_outputs();
        if program.n_outputs() != outs {
            return Err(Error::input(format!(
                "the program has {} outputs but f, g, h, alpha, beta, z{} need {outs}",
                program.n_outputs(),
                if s.estimator.is_some() { " and the estimator's" } else { "" },
            )));
        }
        if let Some(e) = &s.estimator {
            let ideal = e.sigma.iter().chain(&e.quantum).chain(&e.process_sigma).all(|&v| v == 0.0);
            if !s.sampled() && !(e.high_gain.is_some() && ideal) {
                return Err(Error::input(
                    "an estimator needs a sampled controller (a sample time): it measures at the sampling instants \
                     (only a high-gain observer on noise-free, unquantized sensors runs in continuous time)",
                ));
            }
            e.validate(s.n, s.constants.len(), s.signals.n_scenario)?;
        }
        check_finite("constants", &s.constants)?;
        check_len("K", &s.k, s.m * s.r)?;
        check_finite("K", &s.k)?;
        check_len("z_ref", &s.z_ref, s.r)?;
        check_finite("z_ref", &s.z_ref)?;
        if let Some(kaw) = &s.kaw {
            check_len("K_aw", kaw, s.m * s.m)?;
            check_finite("K_aw", kaw)?;
        }
        if let Some(ts) = s.sample_time {
            if !(ts.is_finite() && ts > 0.0) {
                return Err(Error::input(format!("the sample time T_s must be finite and > 0, got {ts}")));
            }
        } else if s.delay && s.signals.sample_time_column.is_none() {
            return Err(Error::input("a computation delay needs a sample time".to_string()));
        }
        s.signals.validate(s.m, s.r, s.p, s.constants.len())?;
        if s.discrete_integral && !(s.sampled() && s.ki.is_some()) {
            return Err(Error::input("a discrete integrator needs a sampled controller (a sample time) with integral action (Ki)"));
        }
        if let Some(ki) = &s.ki {
            check_len("Ki", ki, s.m * s.m)?;
            check_finite("Ki", ki)?;
        }
        for (name, v, want) in [
            ("y_ref", &s.y_ref, s.m),
            ("u_ref", &s.u_ref, s.m),
        ] {
            check_len(name, v, want)?;
            check_finite(name, v)?;
        }
        for (name, v, want) in [
            ("u_min", &s.u_min, s.m),
            ("u_max", &s.u_max, s.m),
            ("x_min", &s.x_min, s.n),
            ("x_max", &s.x_max, s.n),
        ] {
            check_len(name, v, want)?;
            check_not_nan(name, v)?;
        }
        for (i, (lo, hi)) in s.u_min.iter().zip(&s.u_max).enumerate() {
            if lo > hi {
                return Err(Error::input(format!("u_min[{i}] = {lo} > u_max[{i}] = {hi}")));
            }
        }
        for (i, (lo, hi)) in s.x_min.iter().zip(&s.x_max).enumerate() {
            if lo >= hi {
                return Err(Error::input(format!("x_min[{i}] = {lo} must be < x_max[{i}] = {hi}")));
            }
        }
        if !(s.settle_rel.is_finite() && s.settle_rel >= 0.0) {
            return Err(Error::input(format!("settle_rel must be finite and >= 0, got {}", s.settle_rel)));
        }
        if s.settle_abs.len() != 1 && s.settle_abs.len() != s.m {
            return Err(Error::input(format!(
                "settle_abs must have 1 or {} entries, got {}",
                s.m,
                s.settle_abs.len()
            )));
        }
        if s.settle_abs.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::input("settle_abs must be finite and >= 0"));
        }
        Ok(())
    }
}

/// `v` has `want` entries.
fn check_len(name: &str, v: &[f64], want: usize) -> Result<()> {
    if v.len() != want {
        return Err(Error::input(format!("{name} must have {want} entries, got {}", v.len())));
    }
    Ok(())
}

/// Every entry of `v` is finite (the error names the first that is not).
pub(crate) fn check_finite(name: &str, v: &[f64]) -> Result<()> {
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(Error::input(format!("{name}[{i}] is not finite ({x})")));
    }
    Ok(())
}

/// No entry of `v` is NaN (±∞ are allowed: no limit).
fn check_not_nan(name: &str, v: &[f64]) -> Result<()> {
    if let Some(i) = v.iter().position(|x| x.is_nan()) {
        return Err(Error::input(format!("{name}[{i}] is NaN")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tape::{Instr, Op};

    /// A program with `slots` slots and `outputs` outputs (all slot 0): only its shape matters.
    fn program(slots: u32, outputs: usize) -> Program {
        Program::new(slots, 1, vec![], vec![Instr::new(Op::Load, 0, 0, 0)], vec![0; outputs]).unwrap()
    }

    #[test]
    fn validate_names_the_bad_field() {
        // n = 1, m = 1, p = 0, r = 1: 1 slot, 6 outputs.
        let good = ClosedLoopSpec::new(1, 1, 0, vec![], 1, vec![-1.0]);
        let prog = program(1, 6);
        let (two_slots, seven_outputs) = (program(2, 6), program(1, 7));
        assert_eq!(good.n_outputs(), 6);
        assert_eq!(good.z_offset(), 5);
        good.validate(&prog).unwrap();
        let cases: Vec<(ClosedLoopSpec, &Program, &str)> = vec![
            (ClosedLoopSpec { m: 0, ..good.clone() }, &prog, "m ≥ 1 inputs"),
            (good.clone(), &two_slots, "reads 2 slots"),
            (good.clone(), &seven_outputs, "has 7 outputs"),
            (ClosedLoopSpec { k: vec![1.0, 2.0], ..good.clone() }, &prog, "K must have 1 entries, got 2"),
            (ClosedLoopSpec { k: vec![f64::NAN], ..good.clone() }, &prog, "K[0] is not finite"),
            (ClosedLoopSpec { ki: Some(vec![]), ..good.clone() }, &prog, "Ki must have 1 entries"),
            (ClosedLoopSpec { y_ref: vec![f64::INFINITY], ..good.clone() }, &prog, "y_ref[0] is not finite"),
            (ClosedLoopSpec { u_min: vec![f64::NAN], ..good.clone() }, &prog, "u_min[0] is NaN"),
            (ClosedLoopSpec { u_min: vec![1.0], u_max: vec![0.0], ..good.clone() }, &prog, "u_min[0] = 1 > u_max[0] = 0"),
            (ClosedLoopSpec { x_min: vec![1.0], x_max: vec![1.0], ..good.clone() }, &prog, "x_min[0] = 1 must be < x_max[0] = 1"),
            (ClosedLoopSpec { settle_rel: -0.1, ..good.clone() }, &prog, "settle_rel must be finite and >= 0"),
            (ClosedLoopSpec { settle_abs: vec![0.0; 2], ..good.clone() }, &prog, "settle_abs must have 1 or 1 entries"),
            (ClosedLoopSpec { settle_abs: vec![-1.0], ..good.clone() }, &prog, "settle_abs must be finite and >= 0"),
        ];
        for (spec, prog, want) in cases {
            match spec.validate(prog) {
                Err(Error::Input(msg)) => assert!(msg.contains(want), "{msg:?} does not contain {want:?}"),
                other => panic!("{want}: {other:?}"),
            }
        }
    }
}
