//! Studies with the binary: trials on one or two threads give the same report (byte for byte
//! but for the timings, which measure the machine); four shards merged are the unsharded run;
//! a sweep runs the product of its values, each row what the scenario itself reports with those
//! values, and refuses a bad field name or value naming it; a domain map lays its trials on the
//! grid it names and draws the success map.

use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Output};

const STUDY: &str = "tests/configs/study.toml";
const AXES: [&str; 6] = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_photoservo")).current_dir(root()).args(args).output().expect("run photoservo")
}

fn ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(out.status.success(), "{args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// The report without what measures the machine (time per iteration), serialised again.
fn without_timings(text: &str) -> String {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(o) => {
                o.remove("ms_per_iteration_median");
                o.remove("compute_ms_median");
                o.remove("timing_ms_median");
                o.remove("time_to_position_s");
                o.remove("time_to_position_s_median");
                o.values_mut().for_each(strip);
            }
            Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: Value = serde_json::from_str(text).expect("one JSON object");
    strip(&mut v);
    v.to_string()
}

struct Dir(PathBuf);
impl Dir {
    fn new(tag: &str) -> Dir {
        let d = std::env::temp_dir().join(format!("photoservo-studies-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Dir(d)
    }
}
impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn one_or_two_threads_give_the_same_report() {
    let one = ok(&["scenario", STUDY, "--json", "--jobs", "1"]);
    let two = ok(&["scenario", STUDY, "--json", "--jobs", "2"]);
    assert_eq!(without_timings(&one), without_timings(&two));
    let v: Value = serde_json::from_str(&one).unwrap();
    let trials: Vec<u64> = v["per_trial"].as_array().unwrap().iter().map(|t| t["trial"].as_u64().unwrap()).collect();
    assert_eq!(trials, (0..8).collect::<Vec<u64>>(), "in trial order");
    // The default is the machine's cores; --json is silent on stderr.
    let out = run(&["scenario", STUDY, "--json"]);
    assert!(out.status.success() && out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(without_timings(&String::from_utf8(out.stdout).unwrap()), without_timings(&one));
    let out = run(&["scenario", STUDY, "--jobs", "0"]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--jobs"));
}

#[test]
fn four_shards_merged_are_the_unsharded_run() {
    let d = Dir::new("shards");
    let whole = ok(&["scenario", STUDY, "--json"]);
    let mut files = Vec::new();
    for i in 1..=4 {
        let text = ok(&["scenario", STUDY, "--shard", &format!("{i}/4")]);
        let v: Value = serde_json::from_str(&text).unwrap();
        assert_eq!((v["shard"]["index"].as_u64(), v["shard"]["trials"].as_u64()), (Some(i), Some(8)), "{v}");
        assert_eq!(v["per_trial"].as_array().unwrap().len(), 2, "8 trials in 4 slices of 2");
        let f = d.0.join(format!("shard-{i}.json"));
        std::fs::write(&f, text).unwrap();
        files.push(f.display().to_string());
    }
    // In any order.
    let order = [&files[2], &files[0], &files[3], &files[1]];
    let mut args = vec!["merge"];
    args.extend(order.iter().map(|s| s.as_str()));
    let merged = ok(&args);
    assert_eq!(without_timings(&merged), without_timings(&whole));
    // A shard missing, or given twice, is refused naming it.
    let out = run(&["merge", &files[0], &files[1], &files[2]]);
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("4/4"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = run(&["merge", &files[0], &files[0], &files[1], &files[2], &files[3]]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("twice"));
    // More shards than trials: the empty slices merge too.
    let d2 = Dir::new("shards-many");
    let mut many = Vec::new();
    for i in 1..=10 {
        let f = d2.0.join(format!("s{i}.json"));
        std::fs::write(&f, ok(&["scenario", STUDY, "--shard", &format!("{i}/10")])).unwrap();
        many.push(f.display().to_string());
    }
    let mut args = vec!["merge"];
    args.extend(many.iter().map(|s| s.as_str()));
    assert_eq!(without_timings(&ok(&args)), without_timings(&whole));
    for bad in ["0/4", "5/4", "2", "a/b"] {
        let out = run(&["scenario", STUDY, "--shard", bad]);
        assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--shard"), "{bad}");
    }
}

#[test]
fn a_sweep_runs_every_combination_as_the_scenario_would() {
    let d = Dir::new("sweep");
    let csv = d.0.join("sweep.csv");
    let svg = d.0.join("sweep.svg");
    let text = ok(&[
        "sweep",
        STUDY,
        "--set",
        "servo.lambda=0.5,1",
        "--set",
        "lab.sensor.noise_sigma=0,2",
        "--json",
        "--csv",
        csv.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
    ]);
    let v: Value = serde_json::from_str(&text).unwrap();
    let combos = v["combinations"].as_array().unwrap();
    assert_eq!(combos.len(), 4);
    let rows: Vec<String> = std::fs::read_to_string(&csv).unwrap().lines().map(String::from).collect();
    assert_eq!(rows.len(), 5, "a header and one row per combination");
    assert!(
        rows[0].starts_with("servo.lambda,lab.sensor.noise_sigma,success_rate,iterations_median,error_median_x_um")
    );
    assert!(std::fs::read_to_string(&svg).unwrap().contains("success rate against servo.lambda"));
    // The row for lambda = 1, noise 2 is what the scenario reports with those values.
    let c = &combos[3];
    assert_eq!(
        (c["set"]["servo.lambda"].as_str(), c["set"]["lab.sensor.noise_sigma"].as_str()),
        (Some("1"), Some("2"))
    );
    let with_lambda_1 = {
        let t = std::fs::read_to_string(root().join(STUDY)).unwrap() + "\n[servo]\nlambda = 1\n";
        let f = d.0.join("lambda1.toml");
        std::fs::write(&f, t).unwrap();
        ok(&["scenario", f.to_str().unwrap(), "--json", "--noise-sigma", "2"])
    };
    let mut report = c["report"].clone();
    let mut expect: Value = serde_json::from_str(&with_lambda_1).unwrap();
    assert_eq!(report["seed"], 11, "the combination's seed is the file's: {}", report["seed"]);
    report["scenario"] = Value::Null;
    expect["scenario"] = Value::Null;
    report["seed"] = Value::Null;
    expect["seed"] = Value::Null;
    assert_eq!(without_timings(&report.to_string()), without_timings(&expect.to_string()));
    let row: Vec<&str> = rows[4].split(',').collect();
    assert_eq!(row[2].parse::<f64>().unwrap(), expect["success_rate"].as_f64().unwrap());
    assert_eq!(row[3].parse::<f64>().unwrap(), expect["iterations_median"].as_f64().unwrap());
    for (i, a) in AXES.iter().enumerate() {
        assert_eq!(row[4 + i].parse::<f64>().unwrap(), expect["final_error"][a].as_f64().unwrap(), "{a}");
    }
    // Bad names and values are refused before anything runs, naming the field.
    for (set, named) in [
        ("servo.lambdaa=1", "servo.lambdaa"),
        ("servo.lambda=-1", "servo.lambda"),
        ("lab.sensor.noise_sigma=loud", "lab.sensor.noise_sigma"),
        ("trials.x=1", "trials"),
        ("=1", "--set"),
        ("servo.lambda", "--set"),
    ] {
        let out = run(&["sweep", STUDY, "--set", set]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(named), "{set}: {err}");
    }
}

/// Two combinations of the same values draw the same trials (the same starts, noise and
/// landings: the same final errors), unless `--seed-per-combination` gives combination k the
/// file's seed + k: then each reports its own seed and its trials end elsewhere.
#[test]
fn a_seed_per_combination_makes_the_combinations_independent() {
    let finals = |extra: &[&str]| -> Vec<(Value, Value)> {
        let mut args = vec!["sweep", STUDY, "--set", "servo.lambda=1,1", "--json"];
        args.extend_from_slice(extra);
        let v: Value = serde_json::from_str(&ok(&args)).unwrap();
        v["combinations"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| (c["report"]["seed"].clone(), c["report"]["final_error"].clone()))
            .collect()
    };
    let shared = finals(&[]);
    assert_eq!((&shared[0].0, &shared[1].0), (&Value::from(11), &Value::from(11)));
    assert_eq!(shared[0].1, shared[1].1, "the same seed, the same trials");
    let own = finals(&["--seed-per-combination"]);
    assert_eq!((&own[0].0, &own[1].0), (&Value::from(11), &Value::from(12)));
    assert_eq!(own[0].1, shared[0].1, "combination 0 keeps the file's seed");
    assert_ne!(own[0].1, own[1].1, "combination 1 draws its own trials: {:?}", own);
}

#[test]
fn a_domain_map_lays_its_trials_on_the_grid_and_draws_the_success_map() {
    let d = Dir::new("domain");
    let png = d.0.join("domain.png");
    let text =
        ok(&["scenario", STUDY, "--domain", "x_um,rz_deg", "--grid", "3", "--json", "--plot", png.to_str().unwrap()]);
    let v: Value = serde_json::from_str(&text).unwrap();
    let trials = v["per_trial"].as_array().unwrap();
    assert_eq!(trials.len(), 9);
    let near = |a: f64, b: f64| (a - b).abs() < 1e-9;
    for (k, t) in trials.iter().enumerate() {
        let (i, j) = (k % 3, k / 3);
        let p = &t["initial"];
        assert!(near(p["x_um"].as_f64().unwrap(), -50.0 + 50.0 * i as f64), "{k}: {p}");
        assert!(near(p["rz_deg"].as_f64().unwrap(), -0.2 + 0.2 * j as f64), "{k}: {p}");
        for a in ["y_um", "z_um", "rx_deg", "ry_deg"] {
            assert!(near(p[a].as_f64().unwrap(), 0.0), "{k} {a}: {p}");
        }
    }
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    for (args, named) in [
        (vec!["--domain", "x_um"], "--domain"),
        (vec!["--domain", "x_um,x_um"], "--domain"),
        (vec!["--domain", "x_um,tilt"], "--domain"),
        (vec!["--domain", "x_um,y_um", "--grid", "1"], "--grid"),
    ] {
        let mut a = vec!["scenario", STUDY];
        a.extend(args.iter());
        let out = run(&a);
        assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains(named), "{args:?}");
    }
}

/// A sweep's combinations in shards: merged, the same JSON (but for timings) and the same CSV
/// byte for byte as the unsharded sweep.
#[test]
fn a_sweeps_shards_merge_into_the_unsharded_sweep() {
    let d = Dir::new("sweep-shards");
    let csv_whole = d.0.join("whole.csv");
    let csv_merged = d.0.join("merged.csv");
    let set = "servo.lambda=0.5,1,2";
    let whole = ok(&["sweep", STUDY, "--set", set, "--json", "--csv", csv_whole.to_str().unwrap()]);
    let mut files = Vec::new();
    for i in 1..=2 {
        let text = ok(&["sweep", STUDY, "--set", set, "--shard", &format!("{i}/2")]);
        let v: Value = serde_json::from_str(&text).unwrap();
        assert_eq!((v["shard"]["index"].as_u64(), v["shard"]["combinations"].as_u64()), (Some(i), Some(3)), "{v}");
        let f = d.0.join(format!("s{i}.json"));
        std::fs::write(&f, text).unwrap();
        files.push(f.display().to_string());
    }
    let merged = ok(&["merge", &files[1], &files[0], "--json", "--csv", csv_merged.to_str().unwrap()]);
    assert_eq!(without_timings(&merged), without_timings(&whole));
    assert_eq!(std::fs::read_to_string(&csv_merged).unwrap(), std::fs::read_to_string(&csv_whole).unwrap());
    let out = run(&["merge", &files[0]]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("2/2"));
    let out = run(&["sweep", STUDY, "--set", set, "--shard", "1/2", "--csv", "x.csv"]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("merge"));
}
