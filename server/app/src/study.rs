//! Studies over the scenario runner: sweeps of any scenario field over a product of values
//! (`photoservo sweep`), domain maps over a 2-D grid of initial offsets (`scenario --domain`),
//! and the merge of a study's shards (`photoservo merge`), which gives exactly what one run
//! prints (the summary is recomputed from the per-trial results, [`scenario::summary_json`]).

use crate::config::{ConfigError, PoseUmDeg, Scenario};
use crate::scenario;
use photoservo_core::Pose;
use serde_json::{Value, json};

/// `--set name=v1,v2,...`: a field's dotted name and its values, each read as a TOML value
/// (a number, a boolean, or a bare word as a string: `method=seed,default`).
pub fn parse_set(s: &str) -> Result<(String, Vec<toml::Value>), ConfigError> {
    let bad = |m: &str| ConfigError { field: "--set".into(), message: format!("{s:?}: {m}") };
    let (name, values) = s.split_once('=').ok_or_else(|| bad("expected name=v1,v2,... (e.g. servo.lambda=0.3,1,3)"))?;
    let name = name.trim();
    if name.is_empty() {
        return Err(bad("no field name before '='"));
    }
    let vals: Vec<toml::Value> = values.split(',').map(|v| toml_value(v.trim())).collect();
    if vals.is_empty() || values.trim().is_empty() {
        return Err(ConfigError { field: name.into(), message: "no values after '='".into() });
    }
    Ok((name.to_string(), vals))
}

fn toml_value(v: &str) -> toml::Value {
    let doc = format!("v = {v}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(v.into())),
        Err(_) => toml::Value::String(v.to_string()),
    }
}

/// Every combination of the sets' values, the first set varying slowest.
pub fn combinations(sets: &[(String, Vec<toml::Value>)]) -> Vec<Vec<(String, toml::Value)>> {
    let mut out: Vec<Vec<(String, toml::Value)>> = vec![Vec::new()];
    for (name, values) in sets {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                values.iter().map(move |v| {
                    let mut c = prefix.clone();
                    c.push((name.clone(), v.clone()));
                    c
                })
            })
            .collect();
    }
    out
}

/// A TOML value as a CSV cell and a label.
pub fn cell(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// One row of a sweep: the combination's values, then the study's success rate, median
/// iterations, median and max |final error| per axis, the precision bound, and its honesty
/// (RMS and mean of error / bound per axis, the fraction within 3 bounds on all axes).
pub fn sweep_row(combo: &[(String, toml::Value)], report: &Value) -> Vec<String> {
    let num = |v: &Value| v.as_f64().map(|x| x.to_string()).unwrap_or_default();
    let mut row: Vec<String> = combo.iter().map(|(_, v)| cell(v)).collect();
    let rate = if report["per_trial"].is_array() {
        num(&report["success_rate"])
    } else {
        // A single trial reports itself: its success is the rate.
        if report["success"] == true { "1".into() } else { "0".into() }
    };
    row.push(rate);
    row.push(num(if report["per_trial"].is_array() { &report["iterations_median"] } else { &report["iterations"] }));
    for key in ["final_error", "final_error_max", "precision_bound"] {
        let k = if key == "final_error_max" && !report["per_trial"].is_array() { "final_error" } else { key };
        for a in PoseUmDeg::FIELDS {
            row.push(
                report[k][a]
                    .as_f64()
                    .map(|x| if key == "precision_bound" { x } else { x.abs() }.to_string())
                    .unwrap_or_default(),
            );
        }
    }
    // Whether the bound tells the truth over the combination's trials (scenario's `honesty`).
    let h = &report["honesty"];
    for key in ["rms_error_over_bound", "mean_error_over_bound"] {
        row.extend(PoseUmDeg::FIELDS.iter().map(|a| num(&h[key][a])));
    }
    row.push(num(&h["within_3_bounds"]));
    row
}

/// The header of [`sweep_row`]'s rows.
pub fn sweep_header(sets: &[(String, Vec<toml::Value>)]) -> Vec<String> {
    let mut h: Vec<String> = sets.iter().map(|(n, _)| n.clone()).collect();
    h.push("success_rate".into());
    h.push("iterations_median".into());
    for prefix in ["error_median_", "error_max_", "bound_", "rms_error_over_bound_", "mean_error_over_bound_"] {
        h.extend(PoseUmDeg::FIELDS.iter().map(|a| format!("{prefix}{a}")));
    }
    h.push("within_3_bounds".into());
    h
}

/// The axes a domain map spans (`--domain x_um,rz_deg`), as indices into the pose.
pub fn parse_domain(s: &str) -> Result<[usize; 2], ConfigError> {
    let names: Vec<&str> = s.split(',').map(str::trim).collect();
    let index = |n: &str| PoseUmDeg::FIELDS.iter().position(|f| *f == n);
    match names.as_slice() {
        [a, b] if a != b => match (index(a), index(b)) {
            (Some(i), Some(j)) => Ok([i, j]),
            _ => Err(ConfigError {
                field: "--domain".into(),
                message: format!("{s:?}: two of x_um, y_um, z_um, rx_deg, ry_deg, rz_deg"),
            }),
        },
        _ => Err(ConfigError {
            field: "--domain".into(),
            message: format!("{s:?}: two different axes, e.g. x_um,rz_deg"),
        }),
    }
}

/// The initial poses of a domain map: a `grid` × `grid` lattice over ±|initial − desired| of
/// the two axes (the others at the desired pose), row by row, the first axis varying fastest.
pub fn domain_initials(sc: &Scenario, axes: [usize; 2], grid: usize) -> Vec<Pose> {
    let d = sc.desired.to_array();
    let half = sc.initial.minus(&sc.desired).to_array();
    let at = |i: usize, k: usize| {
        if grid == 1 { 0.0 } else { -half[i].abs() + 2.0 * half[i].abs() * k as f64 / (grid - 1) as f64 }
    };
    let mut out = Vec::with_capacity(grid * grid);
    for j in 0..grid {
        for i in 0..grid {
            let mut q = d;
            q[axes[0]] = (d[axes[0]] + at(axes[0], i)).clamp(sc.lab.limits.min[axes[0]], sc.lab.limits.max[axes[0]]);
            q[axes[1]] = (d[axes[1]] + at(axes[1], j)).clamp(sc.lab.limits.min[axes[1]], sc.lab.limits.max[axes[1]]);
            out.push(Pose::from_array(q));
        }
    }
    out
}

/// Where a kind of shard keeps its parts: `shard.<total>` counts them, `<items>` lists them, each
/// with its `<index>`; `study` and `noun` name them in errors.
struct Parts {
    total: &'static str,
    items: &'static str,
    index: &'static str,
    study: &'static str,
    noun: &'static str,
}

/// The parts of a study's shards in their order: every shard of the same study (`same`, and the
/// same shard count and total) once, every part once.
fn join_shards(shards: &[(String, Value)], p: &Parts, same: impl Fn(&Value) -> bool) -> anyhow::Result<Vec<Value>> {
    let (first_name, first) = &shards[0];
    let count = first["shard"]["count"]
        .as_u64()
        .ok_or_else(|| anyhow::anyhow!("{first_name}: not a shard's output (no shard.count)"))?;
    let total = first["shard"][p.total].as_u64().unwrap_or(0) as usize;
    let mut seen = vec![false; count as usize];
    let mut parts: Vec<Option<Value>> = vec![None; total];
    for (name, v) in shards {
        anyhow::ensure!(
            same(v) && v["shard"]["count"] == first["shard"]["count"] && v["shard"][p.total] == first["shard"][p.total],
            "{name}: a shard of another {}, shard count or {} differ) than {first_name}",
            p.study,
            p.total
        );
        let i = v["shard"]["index"]
            .as_u64()
            .filter(|i| *i >= 1 && *i <= count)
            .ok_or_else(|| anyhow::anyhow!("{name}: no shard index in 1..={count}"))?;
        anyhow::ensure!(!seen[i as usize - 1], "{name}: shard {i}/{count} given twice");
        seen[i as usize - 1] = true;
        for t in v[p.items].as_array().into_iter().flatten() {
            let k = t[p.index]
                .as_u64()
                .filter(|k| (*k as usize) < total)
                .ok_or_else(|| anyhow::anyhow!("{name}: a {} without its index", p.noun))? as usize;
            anyhow::ensure!(parts[k].is_none(), "{name}: {} {k} is in two shards", p.noun);
            parts[k] = Some(t.clone());
        }
    }
    let missing: Vec<String> =
        seen.iter().enumerate().filter(|(_, s)| !**s).map(|(i, _)| format!("{}/{count}", i + 1)).collect();
    anyhow::ensure!(missing.is_empty(), "merge: shards {} are missing", missing.join(", "));
    parts
        .into_iter()
        .enumerate()
        .map(|(k, t)| t.ok_or_else(|| anyhow::anyhow!("merge: {} {k} is in no shard", p.noun)))
        .collect()
}

/// Merges the shards of one study into the report one run prints. Each must be a shard of the
/// same study (scenario, method, count, trials), every shard index once, every trial once.
pub fn merge(shards: &[(String, Value)]) -> anyhow::Result<Value> {
    anyhow::ensure!(!shards.is_empty(), "merge: no shard files given");
    let first = &shards[0].1;
    let same = |v: &Value| {
        let key = |v: &Value| (v["scenario"].clone(), v["method"].clone());
        key(v) == key(first)
    };
    let what =
        Parts { total: "trials", items: "per_trial", index: "trial", study: "study (scenario, method", noun: "trial" };
    let per_trial = join_shards(shards, &what, same)?;
    let name = first["scenario"].as_str().unwrap_or_default();
    let method = first["method"].as_str().unwrap_or_default();
    Ok(scenario::summary_json(name, method, &per_trial))
}

/// The CSV of a sweep's rows.
pub fn csv(header: &[String], rows: &[Vec<String>]) -> String {
    let quote = |c: &String| {
        if c.contains(',') || c.contains('"') { format!("\"{}\"", c.replace('"', "\"\"")) } else { c.clone() }
    };
    let mut s = header.iter().map(quote).collect::<Vec<_>>().join(",");
    s.push('\n');
    for r in rows {
        s.push_str(&r.iter().map(quote).collect::<Vec<_>>().join(","));
        s.push('\n');
    }
    s
}

/// One combination of a sweep: its index among all, its values, its report.
pub type SweepResult = (usize, Vec<(String, toml::Value)>, Value);

/// A sweep's fields and the values each takes.
pub type Sets = Vec<(String, Vec<toml::Value>)>;

/// A sweep's result as JSON: the swept fields and, per combination, its index, values and report.
pub fn sweep_json(sets: &[(String, Vec<toml::Value>)], results: &[SweepResult]) -> Value {
    json!({
        "fields": sets.iter().map(|(n, v)| json!({"name": n, "values": v.iter().map(cell).collect::<Vec<_>>()})).collect::<Vec<_>>(),
        "combinations": results.iter().map(|(k, c, r)| json!({
            "index": k,
            "set": c.iter().map(|(n, v)| (n.clone(), json!(cell(v)))).collect::<serde_json::Map<_, _>>(),
            "report": r,
        })).collect::<Vec<_>>(),
    })
}

/// Merges a sweep's shards (`sweep --shard I/N --json` outputs): the same fields, every shard
/// once, every combination once; gives the sets and the results in combination order.
pub fn merge_sweep(shards: &[(String, Value)]) -> anyhow::Result<(Sets, Vec<SweepResult>)> {
    anyhow::ensure!(!shards.is_empty(), "merge: no shard files given");
    let first = &shards[0].1;
    let what = Parts {
        total: "combinations",
        items: "combinations",
        index: "index",
        study: "sweep (fields",
        noun: "combination",
    };
    let found = join_shards(shards, &what, |v| v["fields"] == first["fields"])?;
    let sets: Sets = first["fields"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|f| {
            let values = f["values"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|v| toml_value(v.as_str().unwrap_or_default()))
                .collect();
            (f["name"].as_str().unwrap_or_default().to_string(), values)
        })
        .collect();
    let mut results = Vec::with_capacity(found.len());
    for (k, c) in found.into_iter().enumerate() {
        let combo =
            sets.iter().map(|(n, _)| (n.clone(), toml_value(c["set"][n].as_str().unwrap_or_default()))).collect();
        results.push((k, combo, c["report"].clone()));
    }
    Ok((sets, results))
}

/// A number for people: four significant digits, no float noise (`0.25650000000000006` →
/// `0.2565`); anything else as it is.
pub fn short(cell: &str) -> String {
    match cell.parse::<f64>() {
        Ok(v) if v.is_finite() && v != 0.0 => {
            let digits = (4 - 1 - v.abs().log10().floor() as i32).max(0) as usize;
            let t = format!("{v:.digits$}");
            if t.contains('.') { t.trim_end_matches('0').trim_end_matches('.').to_string() } else { t }
        }
        _ => cell.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_for_people_have_four_significant_digits() {
        assert_eq!(short("0.25650000000000006"), "0.2565");
        assert_eq!(short("0.46000000000000002"), "0.46");
        assert_eq!(short("2000"), "2000");
        assert_eq!(short("12.421500000000002"), "12.42");
        assert_eq!(short("0.0002864788975654116"), "0.0002865");
        assert_eq!(short("0"), "0");
        assert_eq!(short("visp"), "visp");
    }

    /// The product, the first set varying slowest.
    #[test]
    fn combinations_are_the_product_in_order() {
        let sets = vec![parse_set("a=1,2").unwrap(), parse_set("b=x,y,z").unwrap()];
        let c = combinations(&sets);
        let cells: Vec<String> =
            c.iter().map(|c| c.iter().map(|(_, v)| cell(v)).collect::<Vec<_>>().join(" ")).collect();
        assert_eq!(cells, ["1 x", "1 y", "1 z", "2 x", "2 y", "2 z"]);
        assert_eq!(parse_set("servo.photometric=true").unwrap().1, vec![toml::Value::Boolean(true)]);
        assert_eq!(parse_set("s=0.5").unwrap().1, vec![toml::Value::Float(0.5)]);
    }
}
