//! The benchmark's hand-written native CSTR closed loop (`benches/native/mod.rs`) computes the
//! same thing as the engine running the compiled tape.
//!
//! The two differ only in roundoff: the engine's `math::exp` (≤ 2 ulp from libm) against libm's
//! `f64::exp` in the Arrhenius terms, the engine's batched equilibrated elimination against a
//! 2×2 Cramer solve for the inner loop, and the step factor SAFETY·err^(−1/5) (engine:
//! exp(−ln(err)/5) with its own exp and ln; native: `powf`). The right-hand side's operation
//! order, the Runge–Kutta combinations, the error norm and the step control are the same
//! arithmetic. (At commit c871323, whose engine still used `powf` and nalgebra's LU, the native
//! code with the engine's `exp` and solve swapped in agreed with the engine bit for bit on all
//! 4096 benchmark samples.)
//!
//! What roundoff does to this problem: the outer gain puts two closed-loop poles near −11, so
//! after t ≈ 2 the steps (≈ 0.3 min, hλ ≈ −3.3) sit on Dormand–Prince's stability boundary,
//! where the step-size controller is erratic and amplifies differences of 1e-11 in h to 1e-1
//! within some 30 steps. Most trajectories still take the same number of steps, rejections and
//! evaluations in both implementations and agree to roundoff (≈ 1e-11 relative); about one in two
//! thousand takes a different step sequence and then agrees only to the integration accuracy —
//! which for IAE of C_B, whose integrand |C_B − C_B,ref| ≈ 1e-5 has kinks the error estimate
//! does not see, reaches tens of tolerance units. The test asserts both regimes.

#[path = "../benches/native/mod.rs"]
mod native;

use native::{a2_samples, Fixture, FULL_STATE_WIDTH, SEED, WIDTH};
use robustiol_core::{metric_columns, sweep, Control, Status};

const N: usize = 20;

/// |a − b| / (atol + rtol·scale): a difference in units of the integration tolerance.
fn in_tol(a: f64, b: f64, scale: f64, rtol: f64, atol: f64) -> f64 {
    (a - b).abs() / (atol + rtol * scale.abs())
}

#[test]
fn native_baseline_is_the_engines_computation() {
    let fx = Fixture::load();
    let cl = fx.closed_loop();
    let nat = fx.native();
    let opts = fx.options();
    let a2 = a2_samples(N, fx.a2_range, SEED);
    assert!(a2.iter().all(|&a| a >= fx.a2_range.0 && a < fx.a2_range.1));
    let x0 = [fx.x0[0], fx.x0[1], fx.x0[2]];

    let cols = metric_columns(3, 2);
    assert_eq!(cols.iter().map(|c| c.1).sum::<usize>(), WIDTH);
    let out = sweep(&cl, &a2, &x0, N, &opts, Some(1), &Control::new()).unwrap();
    assert_eq!(out.width, WIDTH);

    let (rtol, atol) = (fx.rtol, fx.atol);
    // Tolerance scale of each compared metric column: the metric itself for the integrated
    // ISE, IAE, effort and for max |u|; the output's magnitude for max and final deviation
    // (they are |y − y_ref| with y ≈ y_ref, so their error is the error of y).
    // Overshoot (17, 18) likewise; the state extremes and final state (19..28) by the state.
    let scale = |c: usize, v: f64| match c {
        5 | 7 | 17 => fx.y_ref[0],
        6 | 8 | 18 => fx.y_ref[1],
        _ => v,
    };
    let compared: Vec<usize> = (0..9).chain(11..13).chain(17..FULL_STATE_WIDTH).collect();
    let mut same_steps = 0;
    let mut worst_same = 0.0f64; // tolerance units, samples with identical step counts
    let mut worst_diff = 0.0f64; // tolerance units, samples with other step counts
    let mut worst_rel = 0.0f64; // ISE, IAE, effort, identical step counts
    let mut worst_state = 0.0f64;
    let mut worst_state_rel = 0.0f64;
    let mut worst_settle_rel = 0.0f64;
    let mut step_diffs = Vec::new();
    for i in 0..N {
        assert_eq!(out.status[i], Status::Ok as u8, "engine, sample {i} (A2 = {})", a2[i]);
        let res = nat.simulate(a2[i], &x0);
        assert_eq!(res.status, Status::Ok, "native, sample {i} (A2 = {})", a2[i]);
        let eng = &out.metrics[i * WIDTH..(i + 1) * WIDTH];
        let mine = res.metrics();
        assert_eq!(eng[13], mine[13], "t_end, sample {i}");
        assert!(eng[FULL_STATE_WIDTH..].iter().all(|v| v.is_nan()), "no estimator, no estimation error: {:?}", &eng[FULL_STATE_WIDTH..]);

        // Steps, rejections, evaluations (columns 14..17).
        let same = eng[14..17] == mine[14..17];
        if same {
            same_steps += 1;
        } else {
            step_diffs.push((i, [eng[14], eng[15], eng[16]], [mine[14], mine[15], mine[16]]));
            // A different path through the erratic stretch: a few steps more or less.
            assert!((eng[14] - mine[14]).abs() <= 5.0 && (eng[15] - mine[15]).abs() <= 5.0,
                "sample {i}: steps/rejected engine {:?} vs native {:?}", &eng[14..16], &mine[14..16]);
        }

        // ISE (2), IAE (2), effort, max_dev (2), final_dev (2), max |u| (2), overshoot (2),
        // min, max and final state (3 each).
        for &c in &compared {
            let d = in_tol(mine[c], eng[c], scale(c, eng[c]), rtol, atol);
            if same {
                worst_same = worst_same.max(d);
                if c < 5 {
                    worst_rel = worst_rel.max((mine[c] - eng[c]).abs() / eng[c].abs());
                }
                // Same steps: roundoff-level agreement.
                assert!(d < 1e-2, "metric column {c}, sample {i}: native {} vs engine {}", mine[c], eng[c]);
            } else {
                worst_diff = worst_diff.max(d);
                // Another step sequence: agreement to the integration accuracy.
                assert!(d < 100.0, "metric column {c}, sample {i}: native {} vs engine {}", mine[c], eng[c]);
            }
        }
        // Settling times are accepted step times (or +inf when an output ends outside its band).
        for c in 9..11 {
            if eng[c].is_infinite() || mine[c].is_infinite() {
                assert!(!same || eng[c] == mine[c], "settling time column {c}, sample {i}");
            } else if same {
                let rel = (mine[c] - eng[c]).abs() / eng[c].abs().max(1e-300);
                worst_settle_rel = worst_settle_rel.max(rel);
                assert!(rel < 1e-6, "settling time column {c}, sample {i}: native {} vs engine {}", mine[c], eng[c]);
            }
        }

        // Final state: the engine's trajectory at t_final.
        let traj = cl.simulate(&x0, &[a2[i]], &[fx.t_final], &opts).unwrap();
        assert_eq!(traj.status, Status::Ok);
        for j in 0..3 {
            let d = in_tol(res.y[j], traj.x[j], traj.x[j], rtol, atol);
            worst_state = worst_state.max(d);
            worst_state_rel = worst_state_rel.max((res.y[j] - traj.x[j]).abs() / traj.x[j].abs());
            let limit = if same { 1e-2 } else { 100.0 };
            assert!(d < limit, "x[{j}](t_final), sample {i}: native {} vs engine {}", res.y[j], traj.x[j]);
        }
        // The final-state columns are the last accepted state, which the trajectory at t_final is.
        for j in 0..3 {
            assert_eq!(eng[25 + j].to_bits(), traj.x[j].to_bits(), "final_x[{j}], sample {i}");
        }
        // simulate() and sweep() are the same engine run: their integrated metrics match.
        for c in 0..5 {
            let d = in_tol(traj.metrics[c], eng[c], eng[c], rtol, atol);
            assert!(d < 1e-6, "simulate vs sweep, column {c}, sample {i}");
        }
    }
    eprintln!(
        "native vs engine over {N} samples: identical steps/rejected/nfev on {same_steps}/{N} \
         (others, engine vs native [steps, rejected, nfev]: {step_diffs:?}); \
         metrics differ by at most {worst_same:.2e} × tolerance with identical steps \
         (ISE/IAE/effort {worst_rel:.2e} relative), {worst_diff:.2e} × tolerance otherwise; \
         final states by at most {worst_state:.2e} × tolerance ({worst_state_rel:.2e} relative); \
         settling times by {worst_settle_rel:.2e} relative"
    );
    // The same computation: nearly every trajectory takes exactly the same steps.
    assert!(same_steps >= N - 2, "only {same_steps}/{N} samples took identical steps: {step_diffs:?}");
}

#[test]
fn samples_are_reproducible_prefixes() {
    let r = (1.8e5, 2.2e6);
    let a = a2_samples(20, r, SEED);
    let b = a2_samples(512, r, SEED);
    assert_eq!(&a[..], &b[..20]);
    assert_ne!(a2_samples(20, r, SEED + 1), a);
    let mean = b.iter().sum::<f64>() / b.len() as f64;
    assert!((mean - 0.5 * (r.0 + r.1)).abs() < 0.1 * (r.1 - r.0), "mean {mean}");
}

#[test]
fn machine_code_and_interpreter_give_bitwise_the_same_sweep() {
    // The engine's two evaluators of the same kernels (`codegen.rs` and the interpreter), on
    // 1 and 2 threads and across the portable/AVX2 builds of the loop around them.
    use robustiol_core::Codegen;
    let fx = Fixture::load();
    let native = fx.closed_loop_with(Codegen::Native);
    let interp = fx.closed_loop_with(Codegen::Interpreter);
    #[cfg(target_arch = "x86_64")]
    assert_eq!(native.codegen(), ("native", None), "machine code is available on x86-64");
    assert_eq!(interp.codegen(), ("interpreter", None));
    let n = 200;
    let a2 = a2_samples(n, fx.a2_range, SEED + 7);
    let x0 = [fx.x0[0], fx.x0[1], fx.x0[2]];
    let opts = fx.options();
    let run = |cl: &robustiol_core::ClosedLoop, threads| sweep(cl, &a2, &x0, n, &opts, Some(threads), &Control::new()).unwrap();
    let want = run(&interp, 1);
    assert!(want.status.iter().all(|&s| s == Status::Ok as u8));
    for (cl, threads) in [(&native, 1), (&native, 2), (&interp, 2)] {
        let got = run(cl, threads);
        assert_eq!(got.status, want.status);
        for (i, (a, b)) in got.metrics.iter().zip(&want.metrics).enumerate() {
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{:?} {threads} threads, entry {i}: {a:e} vs {b:e}", cl.codegen());
        }
    }
    robustiol_core::simd::force(Some(robustiol_core::simd::Level::Portable));
    let portable = run(&native, 1);
    robustiol_core::simd::force(None);
    assert!(portable.metrics.iter().zip(&want.metrics).all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())));
}
