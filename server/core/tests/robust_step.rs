//! The robust weights do not shorten a step on 8-bit images. Two 8-bit images a fraction of a
//! pixel apart differ by −1, 0 or +1 grey level wherever the motion is sub-quantum; the pixels
//! that carry the motion are the ±1 ones. Judged against the true pose the current image was
//! rendered at, and against the unweighted law on the same images as the reference: from a tenth
//! of a pixel off on every axis, one Gauss-Newton iteration with the robust weights must leave
//! no more of the image motion than the unweighted one (within 3 % of the start; measured 0.8 %
//! both; before, Tukey's c ≈ 2.3 at the scale's floor gave the ±1 pixels √w ≈ 0.85 and the zero
//! ones 1, and the weighted step left 22 %).
//!
//! And they still reject what they are for: a glint (a bright square) leaves the weighted step
//! as good as on the clean image, where the unweighted one is pulled off.

mod common;
use nalgebra::Vector3;
use photoservo_core::render::render;
use photoservo_core::servo::{Servo, ServoParams};
use photoservo_core::{ImageF32, PivotMode, Pose, Projection};

const SIZE: usize = 256;

/// Rounded to 8 bits as a camera rounds (`image::quantize`), kept as grey levels.
fn quantized(img: &mut ImageF32) {
    img.data.iter_mut().for_each(|v| *v = photoservo_core::image::quantize(*v) as f32);
}

/// The desired and current images, both 8-bit, of the same texture at the zero pose and at `q`.
fn images(q: &Pose) -> (photoservo_core::servo::Geometry, ImageF32, ImageF32) {
    let g = common::geometry(Projection::Perspective, SIZE, PivotMode::Relative);
    let tex = common::smooth_texture(7);
    let (mut des, mut cur) = (ImageF32::new(SIZE, SIZE), ImageF32::new(SIZE, SIZE));
    render(&g.camera, &g.camera_from_specimen(&Pose::ZERO), &tex, 60.0, &mut des);
    render(&g.camera, &g.camera_from_specimen(q), &tex, 60.0, &mut cur);
    quantized(&mut des);
    quantized(&mut cur);
    (g, des, cur)
}

/// The pose after one iteration from `q` on these images.
fn after_one(robust: bool, q: &Pose, des: &ImageF32, cur: &ImageF32, g: photoservo_core::servo::Geometry) -> Pose {
    let params = ServoParams { robust, photometric: true, border: 10, ..ServoParams::default() };
    let mut servo = Servo::new(params, g, des, Pose::ZERO);
    q.plus(&servo.step(cur, q).step)
}

/// The offset's size as the image sees it: the RMS displacement (pixels) of the specimen points
/// on a grid over the field between pose `p` and the zero pose (an axis the image barely sees
/// counts as little as it moves the image).
fn size(p: &Pose, g: &photoservo_core::servo::Geometry) -> f64 {
    let at = |q: &Pose| g.camera.image_from_plane(&g.camera_from_specimen(q));
    let (h0, hp) = (at(&Pose::ZERO), at(p));
    let plane_from_image = h0.try_inverse().expect("the plane is seen");
    let (mut s, mut n) = (0.0, 0.0);
    for v in (16..SIZE - 16).step_by(16) {
        for u in (16..SIZE - 16).step_by(16) {
            let m = plane_from_image * Vector3::new(u as f64, v as f64, 1.0);
            let d = hp * m;
            s += (d.x / d.z - u as f64).powi(2) + (d.y / d.z - v as f64).powi(2);
            n += 1.0;
        }
    }
    (s / n).sqrt()
}

/// A start about a tenth of a pixel off (RMS over the field) on every axis (20 µm per pixel).
fn start() -> Pose {
    Pose {
        x: 1.5e-6,
        y: -1e-6,
        z: 2e-6,
        rx: 0.001f64.to_radians(),
        ry: -0.001f64.to_radians(),
        rz: 0.0025f64.to_radians(),
    }
}

#[test]
fn a_robust_step_on_8_bit_images_undoes_as_much_as_the_unweighted_one() {
    let q = start();
    let (g, des, cur) = images(&q);
    let plain = size(&after_one(false, &q, &des, &cur, g), &g) / size(&q, &g);
    let robust = size(&after_one(true, &q, &des, &cur, g), &g) / size(&q, &g);
    assert!(plain < 0.05, "the unweighted step leaves {:.1} % of the offset", plain * 100.0);
    assert!(
        robust < plain + 0.03,
        "the robust step leaves {:.1} % of the offset, the unweighted one {:.1} %",
        robust * 100.0,
        plain * 100.0
    );
}

#[test]
fn a_glint_pulls_the_unweighted_step_and_not_the_robust_one() {
    let q = start();
    let (g, des, mut cur) = images(&q);
    let clean = size(&after_one(true, &q, &des, &cur, g), &g) / size(&q, &g);
    // A 24-pixel bright square, below saturation, off centre.
    for v in 60..84 {
        for u in 150..174 {
            cur.data[v * SIZE + u] = (cur.data[v * SIZE + u] + 90.0).min(250.0);
        }
    }
    let plain = size(&after_one(false, &q, &des, &cur, g), &g) / size(&q, &g);
    let robust = size(&after_one(true, &q, &des, &cur, g), &g) / size(&q, &g);
    assert!(plain > 0.5, "the glint moved the unweighted step by only {:.0} % of the offset", plain * 100.0);
    assert!(
        robust < clean + 0.03,
        "with the glint the robust step leaves {:.1} %, without {:.1} %",
        robust * 100.0,
        clean * 100.0
    );
}
