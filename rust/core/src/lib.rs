//! robustiol-core: the simulation engine of robustiol.
//!
//! The rooms, from the tape up to the sweep:
//!
//! * [`tape`] — validated register programs compiled from sympy (byte format, loading checks,
//!   evaluation over lanes);
//! * [`interval`] — rigorous outward-rounded interval evaluation of programs (enclosures of
//!   every output over a box, with a flag for possibly undefined values);
//! * [`bound`] — certified upper bounds of an output's maximum over a box (branch and bound
//!   on interval enclosures and the mean-value form);
//! * [`forward`] — forward-mode automatic differentiation of a tape (values bitwise the
//!   interpreter's, Jacobians by the chain rule);
//! * [`kernel`] — a program specialized for the integrator: invariant work hoisted to a
//!   prelude, registers by liveness, bitwise the same outputs;
//! * [`codegen`] — a kernel's prelude and body compiled to SIMD machine code by Cranelift,
//!   bitwise the interpreter's results (the interpreter stays the reference and fallback);
//! * [`math`] — branch-free `exp`, `ln`, `powi`, `sin`, `cos` that vectorize over lanes (within
//!   2 ulp of libm);
//! * [`simd`] — which instruction set the hot loop runs on (AVX2 or portable, bitwise equal);
//! * [`linalg`] — the batched m×m solve of the inner loop u = β_o(x)⁻¹(v − α_o(x)) (paper
//!   eq. 21);
//! * [`tableau`] — explicit Runge–Kutta methods as data: Dormand–Prince 5(4), RK4,
//!   Bogacki–Shampine 3(2), Tsitouras 5(4), with dense output;
//! * [`integrate`] — the lane integrator: per-lane step control, dense output, the solver
//!   defaults;
//! * [`status`] — how a trajectory ends ([`Status`]);
//! * [`control`] — cancellation flag and progress counter of a run ([`Control`]);
//! * [`signal`] — references, disturbances and drifting parameters as functions of time,
//!   scaled by per-sample scenario values;
//! * [`estimate`] — output feedback: noisy sampled measurements (counter-based noise) and the
//!   continuous-discrete extended Kalman filter the controller runs on;
//! * [`spec`] — what a closed loop is besides its tape ([`ClosedLoopSpec`]) and its
//!   validation;
//! * [`metrics`] — the metrics as one table ([`METRICS`]): columns, integrals carried as
//!   extra states ([`Quadratures`]), running updates, rows;
//! * [`closed_loop`] — plant + nominal linearizing inner loop + outer gain (paper eqs. 21, 35)
//!   as an integrable system: its right-hand side, `simulate`, `run_range`;
//! * [`sweep`](mod@sweep) — deterministic parallel sweeps over θ and x0 samples;
//! * [`error`] — the one error type ([`Error`](enum@Error)).
//!
//! No Python here: the binding crate `robustiol-py` only converts and forwards.

pub mod bound;
pub mod closed_loop;
pub mod codegen;
pub mod control;
pub mod error;
pub mod estimate;
pub mod forward;
pub mod integrate;
pub mod interval;
pub mod kernel;
pub mod linalg;
pub mod math;
pub mod metrics;
pub mod signal;
pub mod simd;
pub mod spec;
pub mod status;
pub mod sweep;
pub mod tableau;
pub mod tape;

pub use bound::{maximize, MaximizeOptions, Maximum, Objective};
pub use closed_loop::{ClosedLoop, Trajectory};
pub use codegen::Codegen;
pub use control::Control;
pub use error::{try_filled, Error, ProgramError, Result};
pub use estimate::Estimator;
pub use integrate::{run_lanes, LaneProblem, Outcome, SolveOptions, StepView};
pub use interval::Interval;
pub use kernel::{Kernel, KernelLanes};
pub use metrics::{metric_columns, MetricDef, Quadratures, METRICS};
pub use signal::{Channel, Pieces, Signals, Target};
pub use spec::ClosedLoopSpec;
pub use status::Status;
pub use sweep::{sweep, sweep_from, SweepOutput, CHUNK, LANES, MAX_THREADS_PER_CORE};
pub use tape::{Instr, Op, Program};
