//! The paper's two-loop structure (eqs. 21 and 35) as an integrable system.
//!
//! Plant ẋ = f(x,θ) + g(x,θ)u; inner loop u = β_o(x)⁻¹(v − α_o(x)) built on the nominal θ_o;
//! outer loop v = K(z − z_ref) + K_i ξ with optional integral states ξ̇ = y − y_ref; optional
//! input limits u_min ≤ u ≤ u_max. The metrics ([`crate::metrics`]) are computed along the
//! way: the selected integrals (ISE, IAE per output, control effort ∫‖u − u_ref‖²) as extra
//! integrated states, so they are exact to the integrator's tolerance, and the running ones
//! (maximum and final deviation, settling time, max |u|) at every accepted step.
//!
//! This module holds the right-hand side (`ClosedLoopLanes`, a [`LaneProblem`] on `L` lanes),
//! [`ClosedLoop::simulate`] (one trajectory with dense output on a time grid) and
//! [`ClosedLoop::run_range`] (the samples of a sweep chunk); what a closed loop is and its
//! validation are in [`crate::spec`], the integrator in [`crate::integrate`].
//!
//! # Tape layout
//!
//! One program evaluates plant and controller together (so that common subexpressions are
//! shared). Inputs (slots): `x` (n), then `θ` (p), then the run-time constants (n_const).
//! Outputs, in order: `f` (n), `g` (n×m, row-major), `h` = y (m), `α_o` (m), `β_o` (m×m,
//! row-major), `z` (r = Σ r_i).
//!
//! # Integrated state
//!
//! `[x (n), ξ (m, only with integral action), ISE (m), IAE (m), effort (1)]`, the three
//! integrals only when selected ([`crate::Quadratures`]; their order is that of
//! [`crate::metrics::METRICS`]).

use crate::control::Control;
use crate::error::{size_mul, try_filled, Error, Result};
use crate::estimate::{self, packed, Update};
use crate::integrate::{run_lanes, LaneProblem, Outcome, SolveOptions, StepView};
use crate::kernel::{Kernel, KernelLanes};
use crate::linalg::solve_lanes;
use crate::metrics::{self, Layout, Targets, Tracker};
use crate::signal::Target;
use crate::codegen::Codegen;
use crate::spec::{check_finite, ClosedLoopSpec};
use crate::status::Status;
use crate::tape::Program;

/// A validated closed loop: the tape plus its [`ClosedLoopSpec`].
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    program: Program,
    /// The program specialized for the integrator: θ and constants hoisted (x varies).
    kernel: Kernel,
    spec: ClosedLoopSpec,
    /// Offset of z in the program's output list.
    off_z: usize,
    n_int: usize,
    /// Metric columns and the integrated states of the carried integrals.
    layout: Layout,
    /// Register holding each output of the program.
    out_reg: Vec<usize>,
    /// The signal program specialized for its one varying slot t.
    sig_kernel: Option<Kernel>,
    /// The tape slots (index k of slot n + k) that signals move, each once, with the
    /// intersection of their channels' clip ranges.
    slots: Vec<(usize, f64, f64)>,
    /// Per channel: its entry in `slots` (0 for channels that move no slot).
    chan_slot: Vec<usize>,
    /// With an estimator: the first integrated state of x̂ (then P packed, or ẑ, then the
    /// sensor lags), the number of those states (0 without), of the filter's own (x̂ and P, or
    /// ẑ) and of the lags.
    off_hat: usize,
    n_est: usize,
    n_filter: usize,
    n_lags: usize,
    /// Why the kernels are interpreted although machine code was asked for (None: they run
    /// as asked).
    codegen_error: Option<String>,
}

impl ClosedLoop {
    /// Validates `spec` against `program` (slot count, output layout, every vector's length
    /// and values).
    pub fn new(program: Program, spec: ClosedLoopSpec) -> Result<ClosedLoop> {
        spec.validate(&program)?;
        let s = &spec;
        let off_z = s.z_offset();
        let n_int = if s.ki.is_some() { s.m } else { 0 };
        let n_est = s.estimator.as_ref().map_or(0, |e| e.n_states(s.n));
        let off_hat = s.n + n_int;
        let n_filter = s.estimator.as_ref().map_or(0, |e| e.n_filter(s.n));
        let n_lags = s.estimator.as_ref().map_or(0, |e| e.n_lags());
        let layout = Layout::new(s.n, s.m, s.n + n_int + n_est, s.quadratures, s.estimator.is_some());
        let mut slots: Vec<(usize, f64, f64)> = Vec::new();
        for ch in &s.signals.channels {
            if let Target::Slot(k) = ch.target {
                match slots.iter_mut().find(|e| e.0 == k) {
                    Some(e) => {
                        e.1 = e.1.max(ch.lo);
                        e.2 = e.2.min(ch.hi);
                    }
                    None => slots.push((k, ch.lo, ch.hi)),
                }
            }
        }
        if let Some(&(k, lo, hi)) = slots.iter().find(|e| e.1 > e.2) {
            return Err(Error::input(format!(
                "the clip ranges of the signals moving parameter or constant {k} do not overlap (empty [{lo}, {hi}])"
            )));
        }
        // A slot a signal moves varies along the trajectory like x: its uses move to the body.
        // With an estimator the slots of x̂ (after the constants) vary too.
        let hat = s.n + s.p + s.constants.len();
        let varying: Vec<bool> = (0..program.n_slots())
            .map(|i| i < s.n || i >= hat || slots.iter().any(|e| s.n + e.0 == i))
            .collect();
        let mut kernel = Kernel::new(&program, &varying)?;
        let out_reg = kernel.outputs().to_vec();
        let chan_slot = s
            .signals
            .channels
            .iter()
            .map(|ch| match ch.target {
                Target::Slot(k) => slots.iter().position(|e| e.0 == k).unwrap_or(0),
                _ => 0,
            })
            .collect();
        let mut sig_kernel = match &s.signals.program {
            Some(prog) => Some(Kernel::new(prog, &[true])?),
            None => None,
        };
        // Machine code for both kernels, or (on any failure) the interpreter for both.
        let mut codegen_error = None;
        if s.codegen == Codegen::Native {
            let compiled = kernel.compile_native().and_then(|_| sig_kernel.as_mut().map_or(Ok(()), |k| k.compile_native()));
            if let Err(e) = compiled {
                kernel = kernel.interpreted();
                sig_kernel = sig_kernel.map(|k| k.interpreted());
                codegen_error = Some(e);
            }
        }
        Ok(ClosedLoop {
            program,
            kernel,
            spec,
            off_z,
            n_int,
            layout,
            out_reg,
            sig_kernel,
            slots,
            chan_slot,
            off_hat,
            n_est,
            n_filter,
            n_lags,
            codegen_error,
        })
    }

    pub fn spec(&self) -> &ClosedLoopSpec {
        &self.spec
    }
    /// The evaluator the sweeps run the kernels on: `"native"` (machine code) or
    /// `"interpreter"`, with the reason where machine code was asked for but could not be
    /// generated. (Single-trajectory `simulate` always interprets: one lane.)
    pub fn codegen(&self) -> (&'static str, Option<&str>) {
        match (self.kernel.is_native(), &self.codegen_error) {
            (true, _) => ("native", None),
            (false, e) => ("interpreter", e.as_deref()),
        }
    }
    pub fn program(&self) -> &Program {
        &self.program
    }
    /// Number of integrated states: n, then m integral states (with integral action), then
    /// the carried [`crate::Quadratures`] (m ISE, m IAE, 1 effort).
    pub fn dim(&self) -> usize {
        self.layout.dim()
    }
    /// Number of integral states (0 or m).
    pub fn n_int(&self) -> usize {
        self.n_int
    }
    /// Width of one row of sweep metrics.
    pub fn width(&self) -> usize {
        self.layout.width()
    }
    /// Where the metrics are: columns of a row and states of the carried integrals.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Per-plant-state tolerances (length 1 or n) expanded to every integrated state; an
    /// estimate x̂_k gets x_k's, the integral, covariance and metric states the smallest plant
    /// tolerance.
    pub fn expand_tolerance(&self, name: &str, tol: &[f64]) -> Result<Vec<f64>> {
        let n = self.spec.n;
        let base: Vec<f64> = match tol.len() {
            1 => vec![tol[0]; n],
            len if len == n => tol.to_vec(),
            len => {
                return Err(Error::input(format!("{name} must have 1 or {n} entries, got {len}")))
            }
        };
        let small = base.iter().copied().fold(f64::INFINITY, f64::min);
        let mut out = base.clone();
        out.resize(self.dim(), small);
        if self.n_est > 0 {
            out[self.off_hat..self.off_hat + n].copy_from_slice(&base);
        }
        Ok(out)
    }

    /// Options with tolerances expanded by [`Self::expand_tolerance`], validated.
    pub fn prepare_options(&self, opts: &SolveOptions) -> Result<SolveOptions> {
        let mut o = opts.clone();
        o.rtol = self.expand_tolerance("rtol", &opts.rtol)?;
        o.atol = self.expand_tolerance("atol", &opts.atol)?;
        // The sampling instants (per sample with a sample-time column) and the signals' breaks
        // are the lanes' events (`LaneProblem::next_event`), not the options' period.
        o.sample_period = None;
        o.validate(self.dim())?;
        Ok(o)
    }

    fn check_samples(&self, theta: &[f64], x0: &[f64], n_samples: usize) -> Result<()> {
        let (n, p) = (self.spec.n, self.spec.theta_width());
        if theta.len() != n_samples * p {
            return Err(Error::input(format!(
                "theta must have n_samples × (parameters + scenario values) = {n_samples} × {p} entries, got {}",
                theta.len()
            )));
        }
        if let Some(c) = self.spec.signals.sample_time_column {
            let col = self.spec.p + c;
            if let Some((i, ts)) = theta.chunks_exact(p).map(|row| row[col]).enumerate().find(|(_, ts)| !(ts.is_finite() && *ts > 0.0)) {
                return Err(Error::input(format!(
                    "sample {i}: the sample time T_s (theta column {col}) must be finite and > 0, got {ts}"
                )));
            }
        }
        if x0.len() != n && x0.len() != n_samples * n {
            return Err(Error::input(format!(
                "x0 must have n = {n} entries (one initial state for all samples) or n_samples × n = {} entries, got {}",
                n_samples * n,
                x0.len()
            )));
        }
        check_finite("theta", theta)?;
        check_finite("x0", x0)?;
        Ok(())
    }

    /// Simulates one trajectory and reports it at the times `t_eval` (sorted, within
    /// [opts.t0, opts.t_final]).
    pub fn simulate(&self, x0: &[f64], theta: &[f64], t_eval: &[f64], opts: &SolveOptions) -> Result<Trajectory> {
        self.simulate_with(x0, theta, t_eval, opts, &Control::new(), 0)
    }

    /// [`Self::simulate`] watched by `ctl`: cancelling it stops the integration at its next
    /// step (the trajectory's status is then `Cancelled`). `sample` is the trajectory's index
    /// in a study, the key of its noise ([`crate::estimate::normal`]): with it, sample i of a
    /// sweep is reproduced exactly.
    pub fn simulate_with(&self, x0: &[f64], theta: &[f64], t_eval: &[f64], opts: &SolveOptions, ctl: &Control, sample: u64) -> Result<Trajectory> {
        let first_sample = sample;
        if t_eval.is_empty() {
            return Err(Error::input("t_eval must hold at least one time"));
        }
        let opts = self.prepare_options(opts)?;
        self.check_samples(theta, x0, 1)?;
        check_finite("t_eval", t_eval)?;
        if let Some(i) = t_eval.windows(2).position(|w| w[1] < w[0]) {
            return Err(Error::input(format!(
                "t_eval must be sorted: t_eval[{}] = {} > t_eval[{}] = {}",
                i,
                t_eval[i],
                i + 1,
                t_eval[i + 1]
            )));
        }
        if t_eval[0] < opts.t0 || t_eval[t_eval.len() - 1] > opts.t_final {
            return Err(Error::input(format!(
                "t_eval must lie within [t0, t_final] = [{}, {}]",
                opts.t0, opts.t_final
            )));
        }
        let dim = self.dim();
        let mut metrics = vec![f64::NAN; self.width()];
        let mut status = [Status::Cancelled as u8];
        let tn = t_eval.len();
        let grid = |cols: usize| try_filled("a trajectory on t_eval", size_mul("a trajectory on t_eval", tn, cols)?, f64::NAN);
        let sampled = self.spec.sampled();
        let mut rec = Recorder {
            t_eval: t_eval.to_vec(),
            next: 0,
            states: grid(dim)?,
            held: if sampled { grid(2 * self.spec.m)? } else { Vec::new() },
            t_final: opts.t_final,
        };
        let mut dummy_m = vec![0.0; self.width()];
        let mut dummy_s = [0u8];
        let mut one = ClosedLoopLanes::<1>::new(self, theta, x0, &mut dummy_m, &mut dummy_s, 0, opts.t0, first_sample);
        let mut y0 = vec![0.0; dim];
        one.load(0, 0, &mut y0);
        // Times at t0 are the initial state itself (with an estimator, after the measurement
        // at t0), even if the trajectory stops there.
        while rec.next < t_eval.len() && t_eval[rec.next] == opts.t0 {
            rec.states[rec.next * dim..(rec.next + 1) * dim].copy_from_slice(&y0);
            rec.next += 1;
        }
        {
            let mut lanes = ClosedLoopLanes::<1>::new(self, theta, x0, &mut metrics, &mut status, 0, opts.t0, first_sample);
            lanes.recorder = Some(&mut rec);
            run_lanes(&mut lanes, 0..1, &opts, ctl);
        }
        // Outputs along the trajectory, from the same closed-loop evaluation.
        let (n, m, r) = (self.spec.n, self.spec.m, self.spec.r);
        let mut traj = Trajectory {
            t: t_eval.to_vec(),
            x: grid(n)?,
            xi: grid(self.n_int)?,
            y: grid(m)?,
            y_ref: grid(m)?,
            u: grid(m)?,
            v: grid(m)?,
            z: grid(r)?,
            x_hat: if self.n_est > 0 { grid(n)? } else { Vec::new() },
            p: if self.spec.estimator.as_ref().is_some_and(|e| e.high_gain.is_none()) { grid(n * n)? } else { Vec::new() },
            status: Status::from_u8(status[0]).unwrap_or(Status::Cancelled),
            metrics,
        };
        // The trajectory's values at its output times: every signal right-continuous.
        one.next_break[0] = self.spec.signals.breaks.len();
        let mut state = vec![[0.0; 1]; dim];
        let mut dy = vec![[0.0; 1]; dim];
        for (ti, row) in rec.states.chunks(dim).enumerate() {
            if row.iter().any(|v| !v.is_finite()) {
                continue;
            }
            for (s, &v) in state.iter_mut().zip(row) {
                s[0] = v;
            }
            let mut fail = [None];
            one.eval(&[t_eval[ti]], &state, &mut dy, &mut fail);
            traj.x[ti * n..(ti + 1) * n].copy_from_slice(&row[..n]);
            traj.xi[ti * self.n_int..(ti + 1) * self.n_int].copy_from_slice(&row[n..n + self.n_int]);
            if self.n_est > 0 && self.spec.estimator.as_ref().is_some_and(|e| e.high_gain.is_none()) {
                let est = &row[self.off_hat..];
                for i in 0..n {
                    for j in 0..n {
                        traj.p[(ti * n + i) * n + j] = est[n + packed(n, i, j)];
                    }
                }
            }
            for j in 0..r {
                traj.z[ti * r + j] = one.output(self.off_z + j, 0);
            }
            for j in 0..m {
                traj.y_ref[ti * m + j] = one.yr[j][0];
            }
            for (j, xh) in one.x_hat_out.iter().enumerate() {
                traj.x_hat[ti * n + j] = xh[0];
            }
            if fail[0].is_some() {
                continue;
            }
            for j in 0..m {
                traj.y[ti * m + j] = one.y_out[j][0];
                traj.u[ti * m + j] = one.u[j][0];
                traj.v[ti * m + j] = one.v[j][0];
                // A sampled-data loop applies the held input, not the one of this state.
                if sampled && rec.held[ti * 2 * m].is_finite() {
                    traj.u[ti * m + j] = rec.held[ti * 2 * m + j];
                    traj.v[ti * m + j] = rec.held[ti * 2 * m + m + j];
                }
            }
        }
        Ok(traj)
    }

    /// Runs samples `range` on `L` lanes, writing metrics rows and status codes for those
    /// samples into `metrics` (len(range) × width) and `status` (len(range)); sample i of the
    /// range is sample `first_sample + i` of its study (the key of its noise). Uses the widest
    /// SIMD instruction set of this CPU that gives bitwise the same results (see [`crate::simd`]).
    #[allow(clippy::too_many_arguments)]
    pub fn run_range<const L: usize>(
        &self,
        theta: &[f64],
        x0: &[f64],
        range: std::ops::Range<usize>,
        opts: &SolveOptions,
        metrics: &mut [f64],
        status: &mut [u8],
        ctl: &Control,
        first_sample: u64,
    ) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::level() == crate::simd::Level::Avx2 {
            // SAFETY: the CPU supports AVX2 (checked at run time by `simd::level`).
            unsafe { self.run_range_avx2::<L>(theta, x0, range, opts, metrics, status, ctl, first_sample) };
            return;
        }
        self.run_range_impl::<L>(theta, x0, range, opts, metrics, status, ctl, first_sample);
    }

    /// [`Self::run_range_impl`] compiled for AVX2 (no FMA: the same IEEE operations in the
    /// same order, only wider registers, so results are bitwise those of the portable build).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn run_range_avx2<const L: usize>(
        &self,
        theta: &[f64],
        x0: &[f64],
        range: std::ops::Range<usize>,
        opts: &SolveOptions,
        metrics: &mut [f64],
        status: &mut [u8],
        ctl: &Control,
        first_sample: u64,
    ) {
        self.run_range_impl::<L>(theta, x0, range, opts, metrics, status, ctl, first_sample);
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn run_range_impl<const L: usize>(
        &self,
        theta: &[f64],
        x0: &[f64],
        range: std::ops::Range<usize>,
        opts: &SolveOptions,
        metrics: &mut [f64],
        status: &mut [u8],
        ctl: &Control,
        first_sample: u64,
    ) {
        let base = range.start;
        let mut lanes = ClosedLoopLanes::<L>::new(self, theta, x0, metrics, status, base, opts.t0, first_sample);
        run_lanes(&mut lanes, range, opts, ctl);
    }

    /// Checks the arguments of a sweep of `n_samples` samples and returns prepared options.
    pub fn prepare_sweep(&self, theta: &[f64], x0: &[f64], n_samples: usize, opts: &SolveOptions) -> Result<SolveOptions> {
        self.check_samples(theta, x0, n_samples)?;
        self.prepare_options(opts)
    }
}

/// One simulated trajectory on the requested time grid. Matrices are row-major, one row per
/// time; entries after a trajectory stopped early are NaN.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub t: Vec<f64>,
    /// States, T×n.
    pub x: Vec<f64>,
    /// Integral states, T×(0 or m).
    pub xi: Vec<f64>,
    /// Outputs y = h(x), T×m.
    pub y: Vec<f64>,
    /// The reference y_ref(t), T×m (the set-point where no signal moves it).
    pub y_ref: Vec<f64>,
    /// Inputs, T×m (after limits).
    pub u: Vec<f64>,
    /// Outer-loop inputs v, T×m.
    pub v: Vec<f64>,
    /// Normal-form coordinates, T×r (at the estimate x̂ with an estimator: the controller's).
    pub z: Vec<f64>,
    /// With an estimator: the estimate x̂, T×n, and its covariance P, T×n×n (empty without).
    /// At a sampling instant they are the estimate after that instant's measurement (the one
    /// the held input is computed from, like `u`); at t_final the prediction.
    pub x_hat: Vec<f64>,
    pub p: Vec<f64>,
    pub status: Status,
    /// The trajectory's metrics row (see [`crate::metric_columns`]).
    pub metrics: Vec<f64>,
}

/// The zero-order hold of a sampled-data loop on `L` lanes: a sampling instant pending per
/// lane (the next evaluation is at it), the held (u, u − û, v) per input (3m), and, for a
/// computation delay, the ones computed at the last instant.
struct Hold<const L: usize> {
    pending: [bool; L],
    has_prev: [bool; L],
    held: Vec<[f64; L]>,
    prev: Vec<[f64; L]>,
    /// The lane computed its input at this evaluation (an instant), so the error of the
    /// instant is recorded for a discrete integrator.
    fresh: [bool; L],
    /// A discrete integrator's increment per unit time at the last instant, e_k + K_aw (u_k − û_k) (m).
    rate: Vec<[f64; L]>,
}

impl<const L: usize> Hold<L> {
    /// On lanes at a sampling instant the (u, u − û, v) just computed become the held ones
    /// (with a delay, those of the previous instant); then every lane applies its held values.
    #[inline(always)]
    fn apply(&mut self, u: &mut [[f64; L]], cut: &mut [[f64; L]], v: &mut [[f64; L]], delay: bool) {
        let m = u.len();
        for l in 0..L {
            if !self.pending[l] {
                continue;
            }
            self.pending[l] = false;
            self.fresh[l] = true;
            for j in 0..m {
                for (q, val) in [u[j][l], cut[j][l], v[j][l]].into_iter().enumerate() {
                    let i = q * m + j;
                    self.held[i][l] = if delay && self.has_prev[l] { self.prev[i][l] } else { val };
                    self.prev[i][l] = val;
                }
            }
            self.has_prev[l] = true;
        }
        for j in 0..m {
            u[j] = self.held[j];
            cut[j] = self.held[m + j];
            v[j] = self.held[2 * m + j];
        }
    }
}

struct Recorder {
    t_eval: Vec<f64>,
    next: usize,
    states: Vec<f64>,
    /// Sampled-data loops: the held u and v at each output time (T × 2m), NaN where not
    /// recorded (times at t0).
    held: Vec<f64>,
    t_final: f64,
}

/// A closed loop on `L` lanes: its right-hand side, per-lane metrics, and where results go.
pub struct ClosedLoopLanes<'a, const L: usize> {
    cl: &'a ClosedLoop,
    theta: &'a [f64],
    x0: &'a [f64],
    metrics: &'a mut [f64],
    status: &'a mut [u8],
    base: usize,
    ws: KernelLanes<L>,
    /// θ of some lane changed since the prelude last ran.
    dirty: bool,
    // Latest evaluation per lane.
    y_out: Vec<[f64; L]>,
    u: Vec<[f64; L]>,
    /// u − û per input: what the limits cut off (anti-windup).
    cut: Vec<[f64; L]>,
    v: Vec<[f64; L]>,
    /// Sampled-data loops: the zero-order hold.
    zoh: Hold<L>,
    /// Running metrics per lane.
    tracker: Tracker<L>,
    // Outputs of the latest evaluation, gathered (the β block is solved in place).
    outs: Vec<[f64; L]>,
    // Scratch for the m×m solve over lanes.
    rhs: Vec<[f64; L]>,
    col: Vec<[f64; L]>,
    recorder: Option<&'a mut Recorder>,
    /// Start of every trajectory.
    t0: f64,
    /// Per lane: sampling period (∞ when continuous), instants passed, the next break.
    period: [f64; L],
    k_sample: [u64; L],
    next_break: [usize; L],
    /// The samples' scenario values (columns p … of θ), per lane.
    scen: Vec<[f64; L]>,
    /// The value of each slot the signals move before they do (θ_k or the constant).
    slot_base: Vec<[f64; L]>,
    /// Scratch: the moved slots' values before the clip.
    slot_val: Vec<[f64; L]>,
    /// The signals w(t) of the latest evaluation, and their program's registers.
    w: Vec<[f64; L]>,
    sig_ws: Option<KernelLanes<L>>,
    /// The references of the latest evaluation: z_ref(t) (r), y_ref(t) (m), the feedforward
    /// y_ref^(r_i)(t) (m), and the input disturbances (m).
    zr: Vec<[f64; L]>,
    yr: Vec<[f64; L]>,
    ff: Vec<[f64; L]>,
    du: Vec<[f64; L]>,
    /// The plant's input u + d(t).
    u_plant: Vec<[f64; L]>,
    /// One lane's y_ref(t), for the tracker.
    yr_lane: Vec<f64>,
    /// With an estimator: the measurement update's scratch, one lane's column of the state
    /// (copied out at an instant), each lane's study-wide sample index (the noise key) and
    /// noise scale, the plant's held process noise (n), and F = ∂(f_o + g_o u)/∂x (n×n).
    upd: Option<Update>,
    column: Vec<f64>,
    first_sample: u64,
    sample_id: [u64; L],
    noise_scale: [f64; L],
    w_proc: Vec<[f64; L]>,
    jac: Vec<[f64; L]>,
    /// The estimate x̂ of the latest evaluation (the EKF's state, or T⁻¹(ẑ) of a high-gain
    /// observer), n; a high-gain observer's held measurements (q), β_o(x̂) before the solve
    /// (m×m) and ε per lane.
    x_hat_out: Vec<[f64; L]>,
    y_meas: Vec<[f64; L]>,
    beta_copy: Vec<[f64; L]>,
    eps: [f64; L],
}

impl<'a, const L: usize> ClosedLoopLanes<'a, L> {
    #[allow(clippy::too_many_arguments)]
    fn new(
        cl: &'a ClosedLoop,
        theta: &'a [f64],
        x0: &'a [f64],
        metrics: &'a mut [f64],
        status: &'a mut [u8],
        base: usize,
        t0: f64,
        first_sample: u64,
    ) -> Self {
        let s = &cl.spec;
        let n = s.n;
        let m = s.m;
        let sig = &s.signals;
        let mut ws = cl.kernel.lanes::<L>();
        for (c, &v) in s.constants.iter().enumerate() {
            ws.regs[s.n + s.p + c] = [v; L];
        }
        ClosedLoopLanes {
            cl,
            theta,
            x0,
            metrics,
            status,
            base,
            ws,
            dirty: true,
            y_out: vec![[0.0; L]; m],
            u: vec![[0.0; L]; m],
            cut: vec![[0.0; L]; m],
            v: vec![[0.0; L]; m],
            zoh: Hold {
                pending: [false; L],
                has_prev: [false; L],
                held: vec![[0.0; L]; 3 * m],
                prev: vec![[0.0; L]; 3 * m],
                fresh: [false; L],
                rate: vec![[0.0; L]; m],
            },
            tracker: Tracker::new(&cl.layout),
            outs: vec![[0.0; L]; cl.out_reg.len()],
            rhs: vec![[0.0; L]; m],
            col: vec![[0.0; L]; 2 * m],
            recorder: None,
            t0,
            period: [f64::INFINITY; L],
            k_sample: [0; L],
            next_break: [0; L],
            scen: vec![[0.0; L]; sig.n_scenario],
            slot_base: vec![[0.0; L]; cl.slots.len()],
            slot_val: vec![[0.0; L]; cl.slots.len()],
            w: vec![[0.0; L]; sig.n_signals()],
            sig_ws: cl.sig_kernel.as_ref().map(|k| {
                let mut ws = k.lanes::<L>();
                k.run_prelude(&mut ws);
                ws
            }),
            zr: s.z_ref.iter().map(|&v| [v; L]).collect(),
            yr: s.y_ref.iter().map(|&v| [v; L]).collect(),
            ff: vec![[0.0; L]; m],
            du: vec![[0.0; L]; m],
            u_plant: vec![[0.0; L]; m],
            yr_lane: s.y_ref.clone(),
            upd: s.estimator.as_ref().map(|e| Update::new(e, n, &s.constants)),
            column: Vec::with_capacity(cl.off_hat + cl.n_est),
            first_sample,
            sample_id: [0; L],
            noise_scale: [1.0; L],
            w_proc: vec![[0.0; L]; if s.estimator.is_some() { n } else { 0 }],
            jac: vec![[0.0; L]; if s.estimator.is_some() { n * n } else { 0 }],
            x_hat_out: vec![[0.0; L]; if s.estimator.is_some() { n } else { 0 }],
            y_meas: vec![[0.0; L]; s.estimator.as_ref().map_or(0, |e| e.q)],
            beta_copy: vec![[0.0; L]; if s.estimator.as_ref().is_some_and(|e| e.high_gain.is_some()) { m * m } else { 0 }],
            eps: [1.0; L],
        }
    }

    /// The measurement update of `lane` at instant `step` (0 at t0) on its state `y` (one
    /// lane's column: x, ξ, x̂, P, lags, …), and the plant's process noise for the interval
    /// that starts there.
    fn measure(&mut self, lane: usize, step: u64, y: &mut [f64]) {
        let cl = self.cl;
        let (Some(e), Some(upd)) = (&cl.spec.estimator, self.upd.as_mut()) else {
            return;
        };
        let n = cl.spec.n;
        let (x, rest) = y.split_at_mut(n);
        let (est, tail) = rest[cl.off_hat - n..].split_at_mut(cl.n_filter);
        let lag = &tail[..cl.n_lags];
        let id = self.sample_id[lane];
        upd.measure(e, x, lag, id, step, self.noise_scale[lane]);
        if e.high_gain.is_some() {
            // The high-gain observer holds the measurement until the next instant.
            for (ym, &v) in self.y_meas.iter_mut().zip(upd.measured()) {
                ym[lane] = v;
            }
        } else {
            upd.update(e, est, n);
        }
        if e.process_sigma.iter().any(|&v| v > 0.0) {
            let per = self.period[lane].sqrt();
            for (i, (w, &sd)) in self.w_proc.iter_mut().zip(&e.process_sigma).enumerate() {
                w[lane] = if sd > 0.0 {
                    self.noise_scale[lane] * sd / per * estimate::normal(e.seed, id, step, (e.q + i) as u64)
                } else {
                    0.0
                };
            }
        }
    }

    /// The signals at the lanes' times: w(t), the references, the disturbances, and the
    /// moved slots written into the kernel's registers.
    #[inline(always)]
    fn signals(&mut self, t: &[f64; L]) {
        let cl = self.cl;
        let s = &cl.spec;
        let sig = &s.signals;
        let mut q = 0;
        if let (Some(kernel), Some(ws)) = (&cl.sig_kernel, self.sig_ws.as_mut()) {
            ws.regs[0] = *t;
            kernel.run_body(ws);
            for (wi, &reg) in self.w.iter_mut().zip(kernel.outputs()) {
                *wi = ws.regs[reg];
            }
            q = kernel.outputs().len();
        }
        // Until a lane has passed its next break, the pieces are evaluated to the left of it:
        // the step that ends there sees the values before the jump (see `LaneProblem::next_event`).
        let mut limit = [f64::INFINITY; L];
        for (l, lim) in limit.iter_mut().enumerate() {
            if let Some(&b) = sig.breaks.get(self.next_break[l]) {
                *lim = b;
            }
        }
        for (wi, pc) in self.w[q..].iter_mut().zip(&sig.pieces) {
            for l in 0..L {
                wi[l] = pc.value_before(t[l], limit[l]);
            }
        }
        for (zr, &v) in self.zr.iter_mut().zip(&s.z_ref) {
            *zr = [v; L];
        }
        for (yr, &v) in self.yr.iter_mut().zip(&s.y_ref) {
            *yr = [v; L];
        }
        self.ff.iter_mut().chain(self.du.iter_mut()).for_each(|v| *v = [0.0; L]);
        self.slot_val.copy_from_slice(&self.slot_base);
        for (ch, &slot) in sig.channels.iter().zip(&cl.chan_slot) {
            let mut val = self.w[ch.signal];
            if let Some(c) = ch.scale {
                for l in 0..L {
                    val[l] *= self.scen[c][l];
                }
            }
            let dst = match ch.target {
                Target::ZRef(j) => &mut self.zr[j],
                Target::Feedforward(j) => &mut self.ff[j],
                Target::YRef(j) => &mut self.yr[j],
                Target::Input(j) => &mut self.du[j],
                Target::Slot(_) => &mut self.slot_val[slot],
            };
            for l in 0..L {
                dst[l] += val[l];
            }
        }
        for (&(k, lo, hi), v) in cl.slots.iter().zip(&self.slot_val) {
            let reg = &mut self.ws.regs[s.n + k];
            for l in 0..L {
                reg[l] = v[l].max(lo).min(hi);
            }
        }
    }

    #[inline]
    fn output(&self, index: usize, lane: usize) -> f64 {
        self.ws.regs[self.cl.out_reg[index]][lane]
    }
}

impl<const L: usize> LaneProblem<L> for ClosedLoopLanes<'_, L> {
    fn dim(&self) -> usize {
        self.cl.dim()
    }

    #[inline(always)]
    fn load(&mut self, lane: usize, sample: usize, y0: &mut [f64]) {
        let s = &self.cl.spec;
        let x0 = if self.x0.len() == s.n {
            self.x0
        } else {
            &self.x0[sample * s.n..(sample + 1) * s.n]
        };
        y0[..s.n].copy_from_slice(x0);
        let tw = s.theta_width();
        let row = &self.theta[sample * tw..(sample + 1) * tw];
        for j in 0..s.p {
            self.ws.regs[s.n + j][lane] = row[j];
        }
        for (c, v) in self.scen.iter_mut().enumerate() {
            v[lane] = row[s.p + c];
        }
        for (&(k, _, _), b) in self.cl.slots.iter().zip(self.slot_base.iter_mut()) {
            b[lane] = if k < s.p { row[k] } else { s.constants[k - s.p] };
        }
        self.dirty = true;
        self.tracker.reset(lane);
        self.zoh.has_prev[lane] = false;
        // A sampled loop computes its first input at t0.
        self.zoh.pending[lane] = s.sampled();
        self.period[lane] = match (s.signals.sample_time_column, s.sample_time) {
            (Some(c), _) => row[s.p + c],
            (None, Some(ts)) => ts,
            (None, None) => f64::INFINITY,
        };
        self.k_sample[lane] = 0;
        self.next_break[lane] = s.signals.breaks.partition_point(|&b| b <= self.t0);
        if let Some(e) = &s.estimator {
            // x̂(t0) = x0 + e0, P(t0) = P0, the sensor lags at c(x0); then the measurement at t0.
            let n = s.n;
            self.sample_id[lane] = self.first_sample + sample as u64;
            self.noise_scale[lane] = e.noise_column.map_or(1.0, |c| row[s.p + c]);
            let err_scale = e.error_column.map_or(1.0, |c| row[s.p + c]);
            let off = self.cl.off_hat;
            let lag_at = off + self.cl.n_filter;
            for i in 0..n {
                y0[off + i] = x0[i] + err_scale * e.x0_error[i];
            }
            if let Some(hg) = &e.high_gain {
                // ẑ(t0) = z(x̂(t0)).
                self.eps[lane] = hg.eps_column.map_or(hg.eps, |c| row[s.p + c]);
                self.column.clear();
                self.column.extend_from_slice(&y0[off..off + n]);
                if let Some(upd) = self.upd.as_mut() {
                    upd.normal_form(e, &self.column, &mut y0[off..off + n]);
                }
            } else {
                for i in 0..n {
                    for j in i..n {
                        y0[off + n + packed(n, i, j)] = e.p0[i * n + j];
                    }
                }
            }
            if let Some(upd) = self.upd.as_mut() {
                upd.initial_lags(e, x0, &mut y0[lag_at..lag_at + self.cl.n_lags]);
            }
            self.measure(lane, 0, y0);
        }
    }

    fn next_event(&self, lane: usize) -> f64 {
        let instant = self.t0 + (self.k_sample[lane] + 1) as f64 * self.period[lane];
        let brk = self.cl.spec.signals.breaks.get(self.next_break[lane]).copied().unwrap_or(f64::INFINITY);
        instant.min(brk)
    }

    fn event(&mut self, lane: usize, t: f64, y: &mut [[f64; L]]) {
        let s = &self.cl.spec;
        if self.t0 + (self.k_sample[lane] + 1) as f64 * self.period[lane] <= t {
            self.k_sample[lane] += 1;
            self.zoh.pending[lane] = true;
            if s.discrete_integral {
                // ξ_(k+1) = ξ_k + T_s · (the rate recorded at the last instant).
                for (j, r) in self.zoh.rate.iter().enumerate() {
                    y[s.n + j][lane] += self.period[lane] * r[lane];
                }
            }
            if s.estimator.is_some() {
                // The filter's measurement update, on this lane's column of the state.
                let (n, off) = (s.n, self.cl.off_hat);
                let len = off + self.cl.n_est;
                let mut col = std::mem::take(&mut self.column);
                col.clear();
                col.extend(y[..len].iter().map(|v| v[lane]));
                self.measure(lane, self.k_sample[lane], &mut col);
                for (dst, &v) in y[n..len].iter_mut().zip(&col[n..]) {
                    dst[lane] = v;
                }
                self.column = col;
            }
        }
        let breaks = &self.cl.spec.signals.breaks;
        while self.next_break[lane] < breaks.len() && breaks[self.next_break[lane]] <= t {
            self.next_break[lane] += 1;
        }
    }

    #[inline(always)]
    fn eval(&mut self, t: &[f64; L], y: &[[f64; L]], dy: &mut [[f64; L]], fail: &mut [Option<Status>; L]) {
        let cl = self.cl;
        let s = &cl.spec;
        let (n, m, r) = (s.n, s.m, s.r);
        let active = s.signals.active();
        if self.dirty {
            cl.kernel.run_prelude(&mut self.ws);
            self.dirty = false;
        }
        if active {
            self.signals(t);
        }
        self.ws.regs[..n].copy_from_slice(&y[..n]);
        if cl.n_est > 0 {
            // The controller's (and the filter's) state: x̂, in the slots after the constants.
            let hat = n + s.p + s.constants.len();
            self.ws.regs[hat..hat + n].copy_from_slice(&y[cl.off_hat..cl.off_hat + n]);
        }
        cl.kernel.run_body(&mut self.ws);
        // Gather the outputs into one buffer and cut it into the blocks of the tape layout;
        // everything below runs on all lanes at once (structure of arrays).
        for (o, &reg) in self.outs.iter_mut().zip(&cl.out_reg) {
            *o = self.ws.regs[reg];
        }
        let (f, rest) = self.outs.split_at_mut(n);
        let (g, rest) = rest.split_at_mut(n * m);
        let (h, rest) = rest.split_at_mut(m);
        let (alpha, rest) = rest.split_at_mut(m);
        let (beta, rest) = rest.split_at_mut(m * m);
        let (z, est_out) = rest.split_at_mut(r);
        // v = K (z − z_ref) + K_i ξ, and the right-hand side v − α_o of eq. (21).
        // (Accumulating in locals, stored once, lets the compiler keep them in registers:
        // after inlining it cannot prove that `dy` and the fields of `self` do not alias.)
        for (j, ((vj, rj), aj)) in self.v.iter_mut().zip(self.rhs.iter_mut()).zip(alpha.iter()).enumerate() {
            let mut acc = [0.0; L];
            for ((zq, zr), &kq) in z.iter().zip(&self.zr).zip(&s.k[j * r..(j + 1) * r]) {
                for l in 0..L {
                    acc[l] += kq * (zq[l] - zr[l]);
                }
            }
            if active {
                for l in 0..L {
                    acc[l] += self.ff[j][l];
                }
            }
            if let Some(ki) = &s.ki {
                for (xq, &kq) in y[n..n + m].iter().zip(&ki[j * m..(j + 1) * m]) {
                    for l in 0..L {
                        acc[l] += kq * xq[l];
                    }
                }
            }
            let mut rhs = [0.0; L];
            for l in 0..L {
                rhs[l] = acc[l] - aj[l];
            }
            *vj = acc;
            *rj = rhs;
        }
        let mut ok = [true; L];
        if !self.beta_copy.is_empty() {
            self.beta_copy.copy_from_slice(beta);
        }
        solve_lanes(m, beta, &mut self.rhs, &mut self.col, &mut ok);
        // u within its limits, and the integrands Σ_j w(u_j − u_ref,j) of the input integrals.
        let mut input_integrand = [[0.0; L]; metrics::N_INPUT_INTEGRALS];
        for ((uj, rj), ((&lo, &hi), cj)) in self
            .u
            .iter_mut()
            .zip(&self.rhs)
            .zip(s.u_min.iter().zip(&s.u_max).zip(self.cut.iter_mut()))
        {
            let mut u = [0.0; L];
            for l in 0..L {
                u[l] = rj[l].max(lo).min(hi);
                cj[l] = u[l] - rj[l];
            }
            *uj = u;
        }
        if s.sampled() {
            self.zoh.apply(&mut self.u, &mut self.cut, &mut self.v, s.delay);
        }
        // The plant's input: u, plus the input disturbances d(t) (not held: they act on the
        // plant, not in the controller).
        let u_plant: &[[f64; L]] = if active {
            for ((up, uj), dj) in self.u_plant.iter_mut().zip(&self.u).zip(&self.du) {
                for l in 0..L {
                    up[l] = uj[l] + dj[l];
                }
            }
            &self.u_plant
        } else {
            &self.u
        };
        for (uj, &ur) in self.u.iter().zip(&s.u_ref) {
            for l in 0..L {
                let du = uj[l] - ur;
                for (acc, &(w, _)) in input_integrand.iter_mut().zip(&metrics::INPUT_INTEGRALS) {
                    acc[l] += metrics::weight(w, du);
                }
            }
        }
        // ẋ = f + g u.
        for ((di, fi), gi) in dy[..n].iter_mut().zip(f.iter()).zip(g.chunks_exact(m)) {
            let mut acc = *fi;
            for (gij, uj) in gi.iter().zip(u_plant) {
                for l in 0..L {
                    acc[l] += gij[l] * uj[l];
                }
            }
            *di = acc;
        }
        if let Some(e) = &s.estimator {
            let off = cl.off_hat;
            let (c_x, rest) = est_out.split_at(e.q);
            // The plant's process noise, held over the sampling interval.
            for (d, w) in dy[..n].iter_mut().zip(&self.w_proc) {
                for l in 0..L {
                    d[l] += w[l];
                }
            }
            let n_filter = e.n_filter(n);
            if let Some(hg) = &e.high_gain {
                // x̂ = T⁻¹(ẑ) from the tape; the observer on ẑ, chain by chain.
                self.x_hat_out.copy_from_slice(&rest[..n]);
                let mut lag_state = off + n_filter;
                let mut first = 0;
                for (i, &ri) in hg.chains.iter().enumerate() {
                    // The measured output: the held sample, else the sensor (or its lag) itself.
                    let yi = if s.sampled() {
                        self.y_meas[i]
                    } else if e.tau[i] > 0.0 {
                        let v = y[lag_state];
                        lag_state += 1;
                        v
                    } else {
                        c_x[i]
                    };
                    let mut innov = [0.0; L];
                    let mut scale = [1.0; L];
                    for l in 0..L {
                        innov[l] = yi[l] - y[off + first][l];
                    }
                    for k in 0..ri {
                        for l in 0..L {
                            scale[l] /= self.eps[l];
                        }
                        let a = hg.gains[first + k];
                        let mut d = [0.0; L];
                        if k + 1 < ri {
                            for l in 0..L {
                                d[l] = y[off + first + k + 1][l] + a * scale[l] * innov[l];
                            }
                        } else {
                            // φ_o = v + β_o(x̂)(u − û): the chain's r-th derivative under the
                            // nominal model with the input the plant receives.
                            for l in 0..L {
                                d[l] = self.v[i][l] + a * scale[l] * innov[l];
                            }
                            for (bj, cj) in self.beta_copy[i * m..(i + 1) * m].iter().zip(&self.cut) {
                                for l in 0..L {
                                    if cj[l] != 0.0 {
                                        d[l] += bj[l] * cj[l];
                                    }
                                }
                            }
                        }
                        dy[off + first + k] = d;
                    }
                    first += ri;
                }
            } else {
                let np = n * (n + 1) / 2;
                let (f_o, rest) = rest.split_at(n);
                let (g_o, rest) = rest.split_at(n * m);
                let (f_x, g_x) = rest.split_at(n * n);
                self.x_hat_out.copy_from_slice(&y[off..off + n]);
                // The filter's prediction: dx̂/dt = f_o(x̂) + g_o(x̂) u with the applied (held)
                // u, F = ∂f_o/∂x + Σ_j ∂g_o[·,j]/∂x u_j, and dP/dt = F P + P Fᵀ + Q (upper
                // triangle).
                for i in 0..n {
                    let mut acc = f_o[i];
                    for (gij, uj) in g_o[i * m..(i + 1) * m].iter().zip(&self.u) {
                        for l in 0..L {
                            acc[l] += gij[l] * uj[l];
                        }
                    }
                    dy[off + i] = acc;
                    for k in 0..n {
                        let mut acc = f_x[i * n + k];
                        for (j, uj) in self.u.iter().enumerate() {
                            let d = &g_x[(i * m + j) * n + k];
                            for l in 0..L {
                                acc[l] += d[l] * uj[l];
                            }
                        }
                        self.jac[i * n + k] = acc;
                    }
                }
                let pp = &y[off + n..off + n + np];
                for i in 0..n {
                    for j in i..n {
                        let mut acc = [e.q_cov[i * n + j]; L];
                        for k in 0..n {
                            let (pkj, pik) = (&pp[packed(n, k, j)], &pp[packed(n, i, k)]);
                            let (fik, fjk) = (&self.jac[i * n + k], &self.jac[j * n + k]);
                            for l in 0..L {
                                acc[l] += fik[l] * pkj[l] + pik[l] * fjk[l];
                            }
                        }
                        dy[off + n + packed(n, i, j)] = acc;
                    }
                }
            }
            // The sensors' lags: ds/dt = (c(x) − s)/τ.
            let mut st = off + n_filter;
            for (cj, &tau) in c_x.iter().zip(&e.tau) {
                if tau > 0.0 {
                    for l in 0..L {
                        dy[st][l] = (cj[l] - y[st][l]) / tau;
                    }
                    st += 1;
                }
            }
            for &(w, k) in &metrics::ESTIMATE_INTEGRALS {
                if let Some(i) = cl.layout.state(k) {
                    for c in 0..n {
                        let mut d = [0.0; L];
                        for l in 0..L {
                            d[l] = self.x_hat_out[c][l] - y[c][l];
                        }
                        dy[i + c] = metrics::weigh(w, &d);
                    }
                }
            }
        }
        // Integral states and the integrands of the carried metric integrals.
        for (j, ((hj, yr), yo)) in h.iter().zip(&self.yr).zip(self.y_out.iter_mut()).enumerate() {
            *yo = *hj;
            let mut e = [0.0; L];
            for l in 0..L {
                e[l] = hj[l] - yr[l];
            }
            if cl.n_int > 0 {
                // ξ's rate: the error, plus the back-calculation term (not part of the metrics).
                let mut rate = e;
                if let Some(kaw) = &s.kaw {
                    for (c, &kq) in self.cut.iter().zip(&kaw[j * m..(j + 1) * m]) {
                        for l in 0..L {
                            if c[l].is_finite() {
                                rate[l] += kq * c[l];
                            }
                        }
                    }
                }
                if s.discrete_integral {
                    // The controller's integrator moves only at the instants (`event`).
                    for l in 0..L {
                        if self.zoh.fresh[l] {
                            self.zoh.rate[j][l] = rate[l];
                        }
                    }
                    dy[n + j] = [0.0; L];
                } else {
                    dy[n + j] = rate;
                }
            }
            for &(w, k) in &metrics::ERROR_INTEGRALS {
                if let Some(i) = cl.layout.state(k) {
                    dy[i + j] = metrics::weigh(w, &e);
                }
            }
        }
        self.zoh.fresh = [false; L];
        for (v, &(_, k)) in input_integrand.iter().zip(&metrics::INPUT_INTEGRALS) {
            if let Some(i) = cl.layout.state(k) {
                dy[i] = *v;
            }
        }
        for l in 0..L {
            if !ok[l] {
                // A failed solve of non-finite numbers is a blow-up (status diverged), not a
                // singular β_o. Checked here, on the rare failure, not before every solve: the
                // solve overwrote its copies, but β_o is still in the kernel's registers and
                // v − α_o is non-finite exactly when v or α_o is.
                let beta_regs = &cl.out_reg[n + n * m + 2 * m..n + n * m + 2 * m + m * m];
                let finite_in = beta_regs.iter().all(|&reg| self.ws.regs[reg][l].is_finite())
                    && self.v.iter().chain(alpha.iter()).all(|b| b[l].is_finite());
                fail[l] = Some(if finite_in { Status::SingularBeta } else { Status::Diverged });
                for d in dy.iter_mut() {
                    d[l] = 0.0;
                }
            }
        }
    }

    #[inline(always)]
    fn observe(&mut self, l: usize, t: f64, y: &[[f64; L]]) -> Option<Status> {
        let s = &self.cl.spec;
        for (yl, yr) in self.yr_lane.iter_mut().zip(&self.yr) {
            *yl = yr[l];
        }
        let targets = Targets {
            y_ref: &self.yr_lane,
            settle_rel: s.settle_rel,
            settle_abs: &s.settle_abs,
        };
        self.tracker.observe(l, t, &self.y_out, &self.u, &y[..s.n], &self.x_hat_out, &targets);
        for i in 0..s.n {
            let x = y[i][l];
            if x < s.x_min[i] || x > s.x_max[i] {
                return Some(Status::LeftBox);
            }
        }
        None
    }

    fn finish(&mut self, l: usize, sample: usize, o: &Outcome, y: &[[f64; L]]) {
        let w = self.cl.width();
        let i = sample - self.base;
        self.tracker.write_row(&self.cl.layout, l, o, y, &mut self.metrics[i * w..(i + 1) * w]);
        self.status[i] = o.status as u8;
    }

    fn skip(&mut self, sample: usize) {
        let w = self.cl.width();
        let i = sample - self.base;
        self.metrics[i * w..(i + 1) * w].iter_mut().for_each(|v| *v = f64::NAN);
        self.status[i] = Status::Cancelled as u8;
    }

    fn accepted(&mut self, step: &StepView<'_, L>) {
        let dim = self.cl.dim();
        let m = self.cl.spec.m;
        if let Some(rec) = self.recorder.as_deref_mut() {
            let t_end = step.t + step.h;
            let sampled = !rec.held.is_empty();
            // A sampled loop's input jumps at the step's end (a sampling instant): an output
            // time there takes the next step's held input, unless it is t_final.
            let within = |t: f64| if sampled && t_end < rec.t_final { t < t_end } else { t <= t_end };
            while rec.next < rec.t_eval.len() && within(rec.t_eval[rec.next]) {
                let i = rec.next;
                step.interpolate(rec.t_eval[i], &mut rec.states[i * dim..(i + 1) * dim]);
                if sampled {
                    for j in 0..m {
                        rec.held[i * 2 * m + j] = self.zoh.held[j][step.lane];
                        rec.held[i * 2 * m + m + j] = self.zoh.held[2 * m + j][step.lane];
                    }
                }
                rec.next += 1;
            }
        }
    }
}
