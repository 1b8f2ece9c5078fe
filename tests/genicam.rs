//! The server with Aravis's fake GenICam camera (a camera we did not write): it starts, streams
//! the live view, captures a desired image through the REST API, makes a noise map, and the
//! state and images show the camera's frames. Built and run by `tests/run` with
//! `cargo test --features genicam --test genicam` (Debian's libaravis-dev).
#![cfg(feature = "genicam")]

mod common;
use common::{Server, TempDir, http_bytes, json};

#[tokio::test]
async fn the_server_captures_and_maps_noise_through_the_fake_genicam_camera() {
    let d = TempDir::new("genicam");
    let srv = Server::start(&common::root().join("tests/configs/genicam-fake.toml"), d.path(), &[]);
    let addr = srv.addr;
    let (s, v) = json(addr, "POST", "/api/desired", Some("{\"frames\": 4}")).await;
    assert_eq!(s, 201, "{v}");
    let (s, png) = http_bytes(addr, "GET", "/api/images/desired.png", None, None).await;
    assert_eq!(s, 200);
    let img = image::load_from_memory(&png).unwrap();
    assert_eq!((img.width(), img.height()), (512, 512), "the camera's region of interest");
    let grey = img.to_luma8();
    let (lo, hi) = grey.pixels().fold((255u8, 0u8), |(a, b), p| (a.min(p.0[0]), b.max(p.0[0])));
    assert!(hi > lo + 50, "the fake's test pattern, not a flat frame ({lo}..{hi})");
    let (s, noise) = json(addr, "POST", "/api/noise-map", Some("{\"frames\": 10}")).await;
    assert_eq!(s, 200, "{noise}");
    // The fake's pattern moves from frame to frame: the noise map sees it.
    assert!(noise["mean_sigma"].as_f64().unwrap() > 0.0 && noise["frames"] == 10, "{noise}");
    let (s, st) = json(addr, "GET", "/api/state", None).await;
    assert_eq!(s, 200);
    assert!(st["desired"]["frames"] == 4, "{st}");
    assert!(st["noise"].is_object(), "{st}");
    // The live view is the idle loop's, encoded on its own thread at `image_rate_hz`: the first
    // frame can still be encoding when the noise map answers (a debug build on a loaded machine
    // takes most of a second a PNG), so it is awaited, within a bound, rather than assumed.
    let t0 = std::time::Instant::now();
    let cur = loop {
        let (s, cur) = http_bytes(addr, "GET", "/api/images/current.png", None, None).await;
        if s == 200 {
            break cur;
        }
        assert_eq!(s, 404, "the live view is either there or not yet");
        assert!(t0.elapsed() < std::time::Duration::from_secs(20), "no live view from the camera within 20 s");
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    };
    eprintln!("live view after {:?}", t0.elapsed());
    let cur = image::load_from_memory(&cur).unwrap();
    assert_eq!((cur.width(), cur.height()), (512, 512), "the live view is the camera's region of interest");
}
