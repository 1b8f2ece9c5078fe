//! Control laws.
//!
//! - Gauss-Newton, eq. 3: q̇ = -λ J_s⁺ e = -λ (J_sᵀJ_s)⁺ J_sᵀ e.
//! - Levenberg-Marquardt-like, eq. 15: q̇ = -λ (H + μ diag(H))⁻¹ J_sᵀ e, H = J_sᵀ J_s, with μ
//!   fixed, switched once after some iterations ([`MuSwitch`]) or adapted from the cost
//!   ([`AdaptiveMu`]). The seed does not say in which space
//!   diag(·) damps ([`Damping`]): in stage-pose space (H = Mᵀ H_L M, [`step`]) or, as ViSP's
//!   photometric servo does, in camera-twist space ([`step_camera_damped`]).
//!
//! Both solve a 6 x 6 symmetric system, in Jacobi-scaled form (D A D with D = diag(A)^-1/2, which
//! makes metres and radians commensurate) through a symmetric eigendecomposition, dropping
//! eigenvalues below 1e-6 of the largest (directions the image cannot resolve within the f32
//! accumulation of the normal equations): the pseudo-inverse of eq. 3, which stays defined when
//! an axis is unobservable (z under parallel projection).

use nalgebra::{Matrix6, SymmetricEigen, Vector6};

/// Which law computes the step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Law {
    GaussNewton,
    LevenbergMarquardt { mu: f64, adaptive: Option<AdaptiveMu>, switch: Option<MuSwitch> },
}

/// A μ schedule (ViSP's photometric example): `after` iterations with the law's μ, then μ =
/// `mu` from the next on (ViSP: μ = 0.01, then 1e-4 from its 90th iteration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MuSwitch {
    pub after: usize,
    pub mu: f64,
}

/// μ ← μ · factor when the cost rose, μ ← μ / factor when it fell, within [min, max].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveMu {
    pub min: f64,
    pub max: f64,
    pub factor: f64,
}

impl AdaptiveMu {
    pub fn update(&self, mu: f64, cost_rose: bool) -> f64 {
        let m = if cost_rose { mu * self.factor } else { mu / self.factor };
        m.clamp(self.min, self.max)
    }
}

/// The length that makes translations and rotations commensurate when choosing among
/// equally good steps: a rotation of 1 rad counts as much as a 10 mm translation (a field of
/// view). See [`solve_psd`].
pub const METRIC_LENGTH_M: f64 = 10e-3;

/// x = A⁺ b for a symmetric positive semi-definite A.
///
/// Solved Jacobi-scaled (well conditioned whatever the units). When A is rank deficient (an
/// axis the image cannot observe), the dropped directions N are removed from x in the physical
/// metric W = diag(1/ℓ², 1/ℓ², 1/ℓ², 1, 1, 1), ℓ = [`METRIC_LENGTH_M`]: of all the steps that fit
/// the image equally well, the smallest physical motion — not the smallest in scaled units,
/// which would send an axis that barely shows in the image far away.
pub fn solve_psd(a: &Matrix6<f64>, b: &Vector6<f64>) -> Vector6<f64> {
    let mut d = Vector6::zeros();
    for i in 0..6 {
        let aii = a[(i, i)];
        d[i] = if aii > 0.0 && aii.is_finite() { 1.0 / aii.sqrt() } else { 0.0 };
    }
    let mut s = *a;
    for i in 0..6 {
        for j in 0..6 {
            s[(i, j)] *= d[i] * d[j];
        }
    }
    let eig = SymmetricEigen::new(s);
    let max = eig.eigenvalues.iter().cloned().fold(0.0f64, f64::max);
    let db = b.component_mul(&d);
    let mut y = Vector6::zeros();
    // W-orthonormal basis of the dropped directions, in original coordinates.
    let mut null = [Vector6::<f64>::zeros(); 6];
    let mut n_null = 0;
    let w = Vector6::new(
        1.0 / (METRIC_LENGTH_M * METRIC_LENGTH_M),
        1.0 / (METRIC_LENGTH_M * METRIC_LENGTH_M),
        1.0 / (METRIC_LENGTH_M * METRIC_LENGTH_M),
        1.0,
        1.0,
        1.0,
    );
    let wdot = |p: &Vector6<f64>, q: &Vector6<f64>| p.component_mul(&w).dot(q);
    for k in 0..6 {
        let l = eig.eigenvalues[k];
        let vk = eig.eigenvectors.column(k);
        if l > 1e-6 * max {
            y += vk * (vk.dot(&db) / l);
        } else {
            // An axis with no diagonal (d = 0) has its unit vector as null direction.
            let mut n: Vector6<f64> = vk.component_mul(&d);
            for i in 0..6 {
                if d[i] == 0.0 && vk[i].abs() > 0.5 {
                    n[i] = 1.0;
                }
            }
            for m in null.iter().take(n_null) {
                n -= m * wdot(m, &n);
            }
            let norm = wdot(&n, &n).sqrt();
            if norm > 0.0 {
                null[n_null] = n / norm;
                n_null += 1;
            }
        }
    }
    let mut x = y.component_mul(&d);
    for n in null.iter().take(n_null) {
        x -= n * wdot(n, &x);
    }
    x
}

/// The pose step Δq = -λ (H + μ diag H)⁺ J_sᵀe (μ = 0 for Gauss-Newton).
pub fn step(h: &Matrix6<f64>, jte: &Vector6<f64>, mu: f64, lambda: f64) -> Vector6<f64> {
    let mut a = *h;
    for i in 0..6 {
        a[(i, i)] += mu * h[(i, i)];
    }
    -lambda * solve_psd(&a, jte)
}

/// Where eq. 15's μ diag(·) damps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Damping {
    /// diag of H = Mᵀ H_L M, over stage-pose coordinates.
    Pose,
    /// diag of H_L, over the camera twist (v, ω), then mapped to the stage: ViSP's choice.
    Camera,
}

/// Eq. 15 damped in camera-twist space: q̇ = −λ (Mᵀ (H_L + μ diag(H_L)) M)⁻¹ J_sᵀ e, i.e. the
/// camera twist v = −λ (H_L + μ diag(H_L))⁻¹ L_Iᵀ e mapped to pose rates through M⁻¹ (M =
/// camera twist per unit pose rate, eq. 4). `jte` = J_sᵀ e = Mᵀ L_Iᵀ e. With μ = 0 it is [`step`].
pub fn step_camera_damped(
    h_l: &Matrix6<f64>,
    m: &Matrix6<f64>,
    jte: &Vector6<f64>,
    mu: f64,
    lambda: f64,
) -> Vector6<f64> {
    let mut a = *h_l;
    for i in 0..6 {
        a[(i, i)] += mu * h_l[(i, i)];
    }
    -lambda * solve_psd(&(m.transpose() * a * m), jte)
}

/// Scales `step` uniformly so that no axis exceeds its limit in `max_step`, keeping the
/// direction. Returns the scale applied (1 when nothing saturated).
pub fn saturate(step: &mut Vector6<f64>, max_step: &[f64; 6]) -> f64 {
    let mut scale = 1.0f64;
    for i in 0..6 {
        let a = step[i].abs();
        if a > max_step[i] {
            scale = scale.min(max_step[i] / a);
        }
    }
    if scale < 1.0 {
        *step *= scale;
    }
    scale
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Camera-space damping against its definition, computed another way: solve the camera
    /// twist v = −λ (H_L + μ diag H_L)⁻¹ L_Iᵀe by LU, then q̇ = M⁻¹ v; with μ = 0 it is the
    /// pose-space step (damping space does not matter without damping).
    #[test]
    fn camera_damping_is_the_camera_twist_step_mapped_to_the_stage() {
        let a = Matrix6::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 * 0.1 + if i == j { 3.0 } else { 0.0 });
        let h_l = a.transpose() * a;
        let m = Matrix6::from_fn(|i, j| if i == j { 1.0 + i as f64 } else { 0.05 * (i as f64 - j as f64) });
        let g_l = Vector6::new(0.3, -1.2, 0.7, 2.0, -0.4, 0.9); // L_Iᵀ e
        let jte = m.transpose() * g_l;
        let (mu, lambda) = (0.01, 0.1);
        let mut damped = h_l;
        for i in 0..6 {
            damped[(i, i)] *= 1.0 + mu;
        }
        let v = -lambda * damped.lu().solve(&g_l).unwrap();
        let want = m.lu().solve(&v).unwrap();
        let got = step_camera_damped(&h_l, &m, &jte, mu, lambda);
        assert!((got - want).norm() < 1e-9 * want.norm(), "{got} vs {want}");
        let pose = step(&(m.transpose() * h_l * m), &jte, 0.0, lambda);
        let cam0 = step_camera_damped(&h_l, &m, &jte, 0.0, lambda);
        assert!((pose - cam0).norm() < 1e-9 * pose.norm());
        assert!(
            (step(&(m.transpose() * h_l * m), &jte, mu, lambda) - got).norm() > 1e-6 * got.norm(),
            "the spaces differ with damping"
        );
    }

    fn spd(seed: u64) -> Matrix6<f64> {
        let mut x = seed;
        let mut next = || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let j = nalgebra::SMatrix::<f64, 20, 6>::from_fn(|_, c| next() * if c < 3 { 1e5 } else { 1e3 });
        j.transpose() * j
    }

    /// On a well-posed system the pseudo-inverse is the inverse.
    #[test]
    fn full_rank_solve_is_the_inverse() {
        let a = spd(1);
        let b = Vector6::new(1.0, -2.0, 0.5, 3.0, -1.0, 2.0);
        let x = solve_psd(&a, &b);
        let direct = a.try_inverse().unwrap() * b;
        assert!((x - direct).norm() < 1e-9 * direct.norm());
    }

    /// An axis that only shows through another (column z = 0.017 × column y, as stage z seen by
    /// a parallel camera tilted 1°) gets the smallest physical share of the motion.
    #[test]
    fn rank_deficient_solve_takes_the_smallest_physical_step() {
        let mut j = nalgebra::SMatrix::<f64, 20, 6>::from_fn(|r, c| ((r * 7 + c * 13) % 11) as f64 - 5.0);
        let ycol = j.column(1).into_owned();
        j.set_column(2, &(ycol * 0.017));
        let a = j.transpose() * j;
        let target = Vector6::new(0.0, 1e-4, 0.0, 0.0, 0.0, 0.0); // 100 µm in y
        let b = a * target;
        let x = solve_psd(&a, &b);
        // The fit is exact, and z carries only its 1.7% share (min of y² + z² given y + 0.017 z).
        assert!((a * x - b).norm() < 1e-9 * b.norm());
        assert!((x[2] / x[1] - 0.017).abs() < 1e-6, "y {} z {}", x[1], x[2]);
    }

    #[test]
    fn saturation_keeps_the_direction() {
        let mut s = Vector6::new(2e-3, -1e-3, 0.0, 0.01, 0.0, 0.0);
        let k = saturate(&mut s, &[1e-3, 1e-3, 1e-3, 0.1, 0.1, 0.1]);
        assert!((k - 0.5).abs() < 1e-12);
        assert!((s[0] - 1e-3).abs() < 1e-15 && (s[1] + 0.5e-3).abs() < 1e-15 && (s[3] - 0.005).abs() < 1e-15);
    }
}
