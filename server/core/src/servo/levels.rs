//! The servo's image pyramid: one [`Level`] per resolution, each holding the desired image
//! (raw and as used), its gradient made that of what moves (a flat field), the normal
//! equations at the desired image, and the work buffers the current image is processed into,
//! all allocated once by [`build`].

use super::{Geometry, MatrixAt, Servo, ServoParams};
use crate::camera::{CameraModel, DepthField};
use crate::defocus::{Defocus, didz_into};
use crate::feature::{DesiredRows, NormalEquations, accumulate_defocused};
use crate::filters::{Roi, Scratch, downsample2, gaussian, gradient_with};
use crate::flat_field::FlatField;
use crate::image::ImageF32;
use crate::mapping::{Mapped, Mapping};
use crate::robust::RobustWeights;

pub(super) struct Level {
    pub(super) cam: CameraModel,
    pub(super) roi: Roi,
    /// The desired image at this level, before the level's blur (the pyramid chain).
    pub(super) des_raw: ImageF32,
    /// The desired image as the servo uses it at this level (blurred at coarse levels).
    pub(super) des: ImageF32,
    /// The current image at this level, before the blur (the pyramid chain).
    pub(super) cur_raw: ImageF32,
    /// The current image as used (blurred at coarse levels).
    pub(super) cur: ImageF32,
    /// a I* + b, when the photometric model is on.
    pub(super) des_adj: ImageF32,
    /// The robust weights, when on.
    pub(super) weights: RobustWeights,
    pub(super) blur: Option<f64>,
    pub(super) work: ImageF32,
    pub(super) gx: ImageF32,
    pub(super) gy: ImageF32,
    /// ∂I/∂Z of the image the matrix is taken at, when the defocus term is on.
    pub(super) didz: ImageF32,
    pub(super) desired_normal: NormalEquations,
    pub(super) rows: Option<DesiredRows>,
    /// ∇ln F at this level, when the believed optics have a flat field: every gradient the
    /// matrix takes is then that of what moves, ∇I − I ∇ln F ([`crate::flat_field`]).
    pub(super) flat: Option<(ImageF32, ImageF32)>,
}

impl Level {
    /// The gradient `gx`, `gy` just taken of `img` made that of what moves (a flat field).
    pub(super) fn unshade(
        flat: &Option<(ImageF32, ImageF32)>,
        img: &ImageF32,
        roi: &Roi,
        gx: &mut ImageF32,
        gy: &mut ImageF32,
    ) {
        if let Some((fx, fy)) = flat {
            FlatField::correct_gradient(img, fx, fy, roi, gx, gy);
        }
    }
}

/// The pyramid of `params.pyramid_levels` levels (one for a mapped feature, which is defined on
/// the full image only; none coarser than 16 pixels): 2×2 box averages of `desired`, intrinsics
/// halved per level ([`CameraModel::downsampled`]), the coarse levels blurred by
/// `coarse_blur_sigma`. With a mapping, its work on the full-resolution level.
pub(super) fn build(
    params: &ServoParams,
    geometry: &Geometry,
    desired: &ImageF32,
    desired_depth: &DepthField,
    defocus: Option<&Defocus>,
    mapping: Option<Mapping>,
    scratch: &mut Scratch,
) -> (Vec<Level>, Option<Box<Mapped>>) {
    let mut levels: Vec<Level> = Vec::new();
    let mut cam = geometry.camera;
    // A mapped feature is defined on the full image only.
    let nlev = if mapping.is_some() { 1 } else { params.pyramid_levels.max(1) };
    let mut mapped = None;
    for l in 0..nlev {
        if l > 0 {
            if cam.width / 2 < 16 || cam.height / 2 < 16 {
                break;
            }
            cam = cam.downsampled();
        }
        let (w, h) = (cam.width, cam.height);
        let mut des_raw = ImageF32::new(w, h);
        if l == 0 {
            des_raw.data.copy_from_slice(&desired.data);
        } else {
            downsample2(&levels[l - 1].des_raw, &mut des_raw);
        }
        let blur = (l > 0 && params.coarse_blur_sigma > 0.0).then_some(params.coarse_blur_sigma);
        let mut des = des_raw.clone();
        if let Some(sigma) = blur {
            gaussian(&des_raw, sigma, &mut des, scratch);
        }
        let mut dgx = ImageF32::new(w, h);
        let mut dgy = ImageF32::new(w, h);
        gradient_with(params.gradient, &des, &mut dgx, &mut dgy);
        let roi = Roi::inset(w, h, (params.border >> l).max(params.gradient.reach() + 1));
        let flat = geometry.optics.flat_field.map(|f| {
            assert!(
                f.width == desired.width && f.height == desired.height,
                "the flat field was measured at another image size"
            );
            let (mut fx, mut fy) = (ImageF32::new(w, h), ImageF32::new(w, h));
            f.planes_into(l, &mut fx, &mut fy);
            (fx, fy)
        });
        Level::unshade(&flat, &des, &roi, &mut dgx, &mut dgy);
        // The defocus term at full resolution only: blur is a fine-scale signal, weak where
        // the coarse levels' own blur dominates, and it misleads until the image is aligned.
        let mut didz = ImageF32::new(0, 0);
        if let Some(def) = defocus.filter(|_| l == 0) {
            didz = ImageF32::new(w, h);
            didz_into(def, &cam, desired_depth, &roi, &des, &mut didz);
        }
        let didz_des = (defocus.is_some() && l == 0).then_some(&didz);
        let rows = if params.matrix == MatrixAt::Desired || mapping.is_some() {
            Some(DesiredRows::new(&cam, desired_depth, &roi, &dgx, &dgy, didz_des))
        } else {
            None
        };
        if let (Some(m), Some(r)) = (mapping.clone(), rows.as_ref()) {
            assert_eq!(roi, Servo::roi_for(params, w, h), "the mapping's region is the servo's");
            mapped = Some(Box::new(Mapped::new(m, roi, &des, r.planes())));
        }
        let mut desired_normal = NormalEquations::default();
        accumulate_defocused(&cam, desired_depth, &roi, &dgx, &dgy, didz_des, &des, &des, None, &mut desired_normal);
        levels.push(Level {
            cam,
            roi,
            des_raw,
            des,
            // Level 0 works on the caller's image directly.
            cur_raw: if l == 0 { ImageF32::new(0, 0) } else { ImageF32::new(w, h) },
            cur: if l == 0 { ImageF32::new(0, 0) } else { ImageF32::new(w, h) },
            des_adj: if params.photometric { ImageF32::new(w, h) } else { ImageF32::new(0, 0) },
            weights: if params.robust { RobustWeights::new(w, h, &roi) } else { RobustWeights::none() },
            blur,
            work: ImageF32::new(w, h),
            gx: ImageF32::new(w, h),
            gy: ImageF32::new(w, h),
            didz,
            desired_normal,
            rows,
            flat,
        });
    }
    (levels, mapped)
}
