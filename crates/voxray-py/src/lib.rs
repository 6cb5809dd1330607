//! The PyO3 layer of voxray: numpy arrays in and out, the GIL released around every core call,
//! and core errors turned into Python exceptions (in [`errors`], nowhere else).
//!
//! Argument normalisation and documentation live in the Python package (`python/voxray`); this
//! crate only converts.

mod bricks;
mod convert;
mod errors;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use voxray_core::{AnyVolume, Geometry, Grid, Volume};

use crate::convert::{CameraArgs, SettingsArgs};

/// Large freed buffers (meshes, images handed to numpy and dropped) are kept for the next
/// render or mesh of the same size, which then writes into pages already mapped instead of
/// faulting fresh ones in (see `voxray_core::alloc`).
#[global_allocator]
static ALLOCATOR: voxray_core::alloc::Recycling = voxray_core::alloc::Recycling::new();
use crate::errors::{core_error, detach_catching};

/// A resolved camera as the dict the Python package keeps with each image.
pub(crate) fn camera_dict<'py>(
    py: Python<'py>,
    c: &voxray_core::ResolvedCamera,
) -> PyResult<Bound<'py, PyDict>> {
    let cam = PyDict::new(py);
    cam.set_item("perspective", c.perspective)?;
    cam.set_item("right", c.right.to_array())?;
    cam.set_item("up", c.up.to_array())?;
    cam.set_item("forward", c.forward.to_array())?;
    cam.set_item("eye", c.eye.to_array())?;
    cam.set_item("pixel", c.pixel)?;
    Ok(cam)
}

/// `volume` keeping its structures in `prepared` when given.
fn with_prepared<'a, T: voxray_core::Voxel>(
    volume: Volume<'a, T>,
    prepared: Option<&'a voxray_core::Prepared>,
) -> Volume<'a, T> {
    match prepared {
        Some(p) => volume.with_prepared(p),
        None => volume,
    }
}

/// Borrowed voxels of one of the supported numpy dtypes.
pub(crate) enum Voxels<'py> {
    U8(PyReadonlyArray3<'py, u8>),
    U16(PyReadonlyArray3<'py, u16>),
    I16(PyReadonlyArray3<'py, i16>),
    F32(PyReadonlyArray3<'py, f32>),
}

impl<'py> Voxels<'py> {
    pub(crate) fn extract(data: &Bound<'py, PyAny>) -> PyResult<Self> {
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
        Err(errors::parameter_error(
            data.py(),
            "volume",
            "must be a 3D numpy array of uint8, uint16, int16 or float32",
        ))
    }
}

/// A typed slice and its `[nx, ny, nz]`, or an error when the array is not C-contiguous.
pub(crate) fn slice_of<'a, T: numpy::Element>(
    py: Python<'_>,
    a: &'a PyReadonlyArray3<'_, T>,
) -> PyResult<(&'a [T], [usize; 3])> {
    let s = a.shape();
    let dims = [s[2], s[1], s[0]];
    let data = a
        .as_slice()
        .map_err(|_| errors::parameter_error(py, "volume", "must be C-contiguous"))?;
    Ok((data, dims))
}

/// What renders of one volume keep between them ([`voxray_core::Prepared`]): a Python
/// `Volume` holds one and passes it with its voxels, and drops it when they change.
#[pyclass(frozen, name = "Prepared", module = "voxray._core")]
#[derive(Default)]
struct PyPrepared(voxray_core::Prepared);

#[pymethods]
impl PyPrepared {
    #[new]
    fn new() -> Self {
        Self::default()
    }

    /// Whether the skipping bricks have been built.
    #[getter]
    fn is_built(&self) -> bool {
        self.0.is_built()
    }
}

/// The core's view of `prepared`, if any.
fn prepared_of<'a>(
    prepared: &'a Option<Bound<'_, PyPrepared>>,
) -> Option<&'a voxray_core::Prepared> {
    prepared.as_ref().map(|p| &p.get().0)
}

/// Render a projection. `spacing` and `origin` in world (x, y, z) order, `direction` as three
/// columns; `camera` and `settings` are dicts (see `convert.rs`); `prepared` the volume's kept
/// structures. Returns a dict.
#[pyfunction]
#[pyo3(signature = (data, spacing, origin, direction, camera, settings, prepared=None))]
#[allow(clippy::too_many_arguments)]
fn render<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyAny>,
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    camera: CameraArgs,
    settings: SettingsArgs,
    prepared: Option<Bound<'py, PyPrepared>>,
) -> PyResult<Bound<'py, PyDict>> {
    let prepared = prepared_of(&prepared);
    let camera = camera.to_core().map_err(|e| core_error(py, e))?;
    let settings = settings.to_core().map_err(|e| core_error(py, e))?;
    let geometry = Geometry::new(spacing, origin, direction).map_err(|e| core_error(py, e))?;
    let voxels = Voxels::extract(data)?;
    macro_rules! run {
        ($arr:expr, $variant:ident) => {{
            let (slice, dims) = slice_of(py, $arr)?;
            detach_catching(py, move || {
                let grid = Grid::new(slice, dims)?;
                let volume =
                    AnyVolume::$variant(with_prepared(Volume::new(grid, geometry), prepared));
                voxray_core::render(&volume, &camera, &settings)
            })?
        }};
    }
    let image = match &voxels {
        Voxels::U8(a) => run!(a, U8),
        Voxels::U16(a) => run!(a, U16),
        Voxels::I16(a) => run!(a, I16),
        Voxels::F32(a) => run!(a, F32),
    };
    let (h, w) = (image.height, image.width);
    let shape_err = |_| errors::internal_error(py, "image buffer has the wrong size");
    let out = PyDict::new(py);
    out.set_item(
        "values",
        Array2::from_shape_vec((h, w), image.values)
            .map_err(shape_err)?
            .into_pyarray(py),
    )?;
    out.set_item(
        "hit",
        Array2::from_shape_vec((h, w), image.hit)
            .map_err(shape_err)?
            .into_pyarray(py),
    )?;
    match image.depth {
        Some(d) => out.set_item(
            "depth",
            Array2::from_shape_vec((h, w), d)
                .map_err(shape_err)?
                .into_pyarray(py),
        )?,
        None => out.set_item("depth", py.None())?,
    }
    out.set_item("step", image.step)?;
    out.set_item("camera", camera_dict(py, &image.camera)?)?;
    Ok(out)
}

/// Resample to `spacing` (x, y, z) over the same box; returns (values zyx float32, origin).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn resample<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyAny>,
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    new_spacing: [f64; 3],
    max_voxels: usize,
    threads: Option<usize>,
) -> PyResult<(Bound<'py, numpy::PyArray3<f32>>, [f64; 3])> {
    let geometry = Geometry::new(spacing, origin, direction).map_err(|e| core_error(py, e))?;
    let voxels = Voxels::extract(data)?;
    macro_rules! run {
        ($arr:expr) => {{
            let (slice, dims) = slice_of(py, $arr)?;
            detach_catching(py, move || {
                let grid = Grid::new(slice, dims)?;
                voxray_core::resample(&grid, &geometry, new_spacing, max_voxels, threads)
            })?
        }};
    }
    let r = match &voxels {
        Voxels::U8(a) => run!(a),
        Voxels::U16(a) => run!(a),
        Voxels::I16(a) => run!(a),
        Voxels::F32(a) => run!(a),
    };
    let [nx, ny, nz] = r.dims;
    let arr = numpy::ndarray::Array3::from_shape_vec((nz, ny, nx), r.values)
        .map_err(|_| errors::internal_error(py, "resampled buffer has the wrong size"))?;
    Ok((arr.into_pyarray(py), r.geometry.origin))
}

/// Marching cubes: returns (vertices (V, 3) f64 world, normals (V, 3) f32, triangles (F, 3) u32).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn isosurface<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyAny>,
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    level: f32,
    threads: Option<usize>,
) -> PyResult<(
    Bound<'py, numpy::PyArray2<f64>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, numpy::PyArray2<u32>>,
)> {
    let geometry = Geometry::new(spacing, origin, direction).map_err(|e| core_error(py, e))?;
    let settings = voxray_core::IsoSettings { level, threads };
    let voxels = Voxels::extract(data)?;
    macro_rules! run {
        ($arr:expr) => {{
            let (slice, dims) = slice_of(py, $arr)?;
            detach_catching(py, move || {
                let grid = Grid::new(slice, dims)?;
                voxray_core::isosurface(&grid, &geometry, &settings)
            })?
        }};
    }
    let mesh = match &voxels {
        Voxels::U8(a) => run!(a),
        Voxels::U16(a) => run!(a),
        Voxels::I16(a) => run!(a),
        Voxels::F32(a) => run!(a),
    };
    let nv = mesh.vertices.len();
    let nt = mesh.triangles.len();
    let err = |_| errors::internal_error(py, "mesh buffer has the wrong size");
    let v = Array2::from_shape_vec((nv, 3), mesh.vertices.into_flattened()).map_err(err)?;
    let n = Array2::from_shape_vec((nv, 3), mesh.normals.into_flattened()).map_err(err)?;
    let t = Array2::from_shape_vec((nt, 3), mesh.triangles.into_flattened()).map_err(err)?;
    Ok((v.into_pyarray(py), n.into_pyarray(py), t.into_pyarray(py)))
}

/// Mesh statistics as a dict.
#[pyfunction]
fn mesh_stats<'py>(
    py: Python<'py>,
    vertices: numpy::PyReadonlyArray2<'py, f64>,
    triangles: numpy::PyReadonlyArray2<'py, u32>,
) -> PyResult<Bound<'py, PyDict>> {
    let nv = vertices.shape()[0];
    let bad = |what: &str| errors::parameter_error(py, "mesh", what);
    if vertices.shape()[1] != 3 || triangles.shape()[1] != 3 {
        return Err(bad("vertices and triangles must have 3 columns"));
    }
    let vs = vertices
        .as_slice()
        .map_err(|_| bad("vertices must be C-contiguous"))?;
    let ts = triangles
        .as_slice()
        .map_err(|_| bad("triangles must be C-contiguous"))?;
    if ts.iter().any(|&i| i as usize >= nv) {
        return Err(bad("a triangle refers to a vertex that does not exist"));
    }
    let mesh = voxray_core::Mesh {
        vertices: vs.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        normals: vec![],
        triangles: ts.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    };
    let s = detach_catching(py, move || Ok(mesh.stats()))?;
    let out = PyDict::new(py);
    out.set_item("vertices", s.vertices)?;
    out.set_item("triangles", s.triangles)?;
    out.set_item("area", s.area)?;
    out.set_item("volume", s.volume)?;
    out.set_item("watertight", s.watertight)?;
    out.set_item("consistently_oriented", s.consistently_oriented)?;
    out.set_item("euler_characteristic", s.euler_characteristic)?;
    out.set_item("components", s.components)?;
    Ok(out)
}

/// A slice: `plane` is (centre, normal, up, pixel_u, pixel_v, width, height); `slab` is
/// (thickness, mode, step) or None. Returns the (height, width) float32 image.
#[pyfunction]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn slice<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyAny>,
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    plane: ([f64; 3], [f64; 3], [f64; 3], f64, f64, usize, usize),
    interpolation: &str,
    slab: Option<(f64, String, Option<f64>)>,
    fill: f32,
    threads: Option<usize>,
) -> PyResult<Bound<'py, numpy::PyArray2<f32>>> {
    let geometry = Geometry::new(spacing, origin, direction).map_err(|e| core_error(py, e))?;
    let (centre, normal, up, pu, pv, w, h) = plane;
    let plane = voxray_core::Plane {
        centre,
        normal,
        up,
        pixel: [pu, pv],
        size: [w, h],
    };
    let interpolation = convert::interpolation(interpolation).map_err(|e| core_error(py, e))?;
    let slab = match slab {
        None => None,
        Some((thickness, mode, step)) => Some(voxray_core::Slab {
            thickness,
            mode: convert::slab_mode(&mode).map_err(|e| core_error(py, e))?,
            step,
        }),
    };
    let voxels = Voxels::extract(data)?;
    macro_rules! run {
        ($arr:expr) => {{
            let (sl, dims) = slice_of(py, $arr)?;
            detach_catching(py, move || {
                let grid = Grid::new(sl, dims)?;
                voxray_core::threads::with_threads(threads, || {
                    voxray_core::slice(&grid, &geometry, &plane, interpolation, slab, fill)
                })?
            })?
        }};
    }
    let values = match &voxels {
        Voxels::U8(a) => run!(a),
        Voxels::U16(a) => run!(a),
        Voxels::I16(a) => run!(a),
        Voxels::F32(a) => run!(a),
    };
    let arr = Array2::from_shape_vec((h, w), values)
        .map_err(|_| errors::internal_error(py, "slice buffer has the wrong size"))?;
    Ok(arr.into_pyarray(py))
}

/// Contour lines of a (H, W) float32 image: a list of ((N, 2) row/col points, closed).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn contours<'py>(
    py: Python<'py>,
    image: numpy::PyReadonlyArray2<'py, f32>,
    level: f32,
) -> PyResult<Vec<(Bound<'py, numpy::PyArray2<f64>>, bool)>> {
    let (h, w) = (image.shape()[0], image.shape()[1]);
    let values = image
        .as_slice()
        .map_err(|_| errors::parameter_error(py, "image", "must be C-contiguous"))?;
    let lines = detach_catching(py, move || voxray_core::contours(values, w, h, level))?;
    let mut out = Vec::with_capacity(lines.len());
    for l in lines {
        let n = l.points.len();
        let arr = Array2::from_shape_vec((n, 2), l.points.into_flattened())
            .map_err(|_| errors::internal_error(py, "contour buffer has the wrong size"))?;
        out.push((arr.into_pyarray(py), l.closed));
    }
    Ok(out)
}

/// Rasterize a mesh under a camera framed on `box_corners` (8 world points): returns
/// ((H, W, 4) premultiplied RGBA float32, (H, W) depth, camera dict).
#[pyfunction]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn render_mesh<'py>(
    py: Python<'py>,
    vertices: numpy::PyReadonlyArray2<'py, f64>,
    normals: numpy::PyReadonlyArray2<'py, f32>,
    triangles: numpy::PyReadonlyArray2<'py, u32>,
    box_corners: [[f64; 3]; 8],
    camera: CameraArgs,
    shading: ([f32; 3], f32, f32, f32, f32),
    threads: Option<usize>,
) -> PyResult<(
    Bound<'py, numpy::PyArray3<f32>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, PyDict>,
)> {
    let bad = |what: &str| errors::parameter_error(py, "mesh", what);
    let (vs, ns, ts) = (
        vertices
            .as_slice()
            .map_err(|_| bad("vertices must be C-contiguous"))?,
        normals
            .as_slice()
            .map_err(|_| bad("normals must be C-contiguous"))?,
        triangles
            .as_slice()
            .map_err(|_| bad("faces must be C-contiguous"))?,
    );
    if vertices.shape()[1] != 3 || normals.shape() != vertices.shape() || triangles.shape()[1] != 3
    {
        return Err(bad("vertices and normals must be (V, 3), faces (F, 3)"));
    }
    let mesh = voxray_core::Mesh {
        vertices: vs.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        normals: ns.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        triangles: ts.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    };
    let camera = camera.to_core().map_err(|e| core_error(py, e))?;
    let (color, ambient, diffuse, specular, shininess) = shading;
    let shading = voxray_core::Shading {
        color,
        ambient,
        diffuse,
        specular,
        shininess,
    };
    let corners = box_corners.map(glam::DVec3::from_array);
    let (img, rc) = detach_catching(py, move || {
        let rc = camera.resolve(&corners)?;
        Ok((voxray_core::render_mesh(&mesh, &rc, &shading, threads)?, rc))
    })?;
    let (h, w) = (rc.height, rc.width);
    let err = |_| errors::internal_error(py, "mesh image buffer has the wrong size");
    let rgba = numpy::ndarray::Array3::from_shape_vec((h, w, 4), img.rgba).map_err(err)?;
    let depth = Array2::from_shape_vec((h, w), img.depth).map_err(err)?;
    let cam = camera_dict(py, &rc)?;
    Ok((rgba.into_pyarray(py), depth.into_pyarray(py), cam))
}

/// A colour render (dvr or iso): returns ((H, W, 4) premultiplied RGBA, (H, W) depth, camera).
/// `behind` (RGBA, depth) is geometry the volume is composited over by depth; `draw_box`
/// draws the bounding box and axes over the result; `prepared` is the volume's kept structures.
#[pyfunction]
#[pyo3(signature = (data, spacing, origin, direction, camera, settings, look, behind=None, draw_box=false, prepared=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn render_rgba<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyAny>,
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    camera: CameraArgs,
    settings: SettingsArgs,
    look: convert::LookArgs,
    behind: Option<(
        numpy::PyReadonlyArray3<'py, f32>,
        numpy::PyReadonlyArray2<'py, f32>,
    )>,
    draw_box: bool,
    prepared: Option<Bound<'py, PyPrepared>>,
) -> PyResult<(
    Bound<'py, numpy::PyArray3<f32>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, PyDict>,
)> {
    let prepared = prepared_of(&prepared);
    let camera = camera.to_core().map_err(|e| core_error(py, e))?;
    let settings = settings.to_core().map_err(|e| core_error(py, e))?;
    let look = look.to_core().map_err(|e| core_error(py, e))?;
    let geometry = Geometry::new(spacing, origin, direction).map_err(|e| core_error(py, e))?;
    let behind = match &behind {
        None => None,
        Some((rgba, depth)) => {
            let bad = |what: &str| errors::parameter_error(py, "behind", what);
            let (h, w) = (camera.height, camera.width);
            if rgba.shape() != [h, w, 4] || depth.shape() != [h, w] {
                return Err(bad(
                    "must be an (H, W, 4) image and an (H, W) depth of the render's size",
                ));
            }
            Some(voxray_core::MeshImage {
                rgba: rgba
                    .as_slice()
                    .map_err(|_| bad("must be C-contiguous"))?
                    .to_vec(),
                depth: depth
                    .as_slice()
                    .map_err(|_| bad("must be C-contiguous"))?
                    .to_vec(),
            })
        }
    };
    let voxels = Voxels::extract(data)?;
    macro_rules! run {
        ($arr:expr, $variant:ident) => {{
            let (slice, dims) = slice_of(py, $arr)?;
            let behind = &behind;
            detach_catching(py, move || {
                let grid = Grid::new(slice, dims)?;
                let volume =
                    AnyVolume::$variant(with_prepared(Volume::new(grid, geometry), prepared));
                let mut img = match behind {
                    None => voxray_core::render_rgba(&volume, &camera, &settings, &look)?,
                    Some(m) => {
                        voxray_core::render_with_mesh(&volume, &camera, &settings, &look, m)?
                    }
                };
                if draw_box {
                    let corners = geometry.box_corners(dims);
                    voxray_core::draw_box(&mut img, &corners, &voxray_core::BoxStyle::default())?;
                }
                Ok(img)
            })?
        }};
    }
    let img = match &voxels {
        Voxels::U8(a) => run!(a, U8),
        Voxels::U16(a) => run!(a, U16),
        Voxels::I16(a) => run!(a, I16),
        Voxels::F32(a) => run!(a, F32),
    };
    let rc = img.camera;
    let (h, w) = (rc.height, rc.width);
    let err = |_| errors::internal_error(py, "image buffer has the wrong size");
    let rgba = numpy::ndarray::Array3::from_shape_vec((h, w, 4), img.rgba).map_err(err)?;
    let depth = Array2::from_shape_vec((h, w), img.depth).map_err(err)?;
    let cam = camera_dict(py, &rc)?;
    Ok((rgba.into_pyarray(py), depth.into_pyarray(py), cam))
}

/// Median seconds to rebuild what a transfer-function change costs a 1D-function render: the
/// function, its two compact per-step tables and the skipping table over them (for
/// benchmarks; the big nearest-entry table is built only by the paths that read it).
#[pyfunction]
fn _time_transfer_function(
    py: Python<'_>,
    points: Vec<(f32, [f32; 4])>,
    repeat: usize,
) -> PyResult<f64> {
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
fn _mc_slab_times(py: Python<'_>, data: &Bound<'_, PyAny>, level: f32) -> PyResult<Vec<f64>> {
    let voxels = Voxels::extract(data)?;
    macro_rules! run {
        ($arr:expr) => {{
            let (slice, dims) = slice_of(py, $arr)?;
            detach_catching(py, move || {
                let grid = Grid::new(slice, dims)?;
                Ok(voxray_core::isosurface_slab_times(&grid, level))
            })?
        }};
    }
    Ok(match &voxels {
        Voxels::U8(a) => run!(a),
        Voxels::U16(a) => run!(a),
        Voxels::I16(a) => run!(a),
        Voxels::F32(a) => run!(a),
    })
}

/// Check a geometry without rendering (raises the same errors `render` would).
#[pyfunction]
fn check_geometry(
    py: Python<'_>,
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
) -> PyResult<()> {
    Geometry::new(spacing, origin, direction)
        .map(|_| ())
        .map_err(|e| core_error(py, e))
}

/// Panic inside the core on purpose, to show that a panic arrives as `VoxrayError`.
#[pyfunction]
fn _panic_for_tests(py: Python<'_>) -> PyResult<()> {
    detach_catching(py, || -> voxray_core::Result<()> {
        panic!("deliberate test panic")
    })
}

/// The compiled core of voxray.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPrepared>()?;
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::render_brick, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::combine_partials, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::finish_partial, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::brick_order, m)?)?;
    m.add_function(wrap_pyfunction!(bricks::isosurface_brick, m)?)?;
    m.add_function(wrap_pyfunction!(_time_transfer_function, m)?)?;
    m.add_function(wrap_pyfunction!(_mc_slab_times, m)?)?;
    m.add_function(wrap_pyfunction!(check_geometry, m)?)?;
    m.add_function(wrap_pyfunction!(resample, m)?)?;
    m.add_function(wrap_pyfunction!(isosurface, m)?)?;
    m.add_function(wrap_pyfunction!(mesh_stats, m)?)?;
    m.add_function(wrap_pyfunction!(slice, m)?)?;
    m.add_function(wrap_pyfunction!(contours, m)?)?;
    m.add_function(wrap_pyfunction!(render_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(render_rgba, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_tests, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
