//! Running work on a pool of a chosen size: the one place where thread counts become pools.

use crate::error::{Error, Result};

/// Run `f` on a fresh pool of `threads` workers, or on rayon's global pool for `None`.
pub fn with_threads<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    match threads {
        None => Ok(f()),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(|pool| pool.install(f))
            .map_err(|e| Error::Limit(format!("cannot start {n} threads: {e}"))),
    }
}
