//! Counters for `GET /metrics` (Prometheus text format).

use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};

pub const OUTCOMES: [&str; 6] = ["converged", "max_iterations", "diverged", "stopped", "failed", "interrupted"];

#[derive(Default)]
pub struct Metrics {
    pub iterations: AtomicU64,
    /// Last loop period, microseconds.
    pub last_period_us: AtomicU64,
    pub period_sum_us: AtomicU64,
    pub runs_started: AtomicU64,
    pub runs_by_outcome: [AtomicU64; 6],
    pub ws_clients: AtomicU64,
    pub ws_frames_dropped: AtomicU64,
    pub http_requests: AtomicU64,
}

impl Metrics {
    pub fn record_iteration(&self, total_ms: f64) {
        let us = (total_ms * 1e3) as u64;
        self.iterations.fetch_add(1, Ordering::Relaxed);
        self.last_period_us.store(us, Ordering::Relaxed);
        self.period_sum_us.fetch_add(us, Ordering::Relaxed);
    }
    pub fn record_outcome(&self, outcome: &str) {
        if let Some(i) = OUTCOMES.iter().position(|o| *o == outcome) {
            self.runs_by_outcome[i].fetch_add(1, Ordering::Relaxed);
        }
    }
    pub fn render(&self) -> String {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let mut s = String::new();
        let _ = writeln!(s, "# HELP photoservo_iterations_total Servo iterations since start.");
        let _ = writeln!(s, "# TYPE photoservo_iterations_total counter");
        let _ = writeln!(s, "photoservo_iterations_total {}", g(&self.iterations));
        let _ = writeln!(s, "# HELP photoservo_loop_period_seconds Duration of the last servo iteration.");
        let _ = writeln!(s, "# TYPE photoservo_loop_period_seconds gauge");
        let _ = writeln!(s, "photoservo_loop_period_seconds {}", g(&self.last_period_us) as f64 * 1e-6);
        let _ = writeln!(s, "# HELP photoservo_loop_period_seconds_sum Total time in servo iterations.");
        let _ = writeln!(s, "# TYPE photoservo_loop_period_seconds_sum counter");
        let _ = writeln!(s, "photoservo_loop_period_seconds_sum {}", g(&self.period_sum_us) as f64 * 1e-6);
        let _ = writeln!(s, "# HELP photoservo_runs_started_total Runs started.");
        let _ = writeln!(s, "# TYPE photoservo_runs_started_total counter");
        let _ = writeln!(s, "photoservo_runs_started_total {}", g(&self.runs_started));
        let _ = writeln!(s, "# HELP photoservo_runs_total Runs ended, by outcome.");
        let _ = writeln!(s, "# TYPE photoservo_runs_total counter");
        for (i, o) in OUTCOMES.iter().enumerate() {
            let _ = writeln!(s, "photoservo_runs_total{{outcome=\"{o}\"}} {}", g(&self.runs_by_outcome[i]));
        }
        let _ = writeln!(s, "# HELP photoservo_websocket_clients WebSocket clients connected.");
        let _ = writeln!(s, "# TYPE photoservo_websocket_clients gauge");
        let _ = writeln!(s, "photoservo_websocket_clients {}", g(&self.ws_clients));
        let _ = writeln!(s, "# HELP photoservo_websocket_frames_dropped_total Messages skipped for slow clients.");
        let _ = writeln!(s, "# TYPE photoservo_websocket_frames_dropped_total counter");
        let _ = writeln!(s, "photoservo_websocket_frames_dropped_total {}", g(&self.ws_frames_dropped));
        let _ = writeln!(s, "# HELP photoservo_http_requests_total HTTP requests served.");
        let _ = writeln!(s, "# TYPE photoservo_http_requests_total counter");
        let _ = writeln!(s, "photoservo_http_requests_total {}", g(&self.http_requests));
        s
    }
}
