//! Building the simulated lab's devices from a validated [`Lab`].

use crate::config::Lab;
use photoservo_core::Pose;
use photoservo_core::render::Texture;
use photoservo_hw::sim_camera::SimScene;
use photoservo_hw::texture::{self, TextureError};
use photoservo_hw::{SimCamera, SimStage};
use std::sync::Arc;

/// Loads or generates the specimen texture.
pub fn texture(lab: &Lab) -> Result<Texture, TextureError> {
    let mut t = match &lab.texture {
        Some(p) => texture::from_file(p, lab.specimen_m.0, lab.specimen_m.1)?,
        None => texture::procedural(lab.texture_seed, lab.specimen_m.0, lab.specimen_m.1, lab.texel_m),
    };
    // The contrast about the mean grey level: I' = Ī + c (I − Ī).
    if lab.texture_contrast != 1.0 {
        let d = &mut t.image.data;
        let mean = (d.iter().map(|&v| v as f64).sum::<f64>() / d.len().max(1) as f64) as f32;
        let c = lab.texture_contrast as f32;
        d.iter_mut().for_each(|v| *v = mean + c * (*v - mean));
    }
    Ok(t)
}

/// The simulated stage (at `initial`) and a camera that watches it.
pub fn devices(lab: &Lab, texture: Arc<Texture>, initial: Pose, camera_seed: u64) -> (SimStage, SimCamera) {
    let stage = SimStage::new(lab.limits, lab.speed, initial)
        .with_errors(lab.stage_errors, camera_seed)
        .with_settle(std::time::Duration::from_secs_f64(lab.settle_tau_s));
    let scene = Arc::new(SimScene {
        truth: lab.truth,
        texture: (*texture).clone(),
        background: lab.background,
        optics: lab.optics,
        relief: lab.relief,
    });
    let cam = SimCamera::new(scene, lab.sensor, Box::new(stage.handle()), camera_seed);
    (stage, cam)
}
