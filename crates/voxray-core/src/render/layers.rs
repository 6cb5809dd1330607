//! Rendering several volumes together in one ray pass: the layers' plan.
//!
//! The first layer is the base: its grid carries the rays (its box, crop and clip planes
//! bound the render, the camera frames it), and the others are read at the same world points
//! through [`crate::render::integrate::layers`]. The step follows the finest layer unless
//! given.

use crate::camera::Camera;
use crate::cancel::Cancel;
use crate::error::{ensure_param, Result};
use crate::minmax::MinMaxGrid;
use crate::render::composite::GlobalGrid;
use crate::render::driver::{drive, ColorFilm, Pass, Skip};
use crate::render::integrate::layers::{colour_maxima, AnySampler, Clear, LayerField, Layers};
pub use crate::render::integrate::layers::{Blend, MAX_LAYERS};
use crate::render::lighting::{Lighting, Lights};
use crate::render::look::RgbaImage;
use crate::render::span::Setup;
use crate::render::transfer::{AlphaRange, StepTable, TransferFunction};
use crate::render::RenderSettings;
use crate::sampling::Interpolation;
use crate::volume::AnyVolume;
use crate::with_volume;

impl Blend {
    /// `over`, `additive`, `max` or `color`.
    pub fn parse(name: &str) -> Result<Self> {
        Ok(match name {
            "over" => Blend::Over,
            "additive" => Blend::Additive,
            "max" => Blend::Max,
            "color" => Blend::Color,
            other => {
                return Err(crate::Error::Parameter {
                    name: "blend",
                    message: format!("must be one of over, additive, max, color, got {other:?}"),
                })
            }
        })
    }
}

/// One volume of a layered render and how it is shown.
#[derive(Debug, Clone)]
pub struct Layer<'a> {
    /// The voxels and their placement.
    pub volume: AnyVolume<'a>,
    /// Colour and opacity (per reference step) of a value; a layer's own opacity is folded
    /// into it.
    pub transfer_function: TransferFunction,
    /// Nearest for label maps (label numbers are never blended), trilinear otherwise.
    pub interpolation: Interpolation,
    /// Draw the labels as shaded surfaces (their smoothed boundaries; `over` only).
    pub surface: bool,
}

/// How a layered render composites.
#[derive(Debug, Clone, Copy)]
pub struct LayerSettings {
    /// How the layers' samples combine.
    pub blend: Blend,
    /// World length the transfer functions' opacities are given for.
    pub reference_step: f64,
    /// Rays stop at this opacity.
    pub early_stop: f32,
    /// The shading of label surfaces.
    pub lighting: Lighting,
}

/// Where the voxels given for a layer in a brick of a layered render sit in the layer's
/// whole volume.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerBlock {
    /// Index of the block's first voxel in the whole volume.
    pub offset: [usize; 3],
    /// Voxels per axis of the whole volume.
    pub dims: [usize; 3],
}

/// One brick of a layered render: the part of every ray inside the base voxels `[lo, hi)`
/// it owns, read from each layer's block of voxels around that part.
#[derive(Debug, Clone)]
pub struct LayerBrick {
    /// The base layer's whole grid: it carries the rays and the camera frames it.
    pub global: GlobalGrid,
    /// The first base voxel the brick owns.
    pub lo: [usize; 3],
    /// One past the last base voxel the brick owns.
    pub hi: [usize; 3],
    /// Per layer given, where its block sits in its whole volume.
    pub blocks: Vec<LayerBlock>,
}

/// Ghost voxels a layer's block needs around the world box of a brick: a label surface's
/// smoothed gradient reads two voxels below a sample's cell and three above.
pub const LAYER_GHOST: usize = 3;

/// Render `layers` (the first is the base) seen by `camera`: premultiplied RGBA and depth.
/// `settings.step` of `None` is half the smallest spacing of any layer.
pub fn render_layers(
    layers: &[Layer<'_>],
    camera: &Camera,
    settings: &RenderSettings,
    how: &LayerSettings,
    cancel: Option<&Cancel>,
) -> Result<RgbaImage> {
    validate(layers, settings, how)?;
    let base = &layers[0].volume;
    let global = GlobalGrid {
        dims: base.dims(),
        geometry: *base.geometry(),
    };
    for (i, l) in layers.iter().enumerate().skip(1) {
        ensure_param!(
            overlaps(base, &l.volume),
            "layers",
            "layer {i} does not overlap the base layer's box (no world point lies in both)"
        );
    }
    let finest = layers
        .iter()
        .map(|l| l.volume.geometry().min_spacing())
        .fold(f64::INFINITY, f64::min);
    let settings = RenderSettings {
        step: Some(settings.step.unwrap_or(0.5 * finest)),
        ..*settings
    };
    let whole = |l: &Layer<'_>| LayerBlock {
        offset: [0; 3],
        dims: l.volume.dims(),
    };
    let blocks: Vec<LayerBlock> = layers.iter().map(whole).collect();
    let brick = LayerBrick {
        global,
        lo: [0; 3],
        hi: global.dims,
        blocks,
    };
    integrate(layers, &brick, camera, &settings, how, false, cancel)
}

/// Render one brick of a layered render under the whole render's camera (see
/// [`LayerBrick`]): the premultiplied composite of the samples the brick owns, to be laid
/// over the bricks behind it in visibility order by the over operator.
///
/// Rays do not stop early inside a brick (that depends on what lies in front), and
/// `settings.step` must be given (the whole render's). The over and color blends take every
/// layer at once. The additive blend takes one layer per call (its composites over the bricks
/// are summed afterwards), and so does the max blend, whose brick image holds each ray's raw
/// maximum in red and its depth, `-inf` where it has none: fold the bricks' maxima and
/// colour them with [`colour_layer_maxima`].
pub fn render_layers_brick(
    layers: &[Layer<'_>],
    brick: &LayerBrick,
    camera: &Camera,
    settings: &RenderSettings,
    how: &LayerSettings,
    cancel: Option<&Cancel>,
) -> Result<RgbaImage> {
    validate(layers, settings, how)?;
    ensure_param!(
        settings.step.is_some(),
        "step",
        "a brick of a layered render takes the whole render's step"
    );
    ensure_param!(
        matches!(how.blend, Blend::Over | Blend::Color) || layers.len() == 1,
        "layers",
        "a brick of an additive or max render takes one layer at a time, got {}",
        layers.len()
    );
    ensure_param!(
        brick.blocks.len() == layers.len(),
        "blocks",
        "gives {} blocks for {} layers",
        brick.blocks.len(),
        layers.len()
    );
    for (i, (l, b)) in layers.iter().zip(&brick.blocks).enumerate() {
        let n = l.volume.dims();
        ensure_param!(
            (0..3).all(|c| b.offset[c] + n[c] <= b.dims[c]),
            "blocks",
            "layer {i}'s block of {n:?} voxels at {:?} lies outside its volume of {:?}",
            b.offset,
            b.dims
        );
    }
    let g = brick.global.dims;
    ensure_param!(
        (0..3).all(|c| brick.lo[c] < brick.hi[c] && brick.hi[c] <= g[c]),
        "brick",
        "owns [{:?}, {:?}), not a box inside the base grid of {g:?}",
        brick.lo,
        brick.hi
    );
    let how = LayerSettings {
        early_stop: 1.0,
        ..*how
    };
    integrate(
        layers,
        brick,
        camera,
        settings,
        &how,
        how.blend == Blend::Max,
        cancel,
    )
}

/// Colour the max blend's per-layer maxima folded over the bricks (`maxima[i]` and
/// `depths[i]` for layer `i`'s function `functions[i]`, per pixel; `-inf` where a ray met no
/// sample): the whole render's premultiplied RGBA (4 per pixel) and depth.
pub fn colour_layer_maxima(
    functions: &[TransferFunction],
    maxima: &[&[f32]],
    depths: &[&[f32]],
) -> Result<(Vec<f32>, Vec<f32>)> {
    let n = maxima.first().map_or(0, |m| m.len());
    ensure_param!(
        !functions.is_empty()
            && functions.len() <= MAX_LAYERS
            && maxima.len() == functions.len()
            && depths.len() == functions.len()
            && maxima.iter().chain(depths).all(|m| m.len() == n),
        "maxima",
        "takes 1 to {MAX_LAYERS} layers' maxima and depths, all of one size"
    );
    let tables: Vec<StepTable> = functions.iter().map(|f| f.for_step(1.0, false)).collect();
    let refs: Vec<&StepTable> = tables.iter().collect();
    let (mut rgba, mut depth) = (Vec::with_capacity(4 * n), Vec::with_capacity(n));
    let mut best = vec![(f32::NEG_INFINITY, f32::NAN); functions.len()];
    for p in 0..n {
        for (i, b) in best.iter_mut().enumerate() {
            *b = (maxima[i][p], depths[i][p]);
        }
        let (c, d) = colour_maxima(&refs, &best);
        rgba.extend_from_slice(&c);
        depth.push(d);
    }
    Ok((rgba, depth))
}

/// The checks every layered render makes.
fn validate(layers: &[Layer<'_>], settings: &RenderSettings, how: &LayerSettings) -> Result<()> {
    settings.validate()?;
    ensure_param!(
        !layers.is_empty() && layers.len() <= MAX_LAYERS,
        "layers",
        "takes 1 to {MAX_LAYERS} layers, got {}",
        layers.len()
    );
    ensure_param!(
        how.reference_step.is_finite() && how.reference_step > 0.0,
        "reference_step",
        "must be positive"
    );
    how.lighting.validate()?;
    ensure_param!(
        layers
            .iter()
            .all(|l| !l.surface || how.blend == Blend::Over),
        "surface",
        "label surfaces are drawn with the over blend"
    );
    ensure_param!(
        how.blend != Blend::Color || (3..=4).contains(&layers.len()),
        "layers",
        "a colour volume takes 3 layers (red, green, blue) or 4 (and opacity), got {}",
        layers.len()
    );
    ensure_param!(
        (0.0..=1.0).contains(&how.early_stop),
        "early_stop",
        "must be in [0, 1], got {}",
        how.early_stop
    );
    Ok(())
}

/// The layers' integrator over the rays' parts inside `brick` (the whole base grid for a
/// whole render), `settings.step` given.
fn integrate(
    layers: &[Layer<'_>],
    brick: &LayerBrick,
    camera: &Camera,
    settings: &RenderSettings,
    how: &LayerSettings,
    raw_max: bool,
    cancel: Option<&Cancel>,
) -> Result<RgbaImage> {
    let global = &brick.global;
    let step = settings.resolve_step(global)?;
    let rc = camera.resolve(&global.geometry.box_corners(global.dims))?;
    let ratio = (step / how.reference_step) as f32;
    let fields = settings.exec.run(|| {
        layers
            .iter()
            .zip(&brick.blocks)
            .map(|(l, block)| {
                let g = l.volume.geometry();
                // Positions are found in the whole volume's frame (see `Walk`).
                let (linear, shift) = LayerField::map(&global.geometry, g);
                let table = l.transfer_function.for_step(ratio, false);
                let base = l.transfer_function.for_step(1.0, false);
                // A colour volume's samples are transparent by its opacity layer alone.
                let per_layer = !matches!(how.blend, Blend::Max | Blend::Color);
                let clear = match per_layer && settings.skipping {
                    false => None,
                    true => {
                        let alpha = if l.surface { &base } else { &table }.alpha_range();
                        Some(clear_blocks(&l.volume, &alpha)?)
                    }
                };
                let off = block.offset.map(|o| o as f64);
                Ok(LayerField {
                    sampler: AnySampler::of(&l.volume),
                    interpolation: l.interpolation,
                    linear,
                    shift,
                    lo: off.map(|o| -0.5 - o),
                    hi: [0, 1, 2].map(|c| block.dims[c] as f64 - 0.5 - off[c]),
                    last: l.volume.dims().map(|n| n.saturating_sub(1) as f32),
                    offset: off.map(|o| o as f32),
                    visible: visible_labels(l, &base),
                    vector: !l.surface
                        && block.offset == [0; 3]
                        && AnySampler::of(&l.volume)
                            .vector_kernels(l.interpolation, settings.exec.kernels),
                    table,
                    base,
                    surface: l.surface,
                    grad_to_world: g.gradient_to_world().as_mat3(),
                    clear,
                })
            })
            .collect::<Result<Vec<_>>>()
    })??;
    let f0 = &fields[0];
    let same_grid = fields
        .iter()
        .enumerate()
        .filter(|(i, l)| {
            let same = l.linear == f0.linear && l.shift == f0.shift && l.hi == f0.hi;
            let trilinear = |l: &LayerField| l.interpolation == Interpolation::Trilinear;
            same && trilinear(l)
                && trilinear(f0)
                && layers[*i].volume.dims() == layers[0].volume.dims()
        })
        .fold(0u32, |m, (i, _)| m | 1 << i);
    let integrator = Layers {
        same_grid,
        layers: fields,
        blend: how.blend,
        early_stop: how.early_stop,
        lights: Lights::new(&how.lighting, rc.forward),
        raw_max,
    };
    settings.exec.run(|| -> Result<RgbaImage> {
        let setup = Setup::for_brick(global, brick.lo, brick.hi, step, &settings.clipping, &rc);
        let pass = Pass {
            setup: &setup,
            camera: &rc,
            jitter: settings.jitter_seed,
            far: None,
            skip: Skip::Nothing,
            offset: [0.0; 3],
            vector: false,
            cancel,
        };
        let film: ColorFilm = drive(&integrator, &pass)?;
        Ok(RgbaImage {
            rgba: film.rgba,
            depth: film.depth,
            camera: rc,
        })
    })?
}

/// For a surface layer of uint8 or uint16 labels, whether each label value is visible in
/// `table` (a positive opacity).
fn visible_labels(l: &Layer<'_>, table: &StepTable) -> Option<Vec<bool>> {
    let n = match (&l.volume, l.surface) {
        (AnyVolume::U8(_), true) => 1usize << 8,
        (AnyVolume::U16(_), true) => 1usize << 16,
        _ => return None,
    };
    Some((0..n).map(|v| table.lookup(v as f32)[3] > 0.0).collect())
}

/// The blocks of `volume` in which `alpha` leaves every sample transparent (from the
/// min/max blocks its [`crate::Prepared`] keeps, when it has one).
fn clear_blocks(volume: &AnyVolume<'_>, alpha: &AlphaRange) -> Result<Clear> {
    let built;
    let mm: &MinMaxGrid = match volume.prepared() {
        Some(p) => with_volume!(volume, v => &p.blocks(&v.grid)?.fine),
        None => {
            built = with_volume!(volume, v => MinMaxGrid::build(&v.grid));
            &built
        }
    };
    Ok(Clear {
        clear: mm
            .ranges
            .iter()
            .map(|&(lo, hi)| alpha.max_alpha(lo, hi) <= 0.0)
            .collect(),
        blocks: mm.blocks,
        last: mm.last,
        top: volume.dims().map(|n| n.saturating_sub(2) as f32),
    })
}

/// Whether the boxes of `a` and `b` share a world point: the separating-axis test of two
/// oriented boxes (their face normals and the cross products of their edges).
fn overlaps(a: &AnyVolume<'_>, b: &AnyVolume<'_>) -> bool {
    let ca = a.geometry().box_corners(a.dims());
    let cb = b.geometry().box_corners(b.dims());
    let edges = |c: &[glam::DVec3; 8]| [c[1] - c[0], c[2] - c[0], c[4] - c[0]];
    let (ea, eb) = (edges(&ca), edges(&cb));
    let mut axes = Vec::with_capacity(15);
    axes.extend(ea);
    axes.extend(eb);
    for x in ea {
        for y in eb {
            axes.push(x.cross(y));
        }
    }
    axes.iter().filter(|n| n.length_squared() > 1e-18).all(|n| {
        let range = |c: &[glam::DVec3; 8]| {
            c.iter()
                .map(|p| p.dot(*n))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                    (lo.min(d), hi.max(d))
                })
        };
        let ((a0, a1), (b0, b1)) = (range(&ca), range(&cb));
        a0 <= b1 && b0 <= a1
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::{Geometry, Grid, Volume};

    fn boxed(data: &[u8], n: usize, origin: [f64; 3], direction: [[f64; 3]; 3]) -> AnyVolume<'_> {
        let grid = Grid::new(data, [n, n, n]).unwrap();
        Volume::new(grid, Geometry::new([1.0; 3], origin, direction).unwrap()).into()
    }

    #[test]
    fn boxes_overlap_by_the_separating_axis_test() {
        let data = vec![0u8; 27];
        let eye = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let a = boxed(&data, 3, [0.0; 3], eye);
        // Boxes [-0.5, 2.5]^3: touching at x = 2.5 overlaps, a gap does not.
        assert!(overlaps(&a, &boxed(&data, 3, [3.0, 0.0, 0.0], eye)));
        assert!(!overlaps(&a, &boxed(&data, 3, [3.01, 0.0, 0.0], eye)));
        // A box turned 45 degrees about z: apart, and overlapping.
        let (c, s) = (0.5f64.sqrt(), 0.5f64.sqrt());
        let turned = [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]];
        let far = boxed(&data, 3, [5.2, -0.5, 0.0], turned);
        assert!(!overlaps(&a, &far));
        assert!(overlaps(&a, &boxed(&data, 3, [2.0, 0.0, 0.0], turned)));
    }

    #[test]
    fn a_layer_brick_says_what_it_lacks() {
        let data: Vec<u8> = (0..64).map(|i| (i * 4) as u8).collect();
        let eye = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let layer = |v| Layer {
            volume: v,
            transfer_function: TransferFunction::from_points(&[
                (0.0, [0.0; 4]),
                (255.0, [1.0, 1.0, 1.0, 0.5]),
            ])
            .unwrap(),
            interpolation: Interpolation::Trilinear,
            surface: false,
        };
        let layers = [
            layer(boxed(&data, 4, [0.0; 3], eye)),
            layer(boxed(&data, 4, [0.0; 3], eye)),
        ];
        let whole = LayerBlock {
            offset: [0; 3],
            dims: [4; 3],
        };
        let brick = LayerBrick {
            global: GlobalGrid {
                dims: [4; 3],
                geometry: *layers[0].volume.geometry(),
            },
            lo: [0; 3],
            hi: [2, 4, 4],
            blocks: vec![whole, whole],
        };
        let how = |blend| LayerSettings {
            blend,
            reference_step: 1.0,
            early_stop: 0.99,
            lighting: Lighting::default(),
        };
        let camera = Camera::orbit(30.0, 20.0, 8, 8);
        let stepped = RenderSettings {
            step: Some(0.5),
            ..RenderSettings::default()
        };
        let err = |r: Result<RgbaImage>| r.unwrap_err().to_string();
        let no_step = render_layers_brick(
            &layers,
            &brick,
            &camera,
            &RenderSettings::default(),
            &how(Blend::Over),
            None,
        );
        assert!(err(no_step).contains("step"));
        let two = render_layers_brick(&layers, &brick, &camera, &stepped, &how(Blend::Max), None);
        assert!(err(two).contains("one layer at a time"));
        let outside = LayerBrick {
            blocks: vec![
                whole,
                LayerBlock {
                    offset: [1, 0, 0],
                    dims: [4; 3],
                },
            ],
            ..brick.clone()
        };
        let r = render_layers_brick(
            &layers,
            &outside,
            &camera,
            &stepped,
            &how(Blend::Over),
            None,
        );
        assert!(err(r).contains("outside its volume"));
        let ok = render_layers_brick(&layers, &brick, &camera, &stepped, &how(Blend::Over), None);
        assert!(ok.unwrap().rgba.iter().any(|&a| a > 0.0));
    }

    #[test]
    fn blends_parse_and_bad_names_say_which() {
        assert_eq!(Blend::parse("additive").unwrap(), Blend::Additive);
        assert_eq!(Blend::parse("color").unwrap(), Blend::Color);
        let e = Blend::parse("screen").unwrap_err().to_string();
        assert!(e.contains("blend") && e.contains("screen"), "{e}");
    }
}
