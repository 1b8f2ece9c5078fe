//! The actor through its handle, without HTTP: the simulated lab's stage and camera (a camera
//! paced like the real one, so that the thread is busy for a while), the real store, commands
//! sent with [`Control`]'s methods as the handlers send them.

use super::command::{Acquisition, CommandError, MoveOrder};
use super::mailbox::AskError;
use crate::config::{PoseUmDeg, ServeFile, ServoConfig};
use crate::server::protocol::{Motion, RunState};
use crate::server::{Lab, start};
use photoservo_hw::{Camera, CameraError};
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A camera that takes `per_frame` per grab (a 30 fps camera takes 33 ms).
struct Paced<C> {
    inner: C,
    per_frame: Duration,
}
impl<C: Camera> Camera for Paced<C> {
    fn size(&self) -> (usize, usize) {
        self.inner.size()
    }
    fn grab(&mut self, out: &mut photoservo_core::ImageU8) -> Result<(), CameraError> {
        std::thread::sleep(self.per_frame);
        self.inner.grab(out)
    }
}

struct Bench {
    lab: Lab,
    _dir: TempDir,
}

struct TempDir(PathBuf);
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The fast test lab (an instantaneous stage) with a camera of `per_frame` per grab.
fn bench(tag: &str, per_frame: Duration) -> Bench {
    let dir = std::env::temp_dir().join(format!("photoservo-actor-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(root().join("tests/configs/fast.toml")).unwrap();
    let mut file = ServeFile::parse(&text).unwrap();
    file.data_dir = Some(dir.clone());
    let cfg = file.resolve(&root(), None).unwrap();
    let tex = std::sync::Arc::new(crate::sim::texture(&cfg.lab).unwrap());
    let (stage, cam) = crate::sim::devices(&cfg.lab, tex, cfg.initial, 7);
    let camera = Paced { inner: cam, per_frame };
    let lab = start(&cfg, Box::new(stage), Box::new(camera), root().join("static")).unwrap();
    Bench { lab, _dir: TempDir(dir) }
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap()
}

fn x_um(d: f64) -> MoveOrder {
    let mut given = [false; 6];
    given[0] = true;
    MoveOrder { target: PoseUmDeg::from_array([d, 0.0, 0.0, 0.0, 0.0, 0.0]), relative: true, given }
}

/// Waits (at most 20 s) until the published state satisfies `done`.
async fn until(b: &Bench, what: &str, done: impl Fn(&crate::server::protocol::StateResponse) -> bool) {
    let mut rx = b.lab.state.state.clone();
    let t0 = Instant::now();
    while !done(&rx.borrow_and_update()) {
        assert!(t0.elapsed() < Duration::from_secs(20), "{what}: not within 20 s");
        let _ = tokio::time::timeout(Duration::from_millis(100), rx.changed()).await;
    }
}

/// A move requested while the thread was busy (a slow capture), and then overtaken by a
/// halt, is refused when the thread reaches it: the stage does not move after the operator's
/// halt, however long the request waited.
#[test]
fn a_request_queued_before_a_halt_is_refused_when_taken() {
    let b = bench("preempt", Duration::from_millis(200));
    let ctl = b.lab.state.control.clone();
    rt().block_on(async {
        until(&b, "the pose is published", |s| s.pose.is_some()).await;
        let before = b.lab.state.state.borrow().pose.unwrap();
        let capture = {
            let ctl = ctl.clone();
            tokio::spawn(async move { ctl.capture_desired(Acquisition::frames(10)).await })
        };
        tokio::time::sleep(Duration::from_millis(300)).await;
        let queued = {
            let ctl = ctl.clone();
            tokio::spawn(async move { ctl.move_stage(x_um(300.0)).await })
        };
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert!(!queued.is_finished(), "the move waits behind the capture");
        let halt = b.lab.state.halt.clone();
        tokio::task::spawn_blocking(move || halt.halt()).await.unwrap().unwrap();
        let captured = capture.await.unwrap();
        assert!(matches!(captured, Err(AskError::Refused(CommandError::Halted(_)))), "{captured:?}");
        let moved = queued.await.unwrap();
        assert!(matches!(moved, Err(AskError::Refused(CommandError::Halted(_)))), "{moved:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert_eq!(b.lab.state.state.borrow().pose.unwrap(), before, "the stage did not move");
        // A request made after the halt is carried out.
        let m = ctl.move_stage(x_um(10.0)).await.unwrap();
        assert!((m.target.x_um - before.x_um - 10.0).abs() < 1e-9, "{m:?}");
    });
}

/// During a run every device operation is busy, a stop of another run is refused, and the
/// run's own stop ends it recorded "stopped", with the state's last run saying so.
#[test]
fn during_a_run_only_its_stop_acts() {
    let b = bench("busy", Duration::from_millis(30));
    let ctl = b.lab.state.control.clone();
    rt().block_on(async {
        ctl.capture_desired(Acquisition::frames(2)).await.unwrap();
        ctl.move_stage(x_um(400.0)).await.unwrap();
        // Never converges: thresholds below the noise, no bound, a long budget.
        let servo: ServoConfig = serde_json::from_str(
            r#"{"max_iterations": 100000, "bound_factor": 0, "rising_iterations": 0,
                "step_threshold": {"x_um": 1e-9, "y_um": 1e-9, "z_um": 1e-9, "rx_deg": 1e-12, "ry_deg": 1e-12, "rz_deg": 1e-12}}"#,
        )
        .unwrap();
        let id = ctl.start_run(servo.clone(), None).await.unwrap();
        assert_eq!(b.lab.state.state.borrow().run.as_ref().map(|r| (r.id, r.state)), Some((id, RunState::Running)));
        let busy = |r: Result<(), AskError>| matches!(r, Err(AskError::Refused(CommandError::Busy(m))) if m == format!("run {id} is active"));
        assert!(busy(ctl.move_stage(x_um(1.0)).await.map(drop)));
        assert!(busy(ctl.start_run(servo, None).await.map(drop)));
        assert!(busy(ctl.noise_map(2).await.map(drop)));
        assert!(busy(ctl.revert_calibration().await.map(drop)));
        let other = ctl.stop_run(id + 1).await;
        assert!(matches!(&other, Err(AskError::Refused(CommandError::Busy(m))) if m.contains("is not active")), "{other:?}");
        assert!(b.lab.state.state.borrow().run.is_some(), "a refused stop leaves the run going");
        ctl.stop_run(id).await.unwrap();
        until(&b, "the run ends", |s| s.run.is_none()).await;
        let last = b.lab.state.state.borrow().last_run.clone().unwrap();
        assert_eq!((last.id, last.state), (id, RunState::Stopped));
        until(&b, "the stage rests", |s| s.motion == Some(Motion::Stopped)).await;
        // Idle again: the same move is carried out.
        ctl.move_stage(x_um(1.0)).await.unwrap();
    });
}
