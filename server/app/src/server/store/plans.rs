//! Plan records (`plans` table: the request as posted, its progress, state and detail) and the
//! summary of a plan's visits: per target, each visit's run and the spread of the converged
//! visits' final poses (the repeatability a repositioning study asks for).

use super::{StoreError, parse};
use crate::config::PoseUmDeg;
use crate::server::protocol::{
    PlanInfo, PlanRecord, PlanRequest, PlanState, PlanSummary, RunState, TargetSummary, Visit,
};
use rusqlite::{Connection, OptionalExtension, params};

pub(super) const SCHEMA: &str = "CREATE TABLE IF NOT EXISTS plans (
    id INTEGER PRIMARY KEY,
    created_at REAL NOT NULL,
    ended_at REAL,
    state TEXT NOT NULL,
    detail TEXT NOT NULL,
    request TEXT NOT NULL,
    progress TEXT NOT NULL
 );";

/// Marks the plans a previous process left running.
pub(super) fn mark_interrupted(c: &Connection, now: f64) -> Result<(), rusqlite::Error> {
    c.execute(
        "UPDATE plans SET state = 'interrupted', detail = 'the server stopped during the plan', ended_at = ?1
         WHERE state = 'running'",
        params![now],
    )?;
    Ok(())
}

pub(super) fn create(
    c: &Connection,
    request: &PlanRequest,
    info: &mut PlanInfo,
    now: f64,
) -> Result<i64, rusqlite::Error> {
    c.execute(
        "INSERT INTO plans (created_at, state, detail, request, progress) VALUES (?1, ?2, ?3, ?4, '{}')",
        params![now, info.state, info.detail, serde_json::to_string(request).unwrap_or_default()],
    )?;
    info.id = c.last_insert_rowid();
    progress(c, info, now)?;
    Ok(info.id)
}

/// Records the plan's progress (its end too, when it is no longer running).
pub(super) fn progress(c: &Connection, info: &PlanInfo, now: f64) -> Result<(), rusqlite::Error> {
    let ended = (info.state != PlanState::Running).then_some(now);
    c.execute(
        "UPDATE plans SET state = ?2, detail = ?3, progress = ?4, ended_at = COALESCE(?5, ended_at) WHERE id = ?1",
        params![info.id, info.state, info.detail, serde_json::to_string(info).unwrap_or_default(), ended],
    )?;
    Ok(())
}

fn record(c: &Connection, r: &rusqlite::Row) -> rusqlite::Result<PlanRecord> {
    let id: i64 = r.get(0)?;
    let mut progress: PlanInfo = parse(r.get(6)?).unwrap_or_default();
    // The columns are the truth (an interrupted plan's progress JSON still says running).
    progress.id = id;
    progress.state = r.get(3)?;
    progress.detail = r.get(4)?;
    let mut st = c.prepare_cached("SELECT id FROM runs WHERE plan_id = ?1 ORDER BY id")?;
    let runs = st.query_map(params![id], |r| r.get(0))?.collect::<Result<_, _>>()?;
    Ok(PlanRecord { id, created_at: r.get(1)?, ended_at: r.get(2)?, request: parse(r.get(5)?), progress, runs })
}

const COLUMNS: &str = "id, created_at, ended_at, state, detail, request, progress";

/// Plans newest first, `limit` of them with id below `before` (if given).
pub fn list(c: &Connection, limit: u32, before: Option<i64>) -> Result<Vec<PlanRecord>, StoreError> {
    let mut st = c.prepare(&format!("SELECT {COLUMNS} FROM plans WHERE id < ?1 ORDER BY id DESC LIMIT ?2"))?;
    let rows = st.query_map(params![before.unwrap_or(i64::MAX), limit], |r| record(c, r))?;
    Ok(rows.collect::<Result<_, _>>()?)
}

pub fn get(c: &Connection, id: i64) -> Result<Option<PlanRecord>, StoreError> {
    Ok(c.query_row(&format!("SELECT {COLUMNS} FROM plans WHERE id = ?1"), params![id], |r| record(c, r)).optional()?)
}

/// Sample standard deviation (n − 1) and range (max − min) per axis of `poses`; `None` with
/// fewer than two.
pub fn spread(poses: &[[f64; 6]]) -> Option<([f64; 6], [f64; 6])> {
    if poses.len() < 2 {
        return None;
    }
    let n = poses.len() as f64;
    let (mut std, mut range) = ([0.0; 6], [0.0; 6]);
    for a in 0..6 {
        let mean = poses.iter().map(|p| p[a]).sum::<f64>() / n;
        let ss: f64 = poses.iter().map(|p| (p[a] - mean).powi(2)).sum();
        std[a] = (ss / (n - 1.0)).sqrt();
        let (lo, hi) = poses.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| (l.min(p[a]), h.max(p[a])));
        range[a] = hi - lo;
    }
    Some((std, range))
}

fn median(v: &mut [f64]) -> Option<f64> {
    (!v.is_empty()).then(|| crate::scenario::median(v))
}

/// The plan's visits grouped by target (in the order each target was first visited).
pub fn summary(c: &Connection, id: i64) -> Result<Option<PlanSummary>, StoreError> {
    let Some(plan) = get(c, id)? else { return Ok(None) };
    let mut st = c.prepare(
        "SELECT id, target, plan_pass, plan_step, state, iterations, ended_at - created_at, final_error, final_pose,
                bound_parts
         FROM runs WHERE plan_id = ?1 AND target IS NOT NULL ORDER BY id",
    )?;
    let rows = st.query_map(params![id], |r| {
        Ok((
            r.get::<_, String>(1)?,
            parse::<crate::server::protocol::BoundPartsUmDeg>(r.get(9)?),
            Visit {
                run_id: r.get(0)?,
                pass: r.get::<_, Option<u32>>(2)?.unwrap_or(0),
                step: r.get::<_, Option<u32>>(3)?.unwrap_or(0),
                state: r.get(4)?,
                iterations: r.get::<_, i64>(5)?.max(0) as u64,
                duration_s: r.get(6)?,
                final_error: parse(r.get(7)?),
                final_pose: parse(r.get(8)?),
            },
        ))
    })?;
    let mut targets: Vec<TargetSummary> = Vec::new();
    for row in rows {
        let (name, parts, visit) = row?;
        let converged = visit.state == RunState::Converged;
        match targets.iter_mut().find(|t| t.target == name) {
            Some(t) => {
                if t.bound_parts.is_none() && converged {
                    t.bound_parts = parts;
                }
                t.visits.push(visit)
            }
            None => targets.push(TargetSummary {
                target: name,
                visits: vec![visit],
                converged: 0,
                repeatability_std: None,
                repeatability_range: None,
                mean_final_error: None,
                median_iterations: None,
                median_duration_s: None,
                bound_parts: parts.filter(|_| converged),
            }),
        }
    }
    for t in &mut targets {
        let good: Vec<&Visit> = t.visits.iter().filter(|v| v.state == RunState::Converged).collect();
        t.converged = good.len() as u32;
        let poses: Vec<[f64; 6]> = good.iter().filter_map(|v| v.final_pose.map(|p| p.to_array())).collect();
        if let Some((std, range)) = spread(&poses) {
            t.repeatability_std = Some(PoseUmDeg::from_array(std));
            t.repeatability_range = Some(PoseUmDeg::from_array(range));
        }
        let errors: Vec<[f64; 6]> = good.iter().filter_map(|v| v.final_error.map(|p| p.to_array())).collect();
        if !errors.is_empty() {
            let mut m = [0.0; 6];
            for e in &errors {
                (0..6).for_each(|a| m[a] += e[a] / errors.len() as f64);
            }
            t.mean_final_error = Some(PoseUmDeg::from_array(m));
        }
        t.median_iterations = median(&mut good.iter().map(|v| v.iterations as f64).collect::<Vec<_>>());
        t.median_duration_s = median(&mut good.iter().filter_map(|v| v.duration_s).collect::<Vec<_>>());
    }
    Ok(Some(PlanSummary { plan: plan.progress, targets }))
}

/// The summary as CSV, one row per visit; each row carries its target's repeatability (so that
/// a row stands alone in a spreadsheet; empty where fewer than two visits converged) and the
/// bound's repeatability and desired parts.
pub fn summary_csv(s: &PlanSummary) -> String {
    use std::fmt::Write;
    let axes = PoseUmDeg::FIELDS;
    let cols = |prefix: &str| axes.map(|a| format!("{prefix}{a}")).join(",");
    let mut out = format!(
        "target,run_id,pass,step,state,iterations,duration_s,{},{},{},{},{},{}\n",
        cols("final_error_"),
        cols("final_pose_"),
        cols("std_"),
        cols("range_"),
        cols("bound_repeatability_"),
        cols("bound_desired_")
    );
    let six = |out: &mut String, p: Option<PoseUmDeg>| match p {
        Some(p) => p.to_array().into_iter().for_each(|x| super::csv::cell(out, Some(x))),
        None => out.push_str(",,,,,,"),
    };
    for t in &s.targets {
        for v in &t.visits {
            let _ = write!(out, "{},{},{},{},{},{}", t.target, v.run_id, v.pass, v.step, v.state, v.iterations);
            super::csv::cell(&mut out, v.duration_s);
            six(&mut out, v.final_error);
            six(&mut out, v.final_pose);
            six(&mut out, t.repeatability_std);
            six(&mut out, t.repeatability_range);
            let part = |f: fn(&crate::server::protocol::BoundPartsUmDeg) -> crate::config::BoundUmDeg| {
                t.bound_parts.as_ref().map(f).map(|b| b.to_array())
            };
            for b in [part(|p| p.repeatability), part(|p| p.desired)] {
                match b {
                    Some(b) => b.into_iter().for_each(|x| super::csv::cell(&mut out, x)),
                    None => out.push_str(",,,,,,"),
                }
            }
            out.push('\n');
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the closed form: {1, 2, 3, 4} has sample variance 5/3 and range 3; a constant
    /// axis spreads by 0; one pose has no spread.
    #[test]
    fn spread_is_the_sample_standard_deviation_and_the_range() {
        let poses: Vec<[f64; 6]> = (1..=4).map(|i| [i as f64, 7.0, -(i as f64) * 2.0, 0.0, 0.0, 0.0]).collect();
        let (std, range) = spread(&poses).unwrap();
        assert!((std[0] - (5.0f64 / 3.0).sqrt()).abs() < 1e-12, "{std:?}");
        assert!((std[2] - 2.0 * (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!((std[1], range[0], range[1], range[2]), (0.0, 3.0, 0.0, 6.0));
        assert!(spread(&poses[..1]).is_none());
    }
}
