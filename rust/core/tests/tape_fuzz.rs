//! Property tests of the tape loader and evaluator.
//!
//! * arbitrary bytes, structured near-valid bytes and mutations of valid programs never make
//!   `Program::from_bytes` panic; whenever it accepts bytes, `to_bytes` gives them back byte
//!   for byte and the program evaluates without panicking, lane by lane as point by point;
//! * random valid programs (built with `Program::new`) round-trip through bytes, encode exactly
//!   as the documented format, and evaluate the same on 1, 2 and 8 lanes as at single points,
//!   whatever the workspace held before.

use proptest::prelude::*;
use robustiol_core::tape::{Lanes, HEADER_BYTES, INSTR_BYTES, MAGIC, MAX_SLOTS, VERSION};
use robustiol_core::{Instr, Kernel, Op, Program};

mod common;
use common::Rng;

// ---------------------------------------------------------------------------------------------
// Helpers

/// Finite doubles of every kind, on the shared generator (deterministic values from a
/// proptest-chosen seed).
impl Rng {
    /// A finite double from a mixture: moderate values, small integers, signed zeros, huge
    /// and tiny magnitudes, and arbitrary finite bit patterns (subnormals included).
    fn finite(&mut self) -> f64 {
        match self.below(8) {
            0..=2 => 6.0 * self.unit() - 3.0,
            3 => self.below(9) as f64 - 4.0,
            4 => {
                if self.below(2) == 0 {
                    0.0
                } else {
                    -0.0
                }
            }
            5 => (if self.below(2) == 0 { 1.0 } else { -1.0 }) * 10f64.powi(self.below(601) as i32 - 300),
            _ => loop {
                let v = f64::from_bits(self.next_u64());
                if v.is_finite() {
                    break v;
                }
            },
        }
    }
}

/// Equal bit patterns, or both NaN (Rust leaves the sign and payload of a NaN result
/// unspecified, so two NaNs from the same operations need not share their bits).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// The documented byte format, written independently of `Program::to_bytes`: header, consts,
/// instructions (op, 3 padding bytes, dst, a, b), outputs, all little-endian. Fields are raw,
/// so this can also produce invalid programs.
struct Raw {
    n_slots: u32,
    n_regs: u32,
    consts: Vec<u64>,
    instrs: Vec<([u8; 4], u32, u32, u32)>,
    outputs: Vec<u32>,
}

impl Raw {
    fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend_from_slice(b"RBTP");
        out.extend_from_slice(&1u16.to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        for v in [
            self.n_slots,
            self.n_regs,
            self.consts.len() as u32,
            self.instrs.len() as u32,
            self.outputs.len() as u32,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for c in &self.consts {
            out.extend_from_slice(&c.to_le_bytes());
        }
        for (head, dst, a, b) in &self.instrs {
            out.extend_from_slice(head);
            out.extend_from_slice(&dst.to_le_bytes());
            out.extend_from_slice(&a.to_le_bytes());
            out.extend_from_slice(&b.to_le_bytes());
        }
        for o in &self.outputs {
            out.extend_from_slice(&o.to_le_bytes());
        }
        out
    }

    fn of(p: &Program) -> Raw {
        Raw {
            n_slots: p.n_slots() as u32,
            n_regs: p.n_regs() as u32,
            consts: p.consts().iter().map(|c| c.to_bits()).collect(),
            instrs: p.instrs().iter().map(|i| ([i.op as u8, 0, 0, 0], i.dst, i.a, i.b)).collect(),
            outputs: p.outputs().to_vec(),
        }
    }
}

/// Inputs for `L` lanes: `inputs[lane][slot]`.
fn random_inputs<const L: usize>(p: &Program, rng: &mut Rng) -> Vec<Vec<f64>> {
    (0..L).map(|_| (0..p.n_slots()).map(|_| rng.finite()).collect()).collect()
}

/// Evaluates `p` on `L` lanes in `ws` (whatever it held) and returns `out[lane][output]`.
fn eval_lanes<const L: usize>(p: &Program, ws: &mut Lanes<L>, inputs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    for (l, row) in inputs.iter().enumerate() {
        for (s, &v) in row.iter().enumerate() {
            ws.slots[s][l] = v;
        }
    }
    p.eval(ws);
    (0..L).map(|l| p.outputs().iter().map(|&r| ws.regs[r as usize][l]).collect()).collect()
}

/// Lane evaluation on `L` lanes agrees with `eval_point` on every lane, from a zeroed and
/// from a garbage-filled workspace (a loaded program never reads a register it has not
/// written), and on a second evaluation in the same workspace.
fn check_lanes_agree<const L: usize>(p: &Program, seed: u64) -> Result<(), TestCaseError> {
    let mut rng = Rng::new(seed);
    let inputs = random_inputs::<L>(p, &mut rng);
    let mut ws = p.lanes::<L>();
    prop_assert_eq!(ws.slots.len(), p.n_slots());
    prop_assert_eq!(ws.regs.len(), p.n_regs());
    let lanes = eval_lanes(p, &mut ws, &inputs);
    let again = eval_lanes(p, &mut ws, &inputs);
    let mut dirty = p.lanes::<L>();
    for r in dirty.regs.iter_mut() {
        for v in r.iter_mut() {
            *v = match rng.below(3) {
                0 => f64::NAN,
                1 => f64::INFINITY,
                _ => rng.finite(),
            };
        }
    }
    let from_dirty = eval_lanes(p, &mut dirty, &inputs);
    // A workspace that is too small is grown by eval.
    let mut small = Lanes::<L> { slots: vec![[0.0; L]; p.n_slots()], regs: Vec::new() };
    let from_small = eval_lanes(p, &mut small, &inputs);
    for l in 0..L {
        let mut point = vec![0.0; p.n_outputs()];
        p.eval_point(&inputs[l], &mut point).expect("sizes match");
        for (i, &v) in point.iter().enumerate() {
            for (what, got) in [("lanes", &lanes), ("again", &again), ("dirty", &from_dirty), ("small", &from_small)] {
                prop_assert!(
                    same(got[l][i], v),
                    "L = {}, lane {}, output {}: {} {:e} vs point {:e}\n{:?}\ninputs {:?}",
                    L, l, i, what, got[l][i], v, p, inputs[l]
                );
            }
        }
    }
    // eval_point checks its sizes.
    let mut out = vec![0.0; p.n_outputs()];
    prop_assert!(p.eval_point(&vec![0.0; p.n_slots() + 1], &mut out).is_err());
    let mut out1 = vec![0.0; p.n_outputs() + 1];
    prop_assert!(p.eval_point(&vec![0.0; p.n_slots()], &mut out1).is_err());
    Ok(())
}

/// Everything that must hold for bytes that `from_bytes` accepted.
fn check_loaded(bytes: &[u8], p: &Program, seed: u64) -> Result<(), TestCaseError> {
    prop_assert_eq!(p.to_bytes(), bytes.to_vec(), "to_bytes must reproduce the input");
    prop_assert_eq!(Raw::of(p).encode(), bytes.to_vec(), "the documented layout");
    prop_assert_eq!(
        bytes.len(),
        HEADER_BYTES + 8 * p.consts().len() + INSTR_BYTES * p.instrs().len() + 4 * p.n_outputs()
    );
    prop_assert!(p.n_slots() <= MAX_SLOTS as usize);
    prop_assert!(p.n_regs() <= p.instrs().len());
    prop_assert!(p.consts().iter().all(|c| c.is_finite()));
    let rebuilt = Program::new(
        p.n_slots() as u32,
        p.n_regs() as u32,
        p.consts().to_vec(),
        p.instrs().to_vec(),
        p.outputs().to_vec(),
    );
    prop_assert_eq!(rebuilt.as_ref(), Ok(p));
    check_lanes_agree::<4>(p, seed)
}

// ---------------------------------------------------------------------------------------------
// Random valid programs

/// What the operand fields mean (mirrors the module documentation of `tape`).
#[derive(Clone, Copy, PartialEq, Debug)]
enum Kind {
    Constant,
    Slot,
    Unary,
    Binary,
    IntPower,
}

fn kind(op: Op) -> Kind {
    match op {
        Op::Const => Kind::Constant,
        Op::Load => Kind::Slot,
        Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Pow => Kind::Binary,
        Op::PowI => Kind::IntPower,
        Op::Neg
        | Op::Sqrt
        | Op::Exp
        | Op::Log
        | Op::Sin
        | Op::Cos
        | Op::Tan
        | Op::Tanh
        | Op::Abs => Kind::Unary,
    }
}

/// Random choices from which `build` makes a valid program.
#[derive(Debug, Clone)]
struct Recipe {
    n_slots: u32,
    consts: Vec<f64>,
    /// Per instruction: op selector, operand selectors, destination selector, exponent.
    steps: Vec<(u8, u32, u32, u32, i32)>,
    extra_regs: u32,
    outputs: Vec<u32>,
}

fn build(r: &Recipe) -> (u32, u32, Vec<f64>, Vec<Instr>, Vec<u32>) {
    let mut defined: Vec<u32> = Vec::new();
    let mut instrs = Vec::new();
    for &(opsel, x, y, d, e) in &r.steps {
        let ops: Vec<Op> = Op::ALL
            .iter()
            .copied()
            .filter(|&op| match kind(op) {
                Kind::Constant => !r.consts.is_empty(),
                Kind::Slot => r.n_slots > 0,
                _ => !defined.is_empty(),
            })
            .collect();
        if ops.is_empty() {
            continue;
        }
        let op = ops[opsel as usize % ops.len()];
        let pick = |v: u32| defined[v as usize % defined.len()];
        let (a, b) = match kind(op) {
            Kind::Constant => (x % r.consts.len() as u32, 0),
            Kind::Slot => (x % r.n_slots, 0),
            Kind::Unary => (pick(x), 0),
            Kind::Binary => (pick(x), pick(y)),
            Kind::IntPower => (pick(x), e as u32),
        };
        // A new register, or overwrite one already written (register reuse, as after CSE).
        let dst = if defined.is_empty() || d % 3 != 0 {
            let reg = defined.len() as u32;
            defined.push(reg);
            reg
        } else {
            pick(d / 3)
        };
        instrs.push(Instr::new(op, dst, a, b));
    }
    let used = defined.len() as u32;
    let n_regs = used + r.extra_regs.min(instrs.len() as u32 - used);
    let outputs = if defined.is_empty() {
        Vec::new()
    } else {
        r.outputs.iter().map(|&o| defined[o as usize % defined.len()]).collect()
    };
    (r.n_slots, n_regs, r.consts.clone(), instrs, outputs)
}

fn finite_f64() -> impl Strategy<Value = f64> {
    use proptest::num::f64 as pf;
    prop_oneof![
        -10.0..10.0f64,
        (-4i32..=4).prop_map(|i| i as f64),
        Just(-0.0),
        pf::POSITIVE | pf::NEGATIVE | pf::NORMAL | pf::SUBNORMAL | pf::ZERO,
    ]
}

fn exponent() -> impl Strategy<Value = i32> {
    prop_oneof![4 => -8i32..=8, 1 => any::<i32>()]
}

fn recipe() -> impl Strategy<Value = Recipe> {
    (
        0u32..6,
        prop::collection::vec(finite_f64(), 0..5),
        prop::collection::vec((any::<u8>(), any::<u32>(), any::<u32>(), any::<u32>(), exponent()), 0..48),
        0u32..4,
        prop::collection::vec(any::<u32>(), 0..6),
    )
        .prop_map(|(n_slots, consts, steps, extra_regs, outputs)| Recipe {
            n_slots,
            consts,
            steps,
            extra_regs,
            outputs,
        })
}

fn valid_program() -> impl Strategy<Value = Program> {
    recipe().prop_map(|r| {
        let (s, n, c, i, o) = build(&r);
        Program::new(s, n, c, i, o).unwrap_or_else(|e| panic!("generator built an invalid program: {e}\n{r:?}"))
    })
}

// ---------------------------------------------------------------------------------------------
// Byte-level inputs

#[derive(Debug, Clone)]
enum Mutation {
    /// Overwrite the byte at (position mod length).
    Set(usize, u8),
    /// XOR the byte with a one-bit mask.
    Flip(usize, u8),
    /// Overwrite the 4-aligned little-endian u32 at (index mod words): header counts,
    /// instruction fields, outputs.
    Word(usize, u32),
    Truncate(usize),
    Extend(Vec<u8>),
    Insert(usize, u8),
    Remove(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(p, v)| Mutation::Set(p, v)),
        (any::<usize>(), 0u8..8).prop_map(|(p, b)| Mutation::Flip(p, 1 << b)),
        (any::<usize>(), prop_oneof![0u32..24, any::<u32>(), Just(u32::MAX), Just(MAX_SLOTS), Just(MAX_SLOTS + 1)])
            .prop_map(|(p, v)| Mutation::Word(p, v)),
        any::<usize>().prop_map(Mutation::Truncate),
        prop::collection::vec(any::<u8>(), 1..40).prop_map(Mutation::Extend),
        (any::<usize>(), any::<u8>()).prop_map(|(p, v)| Mutation::Insert(p, v)),
        any::<usize>().prop_map(Mutation::Remove),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let n = bytes.len();
    match *m {
        Mutation::Set(p, v) if n > 0 => bytes[p % n] = v,
        Mutation::Flip(p, mask) if n > 0 => bytes[p % n] ^= mask,
        Mutation::Word(p, v) if n >= 4 => {
            let at = (p % (n / 4)) * 4;
            bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
        }
        Mutation::Truncate(p) => bytes.truncate(p % (n + 1)),
        Mutation::Extend(ref more) => bytes.extend_from_slice(more),
        Mutation::Insert(p, v) => bytes.insert(p % (n + 1), v),
        Mutation::Remove(p) if n > 0 => {
            bytes.remove(p % n);
        }
        _ => {}
    }
}

/// A byte string with a valid header whose counts match its length, and a body of fields
/// that are mostly plausible: destinations mostly sequential, operands mostly registers
/// written earlier, small slot and constant indices, opcodes mostly valid, padding mostly
/// zero, with an occasional arbitrary value in every field. Such bytes get through the header
/// checks and exercise instruction validation, and a fair share of them loads.
fn structured(seed: u64) -> Vec<u8> {
    let mut rng = Rng::new(seed);
    // Per byte string, how often a field is replaced by an arbitrary value: never, 1 in 256
    // or 1 in 16.
    let noise = [0, 256, 16][rng.below(3) as usize];
    let mostly = |rng: &mut Rng, usual: u32| -> u32 {
        if noise > 0 && rng.below(noise) == 0 {
            rng.next_u64() as u32
        } else {
            usual
        }
    };
    let n_consts = if rng.below(4) == 0 { 0 } else { rng.below(4) as usize + 1 };
    let n_slots = if rng.below(4) == 0 { 0 } else { rng.below(4) as u32 + 1 };
    let n_instrs = rng.below(24) as usize;
    let consts = (0..n_consts)
        .map(|_| match rng.below(32) {
            0 => rng.next_u64(),
            1 => [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][rng.below(3) as usize].to_bits(),
            _ => rng.finite().to_bits(),
        })
        .collect();
    let mut instrs = Vec::new();
    // Registers 0..written have been written (when no noise hit a destination).
    let mut written = 0u64;
    for _ in 0..n_instrs {
        let leaves: Vec<u8> = [(0u8, n_consts > 0), (1u8, n_slots > 0)]
            .iter()
            .filter(|(_, ok)| *ok)
            .map(|(op, _)| *op)
            .collect();
        let op = if !leaves.is_empty() && (written == 0 || rng.below(4) == 0) {
            leaves[rng.below(leaves.len() as u64) as usize]
        } else {
            rng.below(Op::ALL.len() as u64) as u8
        };
        let op = mostly(&mut rng, op as u32) as u8;
        let pad = [mostly(&mut rng, 0) as u8, 0, 0];
        let earlier = rng.below(written.max(1)) as u32;
        let a = match op {
            0 => rng.below(n_consts.max(1) as u64) as u32,
            1 => rng.below(n_slots.max(1) as u64) as u32,
            _ => earlier,
        };
        let a = mostly(&mut rng, a);
        // b: a register for binary ops, an exponent for powi, zero otherwise.
        let b = match Op::from_u8(op).map(kind) {
            Some(Kind::Binary) => rng.below(written.max(1)) as u32,
            Some(Kind::IntPower) => (rng.below(17) as i32 - 8) as u32,
            _ => 0,
        };
        let b = mostly(&mut rng, b);
        // The destination: a new register, or one written before (reuse).
        let dst = if written > 0 && rng.below(4) == 0 {
            rng.below(written)
        } else {
            written += 1;
            written - 1
        };
        let dst = mostly(&mut rng, dst as u32);
        instrs.push(([op, pad[0], pad[1], pad[2]], dst, a, b));
    }
    let spare = n_instrs as u64 - written.min(n_instrs as u64);
    let extra = rng.below(spare + 1);
    let n_regs = mostly(&mut rng, (written + extra) as u32);
    let n_outputs = rng.below(5) as usize;
    let outputs = (0..n_outputs).map(|_| {
        // Sometimes the first register not written (unwritten if n_regs has spares).
        let o = if rng.below(16) == 0 { written } else { rng.below(written.max(1)) } as u32;
        mostly(&mut rng, o)
    }).collect();
    Raw { n_slots: mostly(&mut rng, n_slots), n_regs, consts, instrs, outputs }.encode()
}

// ---------------------------------------------------------------------------------------------
// Properties

proptest! {
    // 512 cases per property: the whole file runs in a few seconds in a debug build. Failures
    // are reported with their shrunk input (no regression file: the test binary runs in the
    // crate directory, where proptest cannot locate this source file).
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048), seed in any::<u64>()) {
        if let Ok(p) = Program::from_bytes(&bytes) {
            check_loaded(&bytes, &p, seed)?;
        }
    }

    #[test]
    fn bytes_behind_a_valid_header_never_panic(
        body in prop::collection::vec(any::<u8>(), 0..2048),
        counts in prop::array::uniform5(prop_oneof![0u32..8, any::<u32>()]),
        seed in any::<u64>(),
    ) {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&MAGIC);
        bytes.extend_from_slice(&VERSION.to_le_bytes());
        bytes.extend_from_slice(&0u16.to_le_bytes());
        for c in counts {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
        bytes.extend_from_slice(&body);
        if let Ok(p) = Program::from_bytes(&bytes) {
            check_loaded(&bytes, &p, seed)?;
        }
    }

    #[test]
    fn structured_bytes_never_panic(seed in any::<u64>()) {
        let bytes = structured(seed);
        if let Ok(p) = Program::from_bytes(&bytes) {
            check_loaded(&bytes, &p, seed)?;
        }
    }

    #[test]
    fn mutated_valid_programs_never_panic(
        p in valid_program(),
        muts in prop::collection::vec(mutation(), 1..6),
        seed in any::<u64>(),
    ) {
        let mut bytes = p.to_bytes();
        for m in &muts {
            apply(&mut bytes, m);
        }
        if let Ok(q) = Program::from_bytes(&bytes) {
            check_loaded(&bytes, &q, seed)?;
        }
    }

    #[test]
    fn valid_programs_round_trip(p in valid_program()) {
        let bytes = p.to_bytes();
        prop_assert_eq!(&bytes, &Raw::of(&p).encode());
        let q = Program::from_bytes(&bytes);
        prop_assert_eq!(q.as_ref(), Ok(&p));
        prop_assert_eq!(q.unwrap().to_bytes(), bytes);
    }

    #[test]
    fn valid_programs_evaluate_the_same_on_lanes_and_points(p in valid_program(), seed in any::<u64>()) {
        check_lanes_agree::<1>(&p, seed)?;
        check_lanes_agree::<2>(&p, seed.wrapping_add(1))?;
        check_lanes_agree::<8>(&p, seed.wrapping_add(2))?;
    }

    #[test]
    fn kernels_compute_the_programs_outputs_bitwise(p in valid_program(), mask in any::<u64>(), seed in any::<u64>()) {
        // Whatever slots vary, prelude + body give the program's outputs bit for bit, also
        // after the varying slots change and only the body runs again.
        let varying: Vec<bool> = (0..p.n_slots()).map(|s| mask >> (s % 64) & 1 == 1).collect();
        let k = Kernel::new(&p, &varying).unwrap();
        let mut rng = Rng::new(seed);
        let mut ws = k.lanes::<4>();
        let mut inputs = random_inputs::<4>(&p, &mut rng);
        for round in 0..2 {
            for (l, row) in inputs.iter().enumerate() {
                for (s, &v) in row.iter().enumerate() {
                    ws.regs[s][l] = v;
                }
            }
            if round == 0 {
                k.run_prelude(&mut ws);
            }
            k.run_body(&mut ws);
            let (pre, body) = k.sizes();
            prop_assert!(pre + body <= p.instrs().len());
            for (l, row) in inputs.iter().enumerate() {
                let mut want = vec![0.0; p.n_outputs()];
                p.eval_point(row, &mut want).unwrap();
                for (o, &reg) in k.outputs().iter().enumerate() {
                    prop_assert!(same(ws.regs[reg][l], want[o]), "output {} lane {}: {} vs {}", o, l, ws.regs[reg][l], want[o]);
                }
            }
            // Change only the varying slots for the second round.
            for row in inputs.iter_mut() {
                for (s, v) in row.iter_mut().enumerate() {
                    if varying[s] {
                        *v = rng.finite();
                    }
                }
            }
        }
    }

    #[test]
    fn native_kernels_compute_the_interpreters_outputs_bitwise(p in valid_program(), mask in any::<u64>(), seed in any::<u64>()) {
        // Machine code (codegen.rs) against the interpreter on the same kernel, 8 lanes:
        // prelude and body, then the body again after the varying slots change.
        let varying: Vec<bool> = (0..p.n_slots()).map(|s| mask >> (s % 64) & 1 == 1).collect();
        let interp = Kernel::new(&p, &varying).unwrap();
        let mut native = interp.clone();
        native.compile_native().map_err(|e| TestCaseError::fail(format!("codegen: {e}")))?;
        prop_assert!(native.is_native() && !interp.is_native());
        let mut rng = Rng::new(seed);
        let (mut wi, mut wn) = (interp.lanes::<8>(), native.lanes::<8>());
        let mut inputs = random_inputs::<8>(&p, &mut rng);
        for round in 0..2 {
            for (l, row) in inputs.iter().enumerate() {
                for (s, &v) in row.iter().enumerate() {
                    wi.regs[s][l] = v;
                    wn.regs[s][l] = v;
                }
            }
            if round == 0 {
                interp.run_prelude(&mut wi);
                native.run_prelude(&mut wn);
            }
            interp.run_body(&mut wi);
            native.run_body(&mut wn);
            for &reg in interp.outputs() {
                for l in 0..8 {
                    prop_assert!(same(wi.regs[reg][l], wn.regs[reg][l]), "register {} lane {}: {:e} vs {:e}\n{:?}", reg, l, wi.regs[reg][l], wn.regs[reg][l], p);
                }
            }
            for row in inputs.iter_mut() {
                for (s, v) in row.iter_mut().enumerate() {
                    if varying[s] {
                        *v = rng.finite();
                    }
                }
            }
        }
    }

    #[test]
    fn every_strict_prefix_of_a_valid_program_is_rejected(p in valid_program()) {
        let bytes = p.to_bytes();
        for n in 0..bytes.len() {
            prop_assert!(Program::from_bytes(&bytes[..n]).is_err(), "prefix of {} bytes", n);
        }
        let mut longer = bytes.clone();
        longer.push(0);
        prop_assert!(Program::from_bytes(&longer).is_err());
    }
}

// ---------------------------------------------------------------------------------------------
// The properties above only test something if the loader accepts a fair share of the
// candidate byte strings; check that it does (deterministically, for fixed seeds).

#[test]
fn fuzz_inputs_reach_the_success_path() {
    let n = 4000usize;
    let mut accepted = 0;
    let mut errors = std::collections::HashSet::new();
    for s in 0..n as u64 {
        match Program::from_bytes(&structured(s)) {
            Ok(_) => accepted += 1,
            Err(e) => {
                errors.insert(std::mem::discriminant(&e));
            }
        }
    }
    println!("structured bytes: {accepted} of {n} load; {} kinds of error among the others", errors.len());
    assert!(accepted * 4 >= n, "only {accepted} of {n} structured byte strings load");
    // The rest reach every check behind the header: with a correct magic, version, reserved
    // field and length, 12 of the 17 ProgramError variants are possible (TooLarge to
    // OutputUndefined).
    assert_eq!(errors.len(), 12, "kinds of ProgramError reached");

    // Mutations: one random word overwritten in a valid program.
    let mut rng = Rng::new(7);
    let mut loaded = 0;
    let mut changed = 0;
    for _ in 0..n {
        let r = Recipe {
            n_slots: rng.below(4) as u32 + 1,
            consts: vec![1.5, -2.0],
            steps: (0..rng.below(20) + 1)
                .map(|_| {
                    let v = rng.next_u64();
                    (v as u8, (v >> 8) as u32, (v >> 24) as u32, (v >> 40) as u32, (v % 7) as i32 - 3)
                })
                .collect(),
            extra_regs: 0,
            outputs: vec![rng.next_u64() as u32],
        };
        let (s, nr, c, i, o) = build(&r);
        let p = Program::new(s, nr, c, i, o).unwrap();
        let mut bytes = p.to_bytes();
        apply(&mut bytes, &Mutation::Word(rng.next_u64() as usize, rng.below(8) as u32));
        if let Ok(q) = Program::from_bytes(&bytes) {
            loaded += 1;
            if q != p {
                changed += 1;
            }
            assert_eq!(q.to_bytes(), bytes);
        }
    }
    println!("one-word mutations: {loaded} of {n} load, {changed} of them a different program");
    assert!(changed * 20 >= n, "only {changed} of {n} mutations give a different valid program");
}

#[test]
fn every_opcode_is_classified_and_decodes() {
    for (i, &op) in Op::ALL.iter().enumerate() {
        assert_eq!(op as u8 as usize, i, "wire order");
        assert_eq!(Op::from_u8(i as u8), Some(op));
        let _ = kind(op);
    }
    for v in Op::ALL.len()..=255 {
        assert_eq!(Op::from_u8(v as u8), None);
    }
}
