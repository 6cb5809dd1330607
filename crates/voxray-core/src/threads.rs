//! Running work on a pool of a chosen size: the one place where thread counts become pools.

use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

/// Pools already started, by size, most recently used last. Starting threads for every call
/// costs more than the call on small work, and fresh threads find their thread-local scratch
/// (the marching-cubes edge maps) empty; idle workers sleep, so keeping a few costs nothing.
static POOLS: Mutex<Vec<(usize, Arc<rayon::ThreadPool>)>> = Mutex::new(Vec::new());
const KEPT_POOLS: usize = 4;

/// Run `f` on a pool of `threads` workers, or on rayon's global pool for `None`.
pub fn with_threads<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    match threads {
        None => Ok(f()),
        Some(n) => Ok(pool(n)?.install(f)),
    }
}

/// The kept pool of `n` workers, started on first use.
fn pool(n: usize) -> Result<Arc<rayon::ThreadPool>> {
    let mut pools = POOLS
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(i) = pools.iter().position(|(size, _)| *size == n) {
        let entry = pools.remove(i);
        let pool = Arc::clone(&entry.1);
        pools.push(entry);
        return Ok(pool);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .map_err(|e| Error::Limit(format!("cannot start {n} threads: {e}")))?;
    let pool = Arc::new(pool);
    if pools.len() >= KEPT_POOLS {
        // Dropping a pool lets its workers finish and exit once no call holds it.
        pools.remove(0);
    }
    pools.push((n, Arc::clone(&pool)));
    Ok(pool)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pool_has_the_asked_size_and_is_kept() {
        for n in [1, 3, 2, 3] {
            assert_eq!(
                with_threads(Some(n), rayon::current_num_threads).unwrap(),
                n
            );
        }
        let first = pool(3).unwrap();
        assert!(Arc::ptr_eq(&first, &pool(3).unwrap()));
        // Nested use from inside a pool works and gets the inner size.
        let inner = with_threads(Some(2), || {
            with_threads(Some(1), rayon::current_num_threads)
        });
        assert_eq!(inner.unwrap().unwrap(), 1);
    }
}
