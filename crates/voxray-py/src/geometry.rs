//! Geometry out of volumes: marching-cubes meshes and their statistics, mesh renders, slices,
//! contours, resampling.

use numpy::PyUntypedArrayMethods;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{array2, array3, ExecArgs, VolumeArg};
use crate::convert::{self, CameraArgs};
use crate::errors::{detach_catching, parameter, Result};
use crate::render::camera_dict;
use crate::with_grid;

/// A mesh as (vertices (V, 3) f64 world, normals (V, 3) f32, triangles (F, 3) u32).
pub(crate) type MeshArrays<'py> = (
    Bound<'py, numpy::PyArray2<f64>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, numpy::PyArray2<u32>>,
);

/// `mesh` as numpy arrays.
pub(crate) fn mesh_arrays(py: Python<'_>, mesh: voxray_core::Mesh) -> Result<MeshArrays<'_>> {
    let (nv, nt) = (mesh.vertices.len(), mesh.triangles.len());
    Ok((
        array2(py, (nv, 3), mesh.vertices.into_flattened())?,
        array2(py, (nv, 3), mesh.normals.into_flattened())?,
        array2(py, (nt, 3), mesh.triangles.into_flattened())?,
    ))
}

/// A mesh from numpy arrays (normals optional), checked.
fn mesh_of(
    vertices: &numpy::PyReadonlyArray2<'_, f64>,
    normals: Option<&numpy::PyReadonlyArray2<'_, f32>>,
    triangles: &numpy::PyReadonlyArray2<'_, u32>,
) -> Result<voxray_core::Mesh> {
    let bad = |what| parameter("mesh", what);
    if vertices.shape()[1] != 3 || triangles.shape()[1] != 3 {
        return Err(bad("vertices and triangles must have 3 columns"));
    }
    if normals.is_some_and(|n| n.shape() != vertices.shape()) {
        return Err(bad("normals must be (V, 3), as the vertices"));
    }
    let contiguous = || bad("arrays must be C-contiguous");
    let vs = vertices.as_slice().map_err(|_| contiguous())?;
    let ts = triangles.as_slice().map_err(|_| contiguous())?;
    let nv = vertices.shape()[0];
    if ts.iter().any(|&i| i as usize >= nv) {
        return Err(bad("a triangle refers to a vertex that does not exist"));
    }
    let normals = match normals {
        None => Vec::new(),
        Some(n) => n
            .as_slice()
            .map_err(|_| contiguous())?
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
    };
    Ok(voxray_core::Mesh {
        vertices: vs.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        normals,
        triangles: ts.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    })
}

/// Marching cubes of `volume` at `level`.
#[pyfunction]
pub fn isosurface<'py>(
    py: Python<'py>,
    volume: VolumeArg<'py>,
    level: f32,
    exec: ExecArgs,
    max_triangles: usize,
) -> Result<MeshArrays<'py>> {
    let geometry = volume.geometry()?;
    let settings = voxray_core::IsoSettings {
        level,
        exec: exec.to_core()?,
        max_triangles,
    };
    let voxels = volume.voxels()?;
    // A vertex lands on a voxel centre only where a voxel equals the level: never for integer
    // voxels and a level between whole numbers, which then need no merging.
    let integer = !matches!(voxels, crate::args::Voxels::F32(_));
    let merge = !(integer && level.fract() != 0.0);
    let mesh = with_grid!(py, &voxels, |grid| {
        let mesh = voxray_core::isosurface(&grid, &geometry, &settings)?;
        if !merge {
            return Ok(mesh);
        }
        settings
            .exec
            .run(|| voxray_core::merge_at_voxels(mesh, &geometry))
    })?;
    mesh_arrays(py, mesh)
}

/// Mesh statistics as a dict.
#[pyfunction]
pub fn mesh_stats<'py>(
    py: Python<'py>,
    vertices: numpy::PyReadonlyArray2<'py, f64>,
    triangles: numpy::PyReadonlyArray2<'py, u32>,
) -> Result<Bound<'py, PyDict>> {
    let mesh = mesh_of(&vertices, None, &triangles)?;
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

/// The camera as it frames a box with `box_corners` (8 world points), without rendering: the
/// dict every image keeps (for camera paths that interpolate between views).
#[pyfunction]
pub fn resolve_camera<'py>(
    py: Python<'py>,
    box_corners: [[f64; 3]; 8],
    camera: CameraArgs,
) -> Result<Bound<'py, PyDict>> {
    let camera = camera.to_core()?;
    let rc = camera.resolve(&box_corners.map(glam::DVec3::from_array))?;
    Ok(camera_dict(py, &rc)?)
}

/// Rasterize a mesh under a camera framed on `box_corners` (8 world points): returns
/// ((H, W, 4) premultiplied RGBA float32, (H, W) depth, camera dict).
#[pyfunction]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn render_mesh<'py>(
    py: Python<'py>,
    vertices: numpy::PyReadonlyArray2<'py, f64>,
    normals: numpy::PyReadonlyArray2<'py, f32>,
    triangles: numpy::PyReadonlyArray2<'py, u32>,
    box_corners: [[f64; 3]; 8],
    camera: CameraArgs,
    shading: ([f32; 3], f32, f32, f32, f32),
    exec: ExecArgs,
) -> Result<(
    Bound<'py, numpy::PyArray3<f32>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, PyDict>,
)> {
    let mesh = mesh_of(&vertices, Some(&normals), &triangles)?;
    let camera = camera.to_core()?;
    let exec = exec.to_core()?;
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
        Ok((voxray_core::render_mesh(&mesh, &rc, &shading, &exec)?, rc))
    })?;
    let (h, w) = (rc.height, rc.width);
    Ok((
        array3(py, (h, w, 4), img.rgba)?,
        array2(py, (h, w), img.depth)?,
        camera_dict(py, &rc)?,
    ))
}

/// A slice: `plane` is (centre, normal, up, pixel_u, pixel_v, width, height); `slab` is
/// (thickness, mode, step) or None. Returns the (height, width) float32 image.
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn slice<'py>(
    py: Python<'py>,
    volume: VolumeArg<'py>,
    plane: ([f64; 3], [f64; 3], [f64; 3], f64, f64, usize, usize),
    interpolation: &str,
    slab: Option<(f64, String, Option<f64>)>,
    fill: f32,
    exec: ExecArgs,
) -> Result<Bound<'py, numpy::PyArray2<f32>>> {
    let geometry = volume.geometry()?;
    let (centre, normal, up, pu, pv, w, h) = plane;
    let plane = voxray_core::Plane {
        centre,
        normal,
        up,
        pixel: [pu, pv],
        size: [w, h],
    };
    let interpolation = convert::interpolation(interpolation)?;
    let slab = match slab {
        None => None,
        Some((thickness, mode, step)) => Some(voxray_core::Slab {
            thickness,
            mode: convert::slab_mode(&mode)?,
            step,
        }),
    };
    let exec = exec.to_core()?;
    let values = with_grid!(py, &volume.voxels()?, |grid| {
        voxray_core::slice(&grid, &geometry, &plane, interpolation, slab, fill, &exec)
    })?;
    array2(py, (h, w), values)
}

/// Contour lines of a (H, W) float32 image: a list of ((N, 2) row/col points, closed).
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn contours<'py>(
    py: Python<'py>,
    image: numpy::PyReadonlyArray2<'py, f32>,
    level: f32,
) -> Result<Vec<(Bound<'py, numpy::PyArray2<f64>>, bool)>> {
    let (h, w) = (image.shape()[0], image.shape()[1]);
    let values = image
        .as_slice()
        .map_err(|_| parameter("image", "must be C-contiguous"))?;
    let lines = detach_catching(py, move || voxray_core::contours(values, w, h, level))?;
    lines
        .into_iter()
        .map(|l| {
            let n = l.points.len();
            Ok((array2(py, (n, 2), l.points.into_flattened())?, l.closed))
        })
        .collect()
}

/// Resample to `new_spacing` (x, y, z) over the same box; returns (values zyx float32, origin).
#[pyfunction]
pub fn resample<'py>(
    py: Python<'py>,
    volume: VolumeArg<'py>,
    new_spacing: [f64; 3],
    max_voxels: usize,
    exec: ExecArgs,
) -> Result<(Bound<'py, numpy::PyArray3<f32>>, [f64; 3])> {
    let geometry = volume.geometry()?;
    let exec = exec.to_core()?;
    let r = with_grid!(py, &volume.voxels()?, |grid| {
        voxray_core::resample(&grid, &geometry, new_spacing, max_voxels, &exec)
    })?;
    let [nx, ny, nz] = r.dims;
    Ok((array3(py, (nz, ny, nx), r.values)?, r.geometry.origin))
}

/// Check a geometry without rendering (raises the same errors `render` would).
#[pyfunction]
pub fn check_geometry(spacing: [f64; 3], origin: [f64; 3], direction: [[f64; 3]; 3]) -> Result<()> {
    voxray_core::Geometry::new(spacing, origin, direction)?;
    Ok(())
}
