//! Python dicts and strings into core types: the one place where string options become enums.
//! The Python package has already validated types and names; the core validates values.

use pyo3::prelude::*;

use voxray_core::{Camera, Error, Interpolation, Mode, Orientation, Projection, RenderSettings};

use crate::args::ExecArgs;

/// The camera as the Python package passes it.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct CameraArgs {
    projection: String,
    fov: f64,
    orientation: String,
    angles: [f64; 3],
    eye: [f64; 3],
    target: Option<[f64; 3]>,
    up: [f64; 3],
    width: usize,
    height: usize,
    zoom: f64,
    view_width: Option<f64>,
}

impl CameraArgs {
    pub fn to_core(&self) -> voxray_core::Result<Camera> {
        let projection = match self.projection.as_str() {
            "orthographic" => Projection::Orthographic,
            "perspective" => Projection::Perspective { fov_deg: self.fov },
            other => {
                return Err(choice(
                    "projection",
                    &["orthographic", "perspective"],
                    other,
                ))
            }
        };
        let [a, b, c] = self.angles;
        let orientation = match self.orientation.as_str() {
            "orbit" => Orientation::Orbit {
                azimuth: a,
                elevation: b,
                roll: c,
            },
            "rotations" => Orientation::Rotations { x: a, y: b, z: c },
            "look_at" => Orientation::LookAt {
                eye: self.eye,
                target: self.target.unwrap_or([0.0; 3]),
                up: self.up,
            },
            other => {
                return Err(choice(
                    "orientation",
                    &["orbit", "rotations", "look_at"],
                    other,
                ))
            }
        };
        let camera = Camera {
            projection,
            orientation,
            width: self.width,
            height: self.height,
            zoom: self.zoom,
            view_width: self.view_width,
            target: self.target,
        };
        camera.validate()?;
        Ok(camera)
    }
}

/// Render settings as the Python package passes them; `mode` only for projections.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct SettingsArgs {
    mode: Option<String>,
    interpolation: String,
    step: Option<f64>,
    jitter: Option<u64>,
    background: f32,
    depth: bool,
    skipping: bool,
    exec: ExecArgs,
    max_samples: f64,
    clip_planes: Vec<([f64; 3], [f64; 3])>,
    crop: Option<[[f64; 3]; 2]>,
}

impl SettingsArgs {
    pub fn to_core(&self) -> voxray_core::Result<RenderSettings> {
        let interpolation = interpolation(&self.interpolation)?;
        let mut clipping = voxray_core::Clipping {
            crop: self.crop,
            ..Default::default()
        };
        if self.clip_planes.len() > voxray_core::MAX_CLIP_PLANES {
            return Err(Error::Parameter {
                name: "clip_planes",
                message: format!(
                    "at most {} planes, got {}",
                    voxray_core::MAX_CLIP_PLANES,
                    self.clip_planes.len()
                ),
            });
        }
        for (slot, &(point, normal)) in clipping.planes.iter_mut().zip(&self.clip_planes) {
            *slot = Some(voxray_core::ClipPlane { point, normal });
        }
        let settings = RenderSettings {
            // Colour renders draw their look and never read the mode.
            mode: match &self.mode {
                Some(m) => Mode::parse(m)?,
                None => RenderSettings::default().mode,
            },
            interpolation,
            step: self.step,
            jitter_seed: self.jitter,
            background: self.background,
            depth: self.depth,
            skipping: self.skipping,
            exec: self.exec.to_core()?,
            max_samples: self.max_samples,
            clipping,
        };
        settings.validate()?;
        Ok(settings)
    }
}

/// `interpolation` by name.
pub fn interpolation(name: &str) -> voxray_core::Result<Interpolation> {
    match name {
        "nearest" => Ok(Interpolation::Nearest),
        "trilinear" => Ok(Interpolation::Trilinear),
        other => Err(choice("interpolation", &["nearest", "trilinear"], other)),
    }
}

/// A thick slab's reduction by name.
pub fn slab_mode(name: &str) -> voxray_core::Result<voxray_core::SlabMode> {
    match name {
        "max" => Ok(voxray_core::SlabMode::Max),
        "min" => Ok(voxray_core::SlabMode::Min),
        "mean" => Ok(voxray_core::SlabMode::Mean),
        other => Err(choice("slab", &["max", "min", "mean"], other)),
    }
}

/// The error for a string option outside its allowed names.
pub fn choice(name: &'static str, allowed: &[&str], got: &str) -> Error {
    Error::Parameter {
        name,
        message: format!("must be one of {}, got {got:?}", allowed.join(", ")),
    }
}

/// One 2D transfer-function region: value range, gradient range, RGBA.
type RegionArgs = ([f32; 2], [f32; 2], [f32; 4]);

/// A colour look (dvr or iso) as the Python package passes it.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct LookArgs {
    kind: String,
    points: Vec<(f32, [f32; 4])>,
    reference_step: f64,
    early_stop: f32,
    shade: bool,
    back_to_front: bool,
    level: f32,
    color: [f32; 3],
    lighting: [f32; 4],
    light: Option<[f64; 3]>,
    regions: Option<Vec<RegionArgs>>,
    gradient_opacity: Option<Vec<(f32, f32)>>,
    preintegrated: bool,
}

impl LookArgs {
    pub fn to_core(&self) -> voxray_core::Result<voxray_core::Look> {
        let [ambient, diffuse, specular, shininess] = self.lighting;
        let lighting = voxray_core::Lighting {
            ambient,
            diffuse,
            specular,
            shininess,
            direction: self.light,
        };
        match self.kind.as_str() {
            "dvr" => {
                let classify = match &self.regions {
                    None => voxray_core::Classify::Value(
                        voxray_core::TransferFunction::from_points(&self.points)?,
                    ),
                    Some(regions) => {
                        let regions: Vec<voxray_core::Region2D> = regions
                            .iter()
                            .map(|&(value, gradient, rgba)| voxray_core::Region2D {
                                value,
                                gradient,
                                rgba,
                            })
                            .collect();
                        voxray_core::Classify::ValueGradient(
                            voxray_core::TransferFunction2D::from_regions(&regions)?,
                        )
                    }
                };
                let gradient_opacity = match &self.gradient_opacity {
                    None => None,
                    Some(points) => Some(voxray_core::Curve::from_points(points)?),
                };
                Ok(voxray_core::Look::Dvr(voxray_core::Dvr {
                    classify,
                    gradient_opacity,
                    reference_step: self.reference_step,
                    early_stop: self.early_stop,
                    lighting: self.shade.then_some(lighting),
                    back_to_front: self.back_to_front,
                    preintegrated: self.preintegrated,
                }))
            }
            "iso" => Ok(voxray_core::Look::Iso {
                level: self.level,
                color: self.color,
                lighting,
            }),
            other => Err(choice("mode", &["dvr", "iso"], other)),
        }
    }
}
