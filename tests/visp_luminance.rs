//! The pixel photometric feature against ViSP 3.5's own (`vpFeatureLuminance`, Debian's
//! libvisp-visual-features-dev: Collewet and Marchand's implementation, which the seed's authors
//! used), on ViSP's own specimen (Klimt, from Debian's visp-images-data), as ViSP's example
//! `photometricVisualServoing.cpp` uses it: the interaction matrix at the desired image, the
//! error s − s*, and the Levenberg-Marquardt step v = −λ (H + μ diag H)⁻¹ L*ᵀ e.
//!
//! Ours: `feature::DesiredRows` (eq. 13's rows L_I = −(∇I_x L_x + ∇I_y L_y) from ViSP's seven-tap
//! gradient, `Gradient::SevenTap`, at a constant depth), its `accumulate_error`, and
//! `control::step`. ViSP's side is `tests/visp/luminance.cpp`, built and run by `tests/visp/run`
//! (which installs the packages), that sets `PHOTOSERVO_VISP_LUMINANCE` to the program. Both
//! see the same two 8-bit images (PGM files): the desired view of Klimt 0.8 m away and a
//! current one 2 mm and 0.3° off.
//!
//! What must agree: every pixel's error exactly (both are differences of the same integers);
//! every pixel's interaction row to f32 precision (ours stores them as f32); H = L*ᵀL*, L*ᵀe and
//! the step to 1e-5; and LᵀL, Lᵀe at the current image and at the mean image (the mean of
//! ViSP's two matrices: at a constant depth a row is linear in the gradient) through
//! `feature::accumulate_weighted`, the accumulation of the current and mean matrices.
//! (Measured: rows within 4e-6, the sums within 2e-8; with the five-point gradient in place of
//! ViSP's kernel the rows differ by 240 times their size somewhere, and the test fails.)

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use photoservo_core::feature::{DesiredRows, NormalEquations, accumulate_weighted};
use photoservo_core::filters::{Gradient, Roi, gradient_with};
use photoservo_core::render::render;
use photoservo_core::{CameraModel, DepthField, ImageU8, Intrinsics, Projection};
use photoservo_core::{ImageF32, control};
use std::path::{Path, PathBuf};

const KLIMT: &str = "/usr/share/visp-images-data/ViSP-images/Klimt/Klimt.png";
/// ViSP's example's image size and camera (px = py = 600, the principal point at the centre).
const W: usize = 320;
const H: usize = 240;
const PX: f64 = 600.0;
const Z: f64 = 0.8;
/// vpFeatureLuminance's border (pixels left out at each side).
const BORDER: usize = 10;
const LAMBDA: f64 = 5.0;
const MU: f64 = 0.01;

fn camera() -> CameraModel {
    CameraModel {
        projection: Projection::Perspective,
        intrinsics: Intrinsics { px: PX, py: PX, u0: W as f64 / 2.0, v0: H as f64 / 2.0 },
        width: W,
        height: H,
    }
}

/// An 8-bit view of Klimt (printed 0.5 m wide) from `camera_from_specimen`: the render rounded
/// as the simulated camera rounds it, and the same bytes.
fn view(camera_from_specimen: &Isometry3<f64>) -> (ImageF32, ImageU8) {
    let tex = photoservo_hw::texture::from_file(Path::new(KLIMT), 0.5, 0.5).expect("Klimt from visp-images-data");
    let mut img = ImageF32::new(W, H);
    render(&camera(), camera_from_specimen, &tex, 128.0, &mut img);
    let mut bytes = ImageU8::new(W, H);
    img.to_u8_into(&mut bytes);
    img.data.iter_mut().zip(&bytes.data).for_each(|(v, &b)| *v = b as f32);
    (img, bytes)
}

/// A binary PGM (P5), by the `image` crate's PNM encoder.
fn write_pgm(path: &Path, img: &ImageU8) {
    use image::ImageEncoder;
    use image::codecs::pnm::{PnmEncoder, PnmSubtype, SampleEncoding};
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    PnmEncoder::new(file)
        .with_subtype(PnmSubtype::Graymap(SampleEncoding::Binary))
        .write_image(&img.data, img.width as u32, img.height as u32, image::ExtendedColorType::L8)
        .unwrap();
}

fn read_f64s(path: &Path) -> Vec<f64> {
    std::fs::read(path).unwrap().chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let d: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let n: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    d / n.max(1e-300)
}

#[test]
#[ignore = "needs ViSP 3.5 (Debian's libvisp-visual-features-dev, visp-images-data): run by tests/visp/run"]
fn the_luminance_feature_matches_visp() {
    let prog = PathBuf::from(
        std::env::var("PHOTOSERVO_VISP_LUMINANCE")
            .expect("PHOTOSERVO_VISP_LUMINANCE: the program tests/visp/run builds from tests/visp/luminance.cpp"),
    );
    let desired_pose = Isometry3::from_parts(Translation3::new(0.0, 0.0, Z), UnitQuaternion::identity());
    let off = Isometry3::from_parts(
        Translation3::new(2e-3, -1e-3, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3f64.to_radians()),
    );
    let ((des, des_u8), (cur, cur_u8)) = (view(&desired_pose), view(&(desired_pose * off)));
    let dir = std::env::temp_dir().join(format!("photoservo-visp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (dp, cp, out) = (dir.join("desired.pgm"), dir.join("current.pgm"), dir.join("visp.bin"));
    write_pgm(&dp, &des_u8);
    write_pgm(&cp, &cur_u8);
    let k = camera().intrinsics;
    let args: Vec<String> = [k.px, k.py, k.u0, k.v0, Z, LAMBDA, MU].iter().map(|v| format!("{v:.17e}")).collect();
    let status = std::process::Command::new(&prog).arg(&dp).arg(&cp).args(&args).arg(&out).status().unwrap();
    assert!(status.success(), "{} failed: {status}", prog.display());
    let v = read_f64s(&out);
    std::fs::remove_dir_all(&dir).ok();

    // Ours, on the same images: the desired image's rows at the constant depth Z.
    let roi = Roi::inset(W, H, BORDER);
    let n = roi.count();
    assert_eq!(v[0] as usize, n, "ViSP's feature covers the image less its border of {BORDER}");
    let (l_visp, rest) = v[1..].split_at(6 * n);
    let (e_visp, rest) = rest.split_at(n);
    let (h_visp, rest) = rest.split_at(36);
    let (g_visp, rest) = rest.split_at(6);
    let (step_visp, rest) = rest.split_at(6);
    let (cur_visp, mean_visp) = rest.split_at(42);
    assert_eq!(mean_visp.len(), 42, "ViSP's output: {} numbers", v.len());
    let (mut gx, mut gy) = (ImageF32::new(W, H), ImageF32::new(W, H));
    gradient_with(Gradient::SevenTap, &des, &mut gx, &mut gy);
    let depth = DepthField::constant(Projection::Perspective, Z);
    let rows = DesiredRows::new(&camera(), &depth, &roi, &gx, &gy, None);

    // Every pixel's error, exactly, in ViSP's order (rows of the image, then columns).
    let cols = roi.x1 - roi.x0;
    for (m, &e) in e_visp.iter().enumerate() {
        let (v, u) = (roi.y0 + m / cols, roi.x0 + m % cols);
        assert_eq!(cur.data[v * W + u] - des.data[v * W + u], e as f32, "error at pixel ({u}, {v})");
    }
    // Every pixel's interaction row, to f32 precision: each row's difference against its size
    // (floored at a thousandth of the RMS row, for the flat pixels).
    let planes = rows.planes();
    let norm = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>().sqrt();
    let rms = (l_visp.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt();
    let mut worst = (0f64, 0usize);
    for m in 0..n {
        let ours: Vec<f64> = (0..6).map(|c| planes[c * n + m] as f64).collect();
        let theirs = &l_visp[6 * m..6 * m + 6];
        let d: Vec<f64> = ours.iter().zip(theirs).map(|(a, b)| a - b).collect();
        let r = norm(&d) / norm(theirs).max(1e-3 * rms);
        if r > worst.0 {
            worst = (r, m);
        }
    }
    assert!(worst.0 < 1e-5, "pixel {}'s interaction row differs from ViSP's by {:e} of its size", worst.1, worst.0);
    // The normal equations and the step.
    let h_ours: Vec<f64> = rows.normal.h.iter().copied().collect();
    assert!(rel(&h_ours, h_visp) < 1e-5, "H differs from ViSP's by {:e}", rel(&h_ours, h_visp));
    let (g, _) = rows.accumulate_error(&cur, &des);
    assert!(rel(g.as_slice(), g_visp) < 1e-5, "L*ᵀe differs from ViSP's by {:e}", rel(g.as_slice(), g_visp));
    let step = control::step(&rows.normal.h, &g, MU, LAMBDA);
    let r = rel(step.as_slice(), step_visp);
    assert!(r < 1e-5, "the step {step:?} differs from ViSP's {step_visp:?} by {r:e}");

    // The current image's matrix and the mean image's (ours from the mean image's gradient,
    // ViSP's the mean of its two matrices), through the accumulation every law but the
    // desired-image one uses.
    let mut mean = ImageF32::new(W, H);
    photoservo_core::photometric::mean_into(&cur, &des, &mut mean);
    for (name, img, theirs) in [("current", &cur, cur_visp), ("mean", &mean, mean_visp)] {
        gradient_with(Gradient::SevenTap, img, &mut gx, &mut gy);
        let mut ne = NormalEquations::default();
        accumulate_weighted(&camera(), &depth, &roi, &gx, &gy, &cur, &des, None, &mut ne);
        let h: Vec<f64> = ne.h.iter().copied().collect();
        let (rh, rg) = (rel(&h, &theirs[..36]), rel(ne.g.as_slice(), &theirs[36..]));
        assert!(rh < 1e-5 && rg < 1e-5, "at the {name} image H differs from ViSP's by {rh:e}, Lᵀe by {rg:e}");
    }
}
