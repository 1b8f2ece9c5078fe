//! The parallel image operations against their plain counterparts: the fused mean-matrix
//! normal equations (`mean_matrix`) equal `accumulate_weighted` on the materialised adjusted,
//! mean and gradient images; and every parallel result is bit-identical whether its bands run
//! on the pool or on one thread (what a one-core machine computes).

mod common;
use nalgebra::Isometry3;
use photoservo_core::feature::{NormalEquations, accumulate_weighted};
use photoservo_core::filters::{Roi, gradient};
use photoservo_core::mean_matrix::accumulate_mean;
use photoservo_core::par::on_one_thread;
use photoservo_core::photometric::{affine_fit, affine_into};
use photoservo_core::{ImageF32, Projection};

fn random_image(w: usize, h: usize, seed: u64) -> ImageF32 {
    let mut r = common::Lcg(seed);
    ImageF32::from_vec(w, h, (0..w * h).map(|_| (r.next() * 255.0).round() as f32).collect())
}

fn close(a: &NormalEquations, b: &NormalEquations) {
    let rel = |x: f64, y: f64, scale: f64| (x - y).abs() <= 1e-4 * scale.max(1e-12);
    let hs = a.h.abs().max();
    for (x, y) in a.h.iter().zip(b.h.iter()) {
        assert!(rel(*x, *y, hs), "H: {x} vs {y} (scale {hs})");
    }
    let gs = a.g.abs().max();
    for (x, y) in a.g.iter().zip(b.g.iter()) {
        assert!(rel(*x, *y, gs), "g: {x} vs {y}");
    }
    assert!(rel(a.cost, b.cost, a.cost) && rel(a.grad2, b.grad2, a.grad2), "cost, grad2");
    assert_eq!(a.n, b.n);
}

#[test]
fn the_fused_mean_matrix_equals_the_materialised_one() {
    for (proj, size, border) in
        [(Projection::Perspective, 96, 8), (Projection::Parallel, 77, 2), (Projection::Perspective, 130, 3)]
    {
        let cam = common::camera(proj, size);
        let depth = cam.depth_field(&Isometry3::translation(0.1e-3, -0.2e-3, 50e-3));
        let (cur, des) = (random_image(size, size, 1), random_image(size, size, 2));
        let sqrt_w = random_image(size, size, 3).data.iter().map(|v| v / 255.0).collect::<Vec<f32>>();
        let sqrt_w = ImageF32::from_vec(size, size, sqrt_w);
        let roi = Roi::inset(size, size, border);
        let (gain, offset) = (0.83, 7.5);
        for w in [None, Some(&sqrt_w)] {
            let mut fused = NormalEquations::default();
            accumulate_mean(&cam, &depth, &roi, &cur, &des, gain, offset, w, &mut fused);
            // The materialised path: a I* + b, the mean image, its gradient, the accumulation.
            let mut adj = ImageF32::new(size, size);
            affine_into(&des, gain, offset, &mut adj);
            let mean =
                ImageF32::from_vec(size, size, cur.data.iter().zip(&adj.data).map(|(c, d)| 0.5 * (c + d)).collect());
            let (mut gx, mut gy) = (ImageF32::new(size, size), ImageF32::new(size, size));
            gradient(&mean, &mut gx, &mut gy);
            let mut plain = NormalEquations::default();
            accumulate_weighted(&cam, &depth, &roi, &gx, &gy, &cur, &adj, w, &mut plain);
            close(&fused, &plain);
        }
    }
}

#[test]
fn parallel_results_do_not_depend_on_the_core_count() {
    let size = 200;
    let cam = common::camera(Projection::Perspective, size);
    let depth = cam.depth_field(&Isometry3::translation(0.0, 0.0, 50e-3));
    let (cur, des) = (random_image(size, size, 4), random_image(size, size, 5));
    let roi = Roi::inset(size, size, 8);
    let run = || {
        let mut ne = NormalEquations::default();
        accumulate_mean(&cam, &depth, &roi, &cur, &des, 1.1, -3.0, None, &mut ne);
        let (mut gx, mut gy) = (ImageF32::new(size, size), ImageF32::new(size, size));
        gradient(&cur, &mut gx, &mut gy);
        let mut ne2 = NormalEquations::default();
        accumulate_weighted(&cam, &depth, &roi, &gx, &gy, &cur, &des, None, &mut ne2);
        (ne.h, ne.g, ne.cost, ne2.h, ne2.g, gx.data, gy.data, affine_fit(&cur, &des, &roi, None, 0.0))
    };
    let pooled = run();
    let alone = on_one_thread(run);
    assert!(pooled == alone, "bit-identical on the pool and on one thread");
}
