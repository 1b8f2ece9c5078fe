//! One 512 x 512 frame of Gaussian pixel noise: our generator and table sampler
//! (`photoservo_hw::rng`) against `rand_pcg` + `rand_distr` (the Ziggurat `StandardNormal`) and
//! against `rand_xoshiro`'s xoshiro256++ (our generator) with the same Ziggurat. The figures and
//! the decision are in the README's dependency section.
//! Run: `cargo bench -p photoservo-hw --bench noise`.

use criterion::{Criterion, criterion_group, criterion_main};
use photoservo_hw::rng::Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use std::hint::black_box;

const N: usize = 512 * 512;

fn noise(c: &mut Criterion) {
    let mut out = vec![0f32; N];
    let mut ours = Rng::new(42);
    c.bench_function("noise frame 512x512 (ours: xoshiro256++, table probit)", |b| {
        b.iter(|| ours.fill_gaussian(black_box(2.0), &mut out))
    });
    let mut pcg = rand_pcg::Pcg64Mcg::seed_from_u64(42);
    c.bench_function("noise frame 512x512 (rand_pcg Pcg64Mcg + rand_distr StandardNormal)", |b| {
        b.iter(|| {
            for o in out.iter_mut() {
                *o = black_box(2.0f32) * pcg.sample::<f32, _>(StandardNormal);
            }
        })
    });
    let mut xo = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(42);
    c.bench_function("noise frame 512x512 (rand_xoshiro Xoshiro256PlusPlus + rand_distr StandardNormal)", |b| {
        b.iter(|| {
            for o in out.iter_mut() {
                *o = black_box(2.0f32) * xo.sample::<f32, _>(StandardNormal);
            }
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).warm_up_time(std::time::Duration::from_millis(300)).measurement_time(std::time::Duration::from_secs(2));
    targets = noise
}
criterion_main!(benches);
