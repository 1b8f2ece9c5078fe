//! Opening the run records: the writer's connection (the directory checked writable, SQLite's
//! own integrity check, the schema and its migrations, interrupted runs marked), the readers'
//! (immutable when a full disk keeps SQLite from setting up its shared memory), and
//! [`Records`], the writer's connection while it can be written, or why not (a full disk at
//! start, the file replaced under the server), reopened each second.

use super::{StoreError, free_bytes, now, plans, targets};
use rusqlite::{Connection, params};
use std::path::{Path, PathBuf};

/// What SQLite says of a failed open, without the path it repeats.
pub(super) fn why_not_opened(e: &rusqlite::Error, path: &str) -> String {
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
        StoreError::Sql(sql) if is_full(sql) => StoreError::Full(path.display().to_string()),
        _ => e,
    })?;
    Ok(c)
}

/// Whether an I/O error says the file system is full.
fn is_full_io(e: &std::io::Error) -> bool {
    e.kind() == std::io::ErrorKind::StorageFull || e.kind() == std::io::ErrorKind::QuotaExceeded
}

/// Whether a write failed for want of room (SQLite's SQLITE_FULL).
fn is_full(e: &rusqlite::Error) -> bool {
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
    // the final pose and the target and plan a run belongs to, its end check, its bound's parts.
    for (column, kind) in [
        ("result", "TEXT"),
        ("final_pose", "TEXT"),
        ("target", "TEXT"),
        ("plan_id", "INTEGER"),
        ("plan_pass", "INTEGER"),
        ("plan_step", "INTEGER"),
        ("end_check", "TEXT"),
        ("bound_parts", "TEXT"),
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

/// Device, inode, and whether it is a regular file.
type FileIdentity = (u64, u64, bool);

/// Which file a path names (device and inode), to see the record file replaced under an open
/// connection: SQLite goes on writing into the old file and its WAL, which no reader sees.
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
    pub(super) fn get(&mut self, fail: &dyn Fn(String)) -> Option<&Connection> {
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
