//! The `photoservo` binary.

mod study_cmd;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use study_cmd::{Figures, Outputs, Overrides, StudyArgs};

#[derive(Parser)]
#[command(name = "photoservo", version, about = "6-DoF photometric visual servoing of a hexapod under a microscope")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Emulate a SmarPod controller (ASCII command set, Table I limits, finite speed) for labs
    /// without the hardware, on TCP or on a pseudo-terminal.
    Emulate {
        /// Listen on this TCP address (default 127.0.0.1:2000; port 0 picks one).
        #[arg(long, value_name = "ADDR", conflicts_with = "pty")]
        tcp: Option<String>,
        /// Serve on a new pseudo-terminal and print the path a driver opens.
        #[arg(long)]
        pty: bool,
        /// Speed, mm/s (a move takes distance / speed; 0: instantaneous).
        #[arg(long, value_name = "S", default_value_t = 5.0)]
        speed_mm_s: f64,
        /// Start unreferenced, as after power-up (moves answer !550 until `ref`).
        #[arg(long)]
        unreferenced: bool,
        /// How long `ref` takes, ms (the controller answers it only when done).
        #[arg(long, value_name = "MS", default_value_t = 200)]
        reference_ms: u64,
        /// After each move's travel, how long the closed loop settles (`mst?` says moving), ms.
        #[arg(long, value_name = "MS", default_value_t = 20)]
        settle_ms: u64,
    },
    /// The noise map of the seed's Fig. 6, headless: n frames at rest from the configured
    /// camera, the per-pixel σ as a PNG (darker = noisier), and each frame's image error per
    /// pixel against the mean image without and with the median filter (eq. 17).
    NoiseMap {
        /// Configuration file (default: configs/sim.toml, the simulated lab).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Frames at rest (2 to 1000).
        #[arg(long, value_name = "N", default_value_t = 50)]
        frames: u32,
        /// Where to write the map (PNG).
        #[arg(long, value_name = "PNG")]
        out: PathBuf,
        /// The median filter's window for the filtered error (odd, 3 to 15).
        #[arg(long, value_name = "W", default_value_t = 3)]
        median: usize,
        /// Print one JSON object instead of the text.
        #[arg(long)]
        json: bool,
    },
    /// Calibrate the bench from the specimen in view: known moves around the current pose, the
    /// image motion of each, the camera's geometry fitted to them.
    Calibrate {
        /// Configuration file (default: configs/sim.toml, the simulated lab).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Print one JSON object instead of the text.
        #[arg(long)]
        json: bool,
        /// Write the believed geometry as a TOML fragment ([lab] calibration = "OUT.toml").
        #[arg(long, value_name = "OUT.toml")]
        write: Option<PathBuf>,
        /// Half-width of the translation moves, µm (50).
        #[arg(long, value_name = "UM")]
        box_um: Option<f64>,
        /// Half-width of the rotation moves, degrees (0.3).
        #[arg(long, value_name = "DEG")]
        box_deg: Option<f64>,
        /// Frames averaged per image (8).
        #[arg(long, value_name = "N")]
        frames: Option<u32>,
    },
    /// Print the TypeScript declarations of the wire protocol (web/src/protocol.gen.ts).
    #[command(hide = true)]
    ProtocolTs,
    /// Print the OpenAPI document of the REST API (for the seed's Table I travel; a server
    /// serves its configured travel's at /api/openapi.json). clients/python's models are
    /// generated from it.
    Openapi,
    /// Serve the lab: devices, servo loop, REST API, WebSocket streams and the dashboard
    /// (the default command).
    Serve {
        /// Configuration file (default: configs/sim.toml, the simulated lab).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Address to listen on, overriding the file's (port 0 picks a free port).
        #[arg(long, value_name = "ADDR", conflicts_with = "listen_fd")]
        listen: Option<String>,
        /// Serve on the listening TCP socket inherited as this descriptor (bound by whoever
        /// started the server: a test on port 0, a service manager), instead of binding.
        #[arg(long, value_name = "FD")]
        listen_fd: Option<i32>,
        /// Directory of the dashboard's files (default: ./static).
        #[arg(long, value_name = "DIR")]
        static_dir: Option<PathBuf>,
        /// Where run records live, overriding the file's.
        #[arg(long, value_name = "DIR")]
        data_dir: Option<PathBuf>,
    },
    /// Run a servo task headless in the simulated lab and report the result.
    Scenario {
        /// The scenario file (TOML).
        file: PathBuf,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Write per-iteration telemetry as CSV to this file.
        #[arg(long, value_name = "OUT")]
        csv: Option<PathBuf>,
        #[command(flatten)]
        overrides: Overrides,
        /// Draw the seed's figure panels (velocities, pose error with the precision bound,
        /// image error, trajectory in the camera frame) to this .svg or .png.
        #[arg(long, value_name = "OUT.svg|OUT.png")]
        plot: Option<PathBuf>,
        /// Save the error images I − I* of the iterations given by --at, colour-mapped, in this
        /// directory (error-<iteration>.png; error-t<trial>-<iteration>.png with several trials).
        #[arg(long, value_name = "DIR", requires = "at")]
        frames: Option<PathBuf>,
        /// Iterations whose error images --frames saves, e.g. 1,30,46.
        #[arg(long, value_name = "N,N,...", requires = "frames")]
        at: Option<String>,
        #[command(flatten)]
        study: StudyArgs,
    },
    /// Run a scenario over every combination of field values (`--set servo.lambda=0.3,1,3`) and
    /// report one row per combination.
    Sweep {
        /// The scenario file (TOML).
        file: PathBuf,
        /// A field by its dotted name and its values: --set lab.sensor.noise_sigma=0,2,4
        /// (repeat for a product).
        #[arg(long, value_name = "FIELD=V1,V2,...")]
        set: Vec<String>,
        /// Give each combination its own seed (the scenario's plus the combination's index), so
        /// that no two combinations share starts, noise or stage landings: their statistics are
        /// then independent samples (each combination's report says its seed).
        #[arg(long)]
        seed_per_combination: bool,
        #[command(flatten)]
        out: Outputs,
        #[command(flatten)]
        overrides: Overrides,
        #[command(flatten)]
        study: StudyArgs,
    },
    /// Merge the shards of a study (`scenario --shard I/N` outputs) into what one run prints.
    Merge {
        /// The shards' JSON files, in any order.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// For a sweep's shards (a scenario's always print JSON).
        #[command(flatten)]
        out: Outputs,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Scenario { file, json, csv, overrides, plot, frames, at, study }) => {
            study_cmd::scenario(file, json, csv, overrides, Figures { plot, frames, at }, study)
        }
        Some(Command::Sweep { file, set, seed_per_combination, out, overrides, study }) => {
            study_cmd::sweep(file, set, seed_per_combination, overrides, study, out)
        }
        Some(Command::Merge { files, out }) => study_cmd::merge(files, out),
        Some(Command::Serve { config, listen, listen_fd, static_dir, data_dir }) => {
            let listen = match listen_fd {
                Some(fd) => Listen::Inherited(fd),
                None => Listen::Address(listen),
            };
            serve(config, listen, static_dir, data_dir)
        }
        None => serve(None, Listen::Address(None), None, None),
        Some(Command::Emulate { tcp, pty, speed_mm_s, unreferenced, reference_ms, settle_ms }) => {
            emulate(tcp, pty, speed_mm_s, unreferenced, reference_ms, settle_ms)
        }
        Some(Command::NoiseMap { config, frames, out, median, json }) => noise_map(config, frames, &out, median, json),
        Some(Command::Calibrate { config, json, write, box_um, box_deg, frames }) => {
            let c = photoservo::config::calibration::CalibrateConfig { box_um, box_deg, frames, ..Default::default() };
            calibrate(config, json, write, &c)
        }
        Some(Command::ProtocolTs) => {
            print!("{}", photoservo::server::protocol::typescript());
            Ok(())
        }
        Some(Command::Openapi) => serde_json::to_string_pretty(&photoservo::server::openapi::document())
            .map(|d| println!("{d}"))
            .map_err(anyhow::Error::from),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("photoservo: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Where the server listens: an address to bind (the file's when none), or a socket bound by
/// whoever started it.
enum Listen {
    Address(Option<String>),
    Inherited(i32),
}

/// The listening socket inherited as descriptor `fd`, checked to be one.
#[cfg(unix)]
fn inherited_listener(fd: i32) -> anyhow::Result<std::net::TcpListener> {
    use std::os::fd::FromRawFd;
    let mut accepting: libc::c_int = 0;
    let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: a query of a descriptor number into a local int; it fails on a descriptor that
    // is not an open socket.
    let rc = unsafe {
        libc::getsockopt(fd, libc::SOL_SOCKET, libc::SO_ACCEPTCONN, (&raw mut accepting).cast(), &raw mut len)
    };
    if rc != 0 || accepting == 0 {
        anyhow::bail!("--listen-fd {fd}: not a listening socket ({})", std::io::Error::last_os_error());
    }
    // SAFETY: `fd` is an open listening socket handed to this process, owned from here on.
    let listener = unsafe { std::net::TcpListener::from_raw_fd(fd) };
    listener.local_addr().with_context(|| format!("--listen-fd {fd}: not a TCP socket"))?;
    Ok(listener)
}

#[cfg(not(unix))]
fn inherited_listener(fd: i32) -> anyhow::Result<std::net::TcpListener> {
    anyhow::bail!("--listen-fd {fd}: inherited sockets are supported on Unix only")
}

fn serve(
    config: Option<PathBuf>,
    listen: Listen,
    static_dir: Option<PathBuf>,
    data_dir: Option<PathBuf>,
) -> anyhow::Result<()> {
    let (file, name, mut sf) = read_serve_file(config)?;
    let inherited = match listen {
        Listen::Address(Some(l)) => {
            sf.listen = Some(l);
            None
        }
        Listen::Address(None) => None,
        Listen::Inherited(fd) => {
            let l = inherited_listener(fd)?;
            // The address the Host rule and the log name is the socket's.
            sf.listen = Some(l.local_addr()?.to_string());
            Some(l)
        }
    };
    if let Some(d) = data_dir {
        sf.data_dir = Some(d);
    }
    if let Some(v) = std::env::var("PHOTOSERVO_VIEWER_TOKEN").ok().filter(|v| !v.is_empty()) {
        sf.auth.viewer_token = Some(v);
    }
    let base = file.as_ref().and_then(|p| p.parent().map(|d| d.to_path_buf())).unwrap_or_default();
    let cfg = sf.resolve(&base, std::env::var("PHOTOSERVO_TOKEN").ok()).with_context(|| name.clone())?;
    let static_dir = static_dir.unwrap_or_else(|| {
        let here = PathBuf::from("static");
        if here.is_dir() { here } else { PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/static")) }
    });
    let texture = match cfg.camera.kind.as_deref().unwrap_or("sim") {
        "sim" => Some(std::sync::Arc::new(photoservo::sim::texture(&cfg.lab)?)),
        _ => None,
    };
    let (stage, camera) = photoservo::devices::build(&cfg, texture)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .on_thread_start(photoservo::server::yield_to_the_loop)
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let lab = photoservo::server::start(&cfg, stage, camera, static_dir)?;
        let listener = match inherited {
            Some(l) => {
                l.set_nonblocking(true)?;
                tokio::net::TcpListener::from_std(l)?
            }
            None => tokio::net::TcpListener::bind(cfg.listen)
                .await
                .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", cfg.listen))?,
        };
        // The line scripts wait for (tests pass the listener instead).
        println!("photoservo listening on http://{}", listener.local_addr()?);
        photoservo::server::serve(lab, listener, photoservo::server::wait_for_signal()).await
    })
}

fn emulate(
    tcp: Option<String>,
    pty: bool,
    speed_mm_s: f64,
    unreferenced: bool,
    reference_ms: u64,
    settle_ms: u64,
) -> anyhow::Result<()> {
    use photoservo_hw::emulator::Emulator;
    use std::sync::{Arc, Mutex};
    if !(speed_mm_s.is_finite() && speed_mm_s >= 0.0) {
        bail!("--speed-mm-s must be a number >= 0");
    }
    let ref_time = std::time::Duration::from_millis(reference_ms);
    let emu = Emulator::new(photoservo_hw::TravelLimits::table1(), speed_mm_s * 1e-3, !unreferenced)
        .with_durations(ref_time, ref_time / 2)
        .with_settle(std::time::Duration::from_millis(settle_ms));
    let emu = Arc::new(Mutex::new(emu));
    if pty {
        let path = photoservo_hw::emulator::serve_pty(emu)?;
        println!("photoservo: SmarPod emulator on {path}");
        loop {
            std::thread::park();
        }
    }
    let addr = tcp.unwrap_or_else(|| "127.0.0.1:2000".into());
    let listener = std::net::TcpListener::bind(&addr).with_context(|| format!("cannot listen on {addr}"))?;
    println!("photoservo: SmarPod emulator on tcp://{}", listener.local_addr()?);
    photoservo_hw::emulator::serve_tcp(listener, emu);
    Ok(())
}

/// The server's config file (configs/sim.toml when none is given and it exists), parsed: its
/// path, its name for messages, its contents.
fn read_serve_file(
    config: Option<PathBuf>,
) -> anyhow::Result<(Option<PathBuf>, String, photoservo::config::ServeFile)> {
    let default = PathBuf::from("configs/sim.toml");
    let (file, text) = match config {
        Some(p) => {
            let t = std::fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))?;
            (Some(p), t)
        }
        None if default.is_file() => (Some(default.clone()), std::fs::read_to_string(&default)?),
        None => (None, String::new()),
    };
    let name = file.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "built-in defaults".into());
    let sf = photoservo::config::ServeFile::parse(&text).with_context(|| name.clone())?;
    Ok((file, name, sf))
}

fn calibrate(
    config: Option<PathBuf>,
    json: bool,
    write: Option<PathBuf>,
    request: &photoservo::config::calibration::CalibrateConfig,
) -> anyhow::Result<()> {
    let (file, name, sf) = read_serve_file(config)?;
    let base = file.as_ref().and_then(|p| p.parent().map(|d| d.to_path_buf())).unwrap_or_default();
    let cfg = sf.resolve(&base, None).with_context(|| name.clone())?;
    let settle = std::time::Duration::from_secs_f64(cfg.lab.settle_timeout_s);
    let plan = request.resolve("--", settle).map_err(|e| anyhow::anyhow!("{e}"))?;
    let texture = match cfg.camera.kind.as_deref().unwrap_or("sim") {
        "sim" => Some(std::sync::Arc::new(photoservo::sim::texture(&cfg.lab)?)),
        _ => None,
    };
    let (mut stage, mut camera) = photoservo::devices::build(&cfg, texture)?;
    let nominal = photoservo::calibrate::Nominal::believed(&cfg.lab);
    let c = photoservo::calibrate::calibrate(stage.as_mut(), camera.as_mut(), &nominal, &plan, &mut |_, _| false)
        .map_err(|e| anyhow::anyhow!("calibration: {e}"))?;
    if let Some(out) = &write {
        std::fs::write(out, c.toml(&name)).with_context(|| format!("cannot write {}", out.display()))?;
    }
    if json {
        println!("{}", c.json());
        return Ok(());
    }
    let v = c.values();
    println!("calibration of {name}: {} moves, residual {:.4} px", c.moves.len(), c.residual_px);
    for (i, f) in photoservo::calibrate::FIELDS.iter().enumerate() {
        let unobservable = i == 3 && c.camera.projection.as_deref() == Some("parallel");
        match (unobservable, c.uncertainty[i]) {
            (true, _) => println!("{f:<22} unobservable under parallel projection"),
            (false, Some(u)) => println!("{f:<22} {:>12.5} ± {u:.5}", v[i]),
            (false, None) => println!("{f:<22} {:>12.5}", v[i]),
        }
    }
    for w in &c.warnings {
        println!("warning: {w}");
    }
    if let Some(out) = &write {
        println!("written to {} (use it with [lab] calibration = \"{}\")", out.display(), out.display());
    }
    Ok(())
}

fn noise_map(
    config: Option<PathBuf>,
    frames: u32,
    out: &std::path::Path,
    window: usize,
    json: bool,
) -> anyhow::Result<()> {
    use photoservo::config::ranges;
    ranges::NOISE_FRAMES.check_int(frames, "--frames").map_err(|e| anyhow::anyhow!("{e}"))?;
    if !(3..=15).contains(&window) || window % 2 == 0 {
        bail!("--median must be an odd window from 3 to 15 (got {window})");
    }
    let (file, name, sf) = read_serve_file(config)?;
    let base = file.as_ref().and_then(|p| p.parent().map(|d| d.to_path_buf())).unwrap_or_default();
    let cfg = sf.resolve(&base, None).with_context(|| name.clone())?;
    let texture = match cfg.camera.kind.as_deref().unwrap_or("sim") {
        "sim" => Some(std::sync::Arc::new(photoservo::sim::texture(&cfg.lab)?)),
        _ => None,
    };
    let (mut stage, mut camera) = photoservo::devices::build(&cfg, texture)?;
    // At rest: the stage stopped where it is.
    stage.stop().map_err(|e| anyhow::anyhow!("stage: {e}"))?;
    let (w, h) = camera.size();
    let (acc, kept) = photoservo::noise::acquire(camera.as_mut(), frames, true, &mut |_| ())
        .map_err(|e| anyhow::anyhow!("camera: {e}"))?;
    let sigma = acc.sigma();
    let s = photoservo::noise::summarise(&sigma, frames);
    let png = photoservo::server::images::encode_gray(w, h, &photoservo::noise::map_levels(&sigma));
    std::fs::write(out, png).with_context(|| format!("cannot write {}", out.display()))?;
    let (raw, filtered) = photoservo::noise::errors_at_rest(&kept, &acc.mean(w, h), window);
    let med = |v: &[f64]| {
        let mut v = v.to_vec();
        photoservo::scenario::median(&mut v)
    };
    let (raw_m, filt_m) = (med(&raw), med(&filtered));
    if json {
        let v = serde_json::json!({
            "config": name, "width": w, "height": h, "map": out.display().to_string(), "summary": s,
            "median_window": window, "error_per_pixel": {"raw_median": raw_m, "filtered_median": filt_m,
            "raw": raw, "filtered": filtered},
        });
        println!("{v}");
    } else {
        println!("noise map of {frames} frames at rest, {w}x{h} ({name}): {} (darker = noisier)", out.display());
        println!(
            "σ per pixel: mean {:.3}, median {:.3}, max {:.3} grey levels; σ for the precision bound {:.3}",
            s.mean_sigma, s.median_sigma, s.max_sigma, s.sigma_for_bound
        );
        println!(
            "image error per pixel against the mean image (the seed's Fig. 6c), median over the frames: \
             {raw_m:.3} without processing, {filt_m:.3} with a {window}x{window} median (eq. 17)"
        );
    }
    Ok(())
}
