//! The tape: a validated straight-line register program, evaluated over many lanes at once.
//!
//! Python's `robustiol.compile` turns sympy expressions (after `sympy.cse`) into a tape; the
//! engine evaluates it for `L` trajectories per pass (structure of arrays: every register holds
//! `L` values), so that instruction dispatch is paid once per instruction per batch.
//!
//! # Byte format (version 1, little-endian)
//!
//! ```text
//! header   28 bytes  magic b"RBTP", version u16 = 1, reserved u16 = 0,
//!                    n_slots u32, n_regs u32, n_consts u32, n_instrs u32, n_outputs u32
//! consts   n_consts × f64          (finite)
//! instrs   n_instrs × 16 bytes     op u8, 3 zero bytes, dst u32, a u32, b u32
//! outputs  n_outputs × u32         register holding each output
//! ```
//!
//! Operands by opcode: `Const` reads constant `a`; `Load` reads input slot `a`; unary ops read
//! register `a`; binary ops read registers `a` and `b`; `PowI` reads register `a` and takes `b`
//! as an `i32` exponent. Unused operand fields must be zero, so every program has exactly one
//! encoding and [`Program::to_bytes`] reproduces its input byte for byte.
//!
//! Loading checks every opcode, every register, slot and constant index, that no register is
//! read before it is written, and that every output is written. A program that loads can be
//! evaluated without any further check; arbitrary bytes give an error, never a panic
//! (property-tested in `tests/tape_fuzz.rs`).

use crate::error::ProgramError;
use crate::math;

/// Magic number at the start of every tape.
pub const MAGIC: [u8; 4] = *b"RBTP";
/// The tape format version this engine reads and writes.
pub const VERSION: u16 = 1;
/// Size of the fixed header in bytes.
pub const HEADER_BYTES: usize = 28;
/// Size of one encoded instruction in bytes.
pub const INSTR_BYTES: usize = 16;
/// Upper bounds that keep a hostile header from requesting absurd allocations.
pub const MAX_SLOTS: u32 = 1 << 20;
pub const MAX_REGS: u32 = 1 << 22;

/// An operation of the tape. The numeric values are the wire encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Op {
    Const = 0,
    Load = 1,
    Add = 2,
    Sub = 3,
    Mul = 4,
    Div = 5,
    Neg = 6,
    PowI = 7,
    Pow = 8,
    Sqrt = 9,
    Exp = 10,
    Log = 11,
    Sin = 12,
    Cos = 13,
    Tan = 14,
    Tanh = 15,
    Abs = 16,
}

/// What the operand fields `a`, `b` of an instruction mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Arity {
    Constant,
    Slot,
    Unary,
    Binary,
    IntPower,
}

impl Op {
    /// All opcodes, in wire order.
    pub const ALL: [Op; 17] = [
        Op::Const,
        Op::Load,
        Op::Add,
        Op::Sub,
        Op::Mul,
        Op::Div,
        Op::Neg,
        Op::PowI,
        Op::Pow,
        Op::Sqrt,
        Op::Exp,
        Op::Log,
        Op::Sin,
        Op::Cos,
        Op::Tan,
        Op::Tanh,
        Op::Abs,
    ];

    /// Decodes a wire opcode.
    pub fn from_u8(op: u8) -> Option<Op> {
        Op::ALL.get(op as usize).copied()
    }

    /// The name Python's compiler uses for this opcode.
    pub fn name(self) -> &'static str {
        match self {
            Op::Const => "const",
            Op::Load => "load",
            Op::Add => "add",
            Op::Sub => "sub",
            Op::Mul => "mul",
            Op::Div => "div",
            Op::Neg => "neg",
            Op::PowI => "powi",
            Op::Pow => "pow",
            Op::Sqrt => "sqrt",
            Op::Exp => "exp",
            Op::Log => "log",
            Op::Sin => "sin",
            Op::Cos => "cos",
            Op::Tan => "tan",
            Op::Tanh => "tanh",
            Op::Abs => "abs",
        }
    }

    pub(crate) fn arity(self) -> Arity {
        match self {
            Op::Const => Arity::Constant,
            Op::Load => Arity::Slot,
            Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Pow => Arity::Binary,
            Op::PowI => Arity::IntPower,
            Op::Neg
            | Op::Sqrt
            | Op::Exp
            | Op::Log
            | Op::Sin
            | Op::Cos
            | Op::Tan
            | Op::Tanh
            | Op::Abs => Arity::Unary,
        }
    }
}

/// One instruction: `regs[dst] = op(a, b)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Instr {
    pub op: Op,
    pub dst: u32,
    pub a: u32,
    pub b: u32,
}

impl Instr {
    pub fn new(op: Op, dst: u32, a: u32, b: u32) -> Self {
        Instr { op, dst, a, b }
    }
}

/// A validated tape program. Only constructible through [`Program::new`] and
/// [`Program::from_bytes`], both of which validate, so every index inside is in range.
#[derive(Debug, Clone, PartialEq)]
pub struct Program {
    n_slots: u32,
    n_regs: u32,
    consts: Vec<f64>,
    instrs: Vec<Instr>,
    outputs: Vec<u32>,
}

/// Registers and input slots for evaluating a [`Program`] over `L` lanes.
#[derive(Debug, Clone)]
pub struct Lanes<const L: usize> {
    /// Input slots, `slots[s][lane]`.
    pub slots: Vec<[f64; L]>,
    /// Registers, `regs[r][lane]`; outputs are read from here after [`Program::eval`].
    pub regs: Vec<[f64; L]>,
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    // The caller has checked the total length, so these reads are in bounds.
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        out.copy_from_slice(&self.bytes[self.pos..self.pos + N]);
        self.pos += N;
        out
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take::<4>())
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take::<2>())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take::<8>())
    }
}

impl Program {
    /// Builds and validates a program from its parts.
    pub fn new(
        n_slots: u32,
        n_regs: u32,
        consts: Vec<f64>,
        instrs: Vec<Instr>,
        outputs: Vec<u32>,
    ) -> Result<Program, ProgramError> {
        let p = Program {
            n_slots,
            n_regs,
            consts,
            instrs,
            outputs,
        };
        p.validate()?;
        Ok(p)
    }

    /// Parses and validates the byte format described in the module documentation.
    pub fn from_bytes(bytes: &[u8]) -> Result<Program, ProgramError> {
        if bytes.len() < HEADER_BYTES {
            return Err(ProgramError::TooShort {
                got: bytes.len(),
                need: HEADER_BYTES,
            });
        }
        let mut rd = Reader { bytes, pos: 0 };
        if rd.take::<4>() != MAGIC {
            return Err(ProgramError::BadMagic);
        }
        let version = rd.u16();
        if version != VERSION {
            return Err(ProgramError::Version(version, VERSION));
        }
        let reserved = rd.u16();
        if reserved != 0 {
            return Err(ProgramError::Reserved(reserved));
        }
        let n_slots = rd.u32();
        let n_regs = rd.u32();
        let n_consts = rd.u32();
        let n_instrs = rd.u32();
        let n_outputs = rd.u32();
        // All in u64: no overflow for any header.
        let need = HEADER_BYTES as u64
            + 8 * n_consts as u64
            + INSTR_BYTES as u64 * n_instrs as u64
            + 4 * n_outputs as u64;
        if need != bytes.len() as u64 {
            return Err(ProgramError::Length {
                got: bytes.len(),
                need: usize::try_from(need).unwrap_or(usize::MAX),
            });
        }
        // Sizes are now bounded by the length of `bytes`; n_slots and n_regs are not, so they
        // are checked in `validate` before anything is allocated from them.
        let consts: Vec<f64> = (0..n_consts).map(|_| rd.f64()).collect();
        let mut instrs = Vec::with_capacity(n_instrs as usize);
        for at in 0..n_instrs as usize {
            let head = rd.take::<4>();
            let op = Op::from_u8(head[0]).ok_or(ProgramError::UnknownOpcode { at, op: head[0] })?;
            if head[1..] != [0, 0, 0] {
                return Err(ProgramError::Padding { at });
            }
            let dst = rd.u32();
            let a = rd.u32();
            let b = rd.u32();
            instrs.push(Instr { op, dst, a, b });
        }
        let outputs: Vec<u32> = (0..n_outputs).map(|_| rd.u32()).collect();
        Program::new(n_slots, n_regs, consts, instrs, outputs)
    }

    fn validate(&self) -> Result<(), ProgramError> {
        if self.n_slots > MAX_SLOTS {
            return Err(ProgramError::TooLarge {
                what: "n_slots",
                value: self.n_slots as u64,
                limit: MAX_SLOTS as u64,
            });
        }
        // A register that no instruction writes is useless, so n_regs ≤ n_instrs.
        let reg_limit = (self.instrs.len() as u64).min(MAX_REGS as u64);
        if self.n_regs as u64 > reg_limit {
            return Err(ProgramError::TooLarge {
                what: "n_regs",
                value: self.n_regs as u64,
                limit: reg_limit,
            });
        }
        for (index, &value) in self.consts.iter().enumerate() {
            if !value.is_finite() {
                return Err(ProgramError::NonFiniteConstant { index, value });
            }
        }
        let n_regs = self.n_regs;
        let n_consts = self.consts.len() as u32;
        let mut defined = vec![false; n_regs as usize];
        let read = |defined: &[bool], at: usize, reg: u32| -> Result<(), ProgramError> {
            if reg >= n_regs {
                return Err(ProgramError::RegOutOfRange { at, reg, n_regs });
            }
            if !defined[reg as usize] {
                return Err(ProgramError::Undefined { at, reg });
            }
            Ok(())
        };
        let unused = |at: usize, value: u32| -> Result<(), ProgramError> {
            if value != 0 {
                return Err(ProgramError::UnusedOperand { at, value });
            }
            Ok(())
        };
        for (at, ins) in self.instrs.iter().enumerate() {
            match ins.op.arity() {
                Arity::Constant => {
                    if ins.a >= n_consts {
                        return Err(ProgramError::ConstOutOfRange {
                            at,
                            index: ins.a,
                            n_consts,
                        });
                    }
                    unused(at, ins.b)?;
                }
                Arity::Slot => {
                    if ins.a >= self.n_slots {
                        return Err(ProgramError::SlotOutOfRange {
                            at,
                            slot: ins.a,
                            n_slots: self.n_slots,
                        });
                    }
                    unused(at, ins.b)?;
                }
                Arity::Unary => {
                    read(&defined, at, ins.a)?;
                    unused(at, ins.b)?;
                }
                Arity::IntPower => read(&defined, at, ins.a)?,
                Arity::Binary => {
                    read(&defined, at, ins.a)?;
                    read(&defined, at, ins.b)?;
                }
            }
            if ins.dst >= n_regs {
                return Err(ProgramError::DstOutOfRange {
                    at,
                    reg: ins.dst,
                    n_regs,
                });
            }
            defined[ins.dst as usize] = true;
        }
        for (index, &reg) in self.outputs.iter().enumerate() {
            if reg >= n_regs {
                return Err(ProgramError::OutputOutOfRange { index, reg, n_regs });
            }
            if !defined[reg as usize] {
                return Err(ProgramError::OutputUndefined { index, reg });
            }
        }
        Ok(())
    }

    /// The canonical encoding; `Program::from_bytes(&p.to_bytes()) == p` and, for bytes that
    /// load, `Program::from_bytes(b)?.to_bytes() == b`.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(
            HEADER_BYTES
                + 8 * self.consts.len()
                + INSTR_BYTES * self.instrs.len()
                + 4 * self.outputs.len(),
        );
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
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
        for ins in &self.instrs {
            out.extend_from_slice(&[ins.op as u8, 0, 0, 0]);
            out.extend_from_slice(&ins.dst.to_le_bytes());
            out.extend_from_slice(&ins.a.to_le_bytes());
            out.extend_from_slice(&ins.b.to_le_bytes());
        }
        for o in &self.outputs {
            out.extend_from_slice(&o.to_le_bytes());
        }
        out
    }

    pub fn n_slots(&self) -> usize {
        self.n_slots as usize
    }
    pub fn n_regs(&self) -> usize {
        self.n_regs as usize
    }
    pub fn n_outputs(&self) -> usize {
        self.outputs.len()
    }
    pub fn outputs(&self) -> &[u32] {
        &self.outputs
    }
    pub fn instrs(&self) -> &[Instr] {
        &self.instrs
    }
    pub fn consts(&self) -> &[f64] {
        &self.consts
    }

    /// Zeroed slots and registers sized for this program.
    pub fn lanes<const L: usize>(&self) -> Lanes<L> {
        Lanes {
            slots: vec![[0.0; L]; self.n_slots as usize],
            regs: vec![[0.0; L]; self.n_regs as usize],
        }
    }

    /// Evaluates the program on all `L` lanes of `ws`. Output `i` is then in
    /// `ws.regs[self.outputs()[i]]`. A workspace of the wrong size is resized first.
    pub fn eval<const L: usize>(&self, ws: &mut Lanes<L>) {
        if ws.slots.len() < self.n_slots as usize {
            ws.slots.resize(self.n_slots as usize, [0.0; L]);
        }
        if ws.regs.len() < self.n_regs as usize {
            ws.regs.resize(self.n_regs as usize, [0.0; L]);
        }
        let slots = &ws.slots[..];
        let regs = &mut ws.regs[..];
        for ins in &self.instrs {
            let (a, b) = (ins.a as usize, ins.b as usize);
            // SAFETY (all `get_unchecked` below): `validate` proved dst, and a/b for the
            // arities that read registers, < n_regs ≤ regs.len(); slot a < n_slots ≤
            // slots.len(); constant a < consts.len(). `Program` is immutable after validation.
            let out: [f64; L] = unsafe {
                match ins.op.arity() {
                    Arity::Constant => [*self.consts.get_unchecked(a); L],
                    Arity::Slot => *slots.get_unchecked(a),
                    Arity::Unary | Arity::IntPower => apply(ins.op, regs.get_unchecked(a), &[0.0; L], ins.b),
                    Arity::Binary => apply(ins.op, regs.get_unchecked(a), regs.get_unchecked(b), 0),
                }
            };
            // SAFETY: dst < n_regs ≤ regs.len(), see above.
            unsafe { *regs.get_unchecked_mut(ins.dst as usize) = out };
        }
    }

    /// Evaluates the program at `n_points` points: `inputs` is n_points × n_slots row-major,
    /// `out` n_points × n_outputs. Points go through the lane evaluator 8 at a time.
    pub fn eval_batch(&self, inputs: &[f64], n_points: usize, out: &mut [f64]) -> crate::Result<()> {
        const L: usize = 8;
        let (ns, no) = (self.n_slots(), self.n_outputs());
        if inputs.len() != n_points * ns || out.len() != n_points * no {
            return Err(crate::Error::input(format!(
                "inputs must be {n_points} × {ns} and outputs {n_points} × {no}, got {} and {} entries",
                inputs.len(),
                out.len()
            )));
        }
        let mut ws = self.lanes::<L>();
        for start in (0..n_points).step_by(L) {
            let count = L.min(n_points - start);
            for l in 0..count {
                let row = &inputs[(start + l) * ns..(start + l + 1) * ns];
                for (s, &v) in ws.slots.iter_mut().zip(row) {
                    s[l] = v;
                }
            }
            self.eval(&mut ws);
            for l in 0..count {
                let row = &mut out[(start + l) * no..(start + l + 1) * no];
                for (o, &r) in row.iter_mut().zip(&self.outputs) {
                    *o = ws.regs[r as usize][l];
                }
            }
        }
        Ok(())
    }

    /// Evaluates the program at one point: `inputs` (length `n_slots`) → `out` (length
    /// `n_outputs`).
    pub fn eval_point(&self, inputs: &[f64], out: &mut [f64]) -> crate::Result<()> {
        if inputs.len() != self.n_slots() || out.len() != self.n_outputs() {
            return Err(crate::Error::input(format!(
                "program takes {} inputs and gives {} outputs, got {} and {}",
                self.n_slots(),
                self.n_outputs(),
                inputs.len(),
                out.len()
            )));
        }
        let mut ws = self.lanes::<1>();
        for (s, &v) in ws.slots.iter_mut().zip(inputs) {
            s[0] = v;
        }
        self.eval(&mut ws);
        for (o, &r) in out.iter_mut().zip(&self.outputs) {
            *o = ws.regs[r as usize][0];
        }
        Ok(())
    }
}

/// One arithmetic instruction on `L` lanes: `op(a, b)`, or `op(a)` for unary ops; `imm` is
/// the exponent of `PowI`. `Const` and `Load` are not arithmetic and give zeros.
#[inline(always)]
pub(crate) fn apply<const L: usize>(op: Op, a: &[f64; L], b: &[f64; L], imm: u32) -> [f64; L] {
    match op {
        Op::Add => map2(a, b, |x, y| x + y),
        Op::Sub => map2(a, b, |x, y| x - y),
        Op::Mul => map2(a, b, |x, y| x * y),
        Op::Div => map2(a, b, |x, y| x / y),
        Op::Pow => math::pow_lanes(a, b),
        Op::PowI => math::powi_lanes(a, imm as i32),
        Op::Neg => map1(a, |x| -x),
        Op::Sqrt => map1(a, f64::sqrt),
        Op::Exp => math::exp_lanes(a),
        Op::Log => math::ln_lanes(a),
        Op::Sin => math::sin_lanes(a),
        Op::Cos => math::cos_lanes(a),
        Op::Tan => math::tan_lanes(a),
        Op::Tanh => math::tanh_lanes(a),
        Op::Abs => map1(a, f64::abs),
        Op::Const | Op::Load => [0.0; L],
    }
}

#[inline(always)]
fn map1<const L: usize>(a: &[f64; L], f: impl Fn(f64) -> f64) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = f(a[l]);
    }
    out
}

#[inline(always)]
fn map2<const L: usize>(a: &[f64; L], b: &[f64; L], f: impl Fn(f64, f64) -> f64) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = f(a[l], b[l]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Program {
        // out0 = exp(x0) * c0 + x1 ; out1 = x1^-2
        Program::new(
            2,
            4,
            vec![2.5],
            vec![
                Instr::new(Op::Load, 0, 0, 0),
                Instr::new(Op::Exp, 1, 0, 0),
                Instr::new(Op::Const, 2, 0, 0),
                Instr::new(Op::Mul, 1, 1, 2),
                Instr::new(Op::Load, 3, 1, 0),
                Instr::new(Op::Add, 0, 1, 3),
                Instr::new(Op::PowI, 2, 3, (-2i32) as u32),
            ],
            vec![0, 2],
        )
        .unwrap()
    }

    #[test]
    fn evaluates_known_values_and_reuses_registers() {
        let p = sample();
        let mut out = [0.0; 2];
        p.eval_point(&[0.5, 4.0], &mut out).unwrap();
        assert!((out[0] - (0.5f64.exp() * 2.5 + 4.0)).abs() < 1e-15);
        assert_eq!(out[1], 1.0 / 16.0);
    }

    #[test]
    fn lanes_agree_with_points() {
        let p = sample();
        let mut ws = p.lanes::<4>();
        let xs = [[-1.0, 0.0, 1.0, 2.0], [3.0, -2.0, 0.25, 7.0]];
        ws.slots[0] = xs[0];
        ws.slots[1] = xs[1];
        p.eval(&mut ws);
        for l in 0..4 {
            let mut out = [0.0; 2];
            p.eval_point(&[xs[0][l], xs[1][l]], &mut out).unwrap();
            assert_eq!(out[0].to_bits(), ws.regs[0][l].to_bits());
            assert_eq!(out[1].to_bits(), ws.regs[2][l].to_bits());
        }
    }

    #[test]
    fn bytes_round_trip() {
        let p = sample();
        let b = p.to_bytes();
        let q = Program::from_bytes(&b).unwrap();
        assert_eq!(p, q);
        assert_eq!(q.to_bytes(), b);
    }

    #[test]
    fn rejects_read_before_write() {
        let e = Program::new(1, 1, vec![], vec![Instr::new(Op::Add, 0, 0, 0)], vec![0]);
        assert_eq!(e, Err(ProgramError::Undefined { at: 0, reg: 0 }));
    }

    #[test]
    fn rejects_each_kind_of_bad_index() {
        let load = Instr::new(Op::Load, 0, 0, 0);
        assert!(matches!(
            Program::new(1, 1, vec![], vec![Instr::new(Op::Load, 0, 1, 0)], vec![0]),
            Err(ProgramError::SlotOutOfRange { .. })
        ));
        assert!(matches!(
            Program::new(1, 1, vec![], vec![Instr::new(Op::Const, 0, 0, 0)], vec![0]),
            Err(ProgramError::ConstOutOfRange { .. })
        ));
        assert!(matches!(
            Program::new(1, 1, vec![], vec![Instr::new(Op::Load, 1, 0, 0)], vec![0]),
            Err(ProgramError::TooLarge { .. }) | Err(ProgramError::DstOutOfRange { .. })
        ));
        assert!(matches!(
            Program::new(1, 2, vec![], vec![load, Instr::new(Op::Exp, 1, 5, 0)], vec![1]),
            Err(ProgramError::RegOutOfRange { .. })
        ));
        assert!(matches!(
            Program::new(1, 1, vec![], vec![load], vec![3]),
            Err(ProgramError::OutputOutOfRange { .. })
        ));
        assert!(matches!(
            Program::new(1, 2, vec![], vec![load, load], vec![1]),
            Err(ProgramError::OutputUndefined { .. })
        ));
        assert!(matches!(
            Program::new(1, 1, vec![], vec![Instr::new(Op::Load, 0, 0, 9)], vec![0]),
            Err(ProgramError::UnusedOperand { .. })
        ));
        assert!(matches!(
            Program::new(0, 1, vec![f64::NAN], vec![Instr::new(Op::Const, 0, 0, 0)], vec![0]),
            Err(ProgramError::NonFiniteConstant { .. })
        ));
    }

    #[test]
    fn rejects_bad_headers() {
        let b = sample().to_bytes();
        assert!(matches!(Program::from_bytes(&b[..10]), Err(ProgramError::TooShort { .. })));
        let mut bad = b.clone();
        bad[0] = b'X';
        assert_eq!(Program::from_bytes(&bad), Err(ProgramError::BadMagic));
        let mut bad = b.clone();
        bad[4] = 9;
        assert!(matches!(Program::from_bytes(&bad), Err(ProgramError::Version(9, 1))));
        let mut bad = b.clone();
        bad.push(0);
        assert!(matches!(Program::from_bytes(&bad), Err(ProgramError::Length { .. })));
        let mut bad = b.clone();
        bad[HEADER_BYTES + 8] = 200; // first opcode
        assert!(matches!(
            Program::from_bytes(&bad),
            Err(ProgramError::UnknownOpcode { at: 0, op: 200 })
        ));
        let mut bad = b;
        bad[HEADER_BYTES + 8 + 1] = 1; // padding of the first instruction
        assert_eq!(Program::from_bytes(&bad), Err(ProgramError::Padding { at: 0 }));
    }
}
