//! Bricks across the Python boundary: render one brick of a larger volume into a partial
//! image (a dict of numpy arrays, so it pickles between Dask workers), and fold and finish
//! partial images of the projection modes with the core's own rules.

use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use voxray_core::{Brick, Geometry, GlobalGrid, Grid, Mode, Partial, ResolvedCamera};

use crate::convert::{CameraArgs, LookArgs, SettingsArgs};
use crate::errors::{self, core_error, detach_catching};
use crate::{camera_dict, slice_of, Voxels};

/// Render the brick owning voxels `[lo, hi)` (x, y, z) of a volume of `global_dims`, whose data
/// (with ghost voxels) starts at global index `offset`. Without `look`: a projection partial
/// (`value`, `depth`, `chord`); with one: colour (`rgba`, `depth`).
#[pyfunction]
#[pyo3(signature = (data, offset, lo, hi, global_dims, spacing, origin, direction, camera, settings, look=None))]
#[allow(clippy::too_many_arguments)]
pub fn render_brick<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyAny>,
    offset: [usize; 3],
    lo: [usize; 3],
    hi: [usize; 3],
    global_dims: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    camera: CameraArgs,
    settings: SettingsArgs,
    look: Option<LookArgs>,
) -> PyResult<Bound<'py, PyDict>> {
    let camera = camera.to_core().map_err(|e| core_error(py, e))?;
    let settings = settings.to_core().map_err(|e| core_error(py, e))?;
    let look = match look {
        None => None,
        Some(l) => Some(l.to_core().map_err(|e| core_error(py, e))?),
    };
    let geometry = Geometry::new(spacing, origin, direction).map_err(|e| core_error(py, e))?;
    let global = GlobalGrid {
        dims: global_dims,
        geometry,
    };
    enum Out {
        Projection(Partial),
        Colour(voxray_core::RgbaImage),
    }
    let voxels = Voxels::extract(data)?;
    macro_rules! run {
        ($arr:expr) => {{
            let (slice, dims) = slice_of(py, $arr)?;
            let look = &look;
            detach_catching(py, move || {
                let brick = Brick {
                    grid: Grid::new(slice, dims)?,
                    offset,
                    lo,
                    hi,
                };
                Ok(match look {
                    None => Out::Projection(voxray_core::render_brick(
                        &brick, &global, &camera, &settings,
                    )?),
                    Some(look) => Out::Colour(voxray_core::render_rgba_brick(
                        &brick, &global, &camera, &settings, look,
                    )?),
                })
            })?
        }};
    }
    let out = match &voxels {
        Voxels::U8(a) => run!(a),
        Voxels::U16(a) => run!(a),
        Voxels::I16(a) => run!(a),
        Voxels::F32(a) => run!(a),
    };
    let err = |_| errors::internal_error(py, "partial image buffer has the wrong size");
    let d = PyDict::new(py);
    match out {
        Out::Projection(p) => {
            let (h, w) = (p.camera.height, p.camera.width);
            d.set_item("kind", "projection")?;
            d.set_item("mode", Mode::NAMES[mode_index(p.mode)])?;
            d.set_item("step", p.step)?;
            d.set_item("camera", full_camera(py, &p.camera)?)?;
            d.set_item(
                "value",
                Array2::from_shape_vec((h, w), p.value)
                    .map_err(err)?
                    .into_pyarray(py),
            )?;
            d.set_item(
                "chord",
                Array2::from_shape_vec((h, w), p.chord)
                    .map_err(err)?
                    .into_pyarray(py),
            )?;
            match p.depth {
                Some(v) => d.set_item(
                    "depth",
                    Array2::from_shape_vec((h, w), v)
                        .map_err(err)?
                        .into_pyarray(py),
                )?,
                None => d.set_item("depth", py.None())?,
            }
        }
        Out::Colour(img) => {
            let (h, w) = (img.camera.height, img.camera.width);
            d.set_item("kind", "colour")?;
            d.set_item("camera", full_camera(py, &img.camera)?)?;
            d.set_item(
                "rgba",
                Array3::from_shape_vec((h, w, 4), img.rgba)
                    .map_err(err)?
                    .into_pyarray(py),
            )?;
            d.set_item(
                "depth",
                Array2::from_shape_vec((h, w), img.depth)
                    .map_err(err)?
                    .into_pyarray(py),
            )?;
        }
    }
    Ok(d)
}

fn mode_index(m: Mode) -> usize {
    match m {
        Mode::Xray => 0,
        Mode::Mip => 1,
        Mode::Minip => 2,
        Mode::Average => 3,
    }
}

/// The camera dict plus the image size, enough to rebuild the resolved camera.
fn full_camera<'py>(py: Python<'py>, c: &ResolvedCamera) -> PyResult<Bound<'py, PyDict>> {
    let d = camera_dict(py, c)?;
    d.set_item("width", c.width)?;
    d.set_item("height", c.height)?;
    Ok(d)
}

/// A projection partial as the dict [`render_brick`] returns.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct PartialArgs<'py> {
    mode: String,
    step: f64,
    camera: ResolvedArgs,
    value: PyReadonlyArray2<'py, f64>,
    chord: PyReadonlyArray2<'py, f32>,
    depth: Option<PyReadonlyArray2<'py, f32>>,
}

#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct ResolvedArgs {
    perspective: bool,
    right: [f64; 3],
    up: [f64; 3],
    forward: [f64; 3],
    eye: [f64; 3],
    pixel: f64,
    width: usize,
    height: usize,
}

impl PartialArgs<'_> {
    fn to_core(&self, py: Python<'_>) -> PyResult<Partial> {
        let c = &self.camera;
        let n = c.width * c.height;
        let bad = || errors::parameter_error(py, "partial", "arrays do not match the image size");
        let vec = |a: &PyReadonlyArray2<'_, f32>| -> PyResult<Vec<f32>> {
            if a.len() != n {
                return Err(bad());
            }
            Ok(a.as_array().iter().copied().collect())
        };
        if self.value.len() != n {
            return Err(bad());
        }
        Ok(Partial {
            mode: Mode::parse(&self.mode).map_err(|e| core_error(py, e))?,
            camera: ResolvedCamera {
                perspective: c.perspective,
                right: c.right.into(),
                up: c.up.into(),
                forward: c.forward.into(),
                eye: c.eye.into(),
                pixel: c.pixel,
                width: c.width,
                height: c.height,
            },
            step: self.step,
            value: self.value.as_array().iter().copied().collect(),
            depth: self.depth.as_ref().map(vec).transpose()?,
            chord: vec(&self.chord)?,
        })
    }
}

/// Fold projection partial `b` into `a`: sums, maxima or minima, ties to the nearer sample.
#[pyfunction]
pub fn combine_partials<'py>(
    py: Python<'py>,
    a: PartialArgs<'py>,
    b: PartialArgs<'py>,
) -> PyResult<Bound<'py, PyDict>> {
    let (mut pa, pb) = (a.to_core(py)?, b.to_core(py)?);
    pa.combine(&pb).map_err(|e| core_error(py, e))?;
    let (h, w) = (pa.camera.height, pa.camera.width);
    let err = |_| errors::internal_error(py, "partial image buffer has the wrong size");
    let d = PyDict::new(py);
    d.set_item("kind", "projection")?;
    d.set_item("mode", a.mode.as_str())?;
    d.set_item("step", pa.step)?;
    d.set_item("camera", full_camera(py, &pa.camera)?)?;
    d.set_item(
        "value",
        Array2::from_shape_vec((h, w), pa.value)
            .map_err(err)?
            .into_pyarray(py),
    )?;
    d.set_item(
        "chord",
        Array2::from_shape_vec((h, w), pa.chord)
            .map_err(err)?
            .into_pyarray(py),
    )?;
    match pa.depth {
        Some(v) => d.set_item(
            "depth",
            Array2::from_shape_vec((h, w), v)
                .map_err(err)?
                .into_pyarray(py),
        )?,
        None => d.set_item("depth", py.None())?,
    }
    Ok(d)
}

/// The final image of a projection partial: (values, depth or None, hit).
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn finish_partial<'py>(
    py: Python<'py>,
    p: PartialArgs<'py>,
    background: f32,
) -> PyResult<(
    Bound<'py, numpy::PyArray2<f32>>,
    Option<Bound<'py, numpy::PyArray2<f32>>>,
    Bound<'py, numpy::PyArray2<bool>>,
)> {
    let img = p.to_core(py)?.finish(background);
    let (h, w) = (img.height, img.width);
    let err = |_| errors::internal_error(py, "image buffer has the wrong size");
    let values = Array2::from_shape_vec((h, w), img.values)
        .map_err(err)?
        .into_pyarray(py);
    let hit = Array2::from_shape_vec((h, w), img.hit)
        .map_err(err)?
        .into_pyarray(py);
    let depth = match img.depth {
        Some(v) => Some(
            Array2::from_shape_vec((h, w), v)
                .map_err(err)?
                .into_pyarray(py),
        ),
        None => None,
    };
    Ok((values, depth, hit))
}

/// The front-to-back order of bricks `[(lo, hi), ...]` under a resolved camera.
#[pyfunction]
pub fn brick_order(
    bricks: Vec<([usize; 3], [usize; 3])>,
    global_dims: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    camera: ResolvedArgs,
    py: Python<'_>,
) -> PyResult<Vec<usize>> {
    let geometry = Geometry::new(spacing, origin, direction).map_err(|e| core_error(py, e))?;
    let c = &camera;
    let rc = ResolvedCamera {
        perspective: c.perspective,
        right: c.right.into(),
        up: c.up.into(),
        forward: c.forward.into(),
        eye: c.eye.into(),
        pixel: c.pixel,
        width: c.width,
        height: c.height,
    };
    Ok(voxray_core::front_to_back(
        &bricks,
        &GlobalGrid {
            dims: global_dims,
            geometry,
        },
        &rc,
    ))
}

/// Marching cubes over the cells of voxels `[lo, hi)` of a volume of `global_dims`, from the
/// block at global index `offset`: (vertices, normals, triangles, global vertex ids).
#[pyfunction]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn isosurface_brick<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyAny>,
    offset: [usize; 3],
    lo: [usize; 3],
    hi: [usize; 3],
    global_dims: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    level: f32,
    threads: Option<usize>,
) -> PyResult<(
    Bound<'py, numpy::PyArray2<f64>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, numpy::PyArray2<u32>>,
    Bound<'py, numpy::PyArray1<u64>>,
)> {
    let geometry = Geometry::new(spacing, origin, direction).map_err(|e| core_error(py, e))?;
    let settings = voxray_core::IsoSettings { level, threads };
    let voxels = Voxels::extract(data)?;
    macro_rules! run {
        ($arr:expr) => {{
            let (slice, dims) = slice_of(py, $arr)?;
            detach_catching(py, move || {
                let grid = Grid::new(slice, dims)?;
                voxray_core::isosurface_brick(
                    &grid,
                    &geometry,
                    &settings,
                    offset,
                    lo,
                    hi,
                    global_dims,
                )
            })?
        }};
    }
    let (mesh, ids) = match &voxels {
        Voxels::U8(a) => run!(a),
        Voxels::U16(a) => run!(a),
        Voxels::I16(a) => run!(a),
        Voxels::F32(a) => run!(a),
    };
    let (nv, nt) = (mesh.vertices.len(), mesh.triangles.len());
    let err = |_| errors::internal_error(py, "mesh buffer has the wrong size");
    let v = Array2::from_shape_vec((nv, 3), mesh.vertices.into_flattened()).map_err(err)?;
    let n = Array2::from_shape_vec((nv, 3), mesh.normals.into_flattened()).map_err(err)?;
    let t = Array2::from_shape_vec((nt, 3), mesh.triangles.into_flattened()).map_err(err)?;
    Ok((
        v.into_pyarray(py),
        n.into_pyarray(py),
        t.into_pyarray(py),
        numpy::ndarray::Array1::from(ids).into_pyarray(py),
    ))
}
