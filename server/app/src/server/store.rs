//! Run records in SQLite, written by one thread off the servo loop.
//!
//! The control thread sends [`StoreMsg`]s; the writer commits each one and only then publishes
//! the matching event (telemetry, run lifecycle) to the WebSocket broadcast. So every iteration
//! a client has seen is in the database, even after `kill -9`. On open, runs left `running` by a
//! previous process are marked `interrupted`.
//!
//! A failed write (disk full, read-only, I/O error) is kept in the shared [`RecordHealth`]: the
//! control thread stops a run that can no longer be recorded, and [`check_free_space`] refuses
//! to start one on a data directory with too little room.
//!
//! Schema: `runs` (one row per run: parameters, state, outcome, summary as JSON text; the
//! target and plan it belongs to), `iterations` (run_id, iteration, telemetry JSON),
//! `run_images` (run_id, kind, PNG), [`targets`] (named desired images), [`plans`] (plans and
//! their progress; their summary is read from their runs). This file: the schema and its
//! messages and the writer; `open`: opening the records (schema, migrations, integrity, the
//! read-only state); `runs`: reading runs back (and their CSV); `csv`: how a CSV cell writes
//! a number.

mod csv;
mod open;
pub mod plans;
mod runs;
pub mod targets;

pub use open::{Records, db_path, open_reader, open_writer};
pub use runs::{RunFilter, TelemetryFormat, get_run, image, list_runs, telemetry, telemetry_csv, write_telemetry};

use super::protocol::{BoundUmDeg, PlanInfo, RunState, ServerMessage, TargetInfo, Topic};
use crate::config::PoseUmDeg;
use rusqlite::{Connection, params};
use std::path::Path;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender};
use tokio::sync::broadcast;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// Said once: SQLite's message names the path again, and its own cause repeats it.
    #[error("cannot open the run records {path}: {}", open::why_not_opened(.cause, .path))]
    Open { path: String, cause: rusqlite::Error },
    #[error("database: {0}")]
    Sql(#[from] rusqlite::Error),
    /// Why the records cannot be written, naming the directory and the file.
    #[error("{0}")]
    Unwritable(String),
    /// The file system holding the records is full: the server starts read-only.
    #[error("run records cannot be written: the file system holding {0} is full")]
    Full(String),
    #[error(
        "database {path} is damaged: {detail}. Nothing was written to it. To recover, move it aside \
         (mv {path} {path}.damaged; `sqlite3 {path}.damaged .recover` may save its runs) and start again, \
         or start with --data-dir pointing to another folder"
    )]
    Damaged { path: String, detail: String },
}

/// What the writer records.
pub enum StoreMsg {
    CreateRun {
        method: crate::server::protocol::RecordMethod,
        params: Box<crate::config::ServoConfig>,
        desired_pose: PoseUmDeg,
        initial_pose: PoseUmDeg,
        precision_bound: BoundUmDeg,
        bound_parts: Option<crate::server::protocol::BoundPartsUmDeg>,
        desired_png: Vec<u8>,
        initial_png: Vec<u8>,
        link: RunLink,
        reply: Sender<Result<i64, String>>,
    },
    /// A target stored (replacing one of the same name); streamed as a `target` event.
    SaveTarget {
        info: TargetInfo,
        /// The mean image ([`targets::mean_bytes`]).
        mean: Vec<u8>,
        png: Vec<u8>,
        reply: Sender<Result<(), String>>,
    },
    /// Replies whether there was such a target.
    DeleteTarget {
        name: String,
        reply: Sender<Result<bool, String>>,
    },
    /// A new plan: replies its id (also written into its progress).
    CreatePlan {
        request: Box<super::protocol::PlanRequest>,
        info: PlanInfo,
        reply: Sender<Result<i64, String>>,
    },
    /// A plan's progress or end; recorded, then streamed as a `plan` event.
    PlanProgress(PlanInfo),
    /// A calibration begins (`POST /api/calibrate`), kept like a run: method "calibration",
    /// state `running` (so that a process killed during it leaves it `interrupted`), its
    /// request as the parameters, the start pose; replies its id.
    BeginCalibration {
        params: crate::config::calibration::CalibrateConfig,
        start_pose: PoseUmDeg,
        reply: Sender<Result<i64, String>>,
    },
    /// A calibration's end: its result (or why it failed), the images at the start pose before
    /// and after the moves.
    RecordCalibration {
        id: i64,
        state: RunState,
        detail: String,
        /// None when it did not fit.
        result: Option<super::protocol::CalibrationResult>,
        images: Vec<(&'static str, Vec<u8>)>,
        reply: Sender<Result<i64, String>>,
    },
    /// One iteration; recorded, then streamed as its JSON.
    Iteration(super::telemetry::Telemetry),
    EndRun(RunEnd),
    /// Replies once everything before it is committed.
    Flush(Sender<()>),
}

/// A record's JSON column: the protocol types serialise (a map with non-string keys would not,
/// and none of these has one).
fn to_json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("record columns serialise")
}

/// The last write failure, if the store could not record something since the last run started.
pub type RecordHealth = Arc<std::sync::Mutex<Option<String>>>;

/// Refuses when the file system holding `data_dir` has less than `min_free_bytes` available
/// to this process (statvfs f_bavail · f_frsize).
pub fn check_free_space(data_dir: &Path, min_free_bytes: u64) -> Result<(), String> {
    match free_bytes(data_dir) {
        Some(free) if free < min_free_bytes => Err(format!(
            "the data directory {} has {:.1} MB free, less than the {:.0} MB a run needs (min_free_mb): free some space first",
            data_dir.display(),
            free as f64 / 1e6,
            min_free_bytes as f64 / 1e6
        )),
        _ => Ok(()),
    }
}

#[cfg(unix)]
pub(super) fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated path and `st` a writable statvfs.
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (rc == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

#[cfg(not(unix))]
pub(super) fn free_bytes(_dir: &Path) -> Option<u64> {
    None
}

/// What a run belongs to: the target it servos to, the plan and its place there.
#[derive(Clone, Debug, Default)]
pub struct RunLink {
    pub target: Option<String>,
    pub plan_id: Option<i64>,
    pub pass: Option<u32>,
    pub step: Option<u32>,
}

/// How a run ended, as recorded.
pub struct RunEnd {
    pub run_id: i64,
    pub state: RunState,
    pub detail: String,
    pub iterations: usize,
    pub final_error: PoseUmDeg,
    pub final_pose: PoseUmDeg,
    pub ms_per_iteration_median: f64,
    pub final_png: Vec<u8>,
    /// The run's end against its bound (none when not made).
    pub end_check: Option<super::protocol::EndCheckInfo>,
}

/// Records the end of a run. The record's `iterations` is the number of telemetry rows it holds,
/// so that the count and the rows always agree; when some iterations ran but could not be
/// recorded (a full disk), the detail says how many ran.
fn record_end(conn: &Connection, e: &RunEnd) -> Result<(), rusqlite::Error> {
    let tx = conn.unchecked_transaction()?;
    let recorded: i64 =
        tx.query_row("SELECT COUNT(*) FROM iterations WHERE run_id = ?1", params![e.run_id], |r| r.get(0))?;
    let detail = if recorded as usize == e.iterations {
        e.detail.clone()
    } else {
        format!("{} ({} iterations ran, {recorded} were recorded)", e.detail, e.iterations)
    };
    tx.execute(
        "UPDATE runs SET state = ?2, detail = ?3, iterations = ?4, final_error = ?5,
         ms_per_iteration_median = ?6, ended_at = ?7, final_pose = ?8, end_check = ?9 WHERE id = ?1",
        params![
            e.run_id,
            e.state,
            detail,
            recorded,
            to_json(&e.final_error),
            e.ms_per_iteration_median,
            now(),
            to_json(&e.final_pose),
            e.end_check.as_ref().map(to_json)
        ],
    )?;
    tx.execute(
        "INSERT OR REPLACE INTO run_images (run_id, kind, png) VALUES (?1, 'final', ?2)",
        params![e.run_id, e.final_png],
    )?;
    tx.commit()
}

pub use super::telemetry::unix_now as now;

/// A run's images (desired, initial, final), in the caller's transaction.
fn insert_images(tx: &rusqlite::Transaction, id: i64, images: &[(&str, &Vec<u8>)]) -> Result<(), rusqlite::Error> {
    for (kind, png) in images {
        tx.execute("INSERT INTO run_images (run_id, kind, png) VALUES (?1, ?2, ?3)", params![id, kind, png])?;
    }
    Ok(())
}

fn event_run(id: i64, state: RunState, detail: &str) -> Event {
    Event::new(&ServerMessage::Run { run_id: id, state, detail: detail.into() })
}

/// One message of the event stream (the JSON every WebSocket client is sent), and for an
/// iteration's telemetry when that iteration ended (for the latency histogram).
#[derive(Clone, Debug)]
pub struct Event {
    pub json: Arc<str>,
    /// The stream it belongs to, decided where the message is made (see
    /// [`ServerMessage::topic`]).
    pub topic: Option<Topic>,
    pub iteration_ended: Option<std::time::Instant>,
}

impl Event {
    pub fn new(m: &ServerMessage) -> Event {
        Event { json: m.to_json().into(), topic: m.topic(), iteration_ended: None }
    }
}

/// Answers a message while the records cannot be written: every write refused with `why`; a
/// run's end kept to retry; events that need no record published.
fn refuse(msg: StoreMsg, why: &str, events: &broadcast::Sender<Event>, pending_end: &mut Option<RunEnd>) {
    let no = why.to_string();
    match msg {
        StoreMsg::CreateRun { reply, .. } => drop(reply.send(Err(no))),
        StoreMsg::SaveTarget { reply, .. } => drop(reply.send(Err(no))),
        StoreMsg::DeleteTarget { reply, .. } => drop(reply.send(Err(no))),
        StoreMsg::CreatePlan { reply, .. } => drop(reply.send(Err(no))),
        StoreMsg::BeginCalibration { reply, .. } => drop(reply.send(Err(no))),
        StoreMsg::RecordCalibration { reply, .. } => drop(reply.send(Err(no))),
        StoreMsg::Iteration(_) => {}
        StoreMsg::EndRun(e) => *pending_end = Some(e),
        StoreMsg::PlanProgress(info) => drop(events.send(Event::new(&ServerMessage::Plan(info)))),
        StoreMsg::Flush(reply) => drop(reply.send(())),
    }
}

/// The writer loop: commits each message, then publishes its event.
pub fn writer(mut records: Records, rx: Receiver<StoreMsg>, events: broadcast::Sender<Event>, health: RecordHealth) {
    let fail = |what: String| {
        eprintln!("photoservo: {what}");
        *health.lock().unwrap_or_else(|p| p.into_inner()) = Some(what);
    };
    // A run end that could not be written (disk full) is retried until it is: a stopped run keeps
    // its record once there is room again.
    let mut pending_end: Option<RunEnd> = None;
    loop {
        let msg = match rx.recv_timeout(std::time::Duration::from_secs(1)) {
            Ok(m) => Some(m),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => None,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        };
        let Some(conn) = records.get(&fail) else {
            if let Some(msg) = msg {
                let why = records.read_only().unwrap_or("run records cannot be written").to_string();
                *health.lock().unwrap_or_else(|p| p.into_inner()) = Some(why.clone());
                refuse(msg, &why, &events, &mut pending_end);
            }
            continue;
        };
        if let Some(e) = pending_end.take() {
            match record_end(conn, &e) {
                Ok(()) => {
                    eprintln!("photoservo: recorded the end of run {}", e.run_id);
                    let _ = events.send(event_run(e.run_id, e.state, &e.detail));
                }
                Err(_) => pending_end = Some(e),
            }
        }
        let Some(msg) = msg else { continue };
        match msg {
            StoreMsg::CreateRun {
                method,
                params,
                desired_pose,
                initial_pose,
                precision_bound,
                bound_parts,
                desired_png,
                initial_png,
                link,
                reply,
            } => {
                let r = (|| -> Result<i64, rusqlite::Error> {
                    let tx = conn.unchecked_transaction()?;
                    tx.execute(
                        "INSERT INTO runs (created_at, state, method, params, desired_pose, initial_pose, precision_bound,
                                           target, plan_id, plan_pass, plan_step, bound_parts)
                         VALUES (?1, 'running', ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
                        params![now(), method, to_json(&params), to_json(&desired_pose), to_json(&initial_pose),
                                to_json(&precision_bound), link.target, link.plan_id, link.pass, link.step,
                                bound_parts.as_ref().map(to_json)],
                    )?;
                    let id = tx.last_insert_rowid();
                    insert_images(&tx, id, &[("desired", &desired_png), ("initial", &initial_png)])?;
                    tx.commit()?;
                    Ok(id)
                })();
                let r = r.map_err(|e| format!("run records cannot be written: {e}"));
                match &r {
                    Ok(id) => {
                        *health.lock().unwrap_or_else(|p| p.into_inner()) = None;
                        let _ = events.send(event_run(*id, RunState::Running, "started"));
                    }
                    Err(e) => fail(e.clone()),
                }
                let _ = reply.send(r);
            }
            StoreMsg::BeginCalibration { params, start_pose, reply } => {
                let r = conn
                    .execute(
                        "INSERT INTO runs (created_at, state, detail, method, params, desired_pose, initial_pose)
                         VALUES (?1, 'running', 'calibrating', ?2, ?3, ?4, ?4)",
                        params![
                            now(),
                            crate::server::protocol::RecordMethod::Calibration,
                            to_json(&params),
                            to_json(&start_pose)
                        ],
                    )
                    .map(|_| conn.last_insert_rowid())
                    .map_err(|e| format!("the calibration's record cannot be written: {e}"));
                match &r {
                    Ok(id) => {
                        *health.lock().unwrap_or_else(|p| p.into_inner()) = None;
                        let _ = events.send(event_run(*id, RunState::Running, "calibrating"));
                    }
                    Err(e) => fail(e.clone()),
                }
                let _ = reply.send(r);
            }
            StoreMsg::RecordCalibration { id, state, detail, result, images, reply } => {
                let r = (|| -> Result<i64, rusqlite::Error> {
                    let tx = conn.unchecked_transaction()?;
                    tx.execute(
                        "UPDATE runs SET ended_at = ?2, state = ?3, detail = ?4, result = ?5 WHERE id = ?1",
                        params![id, now(), state, detail, result.as_ref().and_then(|r| serde_json::to_string(r).ok())],
                    )?;
                    let images: Vec<(&str, &Vec<u8>)> = images.iter().map(|(k, p)| (*k, p)).collect();
                    insert_images(&tx, id, &images)?;
                    tx.commit()?;
                    Ok(id)
                })();
                let r = r.map_err(|e| format!("the calibration's record cannot be written: {e}"));
                match &r {
                    Ok(id) => {
                        let _ = events.send(event_run(*id, state, &detail));
                    }
                    Err(e) => fail(e.clone()),
                }
                let _ = reply.send(r);
            }
            StoreMsg::Iteration(t) => {
                let (run_id, iteration) = (t.run_id, t.iteration);
                let msg = t.message();
                let json: Arc<str> = msg.to_json().into();
                let r = conn.execute(
                    "INSERT OR REPLACE INTO iterations (run_id, iteration, telemetry) VALUES (?1, ?2, ?3)",
                    params![run_id, iteration as i64, &*json],
                );
                match r {
                    Ok(_) => {
                        let _ = events.send(Event { json, topic: msg.topic(), iteration_ended: Some(t.ended) });
                    }
                    Err(e) => fail(format!("cannot record iteration {iteration} of run {run_id}: {e}")),
                }
            }
            StoreMsg::EndRun(e) => {
                if let Err(err) = record_end(conn, &e) {
                    fail(format!("cannot record the end of run {} (retrying each second): {err}", e.run_id));
                    pending_end = Some(e);
                } else {
                    let _ = events.send(event_run(e.run_id, e.state, &e.detail));
                }
            }
            StoreMsg::SaveTarget { info, mean, png, reply } => {
                let r = targets::save(conn, &info, &mean, &png)
                    .map_err(|e| format!("the target {:?} cannot be written: {e}", info.name));
                match &r {
                    Ok(()) => {
                        let ev = ServerMessage::Target { name: info.name.clone(), deleted: false };
                        let _ = events.send(Event::new(&ev));
                    }
                    Err(e) => fail(e.clone()),
                }
                let _ = reply.send(r);
            }
            StoreMsg::DeleteTarget { name, reply } => {
                let r = targets::delete(conn, &name).map_err(|e| format!("the target {name:?} cannot be deleted: {e}"));
                if let Ok(true) = r {
                    let _ = events.send(Event::new(&ServerMessage::Target { name, deleted: true }));
                }
                let _ = reply.send(r);
            }
            StoreMsg::CreatePlan { request, mut info, reply } => {
                let r = plans::create(conn, &request, &mut info, now())
                    .map_err(|e| format!("the plan's record cannot be written: {e}"));
                match &r {
                    Ok(_) => {
                        let _ = events.send(Event::new(&ServerMessage::Plan(info)));
                    }
                    Err(e) => fail(e.clone()),
                }
                let _ = reply.send(r);
            }
            StoreMsg::PlanProgress(info) => {
                match plans::progress(conn, &info, now()) {
                    Ok(()) => {}
                    Err(e) => fail(format!("cannot record the progress of plan {}: {e}", info.id)),
                }
                // Streamed even when the write failed: the plan is what it is.
                let _ = events.send(Event::new(&ServerMessage::Plan(info)));
            }
            StoreMsg::Flush(reply) => {
                let _ = reply.send(());
            }
        }
    }
    if let (Some(e), Some(conn)) = (pending_end, records.get(&fail)) {
        if let Err(err) = record_end(conn, &e) {
            eprintln!("photoservo: the end of run {} was not recorded: {err}", e.run_id);
        }
    }
}

fn parse<T: serde::de::DeserializeOwned>(s: Option<String>) -> Option<T> {
    s.and_then(|t| serde_json::from_str(&t).ok())
}
