//! Renders: projections and colour (DVR, iso), with geometry behind and the box drawn over.

use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{array2, array3, VolumeArg};
use crate::convert::{CameraArgs, LookArgs, SettingsArgs};
use crate::errors::{parameter, Result};
use crate::{with_grid, PyCancel};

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

/// Render a projection of `volume` (see `VolumeArg`); `camera` and `settings` are dicts (see
/// `convert.rs`). Returns a dict of `values`, `hit`, `depth` (or None), `step`, `camera`.
#[pyfunction]
#[pyo3(signature = (volume, camera, settings, cancel=None))]
pub fn render<'py>(
    py: Python<'py>,
    volume: VolumeArg<'py>,
    camera: CameraArgs,
    settings: SettingsArgs,
    cancel: Option<Bound<'py, PyCancel>>,
) -> Result<Bound<'py, PyDict>> {
    let cancel = cancel.as_ref().map(|c| &c.get().0);
    let camera = camera.to_core()?;
    let settings = settings.to_core()?;
    let geometry = volume.geometry()?;
    let prepared = volume.prepared();
    let image = with_grid!(py, &volume.voxels()?, |grid| {
        let mut v = voxray_core::Volume::new(grid, geometry);
        if let Some(p) = prepared {
            v = v.with_prepared(p);
        }
        voxray_core::render_cancellable(&v.into(), &camera, &settings, cancel)
    })?;
    let shape = (image.height, image.width);
    let out = PyDict::new(py);
    out.set_item("values", array2(py, shape, image.values)?)?;
    out.set_item("hit", array2(py, shape, image.hit)?)?;
    match image.depth {
        Some(d) => out.set_item("depth", array2(py, shape, d)?)?,
        None => out.set_item("depth", py.None())?,
    }
    out.set_item("step", image.step)?;
    out.set_item("camera", camera_dict(py, &image.camera)?)?;
    Ok(out)
}

/// A colour render (dvr or iso): returns ((H, W, 4) premultiplied RGBA, (H, W) depth, camera).
/// `behind` (RGBA, depth) is geometry the volume is composited over by depth; `draw_box`
/// draws the bounding box and axes over the result.
#[pyfunction]
#[pyo3(signature = (volume, camera, settings, look, behind=None, draw_box=false, cancel=None))]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
pub fn render_rgba<'py>(
    py: Python<'py>,
    volume: VolumeArg<'py>,
    camera: CameraArgs,
    settings: SettingsArgs,
    look: LookArgs,
    behind: Option<(
        numpy::PyReadonlyArray3<'py, f32>,
        numpy::PyReadonlyArray2<'py, f32>,
    )>,
    draw_box: bool,
    cancel: Option<Bound<'py, PyCancel>>,
) -> Result<(
    Bound<'py, numpy::PyArray3<f32>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, PyDict>,
)> {
    use numpy::PyUntypedArrayMethods;
    let cancel = cancel.as_ref().map(|c| &c.get().0);
    let camera = camera.to_core()?;
    let settings = settings.to_core()?;
    let look = look.to_core()?;
    let geometry = volume.geometry()?;
    let prepared = volume.prepared();
    let behind = match &behind {
        None => None,
        Some((rgba, depth)) => {
            let bad = |what| parameter("behind", what);
            let (h, w) = (camera.height, camera.width);
            if rgba.shape() != [h, w, 4] || depth.shape() != [h, w] {
                return Err(bad(
                    "must be an (H, W, 4) image and an (H, W) depth of the render's size",
                ));
            }
            let plain =
                |a: Option<&[f32]>| a.map(<[f32]>::to_vec).ok_or(bad("must be C-contiguous"));
            Some(voxray_core::MeshImage {
                rgba: plain(rgba.as_slice().ok())?,
                depth: plain(depth.as_slice().ok())?,
            })
        }
    };
    let behind = &behind;
    let img = with_grid!(py, &volume.voxels()?, |grid| {
        let dims = grid.dims();
        let mut v = voxray_core::Volume::new(grid, geometry);
        if let Some(p) = prepared {
            v = v.with_prepared(p);
        }
        let v = v.into();
        let mut img = match behind {
            None => {
                voxray_core::render_rgba_cancellable(&v, &camera, &settings, &look, None, cancel)?
            }
            Some(m) => voxray_core::render_with_mesh(&v, &camera, &settings, &look, m)?,
        };
        if draw_box {
            let corners = geometry.box_corners(dims);
            voxray_core::draw_box(&mut img, &corners, &voxray_core::BoxStyle::default())?;
        }
        Ok(img)
    })?;
    let rc = img.camera;
    let (h, w) = (rc.height, rc.width);
    Ok((
        array3(py, (h, w, 4), img.rgba)?,
        array2(py, (h, w), img.depth)?,
        camera_dict(py, &rc)?,
    ))
}
