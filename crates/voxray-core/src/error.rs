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
    /// A request exceeds a size limit set to protect the machine (caller's fault).
    #[error("limit exceeded: {0}")]
    Limit(String),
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
