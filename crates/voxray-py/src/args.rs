//! The arguments every function shares: a volume (numpy voxels and geometry, with its kept
//! structures), execution options, and numpy arrays out. [`with_grid!`] is the one dispatcher
//! over voxel types.

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;

use voxray_core::{Exec, Geometry, Kernels, Traversal};

use crate::errors::{internal, parameter, Result};
use crate::PyPrepared;

/// A volume as the Python package passes it (`Volume._core()`): voxels `[z, y, x]`, spacing
/// and origin in world (x, y, z) order, the direction as three columns, and the kept
/// structures (`None` for a brick of a larger volume).
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct VolumeArg<'py> {
    data: Bound<'py, PyAny>,
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    prepared: Option<Bound<'py, PyPrepared>>,
}

impl<'py> VolumeArg<'py> {
    /// The voxels, borrowed.
    pub fn voxels(&self) -> Result<Voxels<'py>> {
        Voxels::extract(&self.data)
    }

    /// The placement, checked.
    pub fn geometry(&self) -> Result<Geometry> {
        Ok(Geometry::new(self.spacing, self.origin, self.direction)?)
    }

    /// The kept structures, if any.
    pub fn prepared(&self) -> Option<&voxray_core::Prepared> {
        self.prepared.as_ref().map(|p| &p.get().0)
    }
}

/// Borrowed voxels of one of the supported numpy dtypes.
pub enum Voxels<'py> {
    U8(PyReadonlyArray3<'py, u8>),
    U16(PyReadonlyArray3<'py, u16>),
    I16(PyReadonlyArray3<'py, i16>),
    F32(PyReadonlyArray3<'py, f32>),
}

impl<'py> Voxels<'py> {
    pub fn extract(data: &Bound<'py, PyAny>) -> Result<Self> {
        if let Ok(a) = data.extract::<PyReadonlyArray3<u8>>() {
            return Ok(Voxels::U8(a));
        }
        if let Ok(a) = data.extract::<PyReadonlyArray3<u16>>() {
            return Ok(Voxels::U16(a));
        }
        if let Ok(a) = data.extract::<PyReadonlyArray3<i16>>() {
            return Ok(Voxels::I16(a));
        }
        if let Ok(a) = data.extract::<PyReadonlyArray3<f32>>() {
            return Ok(Voxels::F32(a));
        }
        Err(parameter(
            "volume",
            "must be a 3D numpy array of uint8, uint16, int16 or float32",
        ))
    }
}

/// A typed slice and its `[nx, ny, nz]`, or an error when the array is not C-contiguous (or not
/// aligned for its type, which numpy allows for arrays over foreign buffers).
pub fn slice_of<'a, T: numpy::Element>(
    a: &'a PyReadonlyArray3<'_, T>,
) -> Result<(&'a [T], [usize; 3])> {
    let s = a.shape();
    let dims = [s[2], s[1], s[0]];
    let data = a
        .as_slice()
        .map_err(|_| parameter("volume", "must be C-contiguous and aligned"))?;
    Ok((data, dims))
}

/// Run `$body` with the GIL released on the voxels of `$voxels` as a typed
/// `voxray_core::Grid` bound to `$grid`; core errors and panics become Python exceptions.
#[macro_export]
macro_rules! with_grid {
    ($py:expr, $voxels:expr, |$grid:ident| $body:expr) => {{
        use $crate::args::{slice_of, Voxels};
        match $voxels {
            Voxels::U8(a) => {
                let (s, d) = slice_of(a)?;
                $crate::errors::detach_catching($py, move || {
                    let $grid = voxray_core::Grid::new(s, d)?;
                    $body
                })
            }
            Voxels::U16(a) => {
                let (s, d) = slice_of(a)?;
                $crate::errors::detach_catching($py, move || {
                    let $grid = voxray_core::Grid::new(s, d)?;
                    $body
                })
            }
            Voxels::I16(a) => {
                let (s, d) = slice_of(a)?;
                $crate::errors::detach_catching($py, move || {
                    let $grid = voxray_core::Grid::new(s, d)?;
                    $body
                })
            }
            Voxels::F32(a) => {
                let (s, d) = slice_of(a)?;
                $crate::errors::detach_catching($py, move || {
                    let $grid = voxray_core::Grid::new(s, d)?;
                    $body
                })
            }
        }
    }};
}

/// Execution options as the Python package passes them (`voxray.Execution`).
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct ExecArgs {
    threads: Option<usize>,
    kernels: String,
    padded: bool,
    traversal: String,
    pin: bool,
}

impl ExecArgs {
    pub fn to_core(&self) -> voxray_core::Result<Exec> {
        let kernels = match self.kernels.as_str() {
            "auto" => Kernels::Auto,
            "avx2" => Kernels::Avx2,
            "portable" => Kernels::Portable,
            other => return Err(crate::convert::choice("kernels", &Kernels::NAMES, other)),
        };
        let traversal = match self.traversal.as_str() {
            "auto" => Traversal::Auto,
            "walk" => Traversal::Walk,
            "footprints" => Traversal::Footprints,
            other => {
                return Err(crate::convert::choice(
                    "traversal",
                    &Traversal::NAMES,
                    other,
                ))
            }
        };
        let exec = Exec {
            kernels,
            padded: self.padded,
            traversal,
            threads: self.threads,
            pin: self.pin,
        };
        exec.validate()?;
        Ok(exec)
    }
}

/// `values` as a numpy array of `shape` (rows, columns).
pub fn array2<'py, T: numpy::Element>(
    py: Python<'py>,
    shape: (usize, usize),
    values: Vec<T>,
) -> Result<Bound<'py, numpy::PyArray2<T>>> {
    Ok(Array2::from_shape_vec(shape, values)
        .map_err(|_| internal("an output buffer has the wrong size"))?
        .into_pyarray(py))
}

/// `values` as a numpy array of `shape`.
pub fn array3<'py, T: numpy::Element>(
    py: Python<'py>,
    shape: (usize, usize, usize),
    values: Vec<T>,
) -> Result<Bound<'py, numpy::PyArray3<T>>> {
    Ok(Array3::from_shape_vec(shape, values)
        .map_err(|_| internal("an output buffer has the wrong size"))?
        .into_pyarray(py))
}

/// `values` as a one-dimensional numpy array.
pub fn array1<'py, T: numpy::Element>(
    py: Python<'py>,
    values: Vec<T>,
) -> Bound<'py, numpy::PyArray1<T>> {
    Array1::from(values).into_pyarray(py)
}
