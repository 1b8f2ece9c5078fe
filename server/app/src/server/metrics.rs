//! `GET /metrics`: the server's counters, gauges and histograms, kept and encoded by
//! `prometheus-client` (the Prometheus project's own Rust client), so that the exposition's
//! names, types, HELP lines, label escaping and histogram buckets follow the format by
//! construction. Served as the Prometheus text format 0.0.4, or as OpenMetrics 1.0 to a scraper
//! that asks for it (`Accept: application/openmetrics-text`, as Prometheus itself does).
//!
//! Three histograms: `photoservo_iteration_seconds`, the wall time of each servo iteration (image,
//! computation, motion); `photoservo_iteration_phase_seconds{phase}`, each iteration's phases
//! (pose, acquire, compute, command, motion: `servo_loop::Timing`, where the time goes); and
//! `photoservo_telemetry_latency_seconds`, from the end of an
//! iteration to its telemetry message written to a WebSocket client (through the record store
//! and the broadcast), one observation per client and message.

use prometheus_client::encoding::{prometheus_text, text};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::{Registry, Unit};
use std::sync::atomic::AtomicU64;

pub const OUTCOMES: [&str; 7] =
    ["converged", "max_iterations", "stalled", "diverged", "stopped", "failed", "interrupted"];

/// The content type of the Prometheus text format.
pub const PROMETHEUS_TEXT: &str = "text/plain; version=0.0.4; charset=utf-8";
/// The content type of OpenMetrics 1.0.
pub const OPENMETRICS_TEXT: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

type Outcome = [(&'static str, &'static str); 1];
type Phase = [(&'static str, &'static str); 1];

pub struct Metrics {
    registry: Registry,
    iterations: Counter,
    iteration_seconds: Histogram,
    /// One histogram per phase of `Timing::PHASES`, in its order (resolved once: an
    /// observation takes no label lookup).
    phase_seconds: [Histogram; 5],
    /// One histogram per part of `Timing::PARTS` (within the phases), in its order.
    part_seconds: [Histogram; 4],
    stale_frames: Counter,
    last_period: Gauge<f64, AtomicU64>,
    runs_started: Counter,
    runs: Family<Outcome, Counter>,
    ws_clients: Gauge,
    ws_frames_dropped: Counter,
    telemetry_latency: Histogram,
    http_requests: Counter,
    stage_moves: Counter,
    stage_moving: Gauge,
}

impl Default for Metrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("photoservo");
        let iterations = Counter::default();
        registry.register("iterations", "Servo iterations since start", iterations.clone());
        // 0.5 ms to about 4 s: a 128² simulated step to a slow camera's frame.
        let iteration_seconds = Histogram::new(exponential_buckets(5e-4, 2.0, 14));
        registry.register_with_unit(
            "iteration",
            "Wall time of a servo iteration (image, computation, motion)",
            Unit::Seconds,
            iteration_seconds.clone(),
        );
        // 10 µs (a pose read, a command) to about 5 s (a long move).
        let phase_seconds =
            Family::<Phase, Histogram>::new_with_constructor(|| Histogram::new(exponential_buckets(1e-5, 2.0, 20)));
        // Created for every phase up front (so that all five show before the first run); a
        // histogram's clone shares its counts.
        let phase_histograms =
            crate::servo_loop::Timing::PHASES.map(|p| phase_seconds.get_or_create(&[("phase", p)]).clone());
        registry.register_with_unit(
            "iteration_phase",
            "Wall time of each phase of a servo iteration: pose read, frames acquired, computation, move commanded, motion to settled",
            Unit::Seconds,
            phase_seconds.clone(),
        );
        let part_seconds =
            Family::<Phase, Histogram>::new_with_constructor(|| Histogram::new(exponential_buckets(1e-5, 2.0, 20)));
        let part_histograms =
            crate::servo_loop::Timing::PARTS.map(|p| part_seconds.get_or_create(&[("part", p)]).clone());
        registry.register_with_unit(
            "iteration_part",
            "Wall time of the parts within an iteration's phases, for devices that tell them: the wait for a fresh exposure, the exposures and the readout (of acquire), the stage's settle (of motion)",
            Unit::Seconds,
            part_seconds.clone(),
        );
        let stale_frames = Counter::default();
        registry.register(
            "stale_frames",
            "Frames refused because their exposure began before the stage settled",
            stale_frames.clone(),
        );
        let last_period = Gauge::<f64, AtomicU64>::default();
        registry.register_with_unit(
            "loop_period",
            "Wall time of the last servo iteration",
            Unit::Seconds,
            last_period.clone(),
        );
        let runs_started = Counter::default();
        registry.register("runs_started", "Runs started", runs_started.clone());
        let runs = Family::<Outcome, Counter>::default();
        for o in OUTCOMES {
            drop(runs.get_or_create(&[("outcome", o)]));
        }
        registry.register("runs", "Runs ended, by outcome", runs.clone());
        let ws_clients = Gauge::default();
        registry.register("websocket_clients", "WebSocket clients connected", ws_clients.clone());
        let ws_frames_dropped = Counter::default();
        registry.register(
            "websocket_frames_dropped",
            "Messages skipped for slow WebSocket clients",
            ws_frames_dropped.clone(),
        );
        // 0.1 ms to about 3 s.
        let telemetry_latency = Histogram::new(exponential_buckets(1e-4, 2.0, 15));
        registry.register_with_unit(
            "telemetry_latency",
            "From the end of a servo iteration to its telemetry written to a WebSocket client",
            Unit::Seconds,
            telemetry_latency.clone(),
        );
        let http_requests = Counter::default();
        registry.register("http_requests", "HTTP requests served", http_requests.clone());
        let stage_moves = Counter::default();
        registry.register(
            "stage_moves",
            "Moves commanded to the stage, by anyone (moves, runs, plans, calibrations)",
            stage_moves.clone(),
        );
        let stage_moving = Gauge::default();
        registry.register("stage_moving", "1 while the stage was last seen moving, else 0", stage_moving.clone());
        Metrics {
            registry,
            stage_moves,
            stage_moving,
            iterations,
            iteration_seconds,
            phase_seconds: phase_histograms,
            part_seconds: part_histograms,
            stale_frames,
            last_period,
            runs_started,
            runs,
            ws_clients,
            ws_frames_dropped,
            telemetry_latency,
            http_requests,
        }
    }
}

impl Metrics {
    /// One servo iteration and where its time went.
    pub fn record_iteration(&self, timing: &crate::servo_loop::Timing, stale_frames: u32) {
        let s = timing.total_ms * 1e-3;
        self.iterations.inc();
        self.iteration_seconds.observe(s);
        self.last_period.set(s);
        for (h, ms) in self.phase_seconds.iter().zip(timing.phases()) {
            h.observe(ms * 1e-3);
        }
        for (h, ms) in self.part_seconds.iter().zip(timing.parts()) {
            h.observe(ms * 1e-3);
        }
        self.stale_frames.inc_by(u64::from(stale_frames));
    }
    pub fn record_run_started(&self) {
        self.runs_started.inc();
    }
    /// A run ended with `outcome` (one of [`OUTCOMES`]; another is not counted).
    pub fn record_outcome(&self, outcome: &str) {
        if let Some(o) = OUTCOMES.iter().find(|o| **o == outcome) {
            self.runs.get_or_create(&[("outcome", o)]).inc();
        }
    }
    pub fn client_connected(&self) {
        self.ws_clients.inc();
    }
    pub fn client_left(&self) {
        self.ws_clients.dec();
    }
    pub fn frames_dropped(&self, n: u64) {
        self.ws_frames_dropped.inc_by(n);
    }
    /// A telemetry message written to a client `seconds` after its iteration ended.
    pub fn record_telemetry_latency(&self, seconds: f64) {
        self.telemetry_latency.observe(seconds);
    }
    pub fn stage_moved(&self) {
        self.stage_moves.inc();
    }
    pub fn stage_moving(&self, moving: bool) {
        self.stage_moving.set(i64::from(moving));
    }
    pub fn record_request(&self) {
        self.http_requests.inc();
    }

    /// The exposition and its content type: OpenMetrics when `accept` names it, else the
    /// Prometheus text format.
    pub fn render(&self, accept: &str) -> (&'static str, String) {
        let mut s = String::new();
        if accept.contains("application/openmetrics-text") {
            // Writing into a String cannot fail.
            let _ = text::encode(&mut s, &self.registry);
            (OPENMETRICS_TEXT, s)
        } else {
            let _ = prometheus_text::encode(&mut s, &self.registry);
            (PROMETHEUS_TEXT, s)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The samples the README and dashboards query keep their names, in both formats, and a
    /// histogram's count, sum and +Inf bucket agree with what was observed.
    #[test]
    fn names_and_histogram_sums() {
        let m = Metrics::default();
        for ms in [2.0, 3.0, 5.0] {
            let t = crate::servo_loop::Timing {
                acquire_ms: ms / 2.0,
                motion_ms: ms / 4.0,
                total_ms: ms,
                ..Default::default()
            };
            m.record_iteration(&t, 0);
        }
        m.record_outcome("converged");
        m.record_outcome("no such outcome");
        for accept in ["", "application/openmetrics-text; version=1.0.0"] {
            let (_, s) = m.render(accept);
            assert!(s.contains("photoservo_iterations_total 3\n"), "{s}");
            assert!(s.contains("photoservo_runs_total{outcome=\"converged\"} 1\n"), "{s}");
            assert!(s.contains("photoservo_runs_total{outcome=\"diverged\"} 0\n"), "{s}");
            assert!(s.contains("photoservo_iteration_seconds_count 3\n"), "{s}");
            assert!(s.contains("photoservo_iteration_seconds_bucket{le=\"+Inf\"} 3\n"), "{s}");
            // Buckets of 0.5 ms · 2^k count observations up to their bound: 2 ms is in le=0.002.
            assert!(s.contains("photoservo_iteration_seconds_bucket{le=\"0.002\"} 1\n"), "{s}");
            let sum: f64 = s
                .lines()
                .find_map(|l| l.strip_prefix("photoservo_iteration_seconds_sum "))
                .and_then(|v| v.parse().ok())
                .unwrap();
            assert!((sum - 0.010).abs() < 1e-12, "{sum}");
            assert!(s.contains("photoservo_loop_period_seconds 0.005\n"), "{s}");
            // Each phase its own histogram: acquire observed 1, 1.5 and 2.5 ms.
            assert!(s.contains("photoservo_iteration_phase_seconds_count{phase=\"acquire\"} 3\n"), "{s}");
            assert!(s.contains("photoservo_iteration_phase_seconds_sum{phase=\"acquire\"} 0.005\n"), "{s}");
            assert!(s.contains("photoservo_iteration_phase_seconds_count{phase=\"pose\"} 3\n"), "{s}");
        }
        assert!(m.render("application/openmetrics-text").1.ends_with("# EOF\n"));
    }
}
