//! Stored targets on the control thread: capture one (the desired image's acquisition, kept
//! under a name in the run store instead of in memory), delete one, and load one for a run.

use super::command::{CommandError, InUse, TargetCapture};
use super::thread::{Desired, Thread};
use crate::server::protocol::{DesiredInfo, TargetInfo};
use crate::server::store::{StoreMsg, targets};
use crate::servo_loop::{Processing, Processor};

fn unavailable(e: impl std::fmt::Display) -> CommandError {
    CommandError::Unavailable(e.to_string())
}

/// Asks the store's writer and waits for its answer.
fn ask_store<T>(
    store: &std::sync::mpsc::Sender<StoreMsg>,
    make: impl FnOnce(std::sync::mpsc::Sender<Result<T, String>>) -> StoreMsg,
) -> Result<T, CommandError> {
    let (tx, rx) = std::sync::mpsc::channel();
    store.send(make(tx)).map_err(|_| unavailable("the run store is gone"))?;
    // A write the store could not make (a full disk, the file gone): 507, as the API documents.
    rx.recv().map_err(|_| unavailable("the run store is gone"))?.map_err(CommandError::Storage)
}

/// Deletes a target, unless the active plan visits it.
pub(super) fn delete(
    store: &std::sync::mpsc::Sender<StoreMsg>,
    name: &str,
    in_use: InUse<'_>,
) -> Result<(), CommandError> {
    if let Some((plan, names)) = in_use {
        if names.iter().any(|n| n == name) {
            return Err(CommandError::Busy(format!("plan {plan} visits target {name:?}: stop the plan first")));
        }
    }
    match ask_store(store, |reply| StoreMsg::DeleteTarget { name: name.to_string(), reply })? {
        true => Ok(()),
        false => Err(CommandError::NotFound(format!("no target {name:?}"))),
    }
}

impl Thread {
    /// Deletes a target (`DELETE /api/targets/{name}`) while no plan runs.
    pub(super) fn delete_target(&self, name: &str) -> Result<(), CommandError> {
        delete(&self.p.store, name, None)
    }

    pub(super) fn capture_target(&mut self, req: &TargetCapture) -> Result<TargetInfo, CommandError> {
        let exists = self.with_reader(|c| targets::get(c, &req.name))?.is_some();
        if exists && !req.replace {
            return Err(CommandError::Busy(format!(
                "a target named {:?} exists: delete it, or send \"replace\": true",
                req.name
            )));
        }
        crate::server::store::check_free_space(&self.p.data_dir, self.p.min_free_bytes)
            .map_err(CommandError::Storage)?;
        let d = self.acquire_desired(&req.acquisition)?;
        let info = TargetInfo {
            name: req.name.clone(),
            captured_at: d.info.captured_at,
            pose: d.info.pose,
            frames: d.info.frames,
            median_window: d.info.median_window,
            gaussian_sigma: d.info.gaussian_sigma,
            width: d.mean.width as u32,
            height: d.mean.height as u32,
            precision_bound: d.info.precision_bound,
            bound_parts: d.info.bound_parts,
            frames_needed: d.info.frames_needed,
            image: format!("/api/targets/{}/image.png", req.name),
        };
        let (mean, png) = (targets::mean_bytes(&d.mean), crate::server::images::encode_f32(&d.shown));
        let stored = info.clone();
        ask_store(&self.p.store, |reply| StoreMsg::SaveTarget { info: stored, mean, png, reply })?;
        Ok(info)
    }

    /// The run store read from this thread (targets), through one connection opened on first
    /// use.
    pub(super) fn with_reader<T>(
        &mut self,
        f: impl FnOnce(&rusqlite::Connection) -> Result<T, crate::server::store::StoreError>,
    ) -> Result<T, CommandError> {
        if self.reader.is_none() {
            self.reader = Some(crate::server::store::open_reader(&self.p.data_dir).map_err(unavailable)?);
        }
        let c = self.reader.as_ref().expect("opened above");
        f(c).map_err(unavailable)
    }

    /// A stored target as a run's desired image; `field` is named when there is none.
    pub(super) fn load_target(&mut self, name: &str, field: &str) -> Result<Desired, CommandError> {
        let Some((info, mean)) = self.with_reader(|c| targets::load(c, name))? else {
            return Err(CommandError::Invalid { field: field.into(), message: format!("no target named {name:?}") });
        };
        let (w, h) = self.p.camera.size();
        if (info.width as usize, info.height as usize) != (w, h) {
            return Err(CommandError::Invalid {
                field: field.into(),
                message: format!(
                    "target {name:?} is {} × {} px and the camera gives {w} × {h}: capture it again",
                    info.width, info.height
                ),
            });
        }
        let processing = Processing { median_window: info.median_window, gaussian_sigma: info.gaussian_sigma };
        let shown = Processor::new(w, h, processing).process(&mean).clone();
        let info = DesiredInfo {
            captured_at: info.captured_at,
            pose: info.pose,
            frames: info.frames,
            median_window: info.median_window,
            gaussian_sigma: info.gaussian_sigma,
            precision_bound: info.precision_bound,
            bound_parts: info.bound_parts,
            frames_needed: info.frames_needed,
            target: Some(name.to_string()),
        };
        Ok(Desired { mean, shown, info })
    }
}
