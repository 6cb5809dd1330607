//! The one error type of the core.
//!
//! Every variant says whose fault it is, so the binding layer can map it onto the right Python
//! exception (`ValueError` subclasses for caller mistakes, plain `VoxrayError` otherwise).

use thiserror::Error;

/// Everything that can go wrong in the core.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// The caller passed a parameter outside its allowed range (caller's fault).
    #[error("invalid parameter `{name}`: {message}")]
    Parameter {
        /// The parameter's name as the public API spells it.
        name: &'static str,
        /// What is allowed and what was given.
        message: String,
    },
    /// The volume's grid or geometry cannot be rendered (caller's or file's fault).
    #[error("invalid volume: {0}")]
    Volume(String),
    /// A request exceeds a size limit set to protect the machine, or memory ran out (caller's
    /// fault, or the machine's).
    #[error("limit exceeded: {0}")]
    Limit(String),
    /// The caller cancelled the call while it ran (see [`crate::Cancel`]).
    #[error("cancelled")]
    Cancelled,
}

/// `n` copies of `value` in a vector allocated fallibly: a request the allocator cannot meet
/// is an [`Error::Limit`] naming `what`, not an aborted process.
pub fn try_vec<T: Clone>(n: usize, value: T, what: &str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    try_reserve(&mut v, n, what)?;
    v.resize(n, value);
    Ok(v)
}

/// Reserve room for `n` more elements of `v` fallibly (see [`try_vec`]).
pub fn try_reserve<T>(v: &mut Vec<T>, n: usize, what: &str) -> Result<()> {
    v.try_reserve_exact(n).map_err(|_| {
        let bytes = n as f64 * std::mem::size_of::<T>().max(1) as f64;
        Error::Limit(format!(
            "not enough memory for {what} ({:.1} MiB)",
            bytes / (1u64 << 20) as f64
        ))
    })
}

/// The core's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// Fail with [`Error::Parameter`] unless `cond` holds.
macro_rules! ensure_param {
    ($cond:expr, $name:expr, $($fmt:tt)+) => {
        // `!(x > 0.0)` on purpose: it also rejects NaN.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !$cond {
            return Err($crate::error::Error::Parameter { name: $name, message: format!($($fmt)+) });
        }
    };
}
pub(crate) use ensure_param;

/// Fail with [`Error::Limit`] unless `cond` holds.
macro_rules! ensure_limit {
    ($cond:expr, $($fmt:tt)+) => {
        // `!(x <= y)` on purpose: it also refuses NaN.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !$cond {
            return Err($crate::error::Error::Limit(format!($($fmt)+)));
        }
    };
}
pub(crate) use ensure_limit;
