//! A [`Program`] specialized for repeated evaluation inside an integrator.
//!
//! The closed-loop tape is evaluated hundreds of times per trajectory, but most of its inputs
//! (θ, the model constants) change only when a lane takes a new sample. [`Kernel::new`]
//! rewrites a validated program, knowing which input slots vary between evaluations:
//!
//! * slots and constants become registers of one register file (no `Load`/`Const`
//!   instructions remain; constants are filled in once);
//! * instructions whose operands are all invariant move to a **prelude**, run when a lane's
//!   parameters change; the **body** holds only what depends on the varying slots;
//! * instructions whose value no output needs are dropped;
//! * body temporaries get registers by liveness, invariant values keep theirs.
//!
//! Every kernel computes bitwise the same outputs as [`Program::eval`] (the same operations
//! on the same operands in the same order; property-tested in `tests/tape_fuzz.rs`).

use std::sync::Arc;

use crate::codegen::{self, Native};
use crate::error::{Error, Result};
use crate::tape::{apply, Arity, Op, Program};

/// A kernel instruction: `regs[dst] = op(regs[a], regs[b])`; `b` is the exponent of `PowI`
/// (and unused by other unary ops).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct KInstr {
    pub(crate) op: Op,
    pub(crate) dst: u32,
    pub(crate) a: u32,
    pub(crate) b: u32,
}

/// A program rewritten into prelude and body over one register file (see module docs).
#[derive(Debug, Clone)]
pub struct Kernel {
    n_slots: usize,
    n_regs: usize,
    /// Registers holding constants, with their values.
    consts: Vec<(u32, f64)>,
    prelude: Vec<KInstr>,
    body: Vec<KInstr>,
    outputs: Vec<usize>,
    /// Machine code for prelude and body on [`codegen::LANES`] lanes, once compiled.
    native: Option<Arc<Native>>,
}

/// The register file of a [`Kernel`] over `L` lanes. Registers `0..n_slots` are the input
/// slots: write inputs there, then read outputs at [`Kernel::outputs`].
#[derive(Debug, Clone)]
pub struct KernelLanes<const L: usize> {
    pub regs: Vec<[f64; L]>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Val {
    Slot(u32),
    Const(u32),
    Tmp(usize),
}

struct Tmp {
    op: Op,
    a: Val,
    b: Val, // for unary ops a copy of `a`
    imm: u32,
    invariant: bool,
}

/// −(x·y) → (−x)·y and −(x/y) → (−x)/y or x/(−y) where x (or y) is invariant and the product
/// has no other use: the negation moves to the prelude. Exact: IEEE multiplication and
/// division are sign-symmetric, so the result is bitwise the same. (sympy writes −E/(R·T) as
/// −1·E·(R·T)⁻¹, so every Arrhenius exponent carries such a negation.)
fn fold_negations(tmps: &mut Vec<Tmp>, out_vals: &mut [Val], varying: &[bool]) {
    let mut uses = vec![0usize; tmps.len()];
    for t in tmps.iter() {
        for v in [t.a, t.b] {
            if let Val::Tmp(u) = v {
                uses[u] += 1;
            }
        }
    }
    for v in out_vals.iter() {
        if let Val::Tmp(u) = v {
            uses[*u] += 2; // an output is never folded away
        }
    }
    let is_inv = |v: Val, tmps: &[Tmp]| match v {
        Val::Tmp(t) => tmps[t].invariant,
        Val::Const(_) => true,
        Val::Slot(s) => !varying[s as usize],
    };
    let mut alias: Vec<Option<usize>> = vec![None; tmps.len()];
    for t in 0..tmps.len() {
        if tmps[t].op != Op::Neg || tmps[t].invariant {
            continue;
        }
        let Val::Tmp(u) = tmps[t].a else { continue };
        // Count a unary op's duplicated operand once.
        if !(matches!(tmps[u].op, Op::Mul | Op::Div) && uses[u] == 2 && !tmps[u].invariant) {
            continue;
        }
        let (a, b) = (tmps[u].a, tmps[u].b);
        let target = if is_inv(a, tmps) {
            0
        } else if is_inv(b, tmps) {
            1
        } else {
            continue;
        };
        let x = if target == 0 { a } else { b };
        tmps.push(Tmp { op: Op::Neg, a: x, b: x, imm: 0, invariant: true });
        let w = Val::Tmp(tmps.len() - 1);
        if target == 0 {
            tmps[u].a = w;
        } else {
            tmps[u].b = w;
        }
        alias.push(None);
        alias[t] = Some(u);
    }
    let resolve = |v: Val| match v {
        Val::Tmp(t) => Val::Tmp(alias.get(t).copied().flatten().unwrap_or(t)),
        other => other,
    };
    for t in tmps.iter_mut() {
        t.a = resolve(t.a);
        t.b = resolve(t.b);
    }
    for v in out_vals.iter_mut() {
        *v = resolve(*v);
    }
}

impl Kernel {
    /// Rewrites `program`; `varying[s]` says whether slot `s` changes between evaluations.
    pub fn new(program: &Program, varying: &[bool]) -> Result<Kernel> {
        let n_slots = program.n_slots();
        if varying.len() != n_slots {
            return Err(Error::input(format!(
                "varying must have one entry per slot ({n_slots}), got {}",
                varying.len()
            )));
        }
        // 1. Values in SSA form, following the program's register reuse.
        let mut reg_val = vec![Val::Const(0); program.n_regs()];
        let mut tmps: Vec<Tmp> = Vec::with_capacity(program.instrs().len());
        let invariant = |v: Val, tmps: &[Tmp]| match v {
            Val::Slot(s) => !varying[s as usize],
            Val::Const(_) => true,
            Val::Tmp(t) => tmps[t].invariant,
        };
        for ins in program.instrs() {
            let v = match ins.op.arity() {
                Arity::Slot => Val::Slot(ins.a),
                Arity::Constant => Val::Const(ins.a),
                arity => {
                    let a = reg_val[ins.a as usize];
                    let (b, imm) = match arity {
                        Arity::Binary => (reg_val[ins.b as usize], 0),
                        _ => (a, ins.b),
                    };
                    let inv = invariant(a, &tmps) && invariant(b, &tmps);
                    tmps.push(Tmp {
                        op: ins.op,
                        a,
                        b,
                        imm,
                        invariant: inv,
                    });
                    Val::Tmp(tmps.len() - 1)
                }
            };
            reg_val[ins.dst as usize] = v;
        }
        let mut out_vals: Vec<Val> = program.outputs().iter().map(|&r| reg_val[r as usize]).collect();
        fold_negations(&mut tmps, &mut out_vals, varying);
        // 2. Which temporaries are needed: everything reachable from the outputs. (A worklist,
        // not one backward sweep: the negations `fold_negations` appends at the end are read
        // by earlier temporaries.)
        let mut needed = vec![false; tmps.len()];
        let mut work: Vec<usize> = out_vals
            .iter()
            .filter_map(|v| if let Val::Tmp(t) = v { Some(*t) } else { None })
            .collect();
        while let Some(t) = work.pop() {
            if std::mem::replace(&mut needed[t], true) {
                continue;
            }
            for v in [tmps[t].a, tmps[t].b] {
                if let Val::Tmp(u) = v {
                    if !needed[u] {
                        work.push(u);
                    }
                }
            }
        }
        // 3. Registers: slots, used constants, invariant temporaries, then body temporaries.
        let mut const_reg = vec![u32::MAX; program.consts().len()];
        let mut consts = Vec::new();
        let mut next = n_slots as u32;
        let mut use_const = |c: u32, consts: &mut Vec<(u32, f64)>, next: &mut u32| {
            if const_reg[c as usize] == u32::MAX {
                const_reg[c as usize] = *next;
                consts.push((*next, program.consts()[c as usize]));
                *next += 1;
            }
            const_reg[c as usize]
        };
        let mut tmp_reg = vec![u32::MAX; tmps.len()];
        for (t, tmp) in tmps.iter().enumerate() {
            if !needed[t] {
                continue;
            }
            for v in [tmp.a, tmp.b] {
                if let Val::Const(c) = v {
                    use_const(c, &mut consts, &mut next);
                }
            }
            if tmp.invariant {
                tmp_reg[t] = next;
                next += 1;
            }
        }
        for v in &out_vals {
            if let Val::Const(c) = v {
                use_const(*c, &mut consts, &mut next);
            }
        }
        // Body temporaries: reuse a register after the last read of its value.
        let body_ids: Vec<usize> = (0..tmps.len()).filter(|&t| needed[t] && !tmps[t].invariant).collect();
        // last_use[t] = position of the last body instruction reading t (usize::MAX: an output).
        let mut last_use = vec![0usize; tmps.len()];
        let mut def_pos = vec![0usize; tmps.len()];
        for (pos, &t) in body_ids.iter().enumerate() {
            def_pos[t] = pos;
            for v in [tmps[t].a, tmps[t].b] {
                if let Val::Tmp(u) = v {
                    last_use[u] = pos;
                }
            }
        }
        for v in &out_vals {
            if let Val::Tmp(u) = v {
                last_use[*u] = usize::MAX;
            }
        }
        let mut free: Vec<u32> = Vec::new();
        let mut dying: Vec<Vec<usize>> = vec![Vec::new(); body_ids.len()];
        for &t in &body_ids {
            if last_use[t] != usize::MAX && last_use[t] > def_pos[t] {
                dying[last_use[t]].push(t);
            }
        }
        let reg_of = |v: Val, tmp_reg: &[u32]| -> u32 {
            match v {
                Val::Slot(s) => s,
                Val::Const(c) => const_reg[c as usize],
                Val::Tmp(t) => tmp_reg[t],
            }
        };
        let mut body = Vec::with_capacity(body_ids.len());
        for (pos, &t) in body_ids.iter().enumerate() {
            let tmp = &tmps[t];
            let a = reg_of(tmp.a, &tmp_reg);
            let b = if tmp.op.arity() == Arity::Binary { reg_of(tmp.b, &tmp_reg) } else { tmp.imm };
            for &d in &dying[pos] {
                free.push(tmp_reg[d]);
            }
            let dst = match free.iter().enumerate().min_by_key(|(_, r)| **r) {
                Some((i, _)) => free.swap_remove(i),
                None => {
                    next += 1;
                    next - 1
                }
            };
            tmp_reg[t] = dst;
            body.push(KInstr { op: tmp.op, dst, a, b });
        }
        let prelude = (0..tmps.len())
            .filter(|&t| needed[t] && tmps[t].invariant)
            .map(|t| {
                let tmp = &tmps[t];
                let a = reg_of(tmp.a, &tmp_reg);
                let b = if tmp.op.arity() == Arity::Binary { reg_of(tmp.b, &tmp_reg) } else { tmp.imm };
                KInstr { op: tmp.op, dst: tmp_reg[t], a, b }
            })
            .collect();
        let outputs = out_vals.iter().map(|&v| reg_of(v, &tmp_reg) as usize).collect();
        let k = Kernel {
            n_slots,
            n_regs: next as usize,
            consts,
            prelude,
            body,
            outputs,
            native: None,
        };
        k.check()?;
        Ok(k)
    }

    /// Proves the index invariants that `exec` relies on.
    fn check(&self) -> Result<()> {
        let n = self.n_regs as u32;
        let bad = |i: &KInstr| i.dst >= n || i.a >= n || (i.op.arity() == Arity::Binary && i.b >= n);
        if self.prelude.iter().chain(&self.body).any(bad)
            || self.outputs.iter().any(|&o| o >= self.n_regs)
            || self.consts.iter().any(|&(r, _)| r >= n)
        {
            return Err(Error::input("internal error: kernel register out of range"));
        }
        Ok(())
    }

    /// A register file with the constants filled in and the slots zero.
    pub fn lanes<const L: usize>(&self) -> KernelLanes<L> {
        let mut regs = vec![[0.0; L]; self.n_regs];
        for &(r, v) in &self.consts {
            regs[r as usize] = [v; L];
        }
        KernelLanes { regs }
    }

    /// Compiles prelude and body to machine code (see [`crate::codegen`]); afterwards both
    /// run it whenever they are called on [`codegen::LANES`] lanes, with bitwise the
    /// interpreter's results. On error (the reason is returned) the kernel keeps interpreting.
    pub fn compile_native(&mut self) -> std::result::Result<(), String> {
        let native = codegen::compile(self.n_regs, &self.prelude, &self.body, &self.outputs)?;
        self.native = Some(Arc::new(native));
        Ok(())
    }

    /// Whether prelude and body run as machine code on [`codegen::LANES`] lanes.
    pub fn is_native(&self) -> bool {
        self.native.is_some()
    }

    /// The same kernel without its machine code (always interpreted).
    pub fn interpreted(&self) -> Kernel {
        Kernel { native: None, ..self.clone() }
    }

    /// Recomputes the invariant values; call after changing any non-varying slot.
    #[inline(always)]
    pub fn run_prelude<const L: usize>(&self, ws: &mut KernelLanes<L>) {
        if !self.run_native(ws, Native::prelude) {
            exec(&self.prelude, &mut ws.regs, self.n_regs);
        }
    }

    /// Evaluates the body: outputs are then at `ws.regs[self.outputs()[i]]`.
    #[inline(always)]
    pub fn run_body<const L: usize>(&self, ws: &mut KernelLanes<L>) {
        if !self.run_native(ws, Native::body) {
            exec(&self.body, &mut ws.regs, self.n_regs);
        }
    }

    /// Runs `code` (the compiled prelude or body) on `ws` when there is machine code and `L`
    /// is [`codegen::LANES`]; false (nothing done) otherwise.
    #[inline(always)]
    fn run_native<const L: usize>(&self, ws: &mut KernelLanes<L>, code: unsafe fn(&Native, &mut [[f64; codegen::LANES]])) -> bool {
        let Some(native) = self.native.as_deref() else {
            return false;
        };
        if L != codegen::LANES {
            return false;
        }
        if ws.regs.len() < self.n_regs {
            ws.regs.resize(self.n_regs, [0.0; L]);
        }
        // SAFETY: L == codegen::LANES, so [f64; L] and [f64; LANES] are the same type; the
        // register file has at least the n_regs registers the code was compiled for.
        unsafe {
            let regs = std::slice::from_raw_parts_mut(ws.regs.as_mut_ptr() as *mut [f64; codegen::LANES], ws.regs.len());
            code(native, regs);
        }
        true
    }

    /// Register index of each output.
    pub fn outputs(&self) -> &[usize] {
        &self.outputs
    }
    pub fn n_slots(&self) -> usize {
        self.n_slots
    }
    /// Instructions in the prelude and in the body.
    pub fn sizes(&self) -> (usize, usize) {
        (self.prelude.len(), self.body.len())
    }
}

#[inline(always)]
fn exec<const L: usize>(code: &[KInstr], regs: &mut Vec<[f64; L]>, n_regs: usize) {
    if regs.len() < n_regs {
        regs.resize(n_regs, [0.0; L]);
    }
    let regs = &mut regs[..];
    for ins in code {
        // SAFETY: `Kernel::check` proved dst, a (and b for binary ops) < n_regs ≤ regs.len();
        // a kernel is immutable after construction.
        unsafe {
            let a = regs.get_unchecked(ins.a as usize);
            let out = if ins.op.arity() == Arity::Binary {
                apply(ins.op, a, regs.get_unchecked(ins.b as usize), 0)
            } else {
                apply(ins.op, a, &[0.0; L], ins.b)
            };
            *regs.get_unchecked_mut(ins.dst as usize) = out;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tape::Instr;

    #[test]
    fn a_folded_negation_keeps_its_operand() {
        // Found by the property test: −((c + c)·(x + x)) folds to (−(c + c))·(x + x); the
        // appended negation reads c + c, which must stay in the prelude.
        let p = Program::new(
            2,
            5,
            vec![0.5],
            vec![
                Instr::new(Op::Load, 0, 1, 0),
                Instr::new(Op::Const, 1, 0, 0),
                Instr::new(Op::Add, 0, 0, 0),
                Instr::new(Op::Add, 2, 1, 1),
                Instr::new(Op::Mul, 3, 2, 0),
                Instr::new(Op::Neg, 4, 3, 0),
                Instr::new(Op::Add, 3, 4, 4),
            ],
            vec![3],
        )
        .unwrap();
        let k = Kernel::new(&p, &[false, true]).unwrap();
        let mut ws = k.lanes::<1>();
        ws.regs[1] = [3.0];
        k.run_prelude(&mut ws);
        k.run_body(&mut ws);
        let mut want = [0.0];
        p.eval_point(&[0.0, 3.0], &mut want).unwrap();
        assert_eq!(ws.regs[k.outputs()[0]][0].to_bits(), want[0].to_bits());
        assert_eq!(want[0], -12.0);
    }

    #[test]
    fn hoists_invariants_and_matches_the_program() {
        // out0 = exp(-c0 / x0) * p ; out1 = p * 2 (invariant) ; out2 = x0 (a slot).
        let p = Program::new(
            2,
            5,
            vec![3.0, 2.0],
            vec![
                Instr::new(Op::Const, 0, 0, 0),
                Instr::new(Op::Load, 1, 0, 0),
                Instr::new(Op::Div, 2, 0, 1),
                Instr::new(Op::Neg, 2, 2, 0),
                Instr::new(Op::Exp, 2, 2, 0),
                Instr::new(Op::Load, 3, 1, 0),
                Instr::new(Op::Mul, 0, 2, 3),
                Instr::new(Op::Const, 4, 1, 0),
                Instr::new(Op::Mul, 4, 3, 4),
                Instr::new(Op::Sqrt, 2, 4, 0), // dead
            ],
            vec![0, 4, 1],
        )
        .unwrap();
        let k = Kernel::new(&p, &[true, false]).unwrap();
        // prelude: p*2 and −c0 ; body: (−c0)/x0 (the negation folded), exp, mul.
        assert_eq!(k.sizes(), (2, 3));
        let mut ws = k.lanes::<2>();
        ws.regs[0] = [0.5, 2.0];
        ws.regs[1] = [1.5, -1.0];
        k.run_prelude(&mut ws);
        k.run_body(&mut ws);
        for l in 0..2 {
            let mut out = [0.0; 3];
            p.eval_point(&[ws.regs[0][l], ws.regs[1][l]], &mut out).unwrap();
            for (i, &o) in k.outputs().iter().enumerate() {
                assert_eq!(ws.regs[o][l].to_bits(), out[i].to_bits());
            }
        }
    }
}
