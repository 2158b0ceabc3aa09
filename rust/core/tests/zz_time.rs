#[path = "../benches/native/mod.rs"]
mod native;
use robustiol_core::{Kernel, Program};
use std::time::Instant;
#[test]
#[ignore]
fn time_kernels() {
    let p = Program::from_bytes(native::TAPE).unwrap();
    let varying: Vec<bool> = (0..p.n_slots()).map(|i| i < 3).collect();
    let interp = Kernel::new(&p, &varying).unwrap();
    let mut nat = interp.clone();
    nat.compile_native().unwrap();
    println!("sizes {:?}", interp.sizes());
    for round in 0..3 {
        for (name, k) in [("interp", &interp), ("native", &nat)] {
            let mut ws = k.lanes::<8>();
            for s in 0..p.n_slots() { ws.regs[s] = [0.5 + s as f64 * 0.1; 8]; }
            ws.regs[0] = [0.15; 8]; ws.regs[1] = [0.7; 8]; ws.regs[2] = [390.0; 8];
            k.run_prelude(&mut ws);
            let n = 200_000;
            let t = Instant::now();
            for i in 0..n { ws.regs[2][i & 7] += 1e-9; k.run_body(&mut ws); }
            let dt = t.elapsed().as_secs_f64() / n as f64;
            println!("{round} {name}: {:.1} ns per 8-lane body", dt * 1e9);
        }
    }
}
