//! The tape-compiled CSTR closed loop against the same closed loop written by hand.
//!
//! * `per_trajectory` — one thread: `robustiol_core::sweep` (threads = 1) over N = 512 samples
//!   of A₂ against `native::Native`, a scalar hand-written version of the same closed loop
//!   (RHS coded by hand, the same Dormand–Prince 5(4) and step control, rtol 1e-6, atol 1e-9).
//!   `tests/native_baseline.rs` checks that the two take the same steps and agree to roundoff
//!   (or, on the rare sample where roundoff changes the step sequence, to the tolerance).
//!   Beside them `engine_interpreted_1thread` (the kernels interpreted instead of compiled to
//!   machine code, bitwise the same results) and `lane_native`, the limit reference: the loop
//!   by hand over the engine's 8 lanes with its vectorized exp (`native/lanes.rs`), checked
//!   here to take the scalar loop's steps on ≥ 99 % of the samples.
//! * `sweep_threads` — engine sweep of N = 4096 samples on 1 and 2 threads.
//!
//! After criterion, a short interleaved timing of the same workloads prints µs per trajectory,
//! the ratios engine / native, engine / lane-native and machine code / interpreter, and the
//! 2-thread speed-up (skipped with `--test`/`--list`).
//!
//! ```text
//! cargo bench -p robustiol-core --bench engine
//! ```

mod native;

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, SamplingMode, Throughput};
use native::{a2_samples, Fixture, Native, SEED, WIDTH};
use robustiol_core::{sweep, ClosedLoop, Codegen, Control, SolveOptions, Status};

const N_TRAJ: usize = 512;
const N_SWEEP: usize = 4096;

struct Case {
    /// The engine with its kernels as machine code (the default) and interpreted.
    cl: ClosedLoop,
    interp: ClosedLoop,
    native: Native,
    opts: SolveOptions,
    x0: [f64; 3],
    a2: Vec<f64>,
}

impl Case {
    fn new() -> Case {
        let fx = Fixture::load();
        Case {
            cl: fx.closed_loop_with(Codegen::Native),
            interp: fx.closed_loop_with(Codegen::Interpreter),
            native: fx.native(),
            opts: fx.options(),
            x0: [fx.x0[0], fx.x0[1], fx.x0[2]],
            a2: a2_samples(N_SWEEP, fx.a2_range, SEED),
        }
    }

    fn engine(&self, n: usize, threads: usize) -> robustiol_core::SweepOutput {
        sweep(&self.cl, &self.a2[..n], &self.x0, n, &self.opts, Some(threads), &Control::new()).expect("sweep")
    }

    fn interpreted(&self, n: usize) -> robustiol_core::SweepOutput {
        sweep(&self.interp, &self.a2[..n], &self.x0, n, &self.opts, Some(1), &Control::new()).expect("sweep")
    }

    fn native(&self, n: usize, metrics: &mut [f64], status: &mut [u8]) {
        self.native.run(&self.a2[..n], &self.x0, &mut metrics[..n * WIDTH], &mut status[..n]);
    }

    /// The limit reference: the same loop by hand over the engine's lanes (`native/lanes.rs`).
    fn lane_native(&self, n: usize, metrics: &mut [f64], status: &mut [u8]) {
        self.native.run_lanes(&self.a2[..n], &self.x0, &mut metrics[..n * WIDTH], &mut status[..n]);
    }

    /// Every sample ends ok in both implementations. Returns the mean accepted steps per
    /// trajectory and how many samples took exactly the same steps, rejections and
    /// evaluations in both (see `tests/native_baseline.rs` for why a few do not).
    fn sanity_check(&self) -> (f64, usize, usize) {
        let out = self.engine(N_SWEEP, 2);
        let bad = out.status.iter().filter(|&&s| s != Status::Ok as u8).count();
        assert_eq!(bad, 0, "engine: {bad} of {N_SWEEP} samples did not end ok");
        let one = self.engine(N_TRAJ, 1);
        assert_eq!(one.status[..], out.status[..N_TRAJ]);
        let same_bits = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()));
        assert!(same_bits(&one.metrics, &out.metrics), "engine: 1 and 2 threads give different results");
        assert_eq!(self.cl.codegen().0, "native", "machine code unavailable: {:?}", self.cl.codegen().1);
        let interp = self.interpreted(N_TRAJ);
        assert!(same_bits(&interp.metrics, &one.metrics), "engine: machine code and interpreter differ");
        let mut m = vec![0.0; N_SWEEP * WIDTH];
        let mut st = vec![0u8; N_SWEEP];
        self.native(N_SWEEP, &mut m, &mut st);
        assert!(st.iter().all(|&s| s == Status::Ok as u8), "native: a sample did not end ok");
        let mut lm = vec![0.0; N_SWEEP * WIDTH];
        let mut lst = vec![0u8; N_SWEEP];
        self.lane_native(N_SWEEP, &mut lm, &mut lst);
        assert!(lst.iter().all(|&s| s == Status::Ok as u8), "lane-native: a sample did not end ok");
        let (mut steps, mut same, mut same_lanes) = (0.0, 0, 0);
        for i in 0..N_SWEEP {
            let row = |v: &[f64]| v[i * WIDTH + 14..i * WIDTH + 17].to_vec();
            same += usize::from(row(&out.metrics) == row(&m));
            same_lanes += usize::from(row(&lm) == row(&m));
            steps += out.metrics[i * WIDTH + 14];
        }
        // The limit reference does the scalar loop's work: the same steps, rejections and
        // evaluations on (nearly) every sample (its exp differs from libm's by an ulp or two).
        assert!(same_lanes * 100 >= N_SWEEP * 99, "lane-native took the scalar loop's steps on only {same_lanes}/{N_SWEEP}");
        (steps / N_SWEEP as f64, same, same_lanes)
    }
}

fn per_trajectory(c: &mut Criterion, case: &Case) {
    let mut g = c.benchmark_group("per_trajectory");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .throughput(Throughput::Elements(N_TRAJ as u64));
    g.bench_function("engine_1thread", |b| b.iter(|| black_box(case.engine(N_TRAJ, 1))));
    g.bench_function("engine_interpreted_1thread", |b| b.iter(|| black_box(case.interpreted(N_TRAJ))));
    let mut m = vec![0.0; N_TRAJ * WIDTH];
    let mut st = vec![0u8; N_TRAJ];
    g.bench_function("native", |b| {
        b.iter(|| {
            case.native(N_TRAJ, &mut m, &mut st);
            black_box((&m, &st));
        })
    });
    g.bench_function("lane_native", |b| {
        b.iter(|| {
            case.lane_native(N_TRAJ, &mut m, &mut st);
            black_box((&m, &st));
        })
    });
    g.finish();
}

fn sweep_threads(c: &mut Criterion, case: &Case) {
    let mut g = c.benchmark_group("sweep_threads");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(7))
        .throughput(Throughput::Elements(N_SWEEP as u64));
    for threads in [1usize, 2] {
        g.bench_with_input(BenchmarkId::new("engine", threads), &threads, |b, &t| {
            b.iter(|| black_box(case.engine(N_SWEEP, t)))
        });
    }
    g.finish();
}

/// Seconds of one run of `f`.
fn secs(mut f: impl FnMut()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

/// (median, minimum) of `v`.
fn med_min(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (v[v.len() / 2], v[0])
}

/// Interleaved timing of the same workloads (A, B, A, B, …, so that a change in machine load
/// hits both), for the summary lines. Reports the median and, as the least disturbed run on a
/// shared machine, the minimum.
fn summary(case: &Case, (mean_steps, same, same_lanes): (f64, usize, usize)) {
    const ROUNDS: usize = 15;
    let mut m = vec![0.0; N_TRAJ * WIDTH];
    let mut st = vec![0u8; N_TRAJ];
    let (mut eng, mut nat, mut int, mut lan) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        lan.push(secs(|| {
            case.lane_native(N_TRAJ, &mut m, &mut st);
            black_box((&m, &st));
        }) / N_TRAJ as f64);
        eng.push(secs(|| {
            black_box(case.engine(N_TRAJ, 1));
        }) / N_TRAJ as f64);
        int.push(secs(|| {
            black_box(case.interpreted(N_TRAJ));
        }) / N_TRAJ as f64);
        nat.push(secs(|| {
            case.native(N_TRAJ, &mut m, &mut st);
            black_box((&m, &st));
        }) / N_TRAJ as f64);
    }
    let (mut t1, mut t2) = (Vec::new(), Vec::new());
    for _ in 0..5 {
        t1.push(secs(|| {
            black_box(case.engine(N_SWEEP, 1));
        }));
        t2.push(secs(|| {
            black_box(case.engine(N_SWEEP, 2));
        }));
    }
    let ((e, e_min), (n, n_min), (i, i_min), (l, l_min)) = (med_min(eng), med_min(nat), med_min(int), med_min(lan));
    let ((t1, t1_min), (t2, t2_min)) = (med_min(t1), med_min(t2));
    println!();
    println!(
        "== CSTR closed loop, dopri5 rtol 1e-6 atol 1e-9, t in [0, 10]: {mean_steps:.1} accepted steps per \
         trajectory on average; engine and native took identical steps/rejected/nfev on {same}/{N_SWEEP} samples, \
         lane-native and native on {same_lanes}/{N_SWEEP}"
    );
    println!(
        "per trajectory, 1 thread, N = {N_TRAJ} (median | min of {ROUNDS} interleaved runs): \
         engine {:.2} | {:.2} µs, native {:.2} | {:.2} µs, engine/native = {:.3} | {:.3}",
        e * 1e6,
        e_min * 1e6,
        n * 1e6,
        n_min * 1e6,
        e / n,
        e_min / n_min
    );
    println!(
        "limit reference (the loop by hand over 8 lanes): lane-native {:.2} | {:.2} µs, \
         engine/lane-native = {:.3} | {:.3}, lane-native/native = {:.3} | {:.3}",
        l * 1e6,
        l_min * 1e6,
        e / l,
        e_min / l_min,
        l / n,
        l_min / n_min
    );
    println!(
        "kernels as machine code against the interpreter (same sweep, bitwise the same results): \
         interpreted {:.2} | {:.2} µs, machine code / interpreted = {:.3} | {:.3}",
        i * 1e6,
        i_min * 1e6,
        e / i,
        e_min / i_min
    );
    println!(
        "sweep N = {N_SWEEP} (median | min of 5 interleaved runs): 1 thread {:.0} | {:.0} traj/s, \
         2 threads {:.0} | {:.0} traj/s, 2-thread speed-up {:.2}x | {:.2}x",
        N_SWEEP as f64 / t1,
        N_SWEEP as f64 / t1_min,
        N_SWEEP as f64 / t2,
        N_SWEEP as f64 / t2_min,
        t1 / t2,
        t1_min / t2_min
    );
}

fn main() {
    let case = Case::new();
    let check = case.sanity_check();
    let quick = std::env::args().any(|a| a == "--test" || a == "--list");
    let mut c = Criterion::default().configure_from_args();
    per_trajectory(&mut c, &case);
    sweep_threads(&mut c, &case);
    c.final_summary();
    if !quick {
        summary(&case, check);
    }
}
