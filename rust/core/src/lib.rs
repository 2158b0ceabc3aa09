//! robustiol-core: the simulation engine of robustiol.
//!
//! * [`tape`] — validated register programs compiled from sympy, evaluated over lanes;
//! * [`tableau`], [`integrate`] — explicit Runge–Kutta methods (RK4, Dormand–Prince 5(4)) with
//!   per-lane step control and dense output;
//! * [`closed_loop`] — plant + nominal linearizing inner loop + outer gain (paper eqs. 21, 35)
//!   with metrics integrated as extra states;
//! * [`sweep`] — deterministic parallel sweeps over θ and x0 samples.
//!
//! No Python here: the binding crate `robustiol-py` only converts and forwards.

pub mod closed_loop;
pub mod control;
pub mod error;
pub mod integrate;
pub mod kernel;
pub mod linalg;
pub mod math;
pub mod metrics;
pub mod simd;
pub mod spec;
pub mod status;
pub mod sweep;
pub mod tableau;
pub mod tape;

pub use closed_loop::{ClosedLoop, Trajectory};
pub use error::{Error, ProgramError, Result};
pub use control::Control;
pub use integrate::{run_lanes, LaneProblem, Outcome, SolveOptions, StepView};
pub use status::Status;
pub use sweep::{sweep, SweepOutput, CHUNK, LANES};
pub use kernel::{Kernel, KernelLanes};
pub use metrics::{metric_columns, MetricDef, Quadratures, METRICS};
pub use spec::ClosedLoopSpec;
pub use tape::{Instr, Op, Program};
