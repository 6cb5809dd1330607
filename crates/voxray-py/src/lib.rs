//! The PyO3 layer of voxray: numpy arrays in and out, the GIL released around every core call,
//! and core errors turned into Python exceptions (in [`errors`], nowhere else).
//!
//! Argument normalisation and documentation live in the Python package (`python/voxray`); this
//! crate only converts: a volume argument is one dict ([`args::VolumeArg`]), the voxel type is
//! dispatched in one place ([`with_grid!`]), and `?` turns core errors into exceptions.

mod args;
mod bricks;
mod convert;
mod errors;
mod geometry;
mod render;

use pyo3::prelude::*;

use crate::errors::{detach_catching, Result};

// Renders and meshes allocate their outputs afresh each call; the system allocator hands large
// blocks back to the kernel on free, so the next call takes a page fault for every page again
// (BENCHMARKS.md, "Before and after a change"). `--no-default-features` keeps the system one.
#[cfg(feature = "mimalloc")]
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// What renders of one volume keep between them ([`voxray_core::Prepared`]): a Python
/// `Volume` holds one and passes it with its voxels, and drops it when they change.
#[pyclass(frozen, name = "Prepared", module = "voxray._core")]
#[derive(Default)]
pub struct PyPrepared(voxray_core::Prepared);

#[pymethods]
impl PyPrepared {
    #[new]
    fn new() -> Self {
        Self::default()
    }

    /// Whether the skipping blocks have been built.
    #[getter]
    fn is_built(&self) -> bool {
        self.0.is_built()
    }

    /// Bytes held by the structures built so far.
    #[getter]
    fn kept_bytes(&self) -> usize {
        self.0.kept_bytes()
    }
}

/// A flag that stops a running render ([`voxray_core::Cancel`]): the viewer sets it when a
/// client leaves or asks for a newer frame.
#[pyclass(frozen, name = "Cancel", module = "voxray._core")]
#[derive(Default)]
pub struct PyCancel(voxray_core::Cancel);

#[pymethods]
impl PyCancel {
    #[new]
    fn new() -> Self {
        Self::default()
    }

    /// Ask the render to stop (it raises `CancelledError`).
    fn cancel(&self) {
        self.0.cancel();
    }

    /// Whether it was asked to stop.
    #[getter]
    fn cancelled(&self) -> bool {
        self.0.is_cancelled()
    }
}

/// Median seconds to rebuild what a transfer-function change costs a 1D-function render: the
/// function, its two compact per-step tables and the skipping table over them (for
/// benchmarks; the big nearest-entry table is built only by the paths that read it).
#[pyfunction]
fn _time_transfer_function(
    py: Python<'_>,
    points: Vec<(f32, [f32; 4])>,
    repeat: usize,
) -> Result<f64> {
    detach_catching(py, move || {
        let mut times = Vec::with_capacity(repeat.max(1));
        for _ in 0..repeat.max(1) {
            let t = std::time::Instant::now();
            let tf = voxray_core::TransferFunction::from_points(&points)?;
            std::hint::black_box(tf.build_render_tables(0.5));
            times.push(t.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        Ok(times[times.len() / 2])
    })
}

/// Seconds per marching-cubes slab when each runs alone (for the load-balance benchmark).
#[pyfunction]
fn _mc_slab_times(py: Python<'_>, data: &Bound<'_, PyAny>, level: f32) -> Result<Vec<f64>> {
    let voxels = args::Voxels::extract(data)?;
    with_grid!(py, &voxels, |grid| Ok(voxray_core::isosurface_slab_times(
        &grid, level
    )))
}

/// The CPU's vector instruction sets as voxray sees them (for tests and benchmarks).
#[pyfunction]
fn cpu_features() -> Vec<&'static str> {
    let mut out = Vec::new();
    if voxray_core::cpu::has_avx2() {
        out.push("avx2");
    }
    if voxray_core::cpu::has_avx512() {
        out.push("avx512");
    }
    out
}

/// Panic inside the core on purpose, to show that a panic arrives as `VoxrayError`.
#[pyfunction]
fn _panic_for_tests(py: Python<'_>) -> Result<()> {
    detach_catching(py, || -> voxray_core::Result<()> {
        panic!("deliberate test panic")
    })
}

/// The compiled core of voxray.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPrepared>()?;
    m.add_class::<PyCancel>()?;
    m.add_function(wrap_pyfunction!(render::render, m)?)?;
    m.add_function(wrap_pyfunction!(render::render_rgba, m)?)?;
    m.add_function(wrap_pyfunction!(render::render_layers, m)?)?;
    m.add_function(wrap_pyfunction!(render::colour_layer_maxima, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::render_brick, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::combine_partials, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::finish_partial, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::brick_order, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::isosurface_brick, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::isosurface, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::mesh_stats, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::render_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::resolve_camera, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::slice, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::contours, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::resample, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::check_geometry, m)?)?;
    m.add_function(wrap_pyfunction!(_time_transfer_function, m)?)?;
    m.add_function(wrap_pyfunction!(_mc_slab_times, m)?)?;
    m.add_function(wrap_pyfunction!(cpu_features, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_tests, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
