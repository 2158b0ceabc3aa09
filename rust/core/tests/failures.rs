//! What the core does when it cannot do what it is asked: buffers that do not fit become
//! [`Error::OutOfMemory`] (never a process abort), absurd thread counts are refused before a
//! thread starts, and a cancelled `simulate_with` stops with status `Cancelled`.

#[path = "../benches/native/mod.rs"]
mod native;

use native::Fixture;
use robustiol_core::{sweep, try_filled, Control, Error, Status, MAX_THREADS_PER_CORE};

#[test]
fn try_filled_reports_what_does_not_fit() {
    // More bytes than any address space: the allocator says no, the caller gets an error.
    match try_filled("a test buffer", usize::MAX / 4, 0.0f64) {
        Err(Error::OutOfMemory { what, bytes }) => {
            assert_eq!(what, "a test buffer");
            assert_eq!(bytes, (usize::MAX / 4) as u128 * 8);
        }
        other => panic!("expected OutOfMemory, got {:?}", other.map(|v| v.len())),
    }
    assert_eq!(try_filled("small", 3, 7u8).unwrap(), vec![7u8; 3]);
}

#[test]
fn a_sweep_checks_its_inputs_before_it_allocates() {
    let fx = Fixture::load();
    let cl = fx.closed_loop();
    // An absurd sample count with a θ that does not match it is an input error, found before
    // any buffer of n_samples rows is reserved (the out-of-memory path itself is tested from
    // Python, in a process with a limited address space: tests/test_faults.py).
    let n = usize::MAX / 2;
    let err = sweep(&cl, &[1e6], &fx.x0, n, &fx.options(), Some(1), &Control::new()).unwrap_err();
    assert!(matches!(err, Error::Input(_)), "{err:?}");
    let theta = vec![1e6; 1];
    let out = sweep(&cl, &theta, &fx.x0, 1, &fx.options(), Some(1), &Control::new()).unwrap();
    assert_eq!(out.status.len(), 1);
}

#[test]
fn thread_counts_beyond_the_cap_are_refused_before_any_thread_starts() {
    let fx = Fixture::load();
    let cl = fx.closed_loop();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let too_many = MAX_THREADS_PER_CORE * cores + 1;
    let started = std::time::Instant::now();
    match sweep(&cl, &[1e6], &fx.x0, 1, &fx.options(), Some(too_many), &Control::new()) {
        Err(Error::Input(msg)) => assert!(msg.contains("threads") && msg.contains(&too_many.to_string()), "{msg}"),
        other => panic!("expected an input error, got {other:?}"),
    }
    assert!(started.elapsed().as_secs_f64() < 1.0);
    assert!(sweep(&cl, &[1e6], &fx.x0, 1, &fx.options(), Some(MAX_THREADS_PER_CORE * cores), &Control::new()).is_ok());
}

#[test]
fn a_cancelled_simulation_stops_cancelled() {
    let fx = Fixture::load();
    let cl = fx.closed_loop();
    let grid: Vec<f64> = (0..=10).map(|i| fx.t_final * i as f64 / 10.0).collect();
    let ctl = Control::new();
    ctl.cancel();
    let t = cl.simulate_with(&fx.x0, &[1e6], &grid, &fx.options(), &ctl, 0).unwrap();
    assert_eq!(t.status, Status::Cancelled);
    assert!(t.x[fx.n..].iter().all(|v| v.is_nan()), "nothing after t0 is reported");
    let free = cl.simulate(&fx.x0, &[1e6], &grid, &fx.options()).unwrap();
    assert_eq!(free.status, Status::Ok);
}
