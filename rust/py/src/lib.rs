//! `robustiol._core`: the Python face of `robustiol-core`.
//!
//! Conversions, `py.detach` around calls into the core, and error mapping; no numerics.

mod convert;
mod error;

use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use robustiol_core as core;

use convert::{f64_array, f64_array_nd, mat, opt_vec, vec1, F64Array};
use error::{interrupted, invalid_input, raise, CoreError};

/// The `method="dopri5"` default written in the signatures of `simulate` and `sweep` (pyo3
/// needs a literal there to show it in `__text_signature__`): the build fails here if the
/// core's default changes and they are not changed with it.
const METHOD_LITERAL: &str = "dopri5";
const _: () = assert!(same_str(METHOD_LITERAL, core::integrate::DEFAULT_METHOD));

const fn same_str(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// How often a running sweep polls for Ctrl-C.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// A validated tape program (see `robustiol.compile`).
#[pyclass(module = "robustiol._core", frozen)]
struct Program {
    inner: Arc<core::Program>,
}

impl Program {
    /// `inputs` as an (N, n_slots) float64 array, or a clear error.
    fn points<'py>(&self, inputs: &Bound<'py, PyAny>) -> PyResult<F64Array<'py>> {
        let a = f64_array_nd("inputs", inputs, 2)?;
        let (n, ns) = (a.shape[0], a.shape[1]);
        if ns != self.inner.n_slots() {
            return Err(invalid_input(format!(
                "inputs must have shape (N, {}), got ({n}, {ns})",
                self.inner.n_slots()
            )));
        }
        Ok(a)
    }
}

#[pymethods]
impl Program {
    /// Validates `code` (the tape byte format) and loads it.
    #[new]
    fn new(code: &[u8]) -> PyResult<Self> {
        let p = core::Program::from_bytes(code).map_err(|e| CoreError(core::Error::Program(e)))?;
        Ok(Program { inner: Arc::new(p) })
    }

    /// The canonical encoding (identical to the bytes the program was loaded from).
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.to_bytes())
    }

    #[getter]
    fn n_slots(&self) -> usize {
        self.inner.n_slots()
    }
    #[getter]
    fn n_regs(&self) -> usize {
        self.inner.n_regs()
    }
    #[getter]
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }
    #[getter]
    fn n_instrs(&self) -> usize {
        self.inner.instrs().len()
    }
    #[getter]
    fn n_consts(&self) -> usize {
        self.inner.consts().len()
    }

    /// Evaluates the program at each row of `inputs` (N, n_slots) → (N, n_outputs).
    fn evaluate<'py>(&self, py: Python<'py>, inputs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let a = self.points(inputs)?;
        let n = a.shape[0];
        let no = self.inner.n_outputs();
        let data = a.as_slice();
        let prog = self.inner.clone();
        let out = py
            .detach(|| {
                std::panic::catch_unwind(|| {
                    let mut out = vec![0.0; n * no];
                    prog.eval_batch(data, n, &mut out).map(|_| out)
                })
            })
            .map_err(|_| raise("EngineError", "internal error: the engine panicked".into()))?;
        let out = out.map_err(CoreError)?;
        Ok(PyArray1::from_vec(py, out).reshape([n, no])?.into_any())
    }

    /// Values and Jacobians by forward-mode automatic differentiation: at each row of `inputs`
    /// (N, n_slots), with respect to the slots `wrt` (k distinct indices) → `(values (N,
    /// n_outputs), jac (N, n_outputs, k))`. The values are bitwise `evaluate`'s.
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        inputs: &Bound<'py, PyAny>,
        wrt: Vec<usize>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let a = self.points(inputs)?;
        let n = a.shape[0];
        let mut seen = std::collections::HashSet::new();
        if let Some(d) = wrt.iter().find(|&&s| !seen.insert(s)) {
            return Err(invalid_input(format!("wrt lists slot {d} twice")));
        }
        let (no, k) = (self.inner.n_outputs(), wrt.len());
        let size = n
            .checked_mul(no)
            .and_then(|v| v.checked_mul(k))
            .filter(|&v| v <= isize::MAX as usize / 8)
            .ok_or_else(|| pyo3::exceptions::PyMemoryError::new_err(format!("a Jacobian of {n} × {no} × {k} entries does not fit in memory")))?;
        let data = a.as_slice();
        let prog = self.inner.clone();
        let wrt_ref = &wrt;
        let out = py
            .detach(|| {
                std::panic::catch_unwind(|| {
                    let mut vals = vec![0.0; n * no];
                    let mut jac = vec![0.0; size];
                    prog.jacobian_batch(data, n, wrt_ref, &mut vals, &mut jac).map(|_| (vals, jac))
                })
            })
            .map_err(|_| raise("EngineError", "internal error: the engine panicked".into()))?;
        let (vals, jac) = out.map_err(CoreError)?;
        Ok((
            PyArray1::from_vec(py, vals).reshape([n, no])?.into_any(),
            PyArray1::from_vec(py, jac).reshape([n, no, k])?.into_any(),
        ))
    }

    /// Encloses every output over the box `lo ≤ slots ≤ hi` (float64 arrays of n_slots;
    /// infinite bounds allowed). Returns `(lo_out, hi_out, undefined)`: float64 arrays of
    /// n_outputs such that each output lies in [lo_out, hi_out] at every point of the box —
    /// exactly evaluated (outward rounding; libm's elementary functions assumed within 1 ulp)
    /// and as `evaluate` computes it — and whether some output is possibly undefined in the
    /// box (a division by an interval containing 0, sqrt/log/pow outside their domain, a
    /// pole of tan, NaN); that output's interval is then [-inf, inf].
    fn enclose<'py>(
        &self,
        py: Python<'py>,
        lo: &Bound<'py, PyAny>,
        hi: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, bool)> {
        let (lo, hi) = self.box_bounds(lo, hi)?;
        let prog = self.inner.clone();
        let res = py
            .detach(|| {
                std::panic::catch_unwind(|| -> core::Result<(Vec<f64>, Vec<f64>, bool)> {
                    let inputs = lo
                        .iter()
                        .zip(&hi)
                        .enumerate()
                        .map(|(s, (&l, &h))| {
                            core::Interval::checked(l, h).map_err(|e| match e {
                                core::Error::Input(m) => core::Error::input(format!("slot {s}: {m}")),
                                other => other,
                            })
                        })
                        .collect::<core::Result<Vec<_>>>()?;
                    let mut out = vec![core::Interval::ENTIRE; prog.n_outputs()];
                    let undefined = prog.eval_interval(&inputs, &mut out)?;
                    Ok((out.iter().map(|i| i.lo).collect(), out.iter().map(|i| i.hi).collect(), undefined))
                })
            })
            .map_err(|_| raise("EngineError", "internal error: the engine panicked".into()))?;
        let (lo_out, hi_out, undefined) = res.map_err(CoreError)?;
        Ok((
            PyArray1::from_vec(py, lo_out).into_any(),
            PyArray1::from_vec(py, hi_out).into_any(),
            undefined,
        ))
    }

    /// Certified bounds of the maximum of output `output` over the box `lo ≤ slots ≤ hi`
    /// (finite float64 arrays of n_slots; a slot with lo == hi is fixed), by branch and bound
    /// on interval enclosures.
    ///
    /// `mode`: "max" bounds max f, "min" bounds max(-f) = -min f, "abs" bounds max |f|.
    /// `gradient`: None, or a list of `(slot, output)` pairs saying that output `output` is
    /// ∂f/∂slot; it must cover every varying slot (pairs for fixed slots are ignored). With
    /// it, each box's enclosure is intersected with the mean-value form and slots over which
    /// the objective is monotone are fixed at the better face (much faster for functions
    /// whose first-order part cancels); the bound is then rigorous provided those outputs
    /// really are the derivatives. Stops when upper - lower <= max(abs_tol, rel_tol*|lower|)
    /// or after `max_boxes` box evaluations.
    ///
    /// Returns a dict: `upper` (float, >= the true maximum; inf if `undefined`), `lower`
    /// (float, a value the objective certainly reaches, at `argmax`; <= the true maximum),
    /// `argmax` (float64 array of n_slots), `boxes` (int, boxes evaluated), `converged`
    /// (bool: the tolerance was met), `undefined` (bool: some box stayed possibly undefined).
    #[pyo3(signature = (output, lo, hi, *, mode="abs", gradient=None, rel_tol=1e-3, abs_tol=0.0,
                        max_boxes=200000))]
    #[allow(clippy::too_many_arguments)]
    fn maximize<'py>(
        &self,
        py: Python<'py>,
        output: usize,
        lo: &Bound<'py, PyAny>,
        hi: &Bound<'py, PyAny>,
        mode: &str,
        gradient: Option<Vec<(usize, usize)>>,
        rel_tol: f64,
        abs_tol: f64,
        max_boxes: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let objective = core::Objective::from_name(mode)
            .ok_or_else(|| invalid_input(format!("unknown mode {mode:?}; choose one of \"max\", \"min\", \"abs\"")))?;
        let (lo, hi) = self.box_bounds(lo, hi)?;
        let opts = core::MaximizeOptions {
            objective,
            gradient: gradient.unwrap_or_default(),
            rel_tol,
            abs_tol,
            max_boxes,
        };
        let prog = self.inner.clone();
        let r = py
            .detach(|| std::panic::catch_unwind(|| core::maximize(&prog, output, &lo, &hi, &opts)))
            .map_err(|_| raise("EngineError", "internal error: the engine panicked".into()))?
            .map_err(CoreError)?;
        let d = PyDict::new(py);
        d.set_item("upper", r.upper)?;
        d.set_item("lower", r.lower)?;
        d.set_item("argmax", PyArray1::from_vec(py, r.argmax))?;
        d.set_item("boxes", r.boxes)?;
        d.set_item("converged", r.converged)?;
        d.set_item("undefined", r.undefined)?;
        Ok(d)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let py = slf.py();
        Ok((slf.get_type().into_any(), (slf.get().to_bytes(py),)))
    }

    fn __repr__(&self) -> String {
        format!(
            "Program(n_slots={}, n_outputs={}, n_instrs={}, n_regs={})",
            self.inner.n_slots(),
            self.inner.n_outputs(),
            self.inner.instrs().len(),
            self.inner.n_regs()
        )
    }
}

impl Program {
    /// The bounds of a box of the slots as float64 vectors of n_slots.
    fn box_bounds(&self, lo: &Bound<'_, PyAny>, hi: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, Vec<f64>)> {
        let (lo, hi) = (vec1("lo", lo)?, vec1("hi", hi)?);
        let ns = self.inner.n_slots();
        if lo.len() != ns || hi.len() != ns {
            return Err(invalid_input(format!(
                "lo and hi must have shape ({ns},) (one bound per slot), got ({},) and ({},)",
                lo.len(),
                hi.len()
            )));
        }
        Ok((lo, hi))
    }
}

/// Progress counter and cancellation flag of a sweep, shared with the thread that runs it.
#[pyclass(module = "robustiol._core", frozen)]
struct Control {
    inner: Arc<core::Control>,
}

#[pymethods]
impl Control {
    #[new]
    fn new() -> Self {
        Control {
            inner: Arc::new(core::Control::new()),
        }
    }
    /// Asks the sweep to stop; unfinished samples get status "cancelled".
    fn cancel(&self) {
        self.inner.cancel();
    }
    /// Whether `cancel` was called.
    #[getter]
    fn cancelled(&self) -> bool {
        self.inner.is_cancelled()
    }
    /// Samples finished so far.
    #[getter]
    fn done(&self) -> usize {
        self.inner.done()
    }
}

/// Integration options from Python arguments.
#[allow(clippy::too_many_arguments)]
fn solve_options(
    method: &str,
    t0: f64,
    t_final: f64,
    rtol: Option<&Bound<'_, PyAny>>,
    atol: Option<&Bound<'_, PyAny>>,
    first_step: Option<f64>,
    dt: Option<f64>,
    min_step: f64,
    max_step: f64,
    max_steps: u64,
) -> PyResult<core::SolveOptions> {
    let tableau = core::tableau::by_name(method).ok_or_else(|| {
        invalid_input(format!("unknown method {method:?}; choose one of {:?}", method_names()))
    })?;
    // A scalar or a 1-d array; None takes the default.
    let tol = |name: &str, obj: Option<&Bound<'_, PyAny>>, default: f64| -> PyResult<Vec<f64>> {
        match obj {
            None => Ok(vec![default]),
            Some(o) => match o.extract::<f64>() {
                Ok(v) => Ok(vec![v]),
                Err(_) => vec1(name, o),
            },
        }
    };
    Ok(core::SolveOptions {
        tableau,
        t0,
        t_final,
        rtol: tol("rtol", rtol, core::integrate::DEFAULT_RTOL)?,
        atol: tol("atol", atol, core::integrate::DEFAULT_ATOL)?,
        first_step,
        dt,
        min_step,
        max_step,
        max_steps,
        sample_period: None,
    })
}

/// A closed loop's signals of time (`robustiol_core::signal`) from the dict the Python side
/// builds: `program` (a Program of t, or None), `pieces` (list of (starts, degree, coeffs)),
/// `channels` (list of (kind, index, signal, scale column or None, lo, hi), kind one of
/// "z_ref", "feedforward", "y_ref", "input", "slot"), `breaks`, `n_scenario`,
/// `sample_time_column`.
fn signals_from(d: &Bound<'_, PyDict>) -> PyResult<core::Signals> {
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        d.get_item(key)?.ok_or_else(|| invalid_input(format!("signals: missing {key:?}")))
    };
    let program = {
        let p = get("program")?;
        if p.is_none() {
            None
        } else {
            Some((*p.extract::<PyRef<'_, Program>>()?.inner).clone())
        }
    };
    let mut pieces = Vec::new();
    for item in get("pieces")?.try_iter()? {
        let (starts, degree, coeffs): (Bound<'_, PyAny>, usize, Bound<'_, PyAny>) = item?.extract()?;
        pieces.push(core::Pieces { starts: vec1("signal starts", &starts)?, degree, coeffs: vec1("signal coefficients", &coeffs)? });
    }
    let mut channels = Vec::new();
    for item in get("channels")?.try_iter()? {
        let (kind, index, signal, scale, lo, hi): (String, usize, usize, Option<usize>, f64, f64) = item?.extract()?;
        let target = match kind.as_str() {
            "z_ref" => core::Target::ZRef(index),
            "feedforward" => core::Target::Feedforward(index),
            "y_ref" => core::Target::YRef(index),
            "input" => core::Target::Input(index),
            "slot" => core::Target::Slot(index),
            other => return Err(invalid_input(format!("signals: unknown channel kind {other:?}"))),
        };
        channels.push(core::Channel { target, signal, scale, lo, hi });
    }
    Ok(core::Signals {
        program,
        pieces,
        channels,
        breaks: vec1("breaks", &get("breaks")?)?,
        n_scenario: get("n_scenario")?.extract()?,
        sample_time_column: get("sample_time_column")?.extract()?,
    })
}

/// A closed loop's estimator (`robustiol_core::estimate::Estimator`) from the dict the Python
/// side builds: `q`, `sensor` (a Program: x and the constants → c, ∂c/∂x), `sigma`, `quantum`,
/// `tau` (q each), `R` (q×q), `Q`, `P0` (n×n), `x0_error`, `process_sigma` (n),
/// `error_column`, `noise_column` (scenario columns or None), `seed`, and `high_gain` (None, or
/// a dict of `chains`, `gains`, `eps`, `eps_column`: then `R`, `Q`, `P0` may be None).
fn estimator_from(d: &Bound<'_, PyDict>, n: usize) -> PyResult<core::Estimator> {
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        d.get_item(key)?.ok_or_else(|| invalid_input(format!("estimator: missing {key:?}")))
    };
    let q: usize = get("q")?.extract()?;
    let high_gain = match d.get_item("high_gain")? {
        Some(h) if !h.is_none() => {
            let h = h.cast::<PyDict>()?;
            let hget = |key: &str| -> PyResult<Bound<'_, PyAny>> {
                h.get_item(key)?.ok_or_else(|| invalid_input(format!("estimator high_gain: missing {key:?}")))
            };
            Some(core::estimate::HighGain {
                chains: hget("chains")?.extract()?,
                gains: vec1("high-gain gains", &hget("gains")?)?,
                eps: hget("eps")?.extract()?,
                eps_column: hget("eps_column")?.extract()?,
            })
        }
        _ => None,
    };
    let cov = |key: &str, k: usize| -> PyResult<Vec<f64>> {
        match d.get_item(key)? {
            Some(o) if !o.is_none() => mat(key, &o, k, k),
            _ if high_gain.is_some() => Ok(Vec::new()),
            _ => Err(invalid_input(format!("estimator: missing {key:?}"))),
        }
    };
    Ok(core::Estimator {
        q,
        sensor: (*get("sensor")?.extract::<PyRef<'_, Program>>()?.inner).clone(),
        sigma: vec1("sigma", &get("sigma")?)?,
        quantum: vec1("quantum", &get("quantum")?)?,
        tau: vec1("tau", &get("tau")?)?,
        r_cov: cov("R", q)?,
        q_cov: cov("Q", n)?,
        p0: cov("P0", n)?,
        x0_error: vec1("x0_error", &get("x0_error")?)?,
        error_column: get("error_column")?.extract()?,
        noise_column: get("noise_column")?.extract()?,
        process_sigma: vec1("process_sigma", &get("process_sigma")?)?,
        seed: get("seed")?.extract()?,
        high_gain,
    })
}

/// The compiled closed loop of the paper (plant, inner loop eq. 21, outer gain) ready to
/// simulate and sweep. See `robustiol_core::closed_loop` for the tape layout.
#[pyclass(module = "robustiol._core", frozen)]
struct ClosedLoopEngine {
    inner: Arc<core::ClosedLoop>,
}

#[pymethods]
impl ClosedLoopEngine {
    #[new]
    #[pyo3(signature = (program, *, n, m, p, r, constants, k, z_ref, y_ref, u_ref, ki=None,
                        u_min=None, u_max=None, x_min=None, x_max=None, settle_rel=0.02,
                        settle_abs=None, quadratures=None, kaw=None, sample_time=None, delay=false,
                        signals=None, discrete_integral=false, estimator=None, codegen=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        program: PyRef<'_, Program>,
        n: usize,
        m: usize,
        p: usize,
        r: usize,
        constants: &Bound<'_, PyAny>,
        k: &Bound<'_, PyAny>,
        z_ref: &Bound<'_, PyAny>,
        y_ref: &Bound<'_, PyAny>,
        u_ref: &Bound<'_, PyAny>,
        ki: Option<&Bound<'_, PyAny>>,
        u_min: Option<&Bound<'_, PyAny>>,
        u_max: Option<&Bound<'_, PyAny>>,
        x_min: Option<&Bound<'_, PyAny>>,
        x_max: Option<&Bound<'_, PyAny>>,
        settle_rel: f64,
        settle_abs: Option<&Bound<'_, PyAny>>,
        quadratures: Option<Vec<String>>,
        kaw: Option<&Bound<'_, PyAny>>,
        sample_time: Option<f64>,
        delay: bool,
        signals: Option<&Bound<'_, PyDict>>,
        discrete_integral: bool,
        estimator: Option<&Bound<'_, PyDict>>,
        codegen: Option<&str>,
    ) -> PyResult<Self> {
        let mut spec = core::ClosedLoopSpec::new(n, m, p, vec1("constants", constants)?, r, mat("K", k, m, r)?);
        spec.z_ref = vec1("z_ref", z_ref)?;
        spec.y_ref = vec1("y_ref", y_ref)?;
        spec.u_ref = vec1("u_ref", u_ref)?;
        spec.ki = match ki {
            Some(o) if !o.is_none() => Some(mat("Ki", o, m, m)?),
            _ => None,
        };
        spec.sample_time = sample_time;
        spec.delay = delay;
        spec.discrete_integral = discrete_integral;
        spec.kaw = match kaw {
            Some(o) if !o.is_none() => Some(mat("K_aw", o, m, m)?),
            _ => None,
        };
        if let Some(v) = opt_vec("u_min", u_min)? {
            spec.u_min = v;
        }
        if let Some(v) = opt_vec("u_max", u_max)? {
            spec.u_max = v;
        }
        if let Some(v) = opt_vec("x_min", x_min)? {
            spec.x_min = v;
        }
        if let Some(v) = opt_vec("x_max", x_max)? {
            spec.x_max = v;
        }
        spec.settle_rel = settle_rel;
        spec.settle_abs = match settle_abs {
            None => vec![0.0],
            Some(o) => match o.extract::<f64>() {
                Ok(v) => vec![v],
                Err(_) => vec1("settle_abs", o)?,
            },
        };
        if let Some(names) = quadratures {
            spec.quadratures = core::Quadratures::from_names(&names).map_err(CoreError)?;
        }
        if let Some(d) = signals {
            spec.signals = signals_from(d)?;
        }
        if let Some(d) = estimator {
            spec.estimator = Some(estimator_from(d, n)?);
        }
        if let Some(name) = codegen {
            spec.codegen = core::Codegen::parse(name).ok_or_else(|| {
                pyo3::exceptions::PyValueError::new_err(format!("codegen must be 'native' or 'interpreter', got {name:?}"))
            })?;
        }
        let cl = core::ClosedLoop::new((*program.inner).clone(), spec).map_err(CoreError)?;
        Ok(ClosedLoopEngine { inner: Arc::new(cl) })
    }

    /// Number of integrated states (x, integral states, ISE, IAE, effort).
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }

    /// What runs the kernels in sweeps: "native" (machine code) or "interpreter".
    #[getter]
    fn codegen(&self) -> &'static str {
        self.inner.codegen().0
    }

    /// Why the kernels are interpreted although machine code was asked for (None otherwise).
    #[getter]
    fn codegen_error(&self) -> Option<String> {
        self.inner.codegen().1.map(str::to_owned)
    }

    /// (name, width) of each metric column group, in order.
    #[getter]
    fn metric_columns(&self) -> Vec<(&'static str, usize)> {
        core::metric_columns(self.inner.spec().n, self.inner.spec().m)
    }

    /// One trajectory at the times `t_eval`; returns a dict of arrays.
    #[pyo3(signature = (x0, theta, t_eval, *, method="dopri5", rtol=None, atol=None, t0=0.0,
                        t_final=None, first_step=None, dt=None, min_step=0.0,
                        max_step=f64::INFINITY, max_steps=core::integrate::DEFAULT_MAX_STEPS, sample=0))]
    #[allow(clippy::too_many_arguments)]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        theta: &Bound<'py, PyAny>,
        t_eval: &Bound<'py, PyAny>,
        method: &str,
        rtol: Option<&Bound<'py, PyAny>>,
        atol: Option<&Bound<'py, PyAny>>,
        t0: f64,
        t_final: Option<f64>,
        first_step: Option<f64>,
        dt: Option<f64>,
        min_step: f64,
        max_step: f64,
        max_steps: u64,
        sample: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let x0 = vec1("x0", x0)?;
        let theta = vec1("theta", theta)?;
        let t_eval = vec1("t_eval", t_eval)?;
        let t_final = t_final.or_else(|| t_eval.last().copied()).unwrap_or(f64::NAN);
        let opts = solve_options(method, t0, t_final, rtol, atol, first_step, dt, min_step, max_step, max_steps)?;
        let cl = self.inner.clone();
        let ctl = core::Control::new();
        // Watched like a sweep: a long integration (a stiff model, a large max_steps) still
        // answers Ctrl-C within SIGNAL_POLL.
        let traj = match watched(py, &ctl, |_| Ok(()), || cl.simulate_with(&x0, &theta, &t_eval, &opts, &ctl, sample)) {
            Ok(r) => r.map_err(CoreError)?,
            Err((e, _)) => return Err(e),
        };
        let s = self.inner.spec();
        let tn = traj.t.len();
        let d = PyDict::new(py);
        let put2 = |name: &str, v: Vec<f64>, cols: usize| -> PyResult<()> {
            d.set_item(name, PyArray1::from_vec(py, v).reshape([tn, cols])?)
        };
        put2("x", traj.x, s.n)?;
        put2("xi", traj.xi, self.inner.n_int())?;
        put2("y", traj.y, s.m)?;
        put2("y_ref", traj.y_ref, s.m)?;
        put2("u", traj.u, s.m)?;
        put2("v", traj.v, s.m)?;
        put2("z", traj.z, s.r)?;
        if s.estimator.is_some() {
            put2("x_hat", traj.x_hat, s.n)?;
            if !traj.p.is_empty() {
                d.set_item("P", PyArray1::from_vec(py, traj.p).reshape([tn, s.n, s.n])?)?;
            }
        }
        d.set_item("t", PyArray1::from_vec(py, traj.t))?;
        d.set_item("status", traj.status.name())?;
        d.set_item("metrics", PyArray1::from_vec(py, traj.metrics))?;
        Ok(d)
    }

    /// Metrics of `N` trajectories: θ (N, p), x0 (n,) or (N, n). Returns (status (N,) uint8,
    /// metrics (N, width) float64).
    ///
    /// The sweep runs on a worker thread with the GIL released while this thread watches it:
    /// every ~50 ms it checks for signals and, when `progress` is given, calls
    /// `progress(done)` with the samples finished so far. A Ctrl-C, or a KeyboardInterrupt
    /// raised by `progress`, cancels the sweep and raises `robustiol.errors.Interrupted` (a
    /// KeyboardInterrupt) whose `status` and `metrics` hold the samples that finished (the
    /// others "cancelled", NaN); any other exception from `progress` cancels the sweep and is
    /// raised as is. Cancelling `control` from another thread returns the partial results.
    #[pyo3(signature = (theta, x0, t_final, *, method="dopri5", rtol=None, atol=None, t0=0.0,
                        first_step=None, dt=None, min_step=0.0, max_step=f64::INFINITY,
                        max_steps=core::integrate::DEFAULT_MAX_STEPS, threads=None, control=None,
                        progress=None, first_sample=0))]
    #[allow(clippy::too_many_arguments)]
    fn sweep<'py>(
        &self,
        py: Python<'py>,
        theta: &Bound<'py, PyAny>,
        x0: &Bound<'py, PyAny>,
        t_final: f64,
        method: &str,
        rtol: Option<&Bound<'py, PyAny>>,
        atol: Option<&Bound<'py, PyAny>>,
        t0: f64,
        first_step: Option<f64>,
        dt: Option<f64>,
        min_step: f64,
        max_step: f64,
        max_steps: u64,
        threads: Option<usize>,
        control: Option<PyRef<'py, Control>>,
        progress: Option<Bound<'py, PyAny>>,
        first_sample: u64,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let s = self.inner.spec();
        let theta = f64_array_nd("theta", theta, 2)?;
        if theta.shape[1] != s.theta_width() {
            return Err(invalid_input(format!(
                "theta must have shape (N, parameters + scenario values) = (N, {}), got {:?}",
                s.theta_width(),
                theta.shape
            )));
        }
        let n_samples = theta.shape[0];
        let x0 = f64_array("x0", x0)?;
        let x0_ok = x0.shape == [s.n] || x0.shape == [n_samples, s.n];
        if !x0_ok {
            return Err(invalid_input(format!(
                "x0 must have shape ({},) or ({n_samples}, {}), got {:?}",
                s.n, s.n, x0.shape
            )));
        }
        if let Some(p) = &progress {
            if !p.is_callable() {
                return Err(invalid_input("progress must be callable (progress(done) -> None) or None"));
            }
        }
        let opts = solve_options(method, t0, t_final, rtol, atol, first_step, dt, min_step, max_step, max_steps)?;
        let ctl = control
            .map(|c| c.inner.clone())
            .unwrap_or_else(|| Arc::new(core::Control::new()));
        let cl = self.inner.clone();
        let progress: Option<Py<PyAny>> = progress.map(Bound::unbind);
        let (th, xs) = (theta.as_slice(), x0.as_slice());
        let mut reported = usize::MAX;
        let tick = |py: Python<'_>| -> PyResult<()> {
            if let Some(cb) = &progress {
                let done = ctl.done();
                if done != reported {
                    reported = done;
                    cb.call1(py, (done,))?;
                }
            }
            Ok(())
        };
        let outcome = watched(py, &ctl, tick, || core::sweep_from(&cl, th, xs, n_samples, first_sample, &opts, threads, &ctl));
        let outcome = outcome.map_err(|(e, partial)| (e, partial.and_then(|r| r.ok())));
        let out = match outcome {
            Ok(r) => r.map_err(CoreError)?,
            Err((e, partial)) => {
                return Err(match partial {
                    Some(out) if e.is_instance_of::<PyKeyboardInterrupt>(py) => {
                        let w = out.width;
                        let status = PyArray1::from_vec(py, out.status).into_any();
                        let metrics = PyArray1::from_vec(py, out.metrics).reshape([n_samples, w])?.into_any();
                        interrupted(py, status, metrics, e)
                    }
                    _ => e,
                })
            }
        };
        let w = out.width;
        let status = PyArray1::from_vec(py, out.status).into_any();
        let metrics = PyArray1::from_vec(py, out.metrics).reshape([n_samples, w])?.into_any();
        Ok((status, metrics))
    }
}

/// The one place a running computation is watched: `work` runs on a scoped thread with the
/// GIL released, and this thread, every [`SIGNAL_POLL`], checks for signals and calls `tick`
/// (progress). On an error from either it cancels `ctl`, waits for the worker, swallows
/// further Ctrl-C's while the worker winds down (a second Ctrl-C means the same) and returns
/// the error with what the worker returned. A panic of the worker is an `EngineError`.
fn watched<T: Send>(
    py: Python<'_>,
    ctl: &core::Control,
    mut tick: impl FnMut(Python<'_>) -> PyResult<()> + Send,
    work: impl FnOnce() -> T + Send,
) -> Result<T, (PyErr, Option<T>)> {
    let panicked = || raise("EngineError", "internal error: the engine panicked".into());
    py.detach(|| {
        std::thread::scope(|scope| {
            let (tx, rx) = mpsc::channel();
            let worker = scope.spawn(move || {
                let r = work();
                let _ = tx.send(());
                r
            });
            loop {
                match rx.recv_timeout(SIGNAL_POLL) {
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        let seen = Python::attach(|py| py.check_signals().and_then(|()| tick(py)));
                        if let Err(e) = seen {
                            ctl.cancel();
                            let partial = worker.join().ok();
                            Python::attach(|py| while py.check_signals().is_err() {});
                            return Err((e, partial));
                        }
                    }
                    _ => return worker.join().map_err(|_| (panicked(), None)),
                }
            }
        })
    })
}

/// The names of the tableaus the engine knows, in `tableau::ALL` order.
fn method_names() -> Vec<&'static str> {
    core::tableau::ALL.iter().map(|t| t.name).collect()
}

/// The coefficients of a Runge–Kutta tableau by name (one of `METHODS`).
#[pyfunction]
fn tableau<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyDict>> {
    let t = core::tableau::by_name(name).ok_or_else(|| {
        invalid_input(format!("unknown tableau {name:?}; choose one of {:?}", method_names()))
    })?;
    let d = PyDict::new(py);
    d.set_item("name", t.name)?;
    d.set_item("reference", t.reference)?;
    d.set_item("c", t.c.to_vec())?;
    d.set_item("a", t.a.iter().map(|r| r.to_vec()).collect::<Vec<_>>())?;
    d.set_item("b", t.b.to_vec())?;
    d.set_item("e", t.e.to_vec())?;
    d.set_item("p", t.p.iter().map(|r| r.to_vec()).collect::<Vec<_>>())?;
    d.set_item("order", t.order)?;
    d.set_item("error_order", t.error_order)?;
    Ok(d)
}

/// Standard normal draws of the engine's counter-based noise: entry i is the draw keyed by
/// (seed, sample[i], step[i], channel[i]) (`robustiol_core::estimate::normal`), the one the
/// closed loop adds to measurement `channel` (or, for channel q + k, to state k's process noise)
/// at sampling instant `step` of study sample `sample`.
#[pyfunction]
fn noise<'py>(py: Python<'py>, seed: u64, sample: Vec<u64>, step: Vec<u64>, channel: Vec<u64>) -> PyResult<Bound<'py, PyAny>> {
    if sample.len() != step.len() || sample.len() != channel.len() {
        return Err(invalid_input(format!(
            "sample, step and channel must have the same length, got {}, {} and {}",
            sample.len(),
            step.len(),
            channel.len()
        )));
    }
    let out: Vec<f64> = (0..sample.len()).map(|i| core::estimate::normal(seed, sample[i], step[i], channel[i])).collect();
    Ok(PyArray1::from_vec(py, out).into_any())
}

/// (name, width) of each metric column group for n states and m outputs.
#[pyfunction]
fn metric_columns(n: usize, m: usize) -> Vec<(&'static str, usize)> {
    core::metric_columns(n, m)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Program>()?;
    m.add_class::<Control>()?;
    m.add_class::<ClosedLoopEngine>()?;
    m.add_function(wrap_pyfunction!(tableau, m)?)?;
    m.add_function(wrap_pyfunction!(metric_columns, m)?)?;
    m.add_function(wrap_pyfunction!(noise, m)?)?;
    let opcodes = PyDict::new(m.py());
    for op in core::Op::ALL {
        opcodes.set_item(op.name(), op as u8)?;
    }
    m.add("OPCODES", opcodes)?;
    m.add(
        "STATUS_NAMES",
        core::Status::ALL.iter().map(|s| s.name()).collect::<Vec<_>>(),
    )?;
    m.add(
        "STATUS_DESCRIPTIONS",
        core::Status::ALL.iter().map(|s| s.description()).collect::<Vec<_>>(),
    )?;
    // The metrics table, in column order: (name, columns, kind, unit, description); columns is
    // "output", "input", "state" or "one".
    m.add(
        "METRICS",
        core::METRICS
            .iter()
            .map(|d| (d.name, d.columns().name(), d.kind.name(), d.unit, d.description))
            .collect::<Vec<_>>(),
    )?;
    // The tableaus: (name, adaptive, order, error_order, reference).
    m.add(
        "METHODS",
        core::tableau::ALL
            .iter()
            .map(|t| (t.name, t.adaptive(), t.order, t.error_order, t.reference))
            .collect::<Vec<_>>(),
    )?;
    let defaults = PyDict::new(m.py());
    defaults.set_item("method", core::integrate::DEFAULT_METHOD)?;
    defaults.set_item("rtol", core::integrate::DEFAULT_RTOL)?;
    defaults.set_item("atol", core::integrate::DEFAULT_ATOL)?;
    defaults.set_item("max_steps", core::integrate::DEFAULT_MAX_STEPS)?;
    m.add("SOLVER_DEFAULTS", defaults)?;
    m.add("TAPE_VERSION", core::tape::VERSION)?;
    m.add("LANES", core::LANES)?;
    m.add("CHUNK", core::CHUNK)?;
    Ok(())
}
