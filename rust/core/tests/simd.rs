//! The AVX2 build of the hot loop gives bitwise the results of the portable (SSE2) build, so
//! a sweep split over machines of different CPU generations is still deterministic.
//! (One test per binary: `simd::force` is process-wide.)

#[path = "../benches/native/mod.rs"]
mod native;

use native::{a2_samples, Fixture, SEED};
use robustiol_core::{simd, sweep, Control};

#[test]
fn avx2_and_portable_builds_agree_bitwise() {
    let fx = Fixture::load();
    let cl = fx.closed_loop();
    let opts = fx.options();
    let n = 300;
    let a2 = a2_samples(n, fx.a2_range, SEED);
    let run = |level: Option<simd::Level>| {
        simd::force(level);
        let out = sweep(&cl, &a2, &fx.x0, n, &opts, Some(2), &Control::new()).unwrap();
        simd::force(None);
        out
    };
    let portable = run(Some(simd::Level::Portable));
    let best = run(None);
    println!("detected SIMD level: {}", simd::detected().name());
    assert_eq!(portable.status, best.status);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&portable.metrics), bits(&best.metrics));
    assert!(portable.status.iter().all(|&s| s == 0));
}
