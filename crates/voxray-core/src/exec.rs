//! How a run executes: which kernels, which fast paths, how many threads, passed in by the
//! caller and never read from the environment. Every choice here leaves the picture the same
//! (bit for bit, or within the rounding the choice's docs state); they exist so that both
//! sides of every fast path can be compared in one process, and so that a host (the Python
//! package, a Dask worker) decides its own threads and pinning.

/// Which vector kernels a run may use (each only where the CPU has it, see [`crate::cpu`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Kernels {
    /// The widest the CPU has: AVX2 for rays and slices, AVX-512 for marching cubes.
    #[default]
    Auto,
    /// AVX2 at most.
    Avx2,
    /// None: the portable code a CPU without AVX2 (or a non-x86 target) runs.
    Portable,
}

impl Kernels {
    /// Every level's name, as the Python package spells it.
    pub const NAMES: [&'static str; 3] = ["auto", "avx2", "portable"];

    /// Whether AVX2 kernels run: allowed and present.
    pub fn avx2(self) -> bool {
        self != Kernels::Portable && crate::cpu::has_avx2()
    }

    /// Whether the AVX2 mask kernels of marching cubes run (they also need POPCNT and BMI2).
    pub fn popcnt(self) -> bool {
        self != Kernels::Portable && crate::cpu::has_popcnt()
    }

    /// Whether AVX-512 kernels run: allowed and present.
    pub fn avx512(self) -> bool {
        self == Kernels::Auto && crate::cpu::has_avx512()
    }
}

/// How a render walks the volume where both ways are exact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Traversal {
    /// The plan chooses per render (see [`crate::render::plan`]).
    #[default]
    Auto,
    /// Every ray walks the skipping blocks it crosses, in ray order.
    Walk,
    /// Parallel rays take blocks by their image footprints where the mode has such a pass
    /// (MIP and MinIP in object order, DVR's first hits); other renders walk.
    Footprints,
}

impl Traversal {
    /// Every choice's name, as the Python package spells it.
    pub const NAMES: [&'static str; 3] = ["auto", "walk", "footprints"];
}

/// Execution options of a render, mesh, slice or resampling.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exec {
    /// Vector kernels allowed.
    pub kernels: Kernels,
    /// DVR of a volume with kept structures reads an edge-padded copy of it (no clamped
    /// kernels near its faces; values may differ from the clamped field in the last bits).
    pub padded: bool,
    /// Ray order or footprints.
    pub traversal: Traversal,
    /// Worker threads; `None`: the pool the call is made from, or one as large as rayon's
    /// global pool.
    pub threads: Option<usize>,
    /// Bind each worker of a pool of two or more to one CPU (off by default: several
    /// processes on one machine, such as Dask workers, would all bind to the same CPUs).
    pub pin: bool,
}

impl Default for Exec {
    fn default() -> Self {
        Exec {
            kernels: Kernels::Auto,
            padded: true,
            traversal: Traversal::Auto,
            threads: None,
            pin: false,
        }
    }
}

impl Exec {
    /// The defaults with `threads` workers.
    pub fn threads(threads: usize) -> Self {
        Exec {
            threads: Some(threads),
            ..Default::default()
        }
    }

    /// Check the thread count; the error names the parameter.
    pub fn validate(&self) -> crate::Result<()> {
        if let Some(t) = self.threads {
            crate::error::ensure_param!(
                (1..=1024).contains(&t),
                "threads",
                "must be between 1 and 1024, got {t}"
            );
        }
        Ok(())
    }

    /// Run `f` on the pool these options ask for.
    pub fn run<R: Send>(&self, f: impl FnOnce() -> R + Send) -> crate::Result<R> {
        self.validate()?;
        crate::threads::with_threads(self.threads, self.pin, f)
    }
}
