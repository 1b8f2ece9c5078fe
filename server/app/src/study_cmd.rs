//! The study commands of the binary: `scenario` (one task, its trials on several threads, a
//! shard of them, a domain map), `sweep` (a scenario over a product of field values) and
//! `merge` (a study's shards joined into what one run prints).

use anyhow::{Context, bail};
use photoservo::config::{PoseUmDeg, Scenario, ScenarioFile};
use photoservo::{scenario, study};
use std::path::{Path, PathBuf};

/// What `scenario` draws besides its report.
pub struct Figures {
    pub plot: Option<PathBuf>,
    pub frames: Option<PathBuf>,
    pub at: Option<String>,
}

fn parse_at(s: &str) -> anyhow::Result<Vec<usize>> {
    let v: Vec<usize> = s
        .split(',')
        .map(|p| p.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--at: {s:?} is not comma-separated iteration numbers (1, 2, ...)"))?;
    if v.is_empty() || v.contains(&0) || v.len() > 1000 {
        bail!("--at: iterations count from 1, at most 1000 of them (got {s:?})");
    }
    Ok(v)
}

fn parse_initial(s: &str) -> anyhow::Result<PoseUmDeg> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--initial: {s:?} is not six comma-separated numbers"))?;
    if v.len() != 6 {
        bail!("--initial: expected 6 values x_um,y_um,z_um,rx_deg,ry_deg,rz_deg, got {}", v.len());
    }
    Ok(PoseUmDeg::from_array([v[0], v[1], v[2], v[3], v[4], v[5]]))
}

/// What the command line changes in a scenario file.
#[derive(clap::Args, Clone)]
pub struct Overrides {
    /// Initial pose: x_um,y_um,z_um,rx_deg,ry_deg,rz_deg.
    #[arg(long, value_name = "x_um,y_um,z_um,rx_deg,ry_deg,rz_deg", allow_hyphen_values = true)]
    initial: Option<String>,
    /// Specimen texture (PNG or JPEG).
    #[arg(long, value_name = "PATH")]
    texture: Option<PathBuf>,
    /// Sensor noise σ per frame, grey levels.
    #[arg(long, value_name = "S")]
    noise_sigma: Option<f64>,
    /// Seed of the trial draws and the sensor noise.
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Number of trials.
    #[arg(long, value_name = "K")]
    trials: Option<usize>,
    /// Override the file's method: "default", "seed", "seed-literal", "visp", "visp-dct", "visp-pca" or "pgm".
    #[arg(long, value_name = "METHOD")]
    method: Option<String>,
    /// Turn the file's disturbances off (lighting drift, dust): the clean reference on the
    /// same trials, poses and noise.
    #[arg(long)]
    clean: bool,
    /// Run the task on this bench (a bench file's [lab], e.g. configs/benches/real.toml, the
    /// seed's real bench), the file's own [lab] laid over it; replaces the file's `bench`.
    #[arg(long, value_name = "BENCH.toml")]
    bench: Option<PathBuf>,
    /// Calibrate the bench at the desired pose first (the file's [calibrate], or the default
    /// ±50 µm, ±0.3° moves) and servo with the calibrated belief.
    #[arg(long)]
    calibrate: bool,
}

/// How a study runs (`scenario` and `sweep`).
#[derive(clap::Args)]
pub struct StudyArgs {
    /// Trials run at once (default: the machine's cores); the results do not depend on it.
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Run only the I-th of N disjoint slices of the trials and print its JSON (for a cluster's
    /// job array; `photoservo merge` joins the shards).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Instead of random draws, a grid of initial offsets over two axes (±|initial − desired|),
    /// the others at the desired pose; --plot then draws the success map.
    #[arg(long, value_name = "AXIS,AXIS")]
    pub domain: Option<String>,
    /// Points per side of the --domain grid.
    #[arg(long, value_name = "G", default_value_t = 11, requires = "domain")]
    pub grid: usize,
}

impl StudyArgs {
    fn options(&self, json: bool) -> anyhow::Result<scenario::RunOptions> {
        let jobs = self.jobs.unwrap_or_else(scenario::cores);
        if jobs == 0 || jobs > 1024 {
            bail!("--jobs: 1 to 1024 threads (got {jobs})");
        }
        let shard = self.shard.as_deref().map(scenario::Shard::parse).transpose()?;
        Ok(scenario::RunOptions { jobs, shard, progress: !json && shard.is_none() })
    }

    /// The trials' initial poses: the grid of --domain, else the scenario's draws.
    fn initials(&self, sc: &Scenario) -> anyhow::Result<Vec<photoservo_core::Pose>> {
        match &self.domain {
            None => Ok(scenario::initial_poses(sc)),
            Some(d) => {
                let axes = study::parse_domain(d)?;
                if self.grid < 2 || self.grid > 201 {
                    bail!("--grid: 2 to 201 points per side (got {})", self.grid);
                }
                Ok(study::domain_initials(sc, axes, self.grid))
            }
        }
    }
}

/// Reads a scenario file with the command line's changes.
fn load(file: &Path, o: Overrides, sets: &[(String, toml::Value)]) -> anyhow::Result<(Scenario, String)> {
    let Overrides { initial, texture, noise_sigma, seed, trials, method, clean, bench, calibrate } = o;
    let mut sf =
        ScenarioFile::load_with(file, bench.as_deref(), sets).with_context(|| format!("{}", file.display()))?;
    if let Some(s) = initial {
        sf.initial = Some(parse_initial(&s)?);
    }
    if let Some(t) = texture {
        // Relative to the working directory, as any command-line path.
        sf.lab.texture = Some(std::env::current_dir()?.join(t));
    }
    if let Some(s) = noise_sigma {
        sf.lab.sensor.noise_sigma = Some(s);
    }
    if let Some(s) = seed {
        sf.seed = Some(s);
    }
    if let Some(k) = trials {
        sf.trials = Some(k);
    }
    if let Some(m) = method {
        sf.method = Some(m);
    }
    if calibrate && sf.calibrate.is_none() {
        sf.calibrate = Some(Default::default());
    }
    if clean {
        let s = &mut sf.lab.sensor;
        (s.drift_gain, s.drift_offset, s.dust_fraction) = (None, None, None);
    }
    let base = file.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let sc = sf.resolve(&base).with_context(|| format!("{}", file.display()))?;
    let name = file.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Ok((sc, name))
}

pub fn scenario(
    file: PathBuf,
    json: bool,
    csv: Option<PathBuf>,
    o: Overrides,
    figures: Figures,
    study_args: StudyArgs,
) -> anyhow::Result<()> {
    let capture = match &figures.at {
        Some(s) => parse_at(s)?,
        None => Vec::new(),
    };
    if let Some(p) = &figures.plot {
        let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        if ext != "svg" && ext != "png" {
            bail!("--plot: {} must end in .svg or .png", p.display());
        }
    }
    if let Some(d) = &figures.frames {
        std::fs::create_dir_all(d).with_context(|| format!("--frames: cannot create {}", d.display()))?;
    }
    let (sc, name) = load(&file, o, &[])?;
    let opts = study_args.options(json)?;
    let initials = study_args.initials(&sc)?;
    let report = scenario::run_with(&sc, &name, &capture, initials, opts)?;
    if opts.shard.is_some() {
        // A shard's output is its JSON, for `photoservo merge`.
        println!("{}", report.json());
        return Ok(());
    }
    if let (Some(out), Some(d)) = (&figures.plot, &study_args.domain) {
        let axes = study::parse_domain(d)?;
        photoservo::figures::domain_map(
            out,
            &report.json(),
            axes,
            study_args.grid,
            &format!("{name}, method {}", sc.servo.method.name()),
        )?;
        if json {
            println!("{}", report.json());
        } else {
            print!("{}", report.table());
        }
        return Ok(());
    }
    if let Some(out) = &figures.plot {
        let title = format!("{name}, method {}", sc.servo.method.name());
        let info = photoservo::figures::FigureInfo { title: &title, period_s: sc.servo.period_s, truth: &sc.lab.truth };
        photoservo::figures::plot(out, &report.trials, &info)?;
    }
    if let Some(dir) = &figures.frames {
        let several = report.trials.len() > 1;
        for (k, t) in report.trials.iter().enumerate() {
            for (i, e) in &t.error_images {
                let f = if several { format!("error-t{k}-{i}.png") } else { format!("error-{i}.png") };
                let path = dir.join(f);
                let png = photoservo::figures::error_image_png(e)?;
                std::fs::write(&path, png).with_context(|| format!("cannot write {}", path.display()))?;
            }
            let missing: Vec<String> = capture
                .iter()
                .filter(|i| !t.error_images.iter().any(|(j, _)| j == *i))
                .map(|i| i.to_string())
                .collect();
            if !missing.is_empty() {
                eprintln!(
                    "note: trial {k} ended after {} iterations: no error image for iteration {}",
                    t.iterations,
                    missing.join(", ")
                );
            }
        }
    }
    if let Some(out) = csv {
        std::fs::write(&out, report.csv(sc.servo.period_s))
            .with_context(|| format!("cannot write {}", out.display()))?;
    }
    if json {
        println!("{}", report.json());
    } else {
        print!("{}", report.table());
    }
    Ok(())
}

/// `photoservo sweep FILE --set a=1,2 --set b=x,y`: the scenario over every combination (or,
/// with `--shard I/N`, over the I-th slice of them, printed as JSON for `photoservo merge`);
/// with `seed_per_combination`, combination k draws its trials from the scenario's seed + k.
pub fn sweep(
    file: PathBuf,
    set: Vec<String>,
    seed_per_combination: bool,
    o: Overrides,
    study_args: StudyArgs,
    out: Outputs,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        !set.is_empty(),
        "sweep: name what to sweep with --set FIELD=V1,V2,... (e.g. --set servo.lambda=0.3,1,3)"
    );
    anyhow::ensure!(study_args.domain.is_none(), "sweep: --domain belongs to `scenario`");
    out.check()?;
    let sets: Vec<(String, Vec<toml::Value>)> = set.iter().map(|s| study::parse_set(s)).collect::<Result<_, _>>()?;
    let combos = study::combinations(&sets);
    anyhow::ensure!(combos.len() <= 10_000, "sweep: {} combinations, more than 10000", combos.len());
    // Every combination judged before any runs: a bad name or value is said at once.
    let mut scenarios = Vec::with_capacity(combos.len());
    for (k, c) in combos.iter().enumerate() {
        let (mut sc, name) = load(&file, o.clone(), c).with_context(|| {
            format!("--set {}", c.iter().map(|(n, v)| format!("{n}={}", study::cell(v))).collect::<Vec<_>>().join(" "))
        })?;
        if seed_per_combination {
            sc.seed = sc.seed.wrapping_add(k as u64);
        }
        scenarios.push((sc, name));
    }
    let opts = study_args.options(out.json)?;
    let slice = opts.shard.map_or(0..combos.len(), |s| s.range(combos.len()));
    if opts.shard.is_some() {
        anyhow::ensure!(
            out.csv.is_none() && out.plot.is_none(),
            "sweep --shard prints its JSON: write --csv and --plot from `photoservo merge`"
        );
    }
    // Each combination's trials run on the jobs; the shard, if any, slices the combinations.
    let trial_opts = scenario::RunOptions { shard: None, ..opts };
    let mut results = Vec::with_capacity(slice.len());
    for k in slice {
        let (c, (sc, name)) = (&combos[k], &scenarios[k]);
        if opts.progress && std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            let said = c.iter().map(|(n, v)| format!("{n}={}", study::cell(v))).collect::<Vec<_>>().join(" ");
            eprintln!("combination {}/{}: {said}", k + 1, combos.len());
        }
        let mut report = scenario::run_with(sc, name, &[], scenario::initial_poses(sc), trial_opts)?.json();
        report["seed"] = sc.seed.into();
        results.push((k, c.clone(), report));
    }
    if let Some(s) = opts.shard {
        let mut v = study::sweep_json(&sets, &results);
        v["shard"] = serde_json::json!({"index": s.index, "count": s.count, "combinations": combos.len()});
        println!("{v}");
        return Ok(());
    }
    out.write(&sets, &results)
}

/// What a sweep writes: the table or its JSON, the CSV, the plot (a merged sweep too).
#[derive(clap::Args)]
pub struct Outputs {
    /// Print one JSON object (every combination's report) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write the rows as CSV.
    #[arg(long, value_name = "OUT.csv")]
    pub csv: Option<PathBuf>,
    /// Draw success rate and median iterations against the first swept field.
    #[arg(long, value_name = "OUT.svg|OUT.png")]
    pub plot: Option<PathBuf>,
}

impl Outputs {
    fn check(&self) -> anyhow::Result<()> {
        if let Some(p) = &self.plot {
            anyhow::ensure!(
                p.extension().is_some_and(|e| e == "svg" || e == "png"),
                "--plot: {} must end in .svg or .png",
                p.display()
            );
        }
        Ok(())
    }

    fn write(&self, sets: &[(String, Vec<toml::Value>)], results: &[study::SweepResult]) -> anyhow::Result<()> {
        let header = study::sweep_header(sets);
        let rows: Vec<Vec<String>> = results.iter().map(|(_, c, r)| study::sweep_row(c, r)).collect();
        if let Some(out) = &self.csv {
            std::fs::write(out, study::csv(&header, &rows))
                .with_context(|| format!("cannot write {}", out.display()))?;
        }
        if let Some(out) = &self.plot {
            photoservo::figures::sweep_plot(out, sets, results)?;
        }
        if self.json {
            println!("{}", study::sweep_json(sets, results));
        } else {
            let shown = sets.len() + 2 + 6;
            println!("{}", header[..shown].join("  "));
            for r in &rows {
                println!("{}", r[..shown].iter().map(|c| study::short(c)).collect::<Vec<_>>().join("  "));
            }
        }
        Ok(())
    }
}

/// `photoservo merge SHARD.json...`: the report one run would have printed (a scenario's, or a
/// sweep's, whose table, CSV and plot it can then write).
pub fn merge(files: Vec<PathBuf>, out: Outputs) -> anyhow::Result<()> {
    out.check()?;
    let mut shards = Vec::with_capacity(files.len());
    for f in &files {
        let text = std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not a shard's JSON", f.display()))?;
        shards.push((f.display().to_string(), v));
    }
    if shards.first().is_some_and(|(_, v)| v["combinations"].is_array()) {
        let (sets, results) = study::merge_sweep(&shards)?;
        return out.write(&sets, &results);
    }
    anyhow::ensure!(out.csv.is_none() && out.plot.is_none(), "merge: --csv and --plot are for a sweep's shards");
    println!("{}", study::merge(&shards)?);
    Ok(())
}
