//! The simulated camera shows a specimen photograph the way a real camera shows a face-up
//! print: with the camera unrotated, the file's top-left corner is the image's top-left. The
//! truth is the physical arrangement (the print's top edge towards the stage's +y, the camera
//! looking down with its image rows along −y), not our renderer: the file is marked in one
//! quadrant and the image must show the mark in the same quadrant, whichever quadrant it is.

use photoservo::config::ScenarioFile;
use photoservo_core::ImageU8;
use photoservo_hw::Camera;
use std::sync::Arc;

fn quadrant_means(img: &ImageU8) -> [f64; 4] {
    let (w, h) = (img.width, img.height);
    let mut s = [0.0; 4];
    for v in 0..h {
        for u in 0..w {
            let q = (v >= h / 2) as usize * 2 + (u >= w / 2) as usize;
            s[q] += img.data[v * w + u] as f64;
        }
    }
    s.map(|x| x / (w * h / 4) as f64)
}

#[test]
fn a_photograph_is_seen_as_printed() {
    let dir = std::env::temp_dir().join(format!("photoservo-orient-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Quadrants: 0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right.
    for marked in 0..4usize {
        let (w, h) = (300u32, 220u32);
        let img = image::GrayImage::from_fn(w, h, |x, y| {
            let q = (y >= h / 2) as usize * 2 + (x >= w / 2) as usize;
            image::Luma([if q == marked { 220 } else { 40 }])
        });
        let png = dir.join(format!("mark{marked}.png"));
        img.save(&png).unwrap();
        // The camera unrotated and untilted, centred on the specimen, noiseless.
        let text = format!(
            "[initial]\nx_um = 0.0\n[lab]\ntexture = {:?}\n[lab.camera]\nrotation_deg = 0.0\ntilt_deg = 0.0\n",
            png.to_str().unwrap()
        );
        let sc = ScenarioFile::parse(&text).unwrap().resolve(&dir).unwrap();
        let texture = Arc::new(photoservo::sim::texture(&sc.lab).unwrap());
        let (_stage, mut cam) = photoservo::sim::devices(&sc.lab, texture, sc.desired, 1);
        let (cw, ch) = cam.size();
        let mut frame = ImageU8::new(cw, ch);
        cam.grab(&mut frame).unwrap();
        let m = quadrant_means(&frame);
        let brightest = (0..4).max_by(|a, b| m[*a].total_cmp(&m[*b])).unwrap();
        assert_eq!(brightest, marked, "file quadrant {marked} marked; image quadrant means {m:?}");
        assert!(m[marked] > 150.0 && (0..4).filter(|q| *q != marked).all(|q| m[q] < 100.0), "{m:?}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
