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

/// One layer as the Python package passes it: the volume, its transfer function's control
/// points (the layer's opacity folded in) and whether it is sampled nearest (labels).
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct LayerArg<'py> {
    volume: VolumeArg<'py>,
    points: Vec<(f32, [f32; 4])>,
    nearest: bool,
    surface: bool,
}

/// A brick of a layered render as the Python package passes it (see
/// `voxray_core::LayerBrick`): the base's whole grid, the voxels the brick owns and, per layer,
/// `(offset, dims)` of its block in its whole volume.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct LayerBrickArg {
    dims: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
    direction: [[f64; 3]; 3],
    lo: [usize; 3],
    hi: [usize; 3],
    blocks: Vec<([usize; 3], [usize; 3])>,
}

impl LayerBrickArg {
    fn to_core(&self) -> Result<voxray_core::LayerBrick> {
        Ok(voxray_core::LayerBrick {
            global: voxray_core::GlobalGrid {
                dims: self.dims,
                geometry: voxray_core::Geometry::new(self.spacing, self.origin, self.direction)?,
            },
            lo: self.lo,
            hi: self.hi,
            blocks: self
                .blocks
                .iter()
                .map(|&(offset, dims)| voxray_core::LayerBlock { offset, dims })
                .collect(),
        })
    }
}

/// A layered render (see `voxray_core::render_layers`), or one brick of it when `brick` is
/// given (`voxray_core::render_layers_brick`): returns ((H, W, 4) premultiplied RGBA, (H, W)
/// depth, camera).
#[pyfunction]
#[pyo3(signature = (layers, camera, settings, blend, reference_step, early_stop, lighting, cancel=None, brick=None))]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
pub fn render_layers<'py>(
    py: Python<'py>,
    layers: Vec<LayerArg<'py>>,
    camera: CameraArgs,
    settings: SettingsArgs,
    blend: &str,
    reference_step: f64,
    early_stop: f32,
    lighting: ([f32; 4], Option<[f64; 3]>),
    cancel: Option<Bound<'py, PyCancel>>,
    brick: Option<LayerBrickArg>,
) -> Result<(
    Bound<'py, numpy::PyArray3<f32>>,
    Bound<'py, numpy::PyArray2<f32>>,
    Bound<'py, PyDict>,
)> {
    use crate::args::{slice_of, Voxels};
    let brick = brick.map(|b| b.to_core()).transpose()?;
    let ([ambient, diffuse, specular, shininess], direction) = lighting;
    let cancel = cancel.as_ref().map(|c| &c.get().0);
    let camera = camera.to_core()?;
    let settings = settings.to_core()?;
    let how = voxray_core::LayerSettings {
        blend: voxray_core::Blend::parse(blend)?,
        reference_step,
        early_stop,
        lighting: voxray_core::Lighting {
            ambient,
            diffuse,
            specular,
            shininess,
            direction,
        },
    };
    let voxels = layers
        .iter()
        .map(|l| Ok((l.volume.voxels()?, l.volume.geometry()?)))
        .collect::<Result<Vec<_>>>()?;
    let mut core_layers = Vec::with_capacity(layers.len());
    for (l, (v, geometry)) in layers.iter().zip(&voxels) {
        fn volume<'a, T: numpy::Element + voxray_core::Voxel>(
            a: &'a numpy::PyReadonlyArray3<'_, T>,
            geometry: voxray_core::Geometry,
            prepared: Option<&'a voxray_core::Prepared>,
        ) -> Result<voxray_core::AnyVolume<'a>> {
            let (s, d) = slice_of(a)?;
            let grid = voxray_core::Grid::new(s, d)?;
            let v = voxray_core::Volume::new(grid, geometry);
            Ok(match prepared {
                Some(p) => v.with_prepared(p),
                None => v,
            }
            .into())
        }
        let kept = l.volume.prepared();
        let volume = match v {
            Voxels::U8(a) => volume(a, *geometry, kept)?,
            Voxels::U16(a) => volume(a, *geometry, kept)?,
            Voxels::I16(a) => volume(a, *geometry, kept)?,
            Voxels::F32(a) => volume(a, *geometry, kept)?,
        };
        core_layers.push(voxray_core::Layer {
            volume,
            transfer_function: voxray_core::TransferFunction::from_points(&l.points)?,
            interpolation: if l.nearest {
                voxray_core::Interpolation::Nearest
            } else {
                voxray_core::Interpolation::Trilinear
            },
            surface: l.surface,
        });
    }
    let img = crate::errors::detach_catching(py, || match &brick {
        None => voxray_core::render_layers(&core_layers, &camera, &settings, &how, cancel),
        Some(b) => {
            voxray_core::render_layers_brick(&core_layers, b, &camera, &settings, &how, cancel)
        }
    })?;
    let rc = img.camera;
    let (h, w) = (rc.height, rc.width);
    Ok((
        array3(py, (h, w, 4), img.rgba)?,
        array2(py, (h, w), img.depth)?,
        camera_dict(py, &rc)?,
    ))
}

/// The max blend's image from per-layer maxima folded over bricks (see
/// `voxray_core::colour_layer_maxima`): `maxima` and `depths` are (L, H, W), `points` each
/// layer's control points; returns ((H, W, 4) premultiplied RGBA, (H, W) depth).
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn colour_layer_maxima<'py>(
    py: Python<'py>,
    points: Vec<Vec<(f32, [f32; 4])>>,
    maxima: numpy::PyReadonlyArray3<'py, f32>,
    depths: numpy::PyReadonlyArray3<'py, f32>,
) -> Result<(
    Bound<'py, numpy::PyArray3<f32>>,
    Bound<'py, numpy::PyArray2<f32>>,
)> {
    use numpy::PyUntypedArrayMethods;
    let shape = maxima.shape().to_vec();
    if depths.shape() != shape.as_slice() || shape[0] != points.len() {
        let message = format!(
            "takes (layers, height, width) maxima and depths for {} layers, got {:?} and {:?}",
            points.len(),
            shape,
            depths.shape()
        );
        return Err(parameter("maxima", &message));
    }
    let (h, w) = (shape[1], shape[2]);
    let functions = points
        .iter()
        .map(|p| voxray_core::TransferFunction::from_points(p))
        .collect::<voxray_core::Result<Vec<_>>>()?;
    let m = maxima
        .as_slice()
        .map_err(|_| parameter("maxima", "must be C-contiguous"))?;
    let d = depths
        .as_slice()
        .map_err(|_| parameter("depths", "must be C-contiguous"))?;
    let n = h * w;
    let m: Vec<&[f32]> = m.chunks(n.max(1)).take(points.len()).collect();
    let d: Vec<&[f32]> = d.chunks(n.max(1)).take(points.len()).collect();
    let (rgba, depth) = crate::errors::detach_catching(py, || {
        voxray_core::colour_layer_maxima(&functions, &m, &d)
    })?;
    Ok((array3(py, (h, w, 4), rgba)?, array2(py, (h, w), depth)?))
}
