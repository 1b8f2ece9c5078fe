//! The replay camera plays a folder of PNG and PGM frames in name order, once or looped,
//! converting to 8-bit grey, and says so when a frame does not fit.

use photoservo_core::ImageU8;
use photoservo_hw::replay::ReplayCamera;
use photoservo_hw::{Camera, CameraError};

fn folder(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("photoservo-replay-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn plays_frames_in_order_once_or_looped() {
    let d = folder("order");
    for (i, v) in [10u8, 20, 30].iter().enumerate() {
        let img = image::GrayImage::from_pixel(8, 6, image::Luma([*v]));
        let ext = if i == 1 { "pgm" } else { "png" };
        img.save(d.join(format!("frame{i:03}.{ext}"))).unwrap();
    }
    // A colour frame becomes grey.
    std::fs::write(d.join("notes.txt"), "not a frame").unwrap();
    let mut once = ReplayCamera::open(&d, false, None).unwrap();
    assert_eq!((once.size(), once.len()), ((8, 6), 3));
    let mut f = ImageU8::new(8, 6);
    for v in [10, 20, 30] {
        once.grab(&mut f).unwrap();
        assert!(f.data.iter().all(|&p| p == v));
    }
    assert!(matches!(once.grab(&mut f), Err(CameraError::Disconnected(_))), "a finished replay is a stopped camera");
    let mut looped = ReplayCamera::open(&d, true, None).unwrap();
    for v in [10, 20, 30, 10, 20] {
        looped.grab(&mut f).unwrap();
        assert_eq!(f.data[0], v);
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn colour_frames_become_grey_and_misfits_are_errors() {
    let d = folder("misfit");
    image::RgbImage::from_pixel(4, 4, image::Rgb([255, 255, 255])).save(d.join("a.png")).unwrap();
    image::GrayImage::from_pixel(5, 4, image::Luma([1])).save(d.join("b.png")).unwrap();
    let mut cam = ReplayCamera::open(&d, true, None).unwrap();
    let mut f = ImageU8::new(4, 4);
    cam.grab(&mut f).unwrap();
    assert!(f.data.iter().all(|&p| p == 255));
    assert!(matches!(cam.grab(&mut f), Err(CameraError::Size { .. })));
    assert!(matches!(cam.grab(&mut ImageU8::new(3, 3)), Err(CameraError::Size { .. })));
    let empty = folder("empty");
    assert!(ReplayCamera::open(&empty, true, None).is_err());
    std::fs::remove_dir_all(&d).ok();
    std::fs::remove_dir_all(&empty).ok();
}
