//! The one error type of the core.
//!
//! Every fallible entry point of `robustiol-core` returns [`Result`]. The binding crate maps
//! each variant to one Python exception class in exactly one place (`rust/py/src/error.rs`).
//! A failing *trajectory* is not an error: it is a [`crate::Status`] in the results, and the
//! rest of a sweep goes on.

use thiserror::Error;

/// Why a tape program was rejected on load. Produced only by [`crate::tape::Program::from_bytes`]
/// and [`crate::tape::Program::new`]; a program that loads is safe to evaluate.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ProgramError {
    #[error("program is {got} bytes long, shorter than the {need}-byte header")]
    TooShort { got: usize, need: usize },
    #[error("bad magic number: not a robustiol tape (expected b\"RBTP\")")]
    BadMagic,
    #[error("unsupported tape version {0} (this engine reads version {1})")]
    Version(u16, u16),
    #[error("header field `reserved` must be zero, found {0}")]
    Reserved(u16),
    #[error("program length {got} bytes does not match the {need} bytes its header announces")]
    Length { got: usize, need: usize },
    #[error("{what} = {value} exceeds the limit {limit}")]
    TooLarge { what: &'static str, value: u64, limit: u64 },
    #[error("constant #{index} is not finite ({value})")]
    NonFiniteConstant { index: usize, value: f64 },
    #[error("instruction #{at}: unknown opcode {op}")]
    UnknownOpcode { at: usize, op: u8 },
    #[error("instruction #{at}: padding bytes must be zero")]
    Padding { at: usize },
    #[error("instruction #{at}: destination register {reg} out of range (n_regs = {n_regs})")]
    DstOutOfRange { at: usize, reg: u32, n_regs: u32 },
    #[error("instruction #{at}: operand register {reg} out of range (n_regs = {n_regs})")]
    RegOutOfRange { at: usize, reg: u32, n_regs: u32 },
    #[error("instruction #{at}: operand register {reg} is read before it is written")]
    Undefined { at: usize, reg: u32 },
    #[error("instruction #{at}: slot {slot} out of range (n_slots = {n_slots})")]
    SlotOutOfRange { at: usize, slot: u32, n_slots: u32 },
    #[error("instruction #{at}: constant {index} out of range (n_consts = {n_consts})")]
    ConstOutOfRange { at: usize, index: u32, n_consts: u32 },
    #[error("instruction #{at}: unused operand field must be zero, found {value}")]
    UnusedOperand { at: usize, value: u32 },
    #[error("output #{index}: register {reg} out of range (n_regs = {n_regs})")]
    OutputOutOfRange { index: usize, reg: u32, n_regs: u32 },
    #[error("output #{index}: register {reg} is never written")]
    OutputUndefined { index: usize, reg: u32 },
}

/// The error type of every fallible function of the core.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// A tape program failed validation.
    #[error("invalid program: {0}")]
    Program(#[from] ProgramError),
    /// An argument has the wrong shape, a non-finite value or a value out of its range.
    #[error("invalid input: {0}")]
    Input(String),
    /// The rayon thread pool could not be built.
    #[error("could not start the thread pool: {0}")]
    ThreadPool(String),
    /// An output buffer could not be allocated (fallible allocation: the process lives on).
    #[error("out of memory: {what} needs {bytes} bytes")]
    OutOfMemory { what: &'static str, bytes: u128 },
}

impl Error {
    /// Shorthand for an [`Error::Input`] with a formatted message.
    pub fn input(msg: impl Into<String>) -> Self {
        Error::Input(msg.into())
    }
}

/// `Result` with the core's [`Error`](enum@Error).
pub type Result<T> = std::result::Result<T, Error>;

/// A vector of `len` copies of `value`, allocated fallibly: [`Error::OutOfMemory`] (naming
/// `what`) instead of the process abort of `vec![value; len]` when the memory is not there or
/// the size overflows.
pub fn try_filled<T: Clone>(what: &'static str, len: usize, value: T) -> Result<Vec<T>> {
    let bytes = (len as u128) * (std::mem::size_of::<T>() as u128);
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| Error::OutOfMemory { what, bytes })?;
    v.resize(len, value);
    Ok(v)
}

/// `a · b` for buffer sizes, or [`Error::OutOfMemory`] when it overflows `usize`.
pub fn size_mul(what: &'static str, a: usize, b: usize) -> Result<usize> {
    a.checked_mul(b).ok_or(Error::OutOfMemory { what, bytes: (a as u128) * (b as u128) })
}
