//! The HTTP/1.1 listener: the router on hyper's connection, with the bounds `axum::serve`
//! lacks, so that no number of slow or idle clients keeps the halt out.
//!
//! - **Every connection is accepted at once**, never left waiting in the kernel's backlog: a
//!   halt must reach the server whatever else is connected.
//! - At most [`Budget::http`] connections are served in full. Past that, a connection goes to
//!   the **halt lane**: at most [`Budget::lane`] connections, one request each, 2 s to send its
//!   headers, that serve only `POST /api/stage/halt` and `GET /api/health` (through the same
//!   gate: Host, Origin, token) and answer anything else 503 naming the limit. When the lane
//!   too is full, its oldest connection is dropped for the new one, so the newest request (the
//!   operator's halt) is the one served.
//! - A client that opens a connection and never finishes its request headers is dropped after
//!   [`HEADER_READ_TIMEOUT`]; a request body must arrive within `BODY_READ_TIMEOUT` of its
//!   headers (the guard middleware answers 408), so trickled bodies free their slot in seconds.
//! - WebSocket clients are counted apart ([`Budget::websocket`], refused 503 beyond it) and
//!   leave the HTTP count once upgraded.
//! - The three bounds are cut from the process's descriptor limit ([`Budget::from_process`],
//!   which first raises the soft limit to the hard one), less a reserve for the record store,
//!   the devices and the readers, so that sockets can never take every descriptor; and one
//!   descriptor is held in reserve so that even then a connection can be accepted and answered.
//!
//! On shutdown, new connections stop, open ones finish their request in flight (at most 5 s)
//! and close.

use axum::Router;
use axum::body::Body;
use axum::http::{Method, Request, StatusCode, header};
use axum::response::{IntoResponse, Response};
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::{Notify, Semaphore, mpsc, watch};
use tower::ServiceExt;

/// From a connection's start (or its last response) to the end of the next request's headers.
pub const HEADER_READ_TIMEOUT: Duration = Duration::from_secs(10);
/// The same on the halt lane: a halt is a few hundred bytes.
pub const LANE_HEADER_READ_TIMEOUT: Duration = Duration::from_secs(2);
/// At most this many connections are served in full, whatever the descriptor limit.
pub const MAX_CONNECTIONS: usize = 512;
/// At most this many WebSocket clients.
pub const MAX_WEBSOCKETS: usize = 256;
/// Connections of the halt lane.
pub const LANE: usize = 16;
/// Descriptors kept for everything but client sockets (the record store and its readers, the
/// devices, the log, the listener).
pub const RESERVED_DESCRIPTORS: usize = 96;

/// How many sockets of each kind the server holds at most.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Budget {
    pub http: usize,
    pub websocket: usize,
    pub lane: usize,
}

impl Budget {
    /// The bounds within `descriptors` open files: the lane first, then a quarter of the rest
    /// for WebSocket clients, the remainder for HTTP, each at most its maximum.
    pub fn for_descriptors(descriptors: u64) -> Budget {
        let usable = (descriptors as usize).saturating_sub(RESERVED_DESCRIPTORS).max(8);
        let lane = LANE.min(usable / 4).max(2);
        let rest = usable - lane;
        let websocket = MAX_WEBSOCKETS.min(rest / 4).max(1);
        let http = MAX_CONNECTIONS.min(rest - websocket).max(1);
        Budget { http, websocket, lane }
    }

    /// Raises this process's soft descriptor limit to its hard limit, and cuts the budget from
    /// what is then in force.
    pub fn from_process() -> Budget {
        Budget::for_descriptors(raise_descriptor_limit())
    }
}

/// The soft `RLIMIT_NOFILE`, raised to the hard limit first (as servers do: the soft default
/// of 1024 is for select(2), which nothing here uses).
#[cfg(unix)]
pub fn raise_descriptor_limit() -> u64 {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: a valid, writable rlimit.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } != 0 {
        return 1024;
    }
    if lim.rlim_cur < lim.rlim_max {
        let raised = libc::rlimit { rlim_cur: lim.rlim_max, rlim_max: lim.rlim_max };
        // SAFETY: a valid rlimit no higher than the hard limit.
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
            lim.rlim_cur = lim.rlim_max;
        }
    }
    lim.rlim_cur
}

#[cfg(not(unix))]
pub fn raise_descriptor_limit() -> u64 {
    2048
}

/// The halt lane's connections, oldest first, each with the switch that drops it.
#[derive(Default)]
struct Lane {
    next: u64,
    open: VecDeque<(u64, Arc<Notify>)>,
}

impl Lane {
    /// A place for a new connection; the oldest is dropped when all `size` are taken.
    fn enter(&mut self, size: usize) -> (u64, Arc<Notify>) {
        if self.open.len() >= size {
            if let Some((_, drop_it)) = self.open.pop_front() {
                drop_it.notify_one();
            }
        }
        self.next += 1;
        let kill = Arc::new(Notify::new());
        self.open.push_back((self.next, kill.clone()));
        (self.next, kill)
    }
    fn leave(&mut self, id: u64) {
        self.open.retain(|(i, _)| *i != id);
    }
}

/// What the halt lane serves: the halt and the health check, through the whole router (its
/// gate included); anything else is 503.
fn lane_allows(req: &Request<hyper::body::Incoming>) -> bool {
    let p = req.uri().path();
    (req.method() == Method::POST && p == "/api/stage/halt") || (req.method() == Method::GET && p == "/api/health")
}

fn lane_refusal(budget: Budget) -> Response {
    let mut r = super::http::ApiError::new(
        StatusCode::SERVICE_UNAVAILABLE,
        format!(
            "the server is serving its limit of {} connections: on this one only POST /api/stage/halt and GET /api/health are answered; retry when fewer clients are connected",
            budget.http
        ),
    )
    .into_response();
    r.headers_mut().insert(header::CONNECTION, header::HeaderValue::from_static("close"));
    r
}

/// Serves `app` on `listener` within `budget` until `shutdown` completes.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    budget: Budget,
    shutdown: impl std::future::Future<Output = ()>,
) {
    let slots = Arc::new(Semaphore::new(budget.http));
    let lane = Arc::new(Mutex::new(Lane::default()));
    let (done_tx, mut done_rx) = mpsc::channel::<()>(1);
    let (stop_tx, stop_rx) = watch::channel(false);
    // One descriptor held back: when sockets and files have taken every other, it is freed to
    // accept one connection (served on the lane) rather than leave it in the backlog.
    let mut reserve = std::fs::File::open("/dev/null").ok();
    tokio::pin!(shutdown);
    loop {
        let stream = tokio::select! {
            r = listener.accept() => match r {
                Ok((s, _)) => s,
                Err(e) if is_out_of_descriptors(&e) => {
                    match reserve.take() {
                        Some(spare) => {
                            drop(spare);
                            match listener.accept().await {
                                Ok((s, _)) => s,
                                Err(_) => { tokio::time::sleep(Duration::from_millis(10)).await; continue; }
                            }
                        }
                        None => { tokio::time::sleep(Duration::from_millis(10)).await; continue; }
                    }
                }
                // Other accept errors (a connection reset before it was taken): go on.
                Err(_) => { tokio::time::sleep(Duration::from_millis(5)).await; continue; }
            },
            _ = &mut shutdown => break,
        };
        if reserve.is_none() {
            reserve = std::fs::File::open("/dev/null").ok();
        }
        stream.set_nodelay(true).ok();
        let (mut stop, done) = (stop_rx.clone(), done_tx.clone());
        match slots.clone().try_acquire_owned() {
            Ok(permit) => {
                let service = TowerToHyperService::new(app.clone());
                tokio::spawn(async move {
                    let (_permit, _done) = (permit, done);
                    let conn = http1::Builder::new()
                        .timer(TokioTimer::new())
                        .header_read_timeout(HEADER_READ_TIMEOUT)
                        .serve_connection(TokioIo::new(stream), service)
                        .with_upgrades();
                    tokio::pin!(conn);
                    tokio::select! {
                        _ = conn.as_mut() => {}
                        _ = stop.changed() => {
                            conn.as_mut().graceful_shutdown();
                            let _ = tokio::time::timeout(Duration::from_secs(5), conn).await;
                        }
                    }
                });
            }
            Err(_) => {
                let (id, kill) = lane.lock().unwrap_or_else(|p| p.into_inner()).enter(budget.lane);
                let (lane, app) = (lane.clone(), app.clone());
                let service = hyper::service::service_fn(move |req: Request<hyper::body::Incoming>| {
                    let app = app.clone();
                    async move {
                        if lane_allows(&req) {
                            app.oneshot(req.map(Body::new)).await
                        } else {
                            Ok::<_, std::convert::Infallible>(lane_refusal(budget))
                        }
                    }
                });
                tokio::spawn(async move {
                    let _done = done;
                    let conn = http1::Builder::new()
                        .timer(TokioTimer::new())
                        .header_read_timeout(LANE_HEADER_READ_TIMEOUT)
                        .keep_alive(false)
                        .serve_connection(TokioIo::new(stream), service);
                    tokio::select! {
                        _ = conn => {}
                        _ = kill.notified() => {}
                        _ = stop.changed() => {}
                    }
                    lane.lock().unwrap_or_else(|p| p.into_inner()).leave(id);
                });
            }
        }
    }
    let _ = stop_tx.send(true);
    drop(done_tx);
    let _ = tokio::time::timeout(Duration::from_secs(10), done_rx.recv()).await;
}

fn is_out_of_descriptors(e: &std::io::Error) -> bool {
    #[cfg(unix)]
    {
        matches!(e.raw_os_error(), Some(libc::EMFILE) | Some(libc::ENFILE))
    }
    #[cfg(not(unix))]
    {
        let _ = e;
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bounds never take more descriptors than the limit leaves for sockets, and reach
    /// their maxima on a generous limit.
    #[test]
    fn the_budget_fits_the_descriptor_limit() {
        for n in [64u64, 256, 1024, 4096, 20_000, 1 << 20] {
            let b = Budget::for_descriptors(n);
            let sockets = b.http + b.websocket + b.lane;
            assert!(
                sockets as u64 + RESERVED_DESCRIPTORS as u64 <= n.max(RESERVED_DESCRIPTORS as u64 + 8),
                "{n}: {b:?}"
            );
            assert!(b.lane >= 2 && b.websocket >= 1 && b.http >= 1, "{n}: {b:?}");
        }
        assert_eq!(
            Budget::for_descriptors(1 << 20),
            Budget { http: MAX_CONNECTIONS, websocket: MAX_WEBSOCKETS, lane: LANE }
        );
    }

    /// A full lane drops its oldest connection for the new one.
    #[test]
    fn a_full_lane_drops_its_oldest() {
        let mut lane = Lane::default();
        let (a, ka) = lane.enter(2);
        let (_b, _kb) = lane.enter(2);
        let (_c, _kc) = lane.enter(2);
        assert_eq!(lane.open.len(), 2);
        assert!(lane.open.iter().all(|(i, _)| *i != a), "the oldest left");
        // Its switch was thrown (the permit is stored for the connection's task).
        let rt = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
        rt.block_on(async { tokio::time::timeout(Duration::from_millis(100), ka.notified()).await.unwrap() });
    }
}
