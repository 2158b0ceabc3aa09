//! Explicit Runge–Kutta integration over lanes.
//!
//! [`run_lanes`] integrates a [`LaneProblem`] for a range of samples on `L` lanes. Every lane
//! keeps its own time, step size and accept/reject decisions (no lockstep); all lanes share one
//! pass over the stages so that the problem's right-hand side is evaluated for `L` states at
//! once. A lane that finishes takes the next sample at once. The arithmetic applied to one
//! lane never depends on the other lanes, so a trajectory's result is bitwise the same whichever
//! lane, thread or batch computed it.
//!
//! The method is data, a [`Tableau`] of any number of stages (the stage storage is sized from
//! it). One step is, in the manner of SciPy's `_ivp/rk.py`: the stage pass (`rk_step`), the
//! error norm (`_estimate_error_norm`), then accept or reject; a new trajectory starts with
//! its first evaluation and observation and, without a given first step, Hairer's heuristic
//! (`select_initial_step`). Step-size control follows SciPy's `RK45` (and Hairer, Nørsett &
//! Wanner I, §II.4): error norm `‖err / (atol + rtol·max(|y|, |y_new|))‖_rms`, a step accepted
//! when the norm is < 1, new step `h·min(MAX_FACTOR, max(MIN_FACTOR, SAFETY·norm^(−1/(q+1))))`
//! with no growth right after a rejection.
//!
//! The solver defaults ([`DEFAULT_METHOD`], [`DEFAULT_RTOL`], [`DEFAULT_ATOL`],
//! [`DEFAULT_MAX_STEPS`]) are defined here once; the binding reads them.

use std::ops::Range;

use crate::control::Control;
use crate::error::{Error, Result};
use crate::status::Status;
use crate::tableau::Tableau;

/// Safety factor of the step-size controller.
pub const SAFETY: f64 = 0.9;
/// Smallest allowed ratio of a new step to the last one.
pub const MIN_FACTOR: f64 = 0.2;
/// Largest allowed ratio of a new step to the last one.
pub const MAX_FACTOR: f64 = 10.0;
/// Default method of `simulate` and `sweep`: the name of a [`crate::tableau`] table.
pub const DEFAULT_METHOD: &str = "dopri5";
/// Default relative tolerance (SciPy's is 1e-3; control studies want tighter).
pub const DEFAULT_RTOL: f64 = 1e-6;
/// Default absolute tolerance (SciPy's is 1e-6).
pub const DEFAULT_ATOL: f64 = 1e-9;
/// Default limit on attempted steps per trajectory.
pub const DEFAULT_MAX_STEPS: u64 = 100_000;

/// Integration settings shared by all trajectories of a run. Any [`Tableau`] that passes
/// [`Tableau::check`] can be used, whatever its number of stages.
#[derive(Debug, Clone)]
pub struct SolveOptions {
    pub tableau: &'static Tableau,
    /// Initial time.
    pub t0: f64,
    /// Final time, > t0.
    pub t_final: f64,
    /// Relative tolerance, one value or one per integrated state.
    pub rtol: Vec<f64>,
    /// Absolute tolerance, one value or one per integrated state.
    pub atol: Vec<f64>,
    /// First step of an adaptive method; `None` uses Hairer's heuristic.
    pub first_step: Option<f64>,
    /// Step of a fixed-step method (required for those).
    pub dt: Option<f64>,
    /// Smallest step before a trajectory ends with [`Status::StepUnderflow`]; the floor is
    /// always 10 ulp of t.
    pub min_step: f64,
    /// Largest step.
    pub max_step: f64,
    /// Attempted steps (accepted + rejected) before [`Status::StepLimit`].
    pub max_steps: u64,
    /// Sampled-data problems: a step never crosses t0 + k·T_s; at each such instant the
    /// problem is told ([`LaneProblem::sample`]) and the integration restarts there: f is
    /// evaluated anew (the first-same-as-last derivative belongs to the old input) and the
    /// next step starts from the size the error control last proposed. `None`: continuous.
    pub sample_period: Option<f64>,
}

impl SolveOptions {
    /// The defaults on [t0, t_final]: [`DEFAULT_METHOD`] (Dormand–Prince 5(4)) with
    /// [`DEFAULT_RTOL`], [`DEFAULT_ATOL`], [`DEFAULT_MAX_STEPS`], Hairer's first step, no
    /// step bounds.
    pub fn defaults(t0: f64, t_final: f64) -> Self {
        SolveOptions::dopri5(t0, t_final, DEFAULT_RTOL, DEFAULT_ATOL)
    }

    /// Dormand–Prince 5(4) on [t0, t_final] with scalar tolerances and the other defaults.
    pub fn dopri5(t0: f64, t_final: f64, rtol: f64, atol: f64) -> Self {
        SolveOptions {
            tableau: &crate::tableau::DOPRI5,
            t0,
            t_final,
            rtol: vec![rtol],
            atol: vec![atol],
            first_step: None,
            dt: None,
            min_step: 0.0,
            max_step: f64::INFINITY,
            max_steps: DEFAULT_MAX_STEPS,
            sample_period: None,
        }
    }

    /// Classic RK4 with fixed step `dt` on [t0, t_final].
    pub fn rk4(t0: f64, t_final: f64, dt: f64) -> Self {
        SolveOptions {
            tableau: &crate::tableau::RK4,
            dt: Some(dt),
            ..SolveOptions::defaults(t0, t_final)
        }
    }

    /// Checks every field; `dim` is the number of integrated states.
    pub fn validate(&self, dim: usize) -> Result<()> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(Error::input(format!("{name} must be finite, got {v}")))
            }
        };
        finite("t0", self.t0)?;
        finite("t_final", self.t_final)?;
        if let Some(ts) = self.sample_period {
            if !(ts.is_finite() && ts > 0.0) {
                return Err(Error::input(format!("the sample period must be finite and > 0, got {ts}")));
            }
        }
        if self.t_final <= self.t0 {
            return Err(Error::input(format!(
                "t_final must be greater than t0, got t0 = {}, t_final = {}",
                self.t0, self.t_final
            )));
        }
        for (name, tol) in [("rtol", &self.rtol), ("atol", &self.atol)] {
            if tol.len() != 1 && tol.len() != dim {
                return Err(Error::input(format!(
                    "{name} must have 1 or {dim} entries, got {}",
                    tol.len()
                )));
            }
            if let Some(v) = tol.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(Error::input(format!("{name} must be finite and > 0, got {v}")));
            }
        }
        if let Some(h) = self.first_step {
            if !(h.is_finite() && h > 0.0) {
                return Err(Error::input(format!("first_step must be finite and > 0, got {h}")));
            }
        }
        if !self.tableau.adaptive() {
            match self.dt {
                Some(dt) if dt.is_finite() && dt > 0.0 => {}
                Some(dt) => {
                    return Err(Error::input(format!("dt must be finite and > 0, got {dt}")))
                }
                None => {
                    return Err(Error::input(format!(
                        "method {} has a fixed step: give dt",
                        self.tableau.name
                    )))
                }
            }
        }
        if !(self.min_step >= 0.0 && self.min_step.is_finite()) {
            return Err(Error::input(format!(
                "min_step must be finite and >= 0, got {}",
                self.min_step
            )));
        }
        if !(self.max_step > 0.0) {
            return Err(Error::input(format!("max_step must be > 0, got {}", self.max_step)));
        }
        if self.max_steps == 0 {
            return Err(Error::input("max_steps must be at least 1"));
        }
        if let Err(why) = self.tableau.check() {
            return Err(Error::input(format!("tableau {} is malformed: {why}", self.tableau.name)));
        }
        Ok(())
    }

    fn tol(v: &[f64], i: usize) -> f64 {
        if v.len() == 1 {
            v[0]
        } else {
            v[i]
        }
    }
}

/// How one trajectory ended and what it cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    pub status: Status,
    /// Time reached: t_final when ok, else the time the trajectory stopped.
    pub t_end: f64,
    /// Accepted steps.
    pub steps: u64,
    /// Rejected steps.
    pub rejected: u64,
    /// Right-hand-side evaluations spent on this trajectory.
    pub nfev: u64,
}

/// One accepted step of one lane, for dense output.
pub struct StepView<'a, const L: usize> {
    pub lane: usize,
    pub t: f64,
    pub h: f64,
    tableau: &'static Tableau,
    y: &'a [[f64; L]],
    /// Stage derivatives, state-major: `k[i·(S + 1) + j][lane]` is k_j of state i.
    k: &'a [[f64; L]],
}

impl<const L: usize> StepView<'_, L> {
    /// The continuous extension at time `t_out` ∈ [t, t + h], all states, into `out`.
    pub fn interpolate(&self, t_out: f64, out: &mut [f64]) {
        let theta = ((t_out - self.t) / self.h).clamp(0.0, 1.0);
        let evals = self.tableau.stages() + 1;
        // The weights on the stack for any tableau of up to 15 stages, else on the heap.
        let mut stack = [0.0; 16];
        let mut heap = Vec::new();
        let w: &mut [f64] = if evals <= stack.len() {
            &mut stack[..evals]
        } else {
            heap.resize(evals, 0.0);
            &mut heap
        };
        self.tableau.dense_weights(theta, w);
        for ((o, ki), yi) in out.iter_mut().zip(self.k.chunks_exact(evals)).zip(self.y) {
            let mut acc = 0.0;
            for (kij, wj) in ki.iter().zip(w.iter()) {
                acc += wj * kij[self.lane];
            }
            *o = yi[self.lane] + self.h * acc;
        }
    }
}

/// A system integrated by [`run_lanes`]: its right-hand side over `L` lanes and what it
/// records per trajectory.
pub trait LaneProblem<const L: usize> {
    /// Number of integrated states.
    fn dim(&self) -> usize;
    /// Puts sample `sample` on lane `lane`: writes its initial state into `y0` and sets the
    /// lane's parameters.
    fn load(&mut self, lane: usize, sample: usize, y0: &mut [f64]);
    /// `dy[i][l] = F_i(t[l], y[·][l])` for every lane. A lane whose right-hand side cannot be
    /// evaluated sets `fail[l]`.
    fn eval(
        &mut self,
        t: &[f64; L],
        y: &[[f64; L]],
        dy: &mut [[f64; L]],
        fail: &mut [Option<Status>; L],
    );
    /// Called when lane `lane` is at an accepted point (t, y) and the latest `eval` was at that
    /// point. Returning a status ends the trajectory there.
    fn observe(&mut self, lane: usize, t: f64, y: &[[f64; L]]) -> Option<Status>;
    /// Called once per trajectory when it ends; `y` holds its last accepted state.
    fn finish(&mut self, lane: usize, sample: usize, outcome: &Outcome, y: &[[f64; L]]);
    /// A sampling instant of lane `lane` (sampled-data problems, [`SolveOptions::sample_period`]):
    /// called at the trajectory's start and at every t0 + k·T_s it reaches, just before f is
    /// evaluated there at the state of that instant.
    fn sample(&mut self, _lane: usize) {}
    /// The next time after lane `lane`'s current point at which its right-hand side may jump
    /// (a sampling instant of its own, a step of a reference or a disturbance); ∞ for none.
    /// Asked after [`Self::load`] and after every [`Self::event`]. A step never crosses it:
    /// it ends there, [`Self::event`] is called, and the integration restarts as at a
    /// sampling instant of [`SolveOptions::sample_period`]. The step that ends at the event
    /// evaluates f at its end, so until [`Self::event`] is called the problem must give the
    /// values from before the jump there (its left limit).
    fn next_event(&self, _lane: usize) -> f64 {
        f64::INFINITY
    }
    /// Lane `lane` reached the time `t` that [`Self::next_event`] gave, just before f is
    /// evaluated there anew. The problem may change the lane's state `y[i][lane]` there (a
    /// discrete controller state updated at its sampling instant); the integration restarts
    /// from the changed state.
    fn event(&mut self, _lane: usize, _t: f64, _y: &mut [[f64; L]]) {}
    /// Called for samples that were never started because the run was cancelled.
    fn skip(&mut self, sample: usize);
    /// Called after every accepted step, before the lane moves to the new point.
    fn accepted(&mut self, _step: &StepView<'_, L>) {}
}

#[derive(Debug, Clone, Copy)]
struct Lane {
    active: bool,
    need_init: bool,
    sample: usize,
    t: f64,
    h: f64,
    steps: u64,
    rejected: u64,
    attempts: u64,
    nfev: u64,
    after_reject: bool,
    /// Why the latest rejection happened when it was not the error estimate.
    cause: Option<Status>,
    /// Restarting at a sampling instant (not a new trajectory).
    restart: bool,
    /// Sampling instants passed (the next is t0 + k·T_s).
    k_sample: u64,
}

impl Lane {
    const IDLE: Lane = Lane {
        active: false,
        need_init: false,
        sample: 0,
        t: 0.0,
        h: 0.0,
        steps: 0,
        rejected: 0,
        attempts: 0,
        nfev: 0,
        after_reject: false,
        cause: None,
        restart: false,
        k_sample: 0,
    };
}

/// The state of a run on `L` lanes: the lanes, their states and stage derivatives, and the
/// scratch of one step. Its methods are the steps of [`run_lanes`], in the manner of SciPy's
/// `_ivp/rk.py`: starting a trajectory (its first evaluation and observation), the initial
/// step, the stage pass, the error norm, and accepting or rejecting the step. They are all
/// `#[inline(always)]`, so that [`run_lanes`] compiles to the one loop it was when it was
/// written as one function.
struct Runner<'o, const L: usize> {
    opts: &'o SolveOptions,
    tab: &'static Tableau,
    /// Stages S.
    s: usize,
    /// Evaluations per state in `k`: S + 1.
    evals: usize,
    dim: usize,
    adaptive: bool,
    /// The step-size exponent −1/(q + 1), q the error estimate's order.
    err_exp: f64,
    lanes: [Lane; L],
    next: usize,
    end: usize,
    y: Vec<[f64; L]>,
    y0: Vec<f64>,
    /// The first sample's initial state, parked on idle lanes so they compute harmless values.
    y_idle: Option<Vec<f64>>,
    /// The new point y + h Σ b_j k_j.
    ynew: Vec<[f64; L]>,
    /// A stage's state (and scratch of the initial step).
    ys: Vec<[f64; L]>,
    /// Stage derivatives, state-major: `k[i·evals + j]` is k_j of state i; k_0 = f(t, y) and
    /// k_S = f(t + h, y_new) (the next step's k_0).
    k: Vec<[f64; L]>,
    /// The evaluation buffer.
    dy: Vec<[f64; L]>,
    /// f at the initial step's trial point.
    f1: Vec<[f64; L]>,
    t_eval: [f64; L],
    /// This step's size per lane.
    h: [f64; L],
    /// This step ends at a sampling instant.
    at_sample: [bool; L],
    /// The step size planned before it was shortened to end at the sampling instant.
    planned: [f64; L],
    /// The problem's next event per lane ([`LaneProblem::next_event`]).
    event_at: [f64; L],
}

impl<'o, const L: usize> Runner<'o, L> {
    #[inline(always)]
    fn new(opts: &'o SolveOptions, dim: usize, samples: &Range<usize>) -> Self {
        let tab = opts.tableau;
        let s = tab.stages();
        Runner {
            opts,
            tab,
            s,
            evals: s + 1,
            dim,
            adaptive: tab.adaptive(),
            err_exp: -1.0 / (tab.error_order as f64 + 1.0),
            lanes: [Lane::IDLE; L],
            next: samples.start,
            end: samples.end.max(samples.start),
            y: vec![[0.0; L]; dim],
            y0: vec![0.0; dim],
            y_idle: None,
            ynew: vec![[0.0; L]; dim],
            ys: vec![[0.0; L]; dim],
            k: vec![[0.0; L]; dim * (s + 1)],
            dy: vec![[0.0; L]; dim],
            f1: vec![[0.0; L]; dim],
            t_eval: [0.0; L],
            h: [0.0; L],
            at_sample: [false; L],
            planned: [0.0; L],
            event_at: [f64::INFINITY; L],
        }
    }

    /// The next instant of [`SolveOptions::sample_period`] of lane `l` (∞ for none).
    #[inline(always)]
    fn next_period(&self, l: usize) -> f64 {
        match self.opts.sample_period {
            Some(ts) => self.opts.t0 + (self.lanes[l].k_sample + 1) as f64 * ts,
            None => f64::INFINITY,
        }
    }

    /// The next time lane `l`'s steps must end at: a sampling instant or the problem's event
    /// (∞ for a continuous problem without events).
    #[inline(always)]
    fn next_sample(&self, l: usize) -> f64 {
        self.next_period(l).min(self.event_at[l])
    }

    fn load_next<P: LaneProblem<L>>(&mut self, problem: &mut P, l: usize) {
        if self.next < self.end {
            let sample = self.next;
            self.next += 1;
            self.y0.iter_mut().for_each(|v| *v = 0.0);
            problem.load(l, sample, &mut self.y0);
            self.event_at[l] = problem.next_event(l);
            for (yi, &v) in self.y.iter_mut().zip(&self.y0) {
                yi[l] = v;
            }
            if self.y_idle.is_none() {
                self.y_idle = Some(self.y0.clone());
            }
            self.lanes[l] = Lane {
                active: true,
                need_init: true,
                sample,
                t: self.opts.t0,
                ..Lane::IDLE
            };
        } else {
            if let Some(idle) = &self.y_idle {
                for (yi, &v) in self.y.iter_mut().zip(idle) {
                    yi[l] = v;
                }
            }
            self.lanes[l] = Lane::IDLE;
        }
    }

    fn finish<P: LaneProblem<L>>(&mut self, problem: &mut P, ctl: &Control, l: usize, status: Status) {
        let ln = self.lanes[l];
        let outcome = Outcome {
            status,
            t_end: ln.t,
            steps: ln.steps,
            rejected: ln.rejected,
            nfev: ln.nfev,
        };
        problem.finish(l, ln.sample, &outcome, &self.y);
        ctl.tick();
        self.load_next(problem, l);
    }

    fn lane_finite(v: &[[f64; L]], l: usize) -> bool {
        v.iter().all(|vi| vi[l].is_finite())
    }

    fn any_active(&self) -> bool {
        self.lanes.iter().any(|ln| ln.active)
    }

    /// Weighted RMS norm of `v` (lane `l`) with scale atol + rtol·|y|.
    #[inline(always)]
    fn scaled_norm(&self, v: &[[f64; L]], l: usize) -> f64 {
        let mut acc = 0.0;
        for i in 0..self.dim {
            let sc = SolveOptions::tol(&self.opts.atol, i)
                + SolveOptions::tol(&self.opts.rtol, i) * self.y[i][l].abs();
            let r = v[i][l] / sc;
            acc += r * r;
        }
        (acc / self.dim as f64).sqrt()
    }

    /// Reports every unfinished sample, on a lane or not yet started, as skipped (status
    /// cancelled, NaN metrics): partial integrals would look like results.
    #[inline(always)]
    fn cancel<P: LaneProblem<L>>(&mut self, problem: &mut P, ctl: &Control) {
        for l in 0..L {
            if self.lanes[l].active {
                problem.skip(self.lanes[l].sample);
                ctl.tick();
                self.lanes[l] = Lane::IDLE;
            }
        }
        for sample in self.next..self.end {
            problem.skip(sample);
            ctl.tick();
        }
    }

    /// Starts the trajectories of newly loaded lanes: f(t0, y0), the first observation, the
    /// first step. A trajectory that ends right there makes room for the next sample, which
    /// is started in the same way.
    #[inline(always)]
    fn start_lanes<P: LaneProblem<L>>(&mut self, problem: &mut P, ctl: &Control) {
        while self.lanes.iter().any(|ln| ln.need_init) {
            for l in 0..L {
                self.t_eval[l] = self.lanes[l].t;
                if self.lanes[l].need_init && self.opts.sample_period.is_some() {
                    problem.sample(l);
                }
            }
            let mut fail = [None; L];
            problem.eval(&self.t_eval, &self.y, &mut self.dy, &mut fail);
            let mut hairer = [false; L];
            for l in 0..L {
                if !self.lanes[l].need_init {
                    continue;
                }
                let evals = self.evals;
                for (ki, d) in self.k.chunks_exact_mut(evals).zip(&self.dy) {
                    ki[0][l] = d[l];
                }
                self.lanes[l].need_init = false;
                self.lanes[l].nfev += 1;
                let t = self.lanes[l].t;
                let restart = std::mem::replace(&mut self.lanes[l].restart, false);
                if let Some(st) = fail[l] {
                    self.finish(problem, ctl, l, st);
                    continue;
                }
                if !Self::lane_finite(&self.y, l) || !Self::lane_finite(&self.dy, l) {
                    self.finish(problem, ctl, l, Status::Diverged);
                    continue;
                }
                // A restart was observed when its step was accepted, and keeps the step size
                // the error control proposed there (its first step is then clipped to the
                // interval); only f(t_k, y) is new.
                if restart {
                    continue;
                }
                if let Some(st) = problem.observe(l, t, &self.y) {
                    self.finish(problem, ctl, l, st);
                    continue;
                }
                let opts = self.opts;
                self.lanes[l].h = match (self.adaptive, opts.first_step) {
                    (true, Some(h0)) => h0,
                    (true, None) => {
                        hairer[l] = true;
                        0.0
                    }
                    (false, _) => opts.dt.unwrap_or(opts.t_final - opts.t0),
                };
            }
            if hairer.iter().any(|&b| b) {
                self.initial_step(problem, &hairer);
            }
        }
    }

    /// Hairer, Nørsett & Wanner I, §II.4 (SciPy's `select_initial_step`): h0 from ‖y0‖ and
    /// ‖f0‖, then one trial evaluation for ‖f'‖, for the lanes marked in `hairer`; `dy` holds
    /// f(t0, y0).
    #[inline(always)]
    fn initial_step<P: LaneProblem<L>>(&mut self, problem: &mut P, hairer: &[bool; L]) {
        let opts = self.opts;
        let mut h0 = [0.0; L];
        let mut d1 = [0.0; L];
        for l in 0..L {
            if !hairer[l] {
                h0[l] = 0.0;
                continue;
            }
            let d0 = self.scaled_norm(&self.y, l);
            d1[l] = self.scaled_norm(&self.dy, l);
            let guess = if d0 < 1e-5 || d1[l] < 1e-5 { 1e-6 } else { 0.01 * d0 / d1[l] };
            h0[l] = guess.min(opts.t_final - self.lanes[l].t);
        }
        for i in 0..self.dim {
            for l in 0..L {
                self.ys[i][l] = self.y[i][l] + h0[l] * self.dy[i][l];
            }
        }
        for l in 0..L {
            self.t_eval[l] = self.lanes[l].t + h0[l];
        }
        let mut fail = [None; L];
        problem.eval(&self.t_eval, &self.ys, &mut self.f1, &mut fail);
        for l in 0..L {
            if !hairer[l] {
                continue;
            }
            self.lanes[l].nfev += 1;
            for i in 0..self.dim {
                self.ys[i][l] = (self.f1[i][l] - self.dy[i][l]) / h0[l];
            }
            let d2 = self.scaled_norm(&self.ys, l);
            let h1 = if d1[l] <= 1e-15 && d2 <= 1e-15 {
                (h0[l] * 1e-3).max(1e-6)
            } else {
                (0.01 / d1[l].max(d2)).powf(1.0 / (self.tab.error_order as f64 + 1.0))
            };
            let hl = (100.0 * h0[l]).min(h1);
            self.lanes[l].h = if fail[l].is_none() && hl.is_finite() && hl > 0.0 {
                hl
            } else {
                h0[l]
            };
        }
    }

    /// This step's size on every lane (0 on idle lanes) into `h`; returns the lanes whose
    /// step ends at t_final. As SciPy, a step is never smaller than the floor (min_step, 10 ulp
    /// of t); if the error control wants less, the rejection ends the trajectory.
    #[inline(always)]
    fn step_sizes(&mut self) -> [bool; L] {
        let opts = self.opts;
        let mut last = [false; L];
        for l in 0..L {
            let ln = &self.lanes[l];
            if !ln.active {
                self.h[l] = 0.0;
                continue;
            }
            let mut hl = ln.h.min(opts.max_step).max(step_floor(opts, ln.t));
            let rest = opts.t_final - ln.t;
            let to_sample = self.next_sample(l) - ln.t;
            self.at_sample[l] = false;
            if to_sample < rest && (hl >= to_sample || to_sample - hl <= 1e-10 * hl) {
                self.planned[l] = hl;
                hl = to_sample;
                self.at_sample[l] = true;
            } else if hl >= rest || rest - hl <= 1e-10 * hl {
                hl = rest;
                last[l] = true;
            }
            self.h[l] = hl;
        }
        last
    }

    /// The stages k_1 … k_{S−1} and the new point y_new with k_S = f(t + h, y_new), on all
    /// lanes at once (SciPy's `rk_step`). Returns the first failure of an evaluation per lane.
    #[inline(always)]
    fn stages<P: LaneProblem<L>>(&mut self, problem: &mut P) -> [Option<Status>; L] {
        let (tab, s, evals) = (self.tab, self.s, self.evals);
        let mut stage_fail = [None; L];
        for st in 1..=s {
            // Stage `st` (st == s: the new point, weights b).
            let (coef, c): (&[f64], f64) = if st < s { (tab.a[st], tab.c[st]) } else { (tab.b, 1.0) };
            let target = if st < s { &mut self.ys } else { &mut self.ynew };
            // target = y + h Σ_j coef_j k_j (zipped: no bounds checks; the sum in j order).
            for ((t, ki), yi) in target.iter_mut().zip(self.k.chunks_exact(evals)).zip(&self.y) {
                let mut acc = [0.0; L];
                for (kij, &aj) in ki.iter().zip(coef) {
                    if aj != 0.0 {
                        for l in 0..L {
                            acc[l] += aj * kij[l];
                        }
                    }
                }
                for l in 0..L {
                    t[l] = yi[l] + self.h[l] * acc[l];
                }
            }
            for l in 0..L {
                self.t_eval[l] = self.lanes[l].t + c * self.h[l];
            }
            let mut fail = [None; L];
            let state = if st < s { &self.ys } else { &self.ynew };
            problem.eval(&self.t_eval, state, &mut self.dy, &mut fail);
            for (ki, d) in self.k.chunks_exact_mut(evals).zip(&self.dy) {
                ki[st] = *d;
            }
            for l in 0..L {
                if stage_fail[l].is_none() {
                    stage_fail[l] = fail[l];
                }
            }
        }
        stage_fail
    }

    /// The error norm of this step on every lane (SciPy's `_estimate_error_norm`): the RMS
    /// over the states of h Σ_j e_j k_j / (atol + rtol·max(|y|, |y_new|)). Zero for a
    /// fixed-step method; idle lanes are ignored by the caller.
    #[inline(always)]
    fn error_norms(&self) -> [f64; L] {
        let mut err = [0.0; L];
        if !self.adaptive {
            return err;
        }
        let opts = self.opts;
        for (i, ((ki, yi), yn)) in self.k.chunks_exact(self.evals).zip(&self.y).zip(&self.ynew).enumerate() {
            let mut e = [0.0; L];
            for (kij, &ej) in ki.iter().zip(self.tab.e) {
                if ej != 0.0 {
                    for l in 0..L {
                        e[l] += ej * kij[l];
                    }
                }
            }
            let at = SolveOptions::tol(&opts.atol, i);
            let rt = SolveOptions::tol(&opts.rtol, i);
            for l in 0..L {
                let sc = at + rt * yi[l].abs().max(yn[l].abs());
                let r = self.h[l] * e[l] / sc;
                err[l] += r * r;
            }
        }
        for e in err.iter_mut() {
            *e = (*e / self.dim as f64).sqrt();
        }
        err
    }

    /// Accepts or rejects this step on every active lane, from its error norm `err`, its
    /// evaluation failures and whether it was the `last` step; ends the trajectories that are
    /// done and loads the next samples in their place.
    #[inline(always)]
    fn accept_or_reject<P: LaneProblem<L>>(
        &mut self,
        problem: &mut P,
        ctl: &Control,
        err: &[f64; L],
        stage_fail: &[Option<Status>; L],
        last: &[bool; L],
    ) {
        // SAFETY·err^(−1/(q+1)) for all lanes at once (err^e = exp(e·ln err)).
        let mut grow = [0.0; L];
        for l in 0..L {
            grow[l] = SAFETY * crate::math::exp(self.err_exp * crate::math::ln(err[l]));
        }
        for l in 0..L {
            if !self.lanes[l].active {
                continue;
            }
            self.lanes[l].nfev += self.s as u64;
            self.lanes[l].attempts += 1;
            let mut factor = 1.0;
            if self.adaptive {
                let reject_with = if let Some(st) = stage_fail[l] {
                    Some((MIN_FACTOR, Some(st)))
                } else if !err[l].is_finite() {
                    Some((MIN_FACTOR, Some(Status::Diverged)))
                } else if err[l] >= 1.0 {
                    Some((grow[l].max(MIN_FACTOR), None))
                } else {
                    factor = if err[l] == 0.0 {
                        MAX_FACTOR
                    } else {
                        grow[l].min(MAX_FACTOR)
                    };
                    if self.lanes[l].after_reject {
                        factor = factor.min(1.0);
                    }
                    None
                };
                if let Some((fac, cause)) = reject_with {
                    self.reject(problem, ctl, l, fac, cause);
                    continue;
                }
            } else if let Some(st) = stage_fail[l] {
                self.finish(problem, ctl, l, st);
                continue;
            }
            self.accept(problem, ctl, l, factor, last[l]);
        }
    }

    /// Rejects lane `l`'s step: the next try is `fac` times shorter, unless the step limit is
    /// reached or the step would fall below the floor; `cause` is a failure that, rather than
    /// the error estimate, made the step fail.
    #[inline(always)]
    fn reject<P: LaneProblem<L>>(&mut self, problem: &mut P, ctl: &Control, l: usize, fac: f64, cause: Option<Status>) {
        let opts = self.opts;
        let h = self.h[l];
        let ln = &mut self.lanes[l];
        ln.rejected += 1;
        ln.after_reject = true;
        ln.cause = cause;
        ln.h = h * fac;
        let floor = step_floor(opts, ln.t);
        if ln.attempts >= opts.max_steps {
            self.finish(problem, ctl, l, Status::StepLimit);
        } else if ln.h < floor {
            let st = ln.cause.unwrap_or(Status::StepUnderflow);
            self.finish(problem, ctl, l, st);
        }
    }

    /// Accepts lane `l`'s step: dense output, then the lane moves to (t + h, y_new) with the
    /// next step `factor` times this one; ends the trajectory there when it diverged, the
    /// problem's observation says so, it reached t_final or the step limit.
    #[inline(always)]
    fn accept<P: LaneProblem<L>>(&mut self, problem: &mut P, ctl: &Control, l: usize, factor: f64, last: bool) {
        let opts = self.opts;
        let (t, h, evals) = (self.lanes[l].t, self.h[l], self.evals);
        problem.accepted(&StepView {
            lane: l,
            t,
            h,
            tableau: self.tab,
            y: &self.y,
            k: &self.k,
        });
        // y ← y_new and, first same as last, k_0 ← k_S.
        for ((yi, yn), ki) in self.y.iter_mut().zip(&self.ynew).zip(self.k.chunks_exact_mut(evals)) {
            yi[l] = yn[l];
            if let [k0, .., ks] = ki {
                k0[l] = ks[l];
            }
        }
        let at_sample = self.at_sample[l] && !last;
        let t_sample = self.next_sample(l);
        let ln = &mut self.lanes[l];
        ln.t = if last {
            opts.t_final
        } else if at_sample {
            t_sample
        } else {
            t + h
        };
        ln.steps += 1;
        ln.after_reject = false;
        ln.cause = None;
        if self.adaptive {
            // A step shortened to a sampling instant says little about the next one: its
            // growth is capped at the size planned before the shortening.
            ln.h = if at_sample { (h * factor).min(self.planned[l]) } else { h * factor };
        }
        let t_new = ln.t;
        let limit_hit = ln.attempts >= opts.max_steps;
        // A finite state whose derivative is not (an overflow in f(t + h, y_new), which a
        // fixed-step method does not see in an error estimate) has blown up too.
        let derivative_finite = self.k.chunks_exact(evals).all(|ki| ki[0][l].is_finite());
        if !Self::lane_finite(&self.y, l) || !derivative_finite {
            self.finish(problem, ctl, l, Status::Diverged);
        } else if let Some(st) = problem.observe(l, t_new, &self.y) {
            self.finish(problem, ctl, l, st);
        } else if last {
            self.finish(problem, ctl, l, Status::Ok);
        } else if limit_hit {
            self.finish(problem, ctl, l, Status::StepLimit);
        } else if at_sample {
            // A sampling instant: the held input changes, so f(t, y) is evaluated anew and
            // the step control restarts (start_lanes, without a second observation).
            if self.next_period(l) <= t_new {
                self.lanes[l].k_sample += 1;
            }
            if self.event_at[l] <= t_new {
                problem.event(l, t_new, &mut self.y);
                self.event_at[l] = problem.next_event(l);
            }
            let ln = &mut self.lanes[l];
            ln.need_init = true;
            ln.restart = true;
        }
    }
}

/// Integrates samples `samples` of `problem` with `opts` on `L` lanes. Returns early, with
/// every unfinished sample reported as [`Status::Cancelled`], when `ctl` is cancelled.
/// `opts` must have been validated for `problem.dim()`.
///
/// Each pass of the loop is one step on every lane: start the lanes that took a new sample
/// (`Runner::start_lanes`, with `Runner::initial_step`), choose the step sizes
/// (`step_sizes`), run the stages (`stages`), estimate the errors (`error_norms`), accept or
/// reject (`accept_or_reject`).
#[inline(always)]
pub fn run_lanes<const L: usize, P: LaneProblem<L>>(
    problem: &mut P,
    samples: Range<usize>,
    opts: &SolveOptions,
    ctl: &Control,
) {
    let mut run = Runner::<L>::new(opts, problem.dim(), &samples);
    for l in 0..L {
        run.load_next(problem, l);
    }
    loop {
        if ctl.is_cancelled() {
            run.cancel(problem, ctl);
            return;
        }
        run.start_lanes(problem, ctl);
        if !run.any_active() {
            return;
        }
        let last = run.step_sizes();
        let stage_fail = run.stages(problem);
        let err = run.error_norms();
        run.accept_or_reject(problem, ctl, &err, &stage_fail, &last);
    }
}

/// The smallest step at time `t`: min_step, and never below 10 ulp of t.
#[inline(always)]
fn step_floor(opts: &SolveOptions, t: f64) -> f64 {
    opts.min_step.max(10.0 * (next_up(t.abs()) - t.abs()))
}

/// The next double above a non-negative finite `x`.
fn next_up(x: f64) -> f64 {
    f64::from_bits(x.to_bits() + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y' = λ y for one state, λ per sample.
    struct Decay {
        lambda: Vec<f64>,
        lam: [f64; 4],
        out: Vec<(f64, Outcome)>,
    }

    impl LaneProblem<4> for Decay {
        fn dim(&self) -> usize {
            1
        }
        fn load(&mut self, lane: usize, sample: usize, y0: &mut [f64]) {
            self.lam[lane] = self.lambda[sample];
            y0[0] = 1.0;
        }
        fn eval(&mut self, _t: &[f64; 4], y: &[[f64; 4]], dy: &mut [[f64; 4]], _f: &mut [Option<Status>; 4]) {
            for l in 0..4 {
                dy[0][l] = self.lam[l] * y[0][l];
            }
        }
        fn observe(&mut self, _: usize, _: f64, _: &[[f64; 4]]) -> Option<Status> {
            None
        }
        fn finish(&mut self, lane: usize, sample: usize, o: &Outcome, y: &[[f64; 4]]) {
            self.out[sample] = (y[0][lane], *o);
        }
        fn skip(&mut self, _: usize) {}
    }

    #[test]
    fn lanes_do_not_influence_each_other() {
        let lambda: Vec<f64> = (0..11).map(|i| -0.3 * i as f64 - 0.1).collect();
        let opts = SolveOptions::dopri5(0.0, 2.0, 1e-8, 1e-10);
        let mut all = Decay { lambda: lambda.clone(), lam: [0.0; 4], out: vec![(0.0, Outcome { status: Status::Cancelled, t_end: 0.0, steps: 0, rejected: 0, nfev: 0 }); 11] };
        run_lanes(&mut all, 0..11, &opts, &Control::new());
        for i in 0..11 {
            let mut one = Decay { lambda: lambda.clone(), lam: [0.0; 4], out: all.out.clone() };
            run_lanes(&mut one, i..i + 1, &opts, &Control::new());
            assert_eq!(one.out[i].0.to_bits(), all.out[i].0.to_bits());
            assert_eq!(one.out[i].1, all.out[i].1);
            assert_eq!(all.out[i].1.status, Status::Ok);
            assert!((all.out[i].0 - (2.0 * lambda[i]).exp()).abs() < 1e-7);
        }
    }

    /// y' = −c·y(t_k) on [t_k, t_(k+1)): the input sampled and held. Piecewise linear, so the
    /// integrator is exact and y(t_k) = (1 − c T_s)^k y0 — a known answer for the sampling.
    struct Held {
        c: Vec<f64>,
        lane_c: [f64; 4],
        held: [f64; 4],
        pending: [bool; 4],
        samples: [u32; 4],
        out: Vec<(f64, u32, Outcome)>,
    }

    impl LaneProblem<4> for Held {
        fn dim(&self) -> usize {
            1
        }
        fn load(&mut self, lane: usize, sample: usize, y0: &mut [f64]) {
            self.lane_c[lane] = self.c[sample];
            self.samples[lane] = 0;
            y0[0] = 2.0;
        }
        fn eval(&mut self, _t: &[f64; 4], y: &[[f64; 4]], dy: &mut [[f64; 4]], _f: &mut [Option<Status>; 4]) {
            for l in 0..4 {
                if self.pending[l] {
                    self.held[l] = -self.lane_c[l] * y[0][l];
                    self.pending[l] = false;
                }
                dy[0][l] = self.held[l];
            }
        }
        fn observe(&mut self, _: usize, _: f64, _: &[[f64; 4]]) -> Option<Status> {
            None
        }
        fn finish(&mut self, lane: usize, sample: usize, o: &Outcome, y: &[[f64; 4]]) {
            self.out[sample] = (y[0][lane], self.samples[lane], *o);
        }
        fn skip(&mut self, _: usize) {}
        fn sample(&mut self, lane: usize) {
            self.pending[lane] = true;
            self.samples[lane] += 1;
        }
    }

    #[test]
    fn sampling_instants_hold_the_input_and_restart_the_steps() {
        let c: Vec<f64> = (0..6).map(|i| 0.5 + 0.25 * i as f64).collect();
        let ts = 0.1;
        for opts in [
            SolveOptions { sample_period: Some(ts), ..SolveOptions::dopri5(0.0, 2.05, 1e-8, 1e-10) },
            SolveOptions { sample_period: Some(ts), ..SolveOptions::rk4(0.0, 2.05, 0.03) },
        ] {
            let none = (0.0, 0, Outcome { status: Status::Cancelled, t_end: 0.0, steps: 0, rejected: 0, nfev: 0 });
            let mut p = Held { c: c.clone(), lane_c: [0.0; 4], held: [0.0; 4], pending: [false; 4], samples: [0; 4], out: vec![none; 6] };
            run_lanes(&mut p, 0..6, &opts, &Control::new());
            for (i, &ci) in c.iter().enumerate() {
                let (y, n_samples, o) = p.out[i];
                assert_eq!(o.status, Status::Ok);
                // Instants t0 and 0.1, …, 2.0 (21 of them), then 0.05 held to t_final.
                assert_eq!(n_samples, 21);
                let y20 = 2.0 * (1.0 - ci * ts).powi(20);
                let want = y20 * (1.0 - ci * 0.05);
                assert!((y - want).abs() <= 1e-12 * want.abs().max(1.0), "{i}: {y} vs {want}");
                assert!((o.t_end - 2.05).abs() < 1e-15);
            }
        }
        let bad = SolveOptions { sample_period: Some(0.0), ..SolveOptions::dopri5(0.0, 1.0, 1e-8, 1e-10) };
        assert!(bad.validate(1).is_err());
    }

    /// ẏ = H(t − t_jump): a right-hand side that jumps at a time the problem announces.
    struct Jump {
        t_jump: f64,
        announce: bool,
        seen: [Vec<f64>; 2],
        out: Vec<(f64, u64)>,
    }

    impl LaneProblem<2> for Jump {
        fn dim(&self) -> usize {
            1
        }
        fn load(&mut self, lane: usize, _sample: usize, y0: &mut [f64]) {
            self.seen[lane].clear();
            y0[0] = 0.0;
        }
        fn eval(&mut self, t: &[f64; 2], _y: &[[f64; 2]], dy: &mut [[f64; 2]], _f: &mut [Option<Status>; 2]) {
            for l in 0..2 {
                // Announced: the jump is taken once the event is (its left limit before).
                let after = if self.announce { !self.seen[l].is_empty() } else { t[l] >= self.t_jump };
                dy[0][l] = if after { 1.0 } else { 0.0 };
            }
        }
        fn observe(&mut self, _: usize, _: f64, _: &[[f64; 2]]) -> Option<Status> {
            None
        }
        fn finish(&mut self, lane: usize, sample: usize, o: &Outcome, y: &[[f64; 2]]) {
            self.out[sample] = (y[0][lane], o.steps);
        }
        fn skip(&mut self, _: usize) {}
        fn next_event(&self, lane: usize) -> f64 {
            if self.announce && self.seen[lane].is_empty() {
                self.t_jump
            } else {
                f64::INFINITY
            }
        }
        fn event(&mut self, lane: usize, t: f64, _y: &mut [[f64; 2]]) {
            self.seen[lane].push(t);
        }
    }

    #[test]
    fn announced_events_end_the_steps_there() {
        // y(t) = max(t − 1, 0) exactly: with the jump announced, a step ends at t = 1 and
        // Dormand–Prince integrates the two constant pieces exactly; unannounced, the error
        // control has to find the jump, with rejected steps and an error near the tolerance.
        let opts = SolveOptions::dopri5(0.0, 2.5, 1e-6, 1e-9);
        let mut p = Jump { t_jump: 1.0, announce: true, seen: [Vec::new(), Vec::new()], out: vec![(0.0, 0); 3] };
        run_lanes(&mut p, 0..3, &opts, &Control::new());
        for &(y, _) in &p.out {
            assert!((y - 1.5).abs() <= 4.0 * f64::EPSILON, "{y}");
        }
        assert_eq!(p.seen[0], vec![1.0]);
        let mut q = Jump { announce: false, ..p };
        q.out = vec![(0.0, 0); 3];
        run_lanes(&mut q, 0..3, &opts, &Control::new());
        assert!(q.seen[0].is_empty());
        assert!(q.out.iter().all(|&(y, _)| (y - 1.5).abs() > 1e-12), "{:?}", q.out);
    }
}
