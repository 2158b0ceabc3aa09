//! Sweeps: many closed-loop trajectories in parallel with rayon.
//!
//! Samples are cut into fixed chunks of [`CHUNK`] samples; each chunk runs on [`LANES`] lanes
//! on whichever thread rayon gives it. A trajectory's arithmetic never depends on its lane,
//! chunk or thread, so results are bitwise identical for any thread count and for any split of
//! the samples into separate calls (the Python layer's shards).

use rayon::prelude::*;

use crate::closed_loop::ClosedLoop;
use crate::control::Control;
use crate::error::{size_mul, try_filled, Error, Result};
use crate::integrate::SolveOptions;

/// Lanes per batch in sweeps (chosen by `cargo bench --bench engine`, see docs/benchmarks.md).
pub const LANES: usize = 8;
/// Samples per rayon task.
pub const CHUNK: usize = 64;
/// Thread counts above this many per core are refused (they only cost thread start-up).
pub const MAX_THREADS_PER_CORE: usize = 16;

/// Per-sample results of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepOutput {
    /// Status code per sample ([`crate::Status`] as u8).
    pub status: Vec<u8>,
    /// Metrics, n_samples × width, row-major; columns as [`crate::metric_columns`].
    pub metrics: Vec<f64>,
    pub width: usize,
}

/// Simulates `n_samples` trajectories of `cl`: θ from `theta` (n_samples × p, row-major),
/// initial states from `x0` (n, shared, or n_samples × n). `threads = None` uses rayon's
/// global pool. Cancelling `ctl` stops the sweep soon (every lane checks once per step);
/// unfinished samples then have status `Cancelled` and NaN metrics.
pub fn sweep(
    cl: &ClosedLoop,
    theta: &[f64],
    x0: &[f64],
    n_samples: usize,
    opts: &SolveOptions,
    threads: Option<usize>,
    ctl: &Control,
) -> Result<SweepOutput> {
    sweep_from(cl, theta, x0, n_samples, 0, opts, threads, ctl)
}

/// [`sweep`] of samples that are samples `first_sample …` of a larger study (a shard): the
/// sample index keys a loop's measurement and process noise ([`crate::estimate::normal`]),
/// so a study cut into shards gives bitwise the numbers it gives in one piece.
#[allow(clippy::too_many_arguments)]
pub fn sweep_from(
    cl: &ClosedLoop,
    theta: &[f64],
    x0: &[f64],
    n_samples: usize,
    first_sample: u64,
    opts: &SolveOptions,
    threads: Option<usize>,
    ctl: &Control,
) -> Result<SweepOutput> {
    let opts = cl.prepare_sweep(theta, x0, n_samples, opts)?;
    let w = cl.width();
    if let Some(t) = threads {
        let cap = MAX_THREADS_PER_CORE * std::thread::available_parallelism().map_or(1, |n| n.get());
        if t > cap {
            return Err(Error::input(format!(
                "threads = {t} is more than {MAX_THREADS_PER_CORE} per core on this machine (at most {cap}); pass None for one per core"
            )));
        }
    }
    let mut status = try_filled("the status of a sweep", n_samples, crate::Status::Cancelled as u8)?;
    let mut metrics = try_filled("the metrics of a sweep", size_mul("the metrics of a sweep", n_samples, w)?, f64::NAN)?;
    let body = |metrics: &mut [f64], status: &mut [u8]| {
        metrics
            .par_chunks_mut(CHUNK * w)
            .zip(status.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, (mrows, st))| {
                let start = c * CHUNK;
                let range = start..start + st.len();
                cl.run_range::<LANES>(theta, x0, range, &opts, mrows, st, ctl, first_sample);
            });
    };
    match threads {
        None => body(&mut metrics, &mut status),
        Some(0) => return Err(Error::input("threads must be at least 1 (or None for all cores)")),
        Some(t) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .map_err(|e| Error::ThreadPool(e.to_string()))?;
            pool.install(|| body(&mut metrics, &mut status));
        }
    }
    Ok(SweepOutput { status, metrics, width: w })
}
