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
//! migrations, the messages and the writer; `runs`: reading runs back (and their CSV).

pub mod plans;
mod runs;
pub mod targets;

pub use runs::{RunFilter, TelemetryFormat, get_run, image, list_runs, telemetry, telemetry_csv, write_telemetry};

use super::protocol::{PlanInfo, ServerMessage, TargetInfo};
use rusqlite::{Connection, params};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender};
use tokio::sync::broadcast;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// Said once: SQLite's message names the path again, and its own cause repeats it.
    #[error("cannot open the run records {path}: {}", why_not_opened(.cause, .path))]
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
        method: String,
        params: Value,
        desired_pose: Value,
        initial_pose: Value,
        precision_bound: Value,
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
        request: Value,
        info: PlanInfo,
        reply: Sender<Result<i64, String>>,
    },
    /// A plan's progress or end; recorded, then streamed as a `plan` event.
    PlanProgress(PlanInfo),
    /// A calibration begins (`POST /api/calibrate`), kept like a run: method "calibration",
    /// state `running` (so that a process killed during it leaves it `interrupted`), its
    /// request as the parameters, the start pose; replies its id.
    BeginCalibration {
        params: Value,
        start_pose: Value,
        reply: Sender<Result<i64, String>>,
    },
    /// A calibration's end: its result (or why it failed), the images at the start pose before
    /// and after the moves.
    RecordCalibration {
        id: i64,
        state: String,
        detail: String,
        result: Value,
        images: Vec<(&'static str, Vec<u8>)>,
        reply: Sender<Result<i64, String>>,
    },
    /// One iteration; recorded, then streamed as its JSON.
    Iteration(super::telemetry::Telemetry),
    EndRun(RunEnd),
    /// An event that needs no record (stage state), published in order with the others.
    Publish(Arc<str>),
    /// Replies once everything before it is committed.
    Flush(Sender<()>),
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
fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated path and `st` a writable statvfs.
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (rc == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

#[cfg(not(unix))]
fn free_bytes(_dir: &Path) -> Option<u64> {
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
    pub state: String,
    pub detail: String,
    pub iterations: usize,
    pub final_error: Value,
    pub final_pose: Value,
    pub ms_per_iteration_median: f64,
    pub final_png: Vec<u8>,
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
         ms_per_iteration_median = ?6, ended_at = ?7, final_pose = ?8 WHERE id = ?1",
        params![
            e.run_id,
            e.state,
            detail,
            recorded,
            e.final_error.to_string(),
            e.ms_per_iteration_median,
            now(),
            e.final_pose.to_string()
        ],
    )?;
    tx.execute(
        "INSERT OR REPLACE INTO run_images (run_id, kind, png) VALUES (?1, 'final', ?2)",
        params![e.run_id, e.final_png],
    )?;
    tx.commit()
}

/// What SQLite says of a failed open, without the path it repeats.
fn why_not_opened(e: &rusqlite::Error, path: &str) -> String {
    if Path::new(path).is_dir() {
        return "it is a directory, not a database file".into();
    }
    match e {
        rusqlite::Error::SqliteFailure(f, _) => {
            f.to_string().split_once(": ").map_or(f.to_string(), |(_, d)| d.to_lowercase())
        }
        other => other.to_string(),
    }
}

pub fn db_path(data_dir: &Path) -> PathBuf {
    data_dir.join("photoservo.sqlite")
}

fn open(path: &Path) -> Result<Connection, StoreError> {
    let c = Connection::open(path)
        .map_err(|source| StoreError::Open { path: path.display().to_string(), cause: source })?;
    c.busy_timeout(std::time::Duration::from_secs(5))?;
    Ok(c)
}

/// Opens (creating) the database, marks interrupted runs, and returns the writer's connection.
pub fn open_writer(data_dir: &Path) -> Result<Connection, StoreError> {
    std::fs::create_dir_all(data_dir).map_err(|e| {
        StoreError::Unwritable(format!(
            "cannot create the data directory {} ({e}), where the run records {} are kept",
            data_dir.display(),
            db_path(data_dir).display()
        ))
    })?;
    // Say plainly when the directory cannot be written (SQLite would only say "unable to open").
    let path = db_path(data_dir);
    let probe = data_dir.join(".photoservo-write-test");
    std::fs::write(&probe, b"ok").map_err(|e| {
        let _ = std::fs::remove_file(&probe);
        if is_full_io(&e) {
            StoreError::Full(path.display().to_string())
        } else {
            StoreError::Unwritable(format!(
                "the run records {} cannot be written: the data directory {} is not writable ({e})",
                path.display(),
                data_dir.display()
            ))
        }
    })?;
    let _ = std::fs::remove_file(&probe);
    if std::fs::metadata(&path).is_ok_and(|m| m.len() == 0) {
        eprintln!(
            "photoservo: warning: {} is empty (0 bytes): starting with no run history. If it held runs, \
             stop the server and restore it from a backup.",
            path.display()
        );
    }
    let c = open(&path)?;
    check_integrity(&c, &path)?;
    migrate(&c).map_err(|e| match &e {
        StoreError::Sql(rusqlite::Error::SqliteFailure(f, _)) if f.code == rusqlite::ErrorCode::DiskFull => {
            StoreError::Full(path.display().to_string())
        }
        _ => e,
    })?;
    Ok(c)
}

/// Whether an I/O error says the file system is full.
fn is_full_io(e: &std::io::Error) -> bool {
    e.kind() == std::io::ErrorKind::StorageFull || e.kind() == std::io::ErrorKind::QuotaExceeded
}

/// Whether a write failed for want of room (SQLite's SQLITE_FULL).
pub fn is_full(e: &rusqlite::Error) -> bool {
    matches!(e, rusqlite::Error::SqliteFailure(f, _) if f.code == rusqlite::ErrorCode::DiskFull)
}

/// The schema, its migrations, and the runs and plans a stopped process left `running`.
fn migrate(c: &Connection) -> Result<(), StoreError> {
    c.execute_batch(
        "PRAGMA journal_mode = WAL;
         PRAGMA synchronous = NORMAL;
         CREATE TABLE IF NOT EXISTS runs (
            id INTEGER PRIMARY KEY,
            created_at REAL NOT NULL,
            ended_at REAL,
            state TEXT NOT NULL,
            detail TEXT,
            method TEXT NOT NULL,
            params TEXT NOT NULL,
            desired_pose TEXT,
            initial_pose TEXT,
            precision_bound TEXT,
            final_error TEXT,
            iterations INTEGER NOT NULL DEFAULT 0,
            ms_per_iteration_median REAL,
            result TEXT
         );
         CREATE TABLE IF NOT EXISTS iterations (
            run_id INTEGER NOT NULL,
            iteration INTEGER NOT NULL,
            telemetry TEXT NOT NULL,
            PRIMARY KEY (run_id, iteration)
         );
         CREATE TABLE IF NOT EXISTS run_images (
            run_id INTEGER NOT NULL,
            kind TEXT NOT NULL,
            png BLOB NOT NULL,
            PRIMARY KEY (run_id, kind)
         );",
    )?;
    c.execute_batch(targets::SCHEMA)?;
    c.execute_batch(plans::SCHEMA)?;
    // Records written by earlier versions lack the later columns: calibrations' `result`, then
    // the final pose and the target and plan a run belongs to.
    for (column, kind) in [
        ("result", "TEXT"),
        ("final_pose", "TEXT"),
        ("target", "TEXT"),
        ("plan_id", "INTEGER"),
        ("plan_pass", "INTEGER"),
        ("plan_step", "INTEGER"),
    ] {
        let has: bool = c.prepare("SELECT 1 FROM pragma_table_info('runs') WHERE name = ?1")?.exists([column])?;
        if !has {
            c.execute_batch(&format!("ALTER TABLE runs ADD COLUMN {column} {kind}"))?;
        }
    }
    c.execute_batch("CREATE INDEX IF NOT EXISTS runs_by_plan ON runs (plan_id) WHERE plan_id IS NOT NULL")?;
    plans::mark_interrupted(c, now())?;
    c.execute(
        "UPDATE runs SET state = 'interrupted', detail = 'the server stopped during the run', ended_at = ?1,
         iterations = (SELECT COUNT(*) FROM iterations WHERE run_id = runs.id)
         WHERE state = 'running'",
        params![now()],
    )?;
    Ok(())
}

/// Which file a path names (device and inode), to see the record file replaced under an open
/// connection: SQLite goes on writing into the old file and its WAL, which no reader sees.
/// Device, inode, and whether it is a regular file.
type FileIdentity = (u64, u64, bool);

#[cfg(unix)]
fn file_identity(path: &Path) -> Option<FileIdentity> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino(), m.is_file()))
}
#[cfg(not(unix))]
fn file_identity(path: &Path) -> Option<FileIdentity> {
    std::fs::metadata(path).ok().map(|m| (0, 0, m.is_file()))
}

/// The writer's connection, or why there is none: the records are written while the file the
/// server opened is still the one at its path; otherwise (a full disk at start, the file
/// replaced or removed) every write is refused with the reason, and the file is reopened each
/// second until it can be.
pub struct Records {
    data_dir: PathBuf,
    conn: Option<(Connection, Option<FileIdentity>)>,
    unwritable: String,
    last_try: std::time::Instant,
}

impl Records {
    /// Opens the records; a full file system starts them read-only (reads and the halt are
    /// served, writes refused until there is room), any other failure is the caller's.
    pub fn open(data_dir: &Path) -> Result<Records, StoreError> {
        let mut r = Records {
            data_dir: data_dir.to_path_buf(),
            conn: None,
            unwritable: String::new(),
            last_try: std::time::Instant::now(),
        };
        match open_writer(data_dir) {
            Ok(c) => r.conn = Some((c, file_identity(&db_path(data_dir)))),
            Err(e @ StoreError::Full(_)) => r.unwritable = e.to_string(),
            Err(e) => return Err(e),
        }
        Ok(r)
    }
    /// Why writes are refused, if they are.
    pub fn read_only(&self) -> Option<&str> {
        self.conn.is_none().then_some(self.unwritable.as_str())
    }
    /// The connection, after checking that its file is still the one at the path (else it is
    /// dropped, and `fail` told once), or reopening it when a second has passed since the last
    /// try; None while the records cannot be written.
    fn get(&mut self, fail: &dyn Fn(String)) -> Option<&Connection> {
        let path = db_path(&self.data_dir);
        if let Some((_, id)) = &self.conn {
            let now = file_identity(&path);
            if now.is_none() || now != *id {
                self.unwritable = format!(
                    "the record file {} was replaced or removed while the server had it open: records cannot be kept, so runs are refused until it can be opened again",
                    path.display()
                );
                fail(self.unwritable.clone());
                self.conn = None;
                self.last_try = std::time::Instant::now();
            }
        } else if self.last_try.elapsed() >= std::time::Duration::from_secs(1) {
            self.last_try = std::time::Instant::now();
            match open_writer(&self.data_dir) {
                Ok(c) => {
                    eprintln!("photoservo: the records in {} can be written again", path.display());
                    self.conn = Some((c, file_identity(&path)));
                }
                Err(e) => self.unwritable = e.to_string(),
            }
        }
        self.conn.as_ref().map(|(c, _)| c)
    }
}

/// SQLite's own `quick_check` (b-tree structure, page and record formats) before anything is
/// written: a damaged file is refused, never written into.
fn check_integrity(c: &Connection, path: &Path) -> Result<(), StoreError> {
    let damaged = |detail: String| StoreError::Damaged { path: path.display().to_string(), detail };
    let mut st = c.prepare("PRAGMA quick_check(5)").map_err(|e| damaged(e.to_string()))?;
    let rows: Vec<String> = st
        .query_map([], |r| r.get::<_, String>(0))
        .and_then(|rows| rows.collect())
        .map_err(|e| damaged(e.to_string()))?;
    if rows.len() == 1 && rows[0] == "ok" { Ok(()) } else { Err(damaged(format!("quick_check: {}", rows.join("; ")))) }
}

/// A read-only connection for request handlers. On a full file system a reader of the WAL
/// database cannot set up its shared-memory file, so reads fall back to the file alone, opened
/// immutable (what was checkpointed: everything, after a clean shutdown).
pub fn open_reader(data_dir: &Path) -> Result<Connection, StoreError> {
    let path = db_path(data_dir);
    let open = || -> Result<Connection, rusqlite::Error> {
        let c = Connection::open_with_flags(&path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)?;
        c.busy_timeout(std::time::Duration::from_secs(5))?;
        // Opening is lazy: read the schema now, so a reader that cannot read fails here.
        c.query_row("SELECT COUNT(*) FROM sqlite_master", [], |_| Ok(()))?;
        Ok(c)
    };
    match open() {
        Ok(c) => Ok(c),
        Err(e) if path.is_file() && free_bytes(data_dir).is_some_and(|f| f < 64 * 1024) => {
            let uri = format!(
                "file:{}?immutable=1",
                path.display().to_string().replace('%', "%25").replace('?', "%3f").replace('#', "%23")
            );
            let flags = rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_URI;
            Connection::open_with_flags(uri, flags)
                .map_err(|_| StoreError::Open { path: path.display().to_string(), cause: e })
        }
        Err(source) => Err(StoreError::Open { path: path.display().to_string(), cause: source }),
    }
}

pub use super::telemetry::unix_now as now;

/// A run's images (desired, initial, final), in the caller's transaction.
fn insert_images(tx: &rusqlite::Transaction, id: i64, images: &[(&str, &Vec<u8>)]) -> Result<(), rusqlite::Error> {
    for (kind, png) in images {
        tx.execute("INSERT INTO run_images (run_id, kind, png) VALUES (?1, ?2, ?3)", params![id, kind, png])?;
    }
    Ok(())
}

fn event_run(id: i64, state: &str, detail: &str) -> Arc<str> {
    ServerMessage::Run { run_id: id, state: state.into(), detail: detail.into() }.to_json().into()
}

/// One message of the event stream (the JSON every WebSocket client is sent), and for an
/// iteration's telemetry when that iteration ended (for the latency histogram).
#[derive(Clone, Debug)]
pub struct Event {
    pub json: Arc<str>,
    pub iteration_ended: Option<std::time::Instant>,
}

impl From<Arc<str>> for Event {
    fn from(json: Arc<str>) -> Self {
        Event { json, iteration_ended: None }
    }
}

impl From<String> for Event {
    fn from(json: String) -> Self {
        Event { json: json.into(), iteration_ended: None }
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
        StoreMsg::PlanProgress(info) => drop(events.send(ServerMessage::Plan(info).to_json().into())),
        StoreMsg::Publish(ev) => drop(events.send(ev.into())),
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
                    let _ = events.send(event_run(e.run_id, &e.state, &e.detail).into());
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
                desired_png,
                initial_png,
                link,
                reply,
            } => {
                let r = (|| -> Result<i64, rusqlite::Error> {
                    let tx = conn.unchecked_transaction()?;
                    tx.execute(
                        "INSERT INTO runs (created_at, state, method, params, desired_pose, initial_pose, precision_bound,
                                           target, plan_id, plan_pass, plan_step)
                         VALUES (?1, 'running', ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
                        params![now(), method, params.to_string(), desired_pose.to_string(), initial_pose.to_string(),
                                precision_bound.to_string(), link.target, link.plan_id, link.pass, link.step],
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
                        let _ = events.send(event_run(*id, "running", "started").into());
                    }
                    Err(e) => fail(e.clone()),
                }
                let _ = reply.send(r);
            }
            StoreMsg::BeginCalibration { params, start_pose, reply } => {
                let r = conn
                    .execute(
                        "INSERT INTO runs (created_at, state, detail, method, params, desired_pose, initial_pose)
                         VALUES (?1, 'running', 'calibrating', 'calibration', ?2, ?3, ?3)",
                        params![now(), params.to_string(), start_pose.to_string()],
                    )
                    .map(|_| conn.last_insert_rowid())
                    .map_err(|e| format!("the calibration's record cannot be written: {e}"));
                match &r {
                    Ok(id) => {
                        *health.lock().unwrap_or_else(|p| p.into_inner()) = None;
                        let _ = events.send(event_run(*id, "running", "calibrating").into());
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
                        params![id, now(), state, detail, result.to_string()],
                    )?;
                    let images: Vec<(&str, &Vec<u8>)> = images.iter().map(|(k, p)| (*k, p)).collect();
                    insert_images(&tx, id, &images)?;
                    tx.commit()?;
                    Ok(id)
                })();
                let r = r.map_err(|e| format!("the calibration's record cannot be written: {e}"));
                match &r {
                    Ok(id) => {
                        let _ = events.send(event_run(*id, &state, &detail).into());
                    }
                    Err(e) => fail(e.clone()),
                }
                let _ = reply.send(r);
            }
            StoreMsg::Iteration(t) => {
                let (run_id, iteration) = (t.run_id, t.iteration);
                let json: Arc<str> = t.message().to_json().into();
                let r = conn.execute(
                    "INSERT OR REPLACE INTO iterations (run_id, iteration, telemetry) VALUES (?1, ?2, ?3)",
                    params![run_id, iteration as i64, &*json],
                );
                match r {
                    Ok(_) => {
                        let _ = events.send(Event { json, iteration_ended: Some(t.ended) });
                    }
                    Err(e) => fail(format!("cannot record iteration {iteration} of run {run_id}: {e}")),
                }
            }
            StoreMsg::EndRun(e) => {
                if let Err(err) = record_end(conn, &e) {
                    fail(format!("cannot record the end of run {} (retrying each second): {err}", e.run_id));
                    pending_end = Some(e);
                } else {
                    let _ = events.send(event_run(e.run_id, &e.state, &e.detail).into());
                }
            }
            StoreMsg::SaveTarget { info, mean, png, reply } => {
                let r = targets::save(conn, &info, &mean, &png)
                    .map_err(|e| format!("the target {:?} cannot be written: {e}", info.name));
                match &r {
                    Ok(()) => {
                        let ev = ServerMessage::Target { name: info.name.clone(), deleted: false };
                        let _ = events.send(ev.to_json().into());
                    }
                    Err(e) => fail(e.clone()),
                }
                let _ = reply.send(r);
            }
            StoreMsg::DeleteTarget { name, reply } => {
                let r = targets::delete(conn, &name).map_err(|e| format!("the target {name:?} cannot be deleted: {e}"));
                if let Ok(true) = r {
                    let _ = events.send(ServerMessage::Target { name, deleted: true }.to_json().into());
                }
                let _ = reply.send(r);
            }
            StoreMsg::CreatePlan { request, mut info, reply } => {
                let r = plans::create(conn, &request, &mut info, now())
                    .map_err(|e| format!("the plan's record cannot be written: {e}"));
                match &r {
                    Ok(_) => {
                        let _ = events.send(ServerMessage::Plan(info).to_json().into());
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
                let _ = events.send(ServerMessage::Plan(info).to_json().into());
            }
            StoreMsg::Publish(ev) => {
                let _ = events.send(ev.into());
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
