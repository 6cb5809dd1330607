//! Bricks across the Python boundary: render one brick of a larger volume into a partial
//! image (a dict of numpy arrays, so it pickles between Dask workers), and fold and finish
//! partial images of the projection modes with the core's own rules.

use numpy::{PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use voxray_core::{Brick, Geometry, GlobalGrid, Mode, Partial, ResolvedCamera};

use crate::args::{array1, array2, array3, ExecArgs, VolumeArg};
use crate::convert::{CameraArgs, LookArgs, SettingsArgs};
use crate::errors::{parameter, Result};
use crate::geometry::mesh_arrays;
use crate::render::camera_dict;
use crate::with_grid;

/// Render the brick owning voxels `[lo, hi)` (x, y, z) of a volume of `global_dims`, whose
/// data (with ghost voxels) starts at global index `offset`; `volume` holds the brick's voxels
/// and the whole volume's geometry. Without `look`: a projection partial (`value`, `depth`,
/// `chord`); with one: colour (`rgba`, `depth`).
#[pyfunction]
#[pyo3(signature = (volume, offset, lo, hi, global_dims, camera, settings, look=None))]
#[allow(clippy::too_many_arguments)]
pub fn render_brick<'py>(
    py: Python<'py>,
    volume: VolumeArg<'py>,
    offset: [usize; 3],
    lo: [usize; 3],
    hi: [usize; 3],
    global_dims: [usize; 3],
    camera: CameraArgs,
    settings: SettingsArgs,
    look: Option<LookArgs>,
) -> Result<Bound<'py, PyDict>> {
    let camera = camera.to_core()?;
    let settings = settings.to_core()?;
    let look = look.map(|l| l.to_core()).transpose()?;
    let global = GlobalGrid {
        dims: global_dims,
        geometry: volume.geometry()?,
    };
    enum Out {
        Projection(Partial),
        Colour(voxray_core::RgbaImage),
    }
    let look = &look;
    let out = with_grid!(py, &volume.voxels()?, |grid| {
        let brick = Brick {
            grid,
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
    })?;
    match out {
        Out::Projection(p) => partial_dict(py, &p),
        Out::Colour(img) => {
            let (h, w) = (img.camera.height, img.camera.width);
            let d = PyDict::new(py);
            d.set_item("kind", "colour")?;
            d.set_item("camera", full_camera(py, &img.camera)?)?;
            d.set_item("rgba", array3(py, (h, w, 4), img.rgba)?)?;
            d.set_item("depth", array2(py, (h, w), img.depth)?)?;
            Ok(d)
        }
    }
}

/// A projection partial as a dict of numpy arrays (it pickles between Dask workers).
fn partial_dict<'py>(py: Python<'py>, p: &Partial) -> Result<Bound<'py, PyDict>> {
    let (h, w) = (p.camera.height, p.camera.width);
    let d = PyDict::new(py);
    d.set_item("kind", "projection")?;
    d.set_item("mode", Mode::NAMES[mode_index(p.mode)])?;
    d.set_item("step", p.step)?;
    d.set_item("camera", full_camera(py, &p.camera)?)?;
    d.set_item("value", array2(py, (h, w), p.value.clone())?)?;
    d.set_item("chord", array2(py, (h, w), p.chord.clone())?)?;
    match &p.depth {
        Some(v) => d.set_item("depth", array2(py, (h, w), v.clone())?)?,
        None => d.set_item("depth", py.None())?,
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

impl ResolvedArgs {
    fn to_core(&self) -> ResolvedCamera {
        ResolvedCamera {
            perspective: self.perspective,
            right: self.right.into(),
            up: self.up.into(),
            forward: self.forward.into(),
            eye: self.eye.into(),
            pixel: self.pixel,
            width: self.width,
            height: self.height,
        }
    }
}

impl PartialArgs<'_> {
    fn to_core(&self) -> Result<Partial> {
        let c = &self.camera;
        let n = c.width * c.height;
        let bad = || parameter("partial", "arrays do not match the image size");
        let vec = |a: &PyReadonlyArray2<'_, f32>| -> Result<Vec<f32>> {
            if a.len() != n {
                return Err(bad());
            }
            Ok(a.as_array().iter().copied().collect())
        };
        if self.value.len() != n {
            return Err(bad());
        }
        Ok(Partial {
            mode: Mode::parse(&self.mode)?,
            camera: c.to_core(),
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
) -> Result<Bound<'py, PyDict>> {
    let (mut pa, pb) = (a.to_core()?, b.to_core()?);
    pa.combine(&pb)?;
    partial_dict(py, &pa)
}

/// The final image of a projection partial: (values, depth or None, hit).
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn finish_partial<'py>(
    py: Python<'py>,
    p: PartialArgs<'py>,
    background: f32,
) -> Result<(
    Bound<'py, numpy::PyArray2<f32>>,
    Option<Bound<'py, numpy::PyArray2<f32>>>,
    Bound<'py, numpy::PyArray2<bool>>,
)> {
    let img = p.to_core()?.finish(background);
    let shape = (img.height, img.width);
    let depth = img.depth.map(|v| array2(py, shape, v)).transpose()?;
    Ok((
        array2(py, shape, img.values)?,
        depth,
        array2(py, shape, img.hit)?,
    ))
}

/// The front-to-back order of bricks `[(lo, hi), ...]` of a volume of `global_dims` placed by
/// `geometry` (spacing, origin, direction columns) under a resolved camera.
#[pyfunction]
pub fn brick_order(
    bricks: Vec<([usize; 3], [usize; 3])>,
    global_dims: [usize; 3],
    geometry: ([f64; 3], [f64; 3], [[f64; 3]; 3]),
    camera: ResolvedArgs,
) -> Result<Vec<usize>> {
    let (spacing, origin, direction) = geometry;
    let global = GlobalGrid {
        dims: global_dims,
        geometry: Geometry::new(spacing, origin, direction)?,
    };
    Ok(voxray_core::front_to_back(
        &bricks,
        &global,
        &camera.to_core(),
    ))
}

/// Marching cubes over the cells of voxels `[lo, hi)` of a volume of `global_dims`, from the
/// block (`volume`, the whole volume's geometry) at global index `offset`: (vertices, normals,
/// triangles, global vertex ids).
#[pyfunction]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn isosurface_brick<'py>(
    py: Python<'py>,
    volume: VolumeArg<'py>,
    offset: [usize; 3],
    lo: [usize; 3],
    hi: [usize; 3],
    global_dims: [usize; 3],
    level: f32,
    exec: ExecArgs,
) -> Result<(
    Bound<'py, numpy::PyArray2<f64>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, numpy::PyArray2<u32>>,
    Bound<'py, numpy::PyArray1<u64>>,
)> {
    let geometry = volume.geometry()?;
    let settings = voxray_core::IsoSettings {
        level,
        exec: exec.to_core()?,
        ..Default::default()
    };
    let (mesh, ids) = with_grid!(py, &volume.voxels()?, |grid| {
        voxray_core::isosurface_brick(&grid, &geometry, &settings, offset, lo, hi, global_dims)
    })?;
    let (v, n, t) = mesh_arrays(py, mesh)?;
    Ok((v, n, t, array1(py, ids)))
}
