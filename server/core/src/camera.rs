//! Camera models: perspective (eq. 5-7) and parallel (scaled orthographic) projection.
//!
//! Perspective: x = X/Z, y = Y/Z (eq. 5), u = u0 + p_x x, v = v0 + p_y y (eq. 6); p_x, p_y
//! are in pixels (focal length over pixel pitch).
//! Parallel: x = X, y = Y (metres in the camera frame), u = u0 + p_x x, v = v0 + p_y y, with
//! p_x, p_y in pixels per metre (magnification over pixel pitch). Depth does not move a point
//! in the image, but it still enters the interaction matrix through rotations about x and y.

use nalgebra::{Isometry3, Matrix3, Vector3};

/// The projection model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Projection {
    Perspective,
    Parallel,
}

/// Intrinsic parameters: `px`, `py` (pixels, or pixels per metre under parallel projection)
/// and the principal point `u0`, `v0` (pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub px: f64,
    pub py: f64,
    pub u0: f64,
    pub v0: f64,
}

/// A camera: projection, intrinsics and image size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraModel {
    pub projection: Projection,
    pub intrinsics: Intrinsics,
    pub width: usize,
    pub height: usize,
}

/// The specimen plane's depth per pixel, an affine function of normalised coordinates:
/// `a x + b y + c`. Under perspective it is 1/Z (the plane n·X = d gives
/// 1/Z = (n_x x + n_y y + n_z)/d); under parallel projection it is Z itself
/// (Z = (d - n_x x - n_y y)/n_z). A constant depth Z* is `a = b = 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthField {
    pub a: f64,
    pub b: f64,
    pub c: f64,
}

impl CameraModel {
    /// Normalised coordinates of pixel (u, v) (eq. 6 inverted).
    #[inline]
    pub fn normalized(&self, u: f64, v: f64) -> (f64, f64) {
        let k = &self.intrinsics;
        ((u - k.u0) / k.px, (v - k.v0) / k.py)
    }

    /// Pixel coordinates of a point in the camera frame, or None behind the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        let k = &self.intrinsics;
        match self.projection {
            Projection::Perspective => {
                if p.z <= 0.0 {
                    return None;
                }
                Some((k.u0 + k.px * p.x / p.z, k.v0 + k.py * p.y / p.z))
            }
            Projection::Parallel => Some((k.u0 + k.px * p.x, k.v0 + k.py * p.y)),
        }
    }

    /// The homography (an affine map under parallel projection) from the plane z = 0 of a frame
    /// `o` to pixels: (u, v, w)ᵀ = H (s, t, 1)ᵀ for the plane point (s, t, 0) in o.
    pub fn image_from_plane(&self, camera_from_plane: &Isometry3<f64>) -> Matrix3<f64> {
        let k = &self.intrinsics;
        let r = camera_from_plane.rotation.to_rotation_matrix();
        let r = r.matrix();
        let t = camera_from_plane.translation.vector;
        let kmat = Matrix3::new(k.px, 0.0, k.u0, 0.0, k.py, k.v0, 0.0, 0.0, 1.0);
        match self.projection {
            Projection::Perspective => {
                let m = Matrix3::from_columns(&[r.column(0).into(), r.column(1).into(), t]);
                kmat * m
            }
            Projection::Parallel => {
                let m = Matrix3::new(r[(0, 0)], r[(0, 1)], t.x, r[(1, 0)], r[(1, 1)], t.y, 0.0, 0.0, 1.0);
                kmat * m
            }
        }
    }

    /// The depth field of the plane z = 0 of frame `o` (see [`DepthField`]).
    pub fn depth_field(&self, camera_from_plane: &Isometry3<f64>) -> DepthField {
        let n = camera_from_plane.rotation * Vector3::z();
        let d = n.dot(&camera_from_plane.translation.vector);
        match self.projection {
            Projection::Perspective => DepthField { a: n.x / d, b: n.y / d, c: n.z / d },
            Projection::Parallel => DepthField { a: -n.x / n.z, b: -n.y / n.z, c: d / n.z },
        }
    }

    /// The camera seen by a 2x2 box-downsampled image: pixel i of the half-size image covers
    /// pixels 2i and 2i+1, so its centre is at u = 2i + 0.5.
    pub fn downsampled(&self) -> CameraModel {
        let k = &self.intrinsics;
        CameraModel {
            projection: self.projection,
            intrinsics: Intrinsics { px: k.px / 2.0, py: k.py / 2.0, u0: (k.u0 - 0.5) / 2.0, v0: (k.v0 - 0.5) / 2.0 },
            width: self.width / 2,
            height: self.height / 2,
        }
    }
}

impl DepthField {
    /// A constant depth Z* under the given projection.
    pub fn constant(projection: Projection, z: f64) -> Self {
        match projection {
            Projection::Perspective => DepthField { a: 0.0, b: 0.0, c: 1.0 / z },
            Projection::Parallel => DepthField { a: 0.0, b: 0.0, c: z },
        }
    }
    #[inline]
    pub fn at(&self, x: f64, y: f64) -> f64 {
        self.a * x + self.b * y + self.c
    }
}
