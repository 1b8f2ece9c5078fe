//! Reading runs back: the records, their telemetry and images, and the telemetry as CSV.

use super::{StoreError, parse};
use crate::server::protocol::{RunRecord, ServerMessage};
use rusqlite::{Connection, OptionalExtension, params};
use serde_json::Value;

fn run_row(r: &rusqlite::Row) -> rusqlite::Result<RunRecord> {
    Ok(RunRecord {
        id: r.get(0)?,
        created_at: r.get(1)?,
        ended_at: r.get(2)?,
        state: r.get(3)?,
        detail: r.get(4)?,
        method: r.get(5)?,
        params: parse(r.get(6)?).unwrap_or(Value::Null),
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
    })
}

const RUN_COLUMNS: &str = "id, created_at, ended_at, state, detail, method, params, desired_pose, initial_pose,
    precision_bound, final_error, iterations, ms_per_iteration_median, result, final_pose, target, plan_id,
    plan_pass, plan_step";

/// Which runs a listing shows: by method, by outcome, by start time (Unix seconds, `since`
/// included, `until` excluded); `None` lets everything through.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunFilter {
    pub method: Option<String>,
    pub state: Option<String>,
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
    let mut st = c.prepare("SELECT telemetry FROM iterations WHERE run_id = ?1 ORDER BY iteration")?;
    let rows = st.query_map(params![id], |r| r.get::<_, String>(0))?;
    let mut out = Vec::new();
    for r in rows {
        if let Ok(m) = serde_json::from_str(&r?) {
            out.push(m);
        }
    }
    Ok(out)
}

pub fn image(c: &Connection, id: i64, kind: &str) -> Result<Option<Vec<u8>>, StoreError> {
    Ok(c.query_row("SELECT png FROM run_images WHERE run_id = ?1 AND kind = ?2", params![id, kind], |r| r.get(0))
        .optional()?)
}

/// Per-iteration telemetry as CSV.
/// The telemetry as CSV, one row per iteration: errors, velocities, the pose, the precision
/// bound (empty where unobservable), the object in the camera frame, the image error, Unix time,
/// and the run's desired pose on every row (so that a row stands alone in a spreadsheet).
pub fn telemetry_csv(rows: &[ServerMessage], run: Option<&RunRecord>) -> String {
    use std::fmt::Write;
    let axes = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"];
    let cols = |prefix: &str, suffix: &str| axes.map(|a| format!("{prefix}{a}{suffix}")).join(",");
    let mut s = format!(
        "iteration,t_s,t_unix,{},{},{},{},object_x_mm,object_y_mm,object_z_mm,image_error_rms,cost,mu,level,{}\n",
        cols("pose_error_", ""),
        cols("velocity_", "_s"),
        cols("pose_", ""),
        cols("bound_", ""),
        cols("desired_", ""),
    );
    let desired = run.and_then(|r| r.desired_pose).map(|p| p.to_array());
    for r in rows {
        let ServerMessage::Telemetry(t) = r else { continue };
        let (v, o, b) = (&t.velocity, &t.object_camera, &t.precision_bound);
        let _ = write!(s, "{},{},{}", t.iteration, t.t_s, t.t_unix);
        for x in t.pose_error.to_array() {
            let _ = write!(s, ",{x}");
        }
        for x in [v.x_um_s, v.y_um_s, v.z_um_s, v.rx_deg_s, v.ry_deg_s, v.rz_deg_s] {
            let _ = write!(s, ",{x}");
        }
        for x in t.pose.to_array() {
            let _ = write!(s, ",{x}");
        }
        for x in [b.x_um, b.y_um, b.z_um, b.rx_deg, b.ry_deg, b.rz_deg] {
            match x {
                Some(x) => write!(s, ",{x}"),
                None => write!(s, ","),
            }
            .ok();
        }
        let _ = write!(s, ",{},{},{},{},{},{},{}", o.x_mm, o.y_mm, o.z_mm, t.image_error_rms, t.cost, t.mu, t.level);
        match desired {
            Some(d) => d.iter().for_each(|x| {
                let _ = write!(s, ",{x}");
            }),
            None => s.push_str(",,,,,,"),
        }
        s.push('\n');
    }
    s
}
