//! The metrics of a closed-loop trajectory, as one table.
//!
//! [`METRICS`] lists every metric in the column order of a sweep's metrics row; everything
//! else follows from it: [`metric_columns`] (names and widths), which metrics can be carried as
//! extra integrated states ([`Quadratures`], selected by name), where those states go
//! ([`Layout`]), how the closed loop's right-hand side computes the integrands, how the running
//! metrics are updated at accepted points and how a row is written. Adding a metric is one
//! entry in the table; only a new kind of integrand or update rule also needs a variant of
//! [`Weight`] or [`Update`] and its arm where those are computed (`weight`,
//! `Tracker::observe`).
//!
//! Three kinds of metrics:
//!
//! * [`Kind::Integral`] — ∫ w dt over the trajectory, carried as extra integrated states when
//!   selected, so that they take part in error control and are exact to the tolerance asked
//!   (and reported as NaN, at no cost, when not selected);
//! * [`Kind::Running`] — updated at every accepted point (t, x): the first observation, at t0,
//!   initializes them;
//! * [`Kind::Outcome`] — what the integrator reports when the trajectory ends.
//!
//! The integrated state of a closed loop is `[x (n), ξ (m, with integral action), an
//! estimator's states (x̂, P, sensor lags; [`crate::estimate`]), then each selected integral
//! metric in table order (m, n or 1 states each)]`, i.e. today `[x, ξ, ISE (m), IAE (m),
//! effort (1)]` without an estimator. The order matters beyond bookkeeping: the states enter the RMS error
//! norm, so reordering them changes the steps taken.

use crate::error::{Error, Result};
use crate::integrate::Outcome;

/// One metric: its column name, how it is computed and what it means.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricDef {
    /// Column name (and, for an integral, its quadrature name).
    pub name: &'static str,
    /// How the metric is computed; its width follows ([`MetricDef::per_output`]).
    pub kind: Kind,
    /// Unit in terms of those of t, y and u.
    pub unit: &'static str,
    /// One line for reports and the Python documentation.
    pub description: &'static str,
}

/// How a metric is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// ∫ integrand dt from t0 to the end of the trajectory.
    Integral(Integrand),
    /// Updated at every accepted point.
    Running(Update),
    /// A field of the integrator's [`Outcome`].
    Outcome(Field),
}

/// The integrand of an integral metric.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrand {
    /// w(y_i − y_ref,i), one column (and one state) per output.
    Error(Weight),
    /// Σ_j w(u_j − u_ref,j) over the inputs (after the limits), one column.
    Input(Weight),
    /// w(x̂_k − x_k), one column (and one state) per state: the estimation error of a loop
    /// with an estimator ([`crate::estimate`]); not carried (NaN) without one.
    Estimate(Weight),
}

/// The pointwise weight of an integrand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Weight {
    /// w(e) = e².
    Square,
    /// w(e) = |e|.
    Abs,
}

/// The update rule of a running metric, per output (or per input).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Update {
    /// max over accepted points of |y_i − y_ref,i|.
    MaxAbsError,
    /// |y_i − y_ref,i| at the last accepted point.
    LastAbsError,
    /// The last accepted time at which |y_i − y_ref,i| entered the settling band
    /// max(settle_rel·|y_i(t0) − y_ref,i|, settle_abs_i) and stayed in it; t0 when it never
    /// left, +∞ while it is outside.
    Settling,
    /// max over accepted points of |u_j|.
    MaxAbsInput,
    /// How far output i goes past its set-point on the side away from where it started:
    /// max over accepted points of max(0, −sgn(y_i(t0) − y_ref,i)·(y_i − y_ref,i)); 0 for an
    /// output that starts exactly at its set-point.
    Overshoot,
    /// min over accepted points of x_k, per state.
    MinState,
    /// max over accepted points of x_k, per state.
    MaxState,
    /// x_k at the last accepted point, per state.
    LastState,
    /// |x̂_k − x_k| at the last accepted point, per state (NaN without an estimator).
    LastEstimateError,
}

/// What the columns of a metric are indexed by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Columns {
    /// One column per output (m).
    Output,
    /// One column per input (m: the method needs as many inputs as outputs).
    Input,
    /// One column per state (n).
    State,
    /// One column.
    One,
}

impl Columns {
    /// `"output"`, `"input"`, `"state"` or `"one"`.
    pub fn name(self) -> &'static str {
        match self {
            Columns::Output => "output",
            Columns::Input => "input",
            Columns::State => "state",
            Columns::One => "one",
        }
    }
}

/// A field of the integrator's [`Outcome`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// Time reached.
    TEnd,
    /// Accepted steps.
    Steps,
    /// Rejected steps.
    Rejected,
    /// Right-hand-side evaluations.
    Nfev,
}

impl Kind {
    /// `"integral"`, `"running"` or `"outcome"`.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Integral(_) => "integral",
            Kind::Running(_) => "running",
            Kind::Outcome(_) => "outcome",
        }
    }
}

impl Update {
    /// What the columns of a running metric with this rule are indexed by.
    pub const fn columns(self) -> Columns {
        match self {
            Update::MaxAbsError | Update::LastAbsError | Update::Settling | Update::Overshoot => Columns::Output,
            Update::MaxAbsInput => Columns::Input,
            Update::MinState | Update::MaxState | Update::LastState | Update::LastEstimateError => Columns::State,
        }
    }
}

impl MetricDef {
    /// What the metric's columns are indexed by.
    pub const fn columns(&self) -> Columns {
        match self.kind {
            Kind::Integral(Integrand::Error(_)) => Columns::Output,
            Kind::Integral(Integrand::Estimate(_)) => Columns::State,
            Kind::Integral(Integrand::Input(_)) | Kind::Outcome(_) => Columns::One,
            Kind::Running(u) => u.columns(),
        }
    }
    /// Whether the metric has one column per output or input (m columns).
    pub const fn per_output(&self) -> bool {
        matches!(self.columns(), Columns::Output | Columns::Input)
    }
    /// Number of columns (and of integrated states, for an integral) with `n` states and `m`
    /// outputs.
    pub const fn width(&self, n: usize, m: usize) -> usize {
        match self.columns() {
            Columns::Output | Columns::Input => m,
            Columns::State => n,
            Columns::One => 1,
        }
    }
    /// Whether the metric is an integral, carried as extra states when selected.
    pub const fn is_integral(&self) -> bool {
        matches!(self.kind, Kind::Integral(_))
    }
}

/// Every metric, in column order (metrics added later come last, so that the columns of the
/// earlier ones keep their places).
pub const METRICS: [MetricDef; 17] = [
    MetricDef {
        name: "ise",
        kind: Kind::Integral(Integrand::Error(Weight::Square)),
        unit: "y²·t",
        description: "integral squared error ∫ (y_i − y_ref,i)² dt",
    },
    MetricDef {
        name: "iae",
        kind: Kind::Integral(Integrand::Error(Weight::Abs)),
        unit: "y·t",
        description: "integral absolute error ∫ |y_i − y_ref,i| dt",
    },
    MetricDef {
        name: "effort",
        kind: Kind::Integral(Integrand::Input(Weight::Square)),
        unit: "u²·t",
        description: "control effort ∫ ‖u − u_ref‖² dt",
    },
    MetricDef {
        name: "max_dev",
        kind: Kind::Running(Update::MaxAbsError),
        unit: "y",
        description: "maximum deviation max |y_i − y_ref,i| over the accepted points",
    },
    MetricDef {
        name: "final_dev",
        kind: Kind::Running(Update::LastAbsError),
        unit: "y",
        description: "final deviation |y_i − y_ref,i| at the last accepted point",
    },
    MetricDef {
        name: "settling_time",
        kind: Kind::Running(Update::Settling),
        unit: "t",
        description: "time after which |y_i − y_ref,i| stays within max(settle_rel·|y_i(t0) − y_ref,i|, settle_abs_i) (+inf if it ends outside)",
    },
    MetricDef {
        name: "max_abs_u",
        kind: Kind::Running(Update::MaxAbsInput),
        unit: "u",
        description: "maximum input magnitude max |u_j| over the accepted points (after the limits)",
    },
    MetricDef {
        name: "t_end",
        kind: Kind::Outcome(Field::TEnd),
        unit: "t",
        description: "time reached: t_final when ok, else where the trajectory stopped",
    },
    MetricDef {
        name: "steps",
        kind: Kind::Outcome(Field::Steps),
        unit: "1",
        description: "accepted steps",
    },
    MetricDef {
        name: "rejected",
        kind: Kind::Outcome(Field::Rejected),
        unit: "1",
        description: "rejected steps",
    },
    MetricDef {
        name: "nfev",
        kind: Kind::Outcome(Field::Nfev),
        unit: "1",
        description: "right-hand-side evaluations",
    },
    MetricDef {
        name: "overshoot",
        kind: Kind::Running(Update::Overshoot),
        unit: "y",
        description: "overshoot: how far y_i goes past y_ref,i on the side away from y_i(t0) (0 if it starts at y_ref,i)",
    },
    MetricDef {
        name: "min_x",
        kind: Kind::Running(Update::MinState),
        unit: "x",
        description: "smallest value of each state x_k over the accepted points",
    },
    MetricDef {
        name: "max_x",
        kind: Kind::Running(Update::MaxState),
        unit: "x",
        description: "largest value of each state x_k over the accepted points",
    },
    MetricDef {
        name: "final_x",
        kind: Kind::Running(Update::LastState),
        unit: "x",
        description: "each state x_k at the last accepted point",
    },
    MetricDef {
        name: "est_ise",
        kind: Kind::Integral(Integrand::Estimate(Weight::Square)),
        unit: "x²·t",
        description: "integral squared estimation error ∫ (x̂_k − x_k)² dt per state (loops with an estimator; NaN without)",
    },
    MetricDef {
        name: "final_est_err",
        kind: Kind::Running(Update::LastEstimateError),
        unit: "x",
        description: "estimation error |x̂_k − x_k| at the last accepted point per state (loops with an estimator; NaN without)",
    },
];

/// Number of running metrics of [`METRICS`] whose columns are outputs or inputs
/// (`per_state` false) or states.
const fn count_running(per_state: bool) -> usize {
    let (mut n, mut k) = (0, 0);
    while k < METRICS.len() {
        if let Kind::Running(u) = METRICS[k].kind {
            if matches!(u.columns(), Columns::State) == per_state {
                n += 1;
            }
        }
        k += 1;
    }
    n
}

/// Number of running metrics per output (or input).
const N_RUNNING: usize = count_running(false);
/// Number of running metrics per state.
const N_STATE_RUNNING: usize = count_running(true);

/// (update rule, index in [`METRICS`]) of the running metrics per output or input
/// (`per_state` false) or per state, in table order.
const fn running<const N: usize>(per_state: bool) -> [(Update, usize); N] {
    let mut out = [(Update::MaxAbsError, 0); N];
    let (mut i, mut k) = (0, 0);
    while k < METRICS.len() {
        if let Kind::Running(u) = METRICS[k].kind {
            if matches!(u.columns(), Columns::State) == per_state {
                out[i] = (u, k);
                i += 1;
            }
        }
        k += 1;
    }
    out
}

/// The running metrics per output (or input): update rules and table indices, in table order.
/// A constant, so that the loop over it in `Tracker::observe` unrolls and its dispatch on the
/// rule is resolved at compile time (a loop over a run-time list cost the CSTR benchmark 5 %).
const RUNNING: [(Update, usize); N_RUNNING] = running(false);
/// The running metrics per state, likewise.
const STATE_RUNNING: [(Update, usize); N_STATE_RUNNING] = running(true);

/// Number of metrics of [`METRICS`] with the given integrand source (`per_output`: of the
/// output errors, else of the inputs).
const fn count_integrals(per_output: bool) -> usize {
    let (mut n, mut k) = (0, 0);
    while k < METRICS.len() {
        if let Kind::Integral(i) = METRICS[k].kind {
            let counted = match i {
                Integrand::Error(_) => per_output,
                Integrand::Input(_) => !per_output,
                Integrand::Estimate(_) => false,
            };
            if counted {
                n += 1;
            }
        }
        k += 1;
    }
    n
}

/// Number of integrals of the output errors.
pub(crate) const N_ERROR_INTEGRALS: usize = count_integrals(true);
/// Number of integrals of the inputs.
pub(crate) const N_INPUT_INTEGRALS: usize = count_integrals(false);

/// (weight, index in [`METRICS`]) of the integrals of the output errors (`per_output`) or of the
/// inputs, in table order.
const fn integrals<const N: usize>(per_output: bool) -> [(Weight, usize); N] {
    let mut out = [(Weight::Square, 0); N];
    let (mut i, mut k) = (0, 0);
    while k < METRICS.len() {
        if let Kind::Integral(integrand) = METRICS[k].kind {
            let (w, take) = match integrand {
                Integrand::Error(w) => (w, per_output),
                Integrand::Input(w) => (w, !per_output),
                Integrand::Estimate(_) => (Weight::Square, false),
            };
            if take {
                out[i] = (w, k);
                i += 1;
            }
        }
        k += 1;
    }
    out
}

/// The integrals of the output errors: weight and index in [`METRICS`]. Constants, like
/// [`INPUT_INTEGRALS`] and [`RUNNING`], so that the right-hand side's loops over them unroll.
pub(crate) const ERROR_INTEGRALS: [(Weight, usize); N_ERROR_INTEGRALS] = integrals(true);
/// The integrals of the inputs: weight and index in [`METRICS`].
pub(crate) const INPUT_INTEGRALS: [(Weight, usize); N_INPUT_INTEGRALS] = integrals(false);

/// The integrals of the estimation error: weight and index in [`METRICS`].
pub(crate) const ESTIMATE_INTEGRALS: [(Weight, usize); 1] = {
    let mut out = [(Weight::Square, 0); 1];
    let (mut i, mut k) = (0, 0);
    while k < METRICS.len() {
        if let Kind::Integral(Integrand::Estimate(w)) = METRICS[k].kind {
            out[i] = (w, k);
            i += 1;
        }
        k += 1;
    }
    assert!(i == 1, "ESTIMATE_INTEGRALS lists every estimation-error integral");
    out
};

/// Names and widths of the metric columns of a sweep with `n` states and `m` outputs, in the
/// order of [`crate::SweepOutput::metrics`].
pub fn metric_columns(n: usize, m: usize) -> Vec<(&'static str, usize)> {
    METRICS.iter().map(|d| (d.name, d.width(n, m))).collect()
}

/// The index in [`METRICS`] of the metric called `name`.
pub fn index_of(name: &str) -> Option<usize> {
    METRICS.iter().position(|d| d.name == name)
}

/// The integral metrics a closed loop carries as extra integrated states (a set of entries of
/// [`METRICS`]). They take part in error control like every state, so they are exact to the
/// tolerance asked; the others are reported as NaN and cost nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Quadratures {
    /// Bit k: `METRICS[k]` is carried.
    mask: u64,
}

const _: () = assert!(METRICS.len() <= 64, "Quadratures is a 64-bit set");

impl Quadratures {
    /// No integrals.
    pub const NONE: Quadratures = Quadratures { mask: 0 };
    /// Every integral metric of [`METRICS`].
    pub const ALL: Quadratures = {
        let mut mask = 0;
        let mut k = 0;
        while k < METRICS.len() {
            if METRICS[k].is_integral() {
                mask |= 1 << k;
            }
            k += 1;
        }
        Quadratures { mask }
    };

    /// The names that can be selected: the integral metrics, in table order.
    pub fn names() -> impl Iterator<Item = &'static str> {
        METRICS.iter().filter(|d| d.is_integral()).map(|d| d.name)
    }

    /// The set of the integrals named (in any order, repeats allowed); an unknown name or one
    /// that is not an integral is an input error listing the choices.
    pub fn from_names<S: AsRef<str>>(names: &[S]) -> Result<Quadratures> {
        let mut q = Quadratures::NONE;
        for name in names {
            let name = name.as_ref();
            match index_of(name) {
                Some(k) if METRICS[k].is_integral() => q.mask |= 1 << k,
                _ => {
                    let choices: Vec<String> = Quadratures::names().map(|n| format!("{n:?}")).collect();
                    return Err(Error::input(format!(
                        "unknown quadrature {name:?}; choose from {}",
                        choices.join(", ")
                    )));
                }
            }
        }
        Ok(q)
    }

    /// Whether the integral called `name` is carried.
    pub fn contains(self, name: &str) -> bool {
        index_of(name).is_some_and(|k| self.carries(k))
    }

    /// Whether `METRICS[k]` is carried.
    pub fn carries(self, k: usize) -> bool {
        k < 64 && self.mask & (1 << k) != 0
    }

    /// The names of the carried integrals, in table order.
    pub fn selected(self) -> Vec<&'static str> {
        (0..METRICS.len()).filter(|&k| self.carries(k)).map(|k| METRICS[k].name).collect()
    }
}

impl Default for Quadratures {
    /// Every integral.
    fn default() -> Self {
        Quadratures::ALL
    }
}

/// Where the metrics of a closed loop with `n` states and `m` outputs live: the columns of each
/// metric in a row, and the integrated states of the carried integrals.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    n: usize,
    m: usize,
    /// First column of each metric of [`METRICS`].
    col: [usize; METRICS.len()],
    /// First integrated state of each metric, for the carried integrals.
    state: [Option<usize>; METRICS.len()],
    width: usize,
    dim: usize,
}

impl Layout {
    /// The layout for `n` states and `m` outputs, with the carried integrals' states from
    /// `first_state` on (after x, ξ and an estimator's states), in table order. The integrals
    /// of the estimation error are carried only when `estimated` (a loop with an estimator).
    pub fn new(n: usize, m: usize, first_state: usize, q: Quadratures, estimated: bool) -> Layout {
        let mut col = [0; METRICS.len()];
        let mut state = [None; METRICS.len()];
        let (mut c, mut next) = (0, first_state);
        for (k, d) in METRICS.iter().enumerate() {
            col[k] = c;
            c += d.width(n, m);
            let applies = estimated || !matches!(d.kind, Kind::Integral(Integrand::Estimate(_)));
            if d.is_integral() && q.carries(k) && applies {
                state[k] = Some(next);
                next += d.width(n, m);
            }
        }
        Layout {
            n,
            m,
            col,
            state,
            width: c,
            dim: next,
        }
    }

    /// Width of a metrics row.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Number of integrated states including the carried integrals.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// First column of `METRICS[k]`.
    pub fn column(&self, k: usize) -> usize {
        self.col[k]
    }
    /// First integrated state of `METRICS[k]`, if it is a carried integral.
    #[inline(always)]
    pub fn state(&self, k: usize) -> Option<usize> {
        self.state[k]
    }
}

/// w(e) on every lane.
#[inline(always)]
pub(crate) fn weigh<const L: usize>(w: Weight, e: &[f64; L]) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = weight(w, e[l]);
    }
    out
}

/// w(x).
#[inline(always)]
pub(crate) fn weight(w: Weight, x: f64) -> f64 {
    match w {
        Weight::Square => x * x,
        Weight::Abs => x.abs(),
    }
}

/// The settling band and reference a [`Tracker`] needs, borrowed from the closed loop's spec.
pub(crate) struct Targets<'a> {
    pub y_ref: &'a [f64],
    pub settle_rel: f64,
    /// Length 1 or m.
    pub settle_abs: &'a [f64],
}

/// The running metrics of `L` lanes, and the writing of metrics rows.
pub(crate) struct Tracker<const L: usize> {
    /// Per output (and input): the running metrics' values, in the order of [`RUNNING`].
    acc: Vec<[[f64; L]; N_RUNNING]>,
    /// Per state: the running metrics' values, in the order of [`STATE_RUNNING`].
    state_acc: Vec<[[f64; L]; N_STATE_RUNNING]>,
    /// Settling band per output, set at the first observation.
    band: Vec<[f64; L]>,
    /// sgn(y_i(t0) − y_ref,i) per output, set at the first observation (for the overshoot).
    dir: Vec<[f64; L]>,
    /// The lane has not been observed since it was reset.
    first: [bool; L],
}

impl<const L: usize> Tracker<L> {
    pub fn new(layout: &Layout) -> Self {
        Tracker {
            acc: vec![[[f64::NAN; L]; N_RUNNING]; layout.m],
            state_acc: vec![[[f64::NAN; L]; N_STATE_RUNNING]; layout.n],
            band: vec![[0.0; L]; layout.m],
            dir: vec![[0.0; L]; layout.m],
            first: [true; L],
        }
    }

    /// Starts a new trajectory on `lane`.
    #[inline(always)]
    pub fn reset(&mut self, lane: usize) {
        self.first[lane] = true;
        for acc in &mut self.acc {
            for a in acc.iter_mut() {
                a[lane] = f64::NAN;
            }
        }
        for acc in &mut self.state_acc {
            for a in acc.iter_mut() {
                a[lane] = f64::NAN;
            }
        }
    }

    /// Updates the running metrics of `lane` at the accepted point at time `t` with outputs
    /// `y`, inputs `u` (the latest evaluation, which was at that point), states `x` and their
    /// estimates `x_hat` (empty without an estimator).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn observe(&mut self, lane: usize, t: f64, y: &[[f64; L]], u: &[[f64; L]], x: &[[f64; L]], x_hat: &[[f64; L]], tg: &Targets<'_>) {
        let l = lane;
        let first = self.first[l];
        self.first[l] = false;
        for (j, (((acc, band), dir), (yj, uj))) in
            self.acc.iter_mut().zip(&mut self.band).zip(&mut self.dir).zip(y.iter().zip(u)).enumerate()
        {
            let es = yj[l] - tg.y_ref[j];
            let e = es.abs();
            let ua = uj[l].abs();
            if first {
                let abs = if tg.settle_abs.len() == 1 { tg.settle_abs[0] } else { tg.settle_abs[j] };
                band[l] = (tg.settle_rel * e).max(abs);
                dir[l] = if es > 0.0 {
                    1.0
                } else if es < 0.0 {
                    -1.0
                } else {
                    0.0
                };
            }
            // RUNNING is a constant: this loop unrolls and the match is resolved.
            for (a, &(update, _)) in acc.iter_mut().zip(&RUNNING) {
                let a = &mut a[l];
                match update {
                    Update::MaxAbsError => *a = if first { e } else { a.max(e) },
                    Update::LastAbsError => *a = e,
                    Update::MaxAbsInput => *a = if first { ua } else { a.max(ua) },
                    Update::Settling => {
                        // +∞ exactly while the output is outside its band.
                        if first {
                            *a = t;
                        }
                        if e > band[l] {
                            *a = f64::INFINITY;
                        } else if *a == f64::INFINITY {
                            *a = t;
                        }
                    }
                    Update::Overshoot => {
                        let past = (-dir[l] * es).max(0.0);
                        *a = if first { past } else { a.max(past) };
                    }
                    Update::MinState | Update::MaxState | Update::LastState | Update::LastEstimateError => {}
                }
            }
        }
        for (k, (acc, xk)) in self.state_acc.iter_mut().zip(x).enumerate() {
            let v = xk[l];
            for (a, &(update, _)) in acc.iter_mut().zip(&STATE_RUNNING) {
                let a = &mut a[l];
                match update {
                    Update::MinState => *a = if first { v } else { a.min(v) },
                    Update::MaxState => *a = if first { v } else { a.max(v) },
                    Update::LastState => *a = v,
                    Update::LastEstimateError => {
                        if let Some(xh) = x_hat.get(k) {
                            *a = (xh[l] - v).abs();
                        }
                    }
                    _ => {}
                }
            }
        }
    }

    /// Writes the metrics row of the trajectory that ended on `lane` with outcome `o` and last
    /// accepted state `y`.
    pub fn write_row(&self, layout: &Layout, lane: usize, o: &Outcome, y: &[[f64; L]], row: &mut [f64]) {
        let (mut r, mut rs) = (0, 0);
        for (k, d) in METRICS.iter().enumerate() {
            let c = layout.col[k];
            let cols = &mut row[c..c + d.width(layout.n, layout.m)];
            match d.kind {
                Kind::Integral(_) => match layout.state[k] {
                    Some(i) => cols.iter_mut().zip(&y[i..]).for_each(|(v, yi)| *v = yi[lane]),
                    None => cols.iter_mut().for_each(|v| *v = f64::NAN),
                },
                Kind::Running(u) if matches!(u.columns(), Columns::State) => {
                    cols.iter_mut().zip(&self.state_acc).for_each(|(v, acc)| *v = acc[rs][lane]);
                    rs += 1;
                }
                Kind::Running(_) => {
                    cols.iter_mut().zip(&self.acc).for_each(|(v, acc)| *v = acc[r][lane]);
                    r += 1;
                }
                Kind::Outcome(f) => {
                    cols[0] = match f {
                        Field::TEnd => o.t_end,
                        Field::Steps => o.steps as f64,
                        Field::Rejected => o.rejected as f64,
                        Field::Nfev => o.nfev as f64,
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_order_and_widths() {
        assert_eq!(
            metric_columns(3, 2),
            vec![
                ("ise", 2),
                ("iae", 2),
                ("effort", 1),
                ("max_dev", 2),
                ("final_dev", 2),
                ("settling_time", 2),
                ("max_abs_u", 2),
                ("t_end", 1),
                ("steps", 1),
                ("rejected", 1),
                ("nfev", 1),
                ("overshoot", 2),
                ("min_x", 3),
                ("max_x", 3),
                ("final_x", 3),
                ("est_ise", 3),
                ("final_est_err", 3),
            ]
        );
        for (i, a) in METRICS.iter().enumerate() {
            assert_eq!(index_of(a.name), Some(i), "names are distinct");
            assert!(!a.description.is_empty() && !a.unit.is_empty());
        }
    }

    #[test]
    fn quadratures_by_name() {
        assert_eq!(Quadratures::names().collect::<Vec<_>>(), ["ise", "iae", "effort", "est_ise"]);
        assert_eq!(Quadratures::default(), Quadratures::ALL);
        assert_eq!(Quadratures::from_names(&["effort", "ise", "iae", "est_ise"]).unwrap(), Quadratures::ALL);
        assert_eq!(Quadratures::from_names::<&str>(&[]).unwrap(), Quadratures::NONE);
        let q = Quadratures::from_names(&["iae", "iae"]).unwrap();
        assert_eq!(q.selected(), ["iae"]);
        assert!(q.contains("iae") && !q.contains("ise") && !q.contains("nope"));
        for bad in ["nope", "max_dev", "ISE", ""] {
            match Quadratures::from_names(&["ise", bad]) {
                Err(Error::Input(msg)) => {
                    assert_eq!(msg, format!("unknown quadrature {bad:?}; choose from \"ise\", \"iae\", \"effort\", \"est_ise\""))
                }
                other => panic!("{bad}: {other:?}"),
            }
        }
    }

    #[test]
    fn integrated_states_follow_the_table() {
        // [x (3), ξ (2)] then ISE (2), IAE (2), effort (1).
        let all = Layout::new(3, 2, 5, Quadratures::ALL, false);
        assert_eq!((all.dim(), all.width()), (10, 17 + 2 + 9 + 6));
        assert_eq!(all.state(15), None, "no estimator, no estimation-error states");
        let est = Layout::new(3, 2, 14, Quadratures::ALL, true);
        assert_eq!((est.dim(), est.state(15)), (14 + 5 + 3, Some(19)));
        assert_eq!(ESTIMATE_INTEGRALS, [(Weight::Square, 15)]);
        assert_eq!((all.state(0), all.state(1), all.state(2)), (Some(5), Some(7), Some(9)));
        assert_eq!(ERROR_INTEGRALS, [(Weight::Square, 0), (Weight::Abs, 1)]);
        assert_eq!(INPUT_INTEGRALS, [(Weight::Square, 2)]);
        assert_eq!(RUNNING.map(|r| r.1), [3, 4, 5, 6, 11]);
        assert_eq!(STATE_RUNNING.map(|r| r.1), [12, 13, 14, 16]);
        let some = Layout::new(1, 2, 3, Quadratures::from_names(&["effort", "iae"]).unwrap(), false);
        assert_eq!((some.dim(), some.width()), (6, 17 + 2 + 3 + 2));
        assert_eq!((some.state(0), some.state(1), some.state(2)), (None, Some(3), Some(5)));
        let none = Layout::new(3, 3, 3, Quadratures::NONE, true);
        assert_eq!((none.dim(), none.width()), (3, 7 * 3 + 5 + 3 * 3 + 2 * 3));
        assert!((0..METRICS.len()).all(|k| none.state(k).is_none()));
        assert_eq!(all.column(3), 5);
    }
}
