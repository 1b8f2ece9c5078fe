//! Our generator (`photoservo_hw::rng`) against `rand_xoshiro`, an implementation of the same
//! algorithms we did not write, and the value stability a scenario's `seed` promises.

use photoservo_hw::rng::{Rng, mix64};
use rand::{Rng as _, SeedableRng};
use rand_xoshiro::{SplitMix64, Xoshiro256PlusPlus};

/// `Rng::new(seed)` is xoshiro256++ seeded from SplitMix64 exactly as rand_xoshiro's
/// `seed_from_u64` seeds it: the first thousand words agree for several seeds, and `mix64` is
/// SplitMix64's first output.
#[test]
fn generator_is_xoshiro256plusplus_seeded_by_splitmix64() {
    for seed in [0u64, 1, 42, 0xdead_beef, u64::MAX] {
        let mut ours = Rng::new(seed);
        let mut theirs = Xoshiro256PlusPlus::seed_from_u64(seed);
        for k in 0..1000 {
            assert_eq!(ours.next_u64(), theirs.next_u64(), "seed {seed}, word {k}");
        }
        assert_eq!(mix64(seed), SplitMix64::seed_from_u64(seed).next_u64(), "mix64({seed})");
    }
}

/// The noise a seed gives is pinned: these values are what seed 42 gave when this test was
/// written (photoservo 0.1, x86-64 Linux; the table's probit uses the platform's `ln` and
/// `sqrt` in f64, rounded to f32). A change to the generator or the sampler that alters them changes
/// every recorded scenario's noise, and must say so in the README and change this test.
#[test]
fn seed_42_gives_the_same_noise_forever() {
    let mut r = Rng::new(42);
    let mut frame = vec![0f32; 512 * 512];
    r.fill_gaussian(2.0, &mut frame);
    let first: Vec<u32> = frame[..6].iter().map(|v| v.to_bits()).collect();
    // FNV-1a over every sample's bits: the whole frame, not only its start.
    let hash = frame.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| {
        v.to_bits().to_le_bytes().iter().fold(h, |h, b| (h ^ *b as u64).wrapping_mul(0x100_0000_01b3))
    });
    assert_eq!((first, hash), (PINNED_FIRST.to_vec(), PINNED_HASH), "seed 42's noise changed");
}

/// Bits of the first six samples (σ = 2): −1.2413, 1.7879, −0.8166, −0.9421, −3.3408, 4.2840.
const PINNED_FIRST: [u32; 6] = [3214861355, 1071963009, 3209760184, 3211865509, 3226849231, 1082726096];
const PINNED_HASH: u64 = 12500985441822473999;
