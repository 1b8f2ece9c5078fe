//! Reading runs back: the records, their telemetry and images, and the telemetry as CSV.

use super::{StoreError, parse};
use crate::server::protocol::{RecordMethod, RunParams, RunRecord, RunState, ServerMessage};
use rusqlite::{Connection, OptionalExtension, params};

fn run_row(r: &rusqlite::Row) -> rusqlite::Result<RunRecord> {
    let method: RecordMethod = r.get(5)?;
    let params: Option<String> = r.get(6)?;
    let params = match method {
        RecordMethod::Calibration => parse(params).map(RunParams::Calibration),
        _ => parse(params).map(|s| RunParams::Servo(Box::new(s))),
    };
    Ok(RunRecord {
        id: r.get(0)?,
        created_at: r.get(1)?,
        ended_at: r.get(2)?,
        state: r.get(3)?,
        detail: r.get(4)?,
        method,
        params,
        desired_pose: parse(r.get(7)?),
        initial_pose: parse(r.get(8)?),
        precision_bound: parse(r.get(9)?),
        final_error: parse(r.get(10)?),
        iterations: r.get::<_, i64>(11)?.max(0) as u64,
        ms_per_iteration_median: r.get(12)?,
        result: parse(r.get(13)?),
        final_pose: parse(r.get(14)?),
        target: r.get(15)?,
        plan_id: r.get(16)?,
        plan_pass: r.get(17)?,
        plan_step: r.get(18)?,
        end_check: parse(r.get(19)?),
        bound_parts: parse(r.get(20)?),
    })
}

const RUN_COLUMNS: &str = "id, created_at, ended_at, state, detail, method, params, desired_pose, initial_pose,
    precision_bound, final_error, iterations, ms_per_iteration_median, result, final_pose, target, plan_id,
    plan_pass, plan_step, end_check, bound_parts";

/// Which runs a listing shows: by method, by outcome, by start time (Unix seconds, `since`
/// included, `until` excluded); `None` lets everything through.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunFilter {
    pub method: Option<RecordMethod>,
    pub state: Option<RunState>,
    pub since: Option<f64>,
    pub until: Option<f64>,
}

/// Runs newest first, `limit` of them with id below `before` (if given), as `filter` says.
pub fn list_runs(
    c: &Connection,
    limit: u32,
    before: Option<i64>,
    filter: &RunFilter,
) -> Result<Vec<RunRecord>, StoreError> {
    let mut st = c.prepare(&format!(
        "SELECT {RUN_COLUMNS} FROM runs WHERE id < ?1
         AND (?3 IS NULL OR method = ?3) AND (?4 IS NULL OR state = ?4)
         AND (?5 IS NULL OR created_at >= ?5) AND (?6 IS NULL OR created_at < ?6)
         ORDER BY id DESC LIMIT ?2"
    ))?;
    let f = filter;
    let rows =
        st.query_map(params![before.unwrap_or(i64::MAX), limit, f.method, f.state, f.since, f.until], run_row)?;
    Ok(rows.collect::<Result<_, _>>()?)
}

pub fn get_run(c: &Connection, id: i64) -> Result<Option<RunRecord>, StoreError> {
    Ok(c.query_row(&format!("SELECT {RUN_COLUMNS} FROM runs WHERE id = ?1"), params![id], run_row).optional()?)
}

/// The run's telemetry messages in order.
pub fn telemetry(c: &Connection, id: i64) -> Result<Vec<ServerMessage>, StoreError> {
    let mut out = Vec::new();
    each_row(c, id, |text| {
        if let Ok(m) = serde_json::from_str(text) {
            out.push(m);
        }
        true
    })?;
    Ok(out)
}

/// Calls `f` with each stored telemetry message's JSON, in order, until it returns false.
fn each_row(c: &Connection, id: i64, mut f: impl FnMut(&str) -> bool) -> Result<(), StoreError> {
    let mut st = c.prepare("SELECT telemetry FROM iterations WHERE run_id = ?1 ORDER BY iteration")?;
    let mut rows = st.query(params![id])?;
    while let Some(row) = rows.next()? {
        let text = row.get_ref(0)?.as_str().map_err(rusqlite::Error::from)?;
        if !f(text) {
            break;
        }
    }
    Ok(())
}

/// A telemetry download's format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TelemetryFormat {
    /// `telemetry.json`: `{"run_id", "run", "telemetry": [messages]}` (the shape of
    /// [`TelemetryList`](crate::server::protocol::TelemetryList)).
    Json,
    /// `telemetry.csv`: [`telemetry_csv`]'s columns.
    Csv,
}

/// A download's chunks are at least this long (except the last).
pub const CHUNK_BYTES: usize = 32 * 1024;

/// Writes a run's telemetry download in chunks of about [`CHUNK_BYTES`] to `sink`, row by row
/// from the database (a 30 000-iteration run is never held whole); stops early when `sink`
/// returns false (the client went away).
pub fn write_telemetry(
    c: &Connection,
    run: &RunRecord,
    format: TelemetryFormat,
    mut sink: impl FnMut(Vec<u8>) -> bool,
) -> Result<(), StoreError> {
    let mut buf = String::with_capacity(2 * CHUNK_BYTES);
    let mut open = true;
    let mut flush = |buf: &mut String, open: &mut bool, force: bool| {
        if *open && (force || buf.len() >= CHUNK_BYTES) {
            *open = sink(std::mem::replace(buf, String::with_capacity(2 * CHUNK_BYTES)).into_bytes());
        }
        *open
    };
    let desired = run.desired_pose.map(|p| p.to_array());
    match format {
        TelemetryFormat::Json => {
            buf.push_str(&format!(
                "{{\"run_id\":{},\"run\":{},\"telemetry\":[",
                run.id,
                serde_json::to_string(run).unwrap_or_else(|_| "null".into())
            ));
        }
        TelemetryFormat::Csv => buf.push_str(&csv_header()),
    }
    let mut first = true;
    each_row(c, run.id, |text| {
        match format {
            TelemetryFormat::Json => {
                if !first {
                    buf.push(',');
                }
                buf.push_str(text);
            }
            TelemetryFormat::Csv => {
                if let Ok(ServerMessage::Telemetry(t)) = serde_json::from_str(text) {
                    csv_row(&mut buf, &t, desired);
                }
            }
        }
        first = false;
        flush(&mut buf, &mut open, false)
    })?;
    if format == TelemetryFormat::Json {
        buf.push_str("]}");
    }
    flush(&mut buf, &mut open, true);
    Ok(())
}

pub fn image(c: &Connection, id: i64, kind: &str) -> Result<Option<Vec<u8>>, StoreError> {
    Ok(c.query_row("SELECT png FROM run_images WHERE run_id = ?1 AND kind = ?2", params![id, kind], |r| r.get(0))
        .optional()?)
}

/// The telemetry as CSV, one row per iteration: errors, velocities, the pose, the precision
/// bound (empty where unobservable), the object in the camera frame, the image error, Unix time,
/// and the run's desired pose on every row (so that a row stands alone in a spreadsheet).
pub fn telemetry_csv(rows: &[ServerMessage], run: Option<&RunRecord>) -> String {
    let mut s = csv_header();
    let desired = run.and_then(|r| r.desired_pose).map(|p| p.to_array());
    for r in rows {
        if let ServerMessage::Telemetry(t) = r {
            csv_row(&mut s, t, desired);
        }
    }
    s
}

fn csv_header() -> String {
    let axes = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"];
    let cols = |prefix: &str, suffix: &str| axes.map(|a| format!("{prefix}{a}{suffix}")).join(",");
    format!(
        "iteration,t_s,t_unix,{},{},{},{},object_x_mm,object_y_mm,object_z_mm,image_error_rms,cost,mu,level,{},\
         pose_ms,acquire_ms,compute_ms,command_ms,motion_ms,total_ms,wait_ms,exposure_ms,readout_ms,settle_ms,stale_frames\n",
        cols("pose_error_", ""),
        cols("velocity_", "_s"),
        cols("pose_", ""),
        cols("bound_", ""),
        cols("desired_", ""),
    )
}

fn csv_row(s: &mut String, t: &crate::server::protocol::TelemetryMsg, desired: Option<[f64; 6]>) {
    use super::csv::cell;
    let (v, o, b) = (&t.velocity, &t.object_camera, &t.precision_bound);
    s.push_str(&t.iteration.to_string());
    cell(s, Some(t.t_s));
    cell(s, Some(t.t_unix));
    let numbers =
        t.pose_error.to_array().into_iter().chain([v.x_um_s, v.y_um_s, v.z_um_s, v.rx_deg_s, v.ry_deg_s, v.rz_deg_s]);
    numbers.chain(t.pose.to_array()).for_each(|x| cell(s, Some(x)));
    [b.x_um, b.y_um, b.z_um, b.rx_deg, b.ry_deg, b.rz_deg].into_iter().for_each(|x| cell(s, x));
    [o.x_mm, o.y_mm, o.z_mm, t.image_error_rms, t.cost, t.mu].into_iter().for_each(|x| cell(s, Some(x)));
    s.push(',');
    s.push_str(&t.level.to_string());
    match desired {
        Some(d) => d.into_iter().for_each(|x| cell(s, Some(x))),
        None => s.push_str(",,,,,,"),
    }
    [t.pose_ms, t.acquire_ms, t.compute_ms, t.command_ms, t.motion_ms, t.total_ms]
        .into_iter()
        .chain([t.wait_ms, t.exposure_ms, t.readout_ms, t.settle_ms])
        .for_each(|x| cell(s, Some(x)));
    s.push(',');
    s.push_str(&t.stale_frames.to_string());
    s.push('\n');
}
