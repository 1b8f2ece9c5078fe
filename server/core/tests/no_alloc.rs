//! The servo's hot path allocates nothing: after the first iteration at each level, further
//! iterations (filters, gradient, interaction matrix, normal equations, solve) make no heap
//! allocation, for every matrix choice. Counted with a global allocator wrapper.

mod common;
use photoservo_core::control::Law;
use photoservo_core::filters::{Scratch, gaussian, median};
use photoservo_core::render::render;
use photoservo_core::servo::{MatrixAt, Servo, ServoParams};
use photoservo_core::{ImageF32, PivotMode, Pose, Projection};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static A: Counting = Counting;

#[test]
fn servo_iterations_do_not_allocate() {
    let g = common::geometry(Projection::Perspective, 128, PivotMode::Relative);
    let tex = common::smooth_texture(3);
    let mut des = ImageF32::new(128, 128);
    let mut cur = ImageF32::new(128, 128);
    let q0 = Pose::ZERO;
    render(&g.camera, &g.camera_from_specimen(&q0), &tex, 60.0, &mut des);
    let q = Pose { x: 50e-6, rz: 0.01, ..Pose::ZERO };
    render(&g.camera, &g.camera_from_specimen(&q), &tex, 60.0, &mut cur);
    let (mut a, mut b) = (ImageF32::new(128, 128), ImageF32::new(128, 128));
    let mut scratch = Scratch::default();
    // The defocus term too, with a believed finite depth of field.
    let cases =
        [MatrixAt::Desired, MatrixAt::Current, MatrixAt::Mean].into_iter().flat_map(|m| [(m, false), (m, true)]);
    for (matrix, defocus) in cases {
        let mut g = g;
        g.optics = photoservo_core::defocus::BelievedOptics {
            numerical_aperture: 0.05,
            focus_offset_m: 50e-6,
            flat_field: None,
        };
        let params = ServoParams {
            law: Law::LevenbergMarquardt { mu: 1e-3, adaptive: None, switch: None },
            matrix,
            max_step: [1e-3, 1e-3, 1e-3, 0.03, 0.03, 0.06],
            pyramid_levels: 3,
            level_switch_px: 0.0,
            level_max_iterations: 2,
            coarse_blur_sigma: 1.5,
            global_steps: 2,
            photometric: true,
            robust: true,
            defocus,
            ..ServoParams::default()
        };
        let mut servo = Servo::new(params, g, &des, q0);
        assert_eq!(servo.defocus().is_some(), defocus);
        // Warm up: the first pass through the filters sizes their scratch memory.
        median(&cur, 3, &mut a, &mut scratch);
        gaussian(&a, 1.0, &mut b, &mut scratch);
        servo.step(&b, &q);
        let before = ALLOCS.load(Ordering::Relaxed);
        for _ in 0..12 {
            median(&cur, 3, &mut a, &mut scratch);
            gaussian(&a, 1.0, &mut b, &mut scratch);
            let r = servo.step(&b, &q);
            assert!(r.step.iter().all(|v| v.is_finite()));
        }
        let after = ALLOCS.load(Ordering::Relaxed);
        assert_eq!(after - before, 0, "{matrix:?} defocus {defocus}: {} allocations in 12 iterations", after - before);
        // A global step carried on the first image (servo::virtual_step) allocates nothing
        // either: a second servo, built (its buffers allocated) before the count, takes its
        // first, refined, global step within it.
        let refine = ServoParams { global_refine: true, ..params };
        let mut fresh = Servo::new(refine, g, &des, q0);
        median(&cur, 3, &mut a, &mut scratch);
        gaussian(&a, 1.0, &mut b, &mut scratch);
        let before = ALLOCS.load(Ordering::Relaxed);
        let r = fresh.step(&b, &q);
        let after = ALLOCS.load(Ordering::Relaxed);
        assert!(r.step.iter().all(|v| v.is_finite()));
        assert_eq!(
            after - before,
            0,
            "{matrix:?} defocus {defocus}: {} allocations in a refined global step",
            after - before
        );
    }
}
