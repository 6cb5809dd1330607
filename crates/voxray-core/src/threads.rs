//! Running work on a pool of a chosen size: the one place where thread counts become pools.
//!
//! On request ([`crate::Exec::pin`]) the workers of a pool of two or more are each bound to one
//! CPU of those the process may use, worker `i` to the `i`-th (round robin). Unbound, a worker
//! woken for a job that another worker just split may be placed by the kernel on the waker's
//! own busy CPU and move to an idle one only at the next balancing tick, a late start that
//! short runs notice (BENCHMARKS.md measures it). Binding is off by default: several
//! processes on one machine (Dask workers) would all bind to CPUs 0..n.

use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

/// Pools already started, by size, most recently used last. Starting threads for every call
/// costs more than the call on small work, and fresh threads find their thread-local scratch
/// (the marching-cubes edge maps) empty; idle workers sleep, so keeping a few costs nothing.
static POOLS: Mutex<Vec<(usize, bool, Arc<rayon::ThreadPool>)>> = Mutex::new(Vec::new());
const KEPT_POOLS: usize = 4;

/// Run `f` on a pool of `threads` workers (bound to CPUs when `pin`); for `None`, on the pool
/// `f` is called from, or outside any pool on a kept pool as large as rayon's global one (all
/// cores, unless `RAYON_NUM_THREADS` says otherwise).
pub fn with_threads<R: Send>(
    threads: Option<usize>,
    pin: bool,
    f: impl FnOnce() -> R + Send,
) -> Result<R> {
    match threads {
        None if rayon::current_thread_index().is_some() => Ok(f()),
        None => Ok(pool(rayon::current_num_threads(), pin)?.install(f)),
        Some(n) => Ok(pool(n, pin)?.install(f)),
    }
}

/// The kept pool of `n` workers, bound to CPUs or not, started on first use.
fn pool(n: usize, pin: bool) -> Result<Arc<rayon::ThreadPool>> {
    let mut pools = POOLS
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(i) = pools.iter().position(|&(size, p, _)| size == n && p == pin) {
        let entry = pools.remove(i);
        let pool = Arc::clone(&entry.2);
        pools.push(entry);
        return Ok(pool);
    }
    let cpus = if n > 1 && pin {
        binding::allowed_cpus()
    } else {
        Vec::new()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .start_handler(move |i| {
            if !cpus.is_empty() {
                binding::bind(cpus[i % cpus.len()]);
            }
        })
        .build()
        .map_err(|e| Error::Limit(format!("cannot start {n} threads: {e}")))?;
    let pool = Arc::new(pool);
    if pools.len() >= KEPT_POOLS {
        // Dropping a pool lets its workers finish and exit once no call holds it.
        pools.remove(0);
    }
    pools.push((n, pin, Arc::clone(&pool)));
    Ok(pool)
}

#[cfg(target_os = "linux")]
mod binding {
    /// The CPUs this process may run on, in order; empty if the kernel does not say. Read
    /// once, before any worker is bound (the first pool to bind asks), so that a pool started
    /// from inside a bound worker spreads over them all rather than over its one CPU.
    pub(super) fn allowed_cpus() -> Vec<usize> {
        static ALLOWED: std::sync::OnceLock<Vec<usize>> = std::sync::OnceLock::new();
        ALLOWED.get_or_init(own_cpus).clone()
    }

    /// The CPUs the calling thread may run on, in order.
    pub(super) fn own_cpus() -> Vec<usize> {
        // SAFETY: `cpu_set_t` is a plain bit array, for which all zeros is a valid value, and
        // `sched_getaffinity` writes at most the size passed, which is its size.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
                return Vec::new();
            }
            (0..libc::CPU_SETSIZE as usize)
                .filter(|&c| libc::CPU_ISSET(c, &set))
                .collect()
        }
    }

    /// Bind the calling thread to `cpu`. A refusal (the CPU was taken away since) leaves the
    /// thread unbound, which only costs the late start the binding avoids.
    pub(super) fn bind(cpu: usize) {
        // SAFETY: as in `allowed_cpus`; `cpu` is below CPU_SETSIZE, since it came from there,
        // and `sched_setaffinity` only reads the set.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod binding {
    pub(super) fn allowed_cpus() -> Vec<usize> {
        Vec::new()
    }

    pub(super) fn bind(_cpu: usize) {}

    #[cfg(test)]
    pub(super) fn own_cpus() -> Vec<usize> {
        Vec::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pool_has_the_asked_size_and_is_kept() {
        for n in [1, 3, 2, 3] {
            assert_eq!(
                with_threads(Some(n), false, rayon::current_num_threads).unwrap(),
                n
            );
        }
        let first = pool(3, false).unwrap();
        assert!(Arc::ptr_eq(&first, &pool(3, false).unwrap()));
        assert!(!Arc::ptr_eq(&first, &pool(3, true).unwrap()));
        // Nested use from inside a pool works and gets the inner size.
        let inner = with_threads(Some(2), false, || {
            with_threads(Some(1), false, rayon::current_num_threads)
        });
        assert_eq!(inner.unwrap().unwrap(), 1);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn workers_of_a_pinned_pool_are_bound_to_one_cpu_each() {
        let cpus = binding::allowed_cpus();
        assert!(!cpus.is_empty(), "the kernel lists this process's CPUs");
        let bound = |i: usize| vec![cpus[i % cpus.len()]];
        let n = 3;
        // Unpinned pools (the default) leave their workers free.
        let free: Vec<Vec<usize>> = pool(n, false).unwrap().broadcast(|_| binding::own_cpus());
        assert!(free.iter().all(|own| *own == cpus), "{free:?}");
        let three = pool(n, true).unwrap();
        let seen: Vec<(usize, Vec<usize>)> = three.broadcast(|b| (b.index(), binding::own_cpus()));
        assert_eq!(seen.len(), n);
        for (i, own) in seen {
            assert_eq!(own, bound(i), "worker {i}");
        }
        // A one-worker pool stays free to move, and the caller is never bound.
        assert_eq!(pool(1, true).unwrap().install(binding::own_cpus), cpus);
        assert_eq!(binding::own_cpus(), cpus);
        // A pool started from inside a bound worker still spreads over every CPU.
        let nested = three.install(|| {
            pool(5, true)
                .unwrap()
                .broadcast(|b| (b.index(), binding::own_cpus()))
        });
        for (i, own) in nested {
            assert_eq!(own, bound(i), "nested worker {i}");
        }
    }

    #[test]
    fn none_runs_on_the_current_pool_or_a_kept_one() {
        let size = with_threads(None, false, rayon::current_num_threads).unwrap();
        assert_eq!(size, rayon::current_num_threads());
        assert!(with_threads(None, false, rayon::current_thread_index)
            .unwrap()
            .is_some());
        let inner = with_threads(Some(2), false, || {
            with_threads(None, false, rayon::current_num_threads)
        });
        assert_eq!(inner.unwrap().unwrap(), 2);
    }
}
