//! `GET /api/ws`: the live stream.
//!
//! Text frames are JSON: `{"type": "hello", ...}` on connect; `telemetry` per iteration (see
//! `Telemetry::json`); `run` lifecycle events; `stage` when the pose or the motion changes;
//! `lagged` `{skipped}` when this client fell behind and missed messages; `error` for a bad
//! client message. Binary frames are images (header in [`super::protocol::image_frame`]), at most
//! `image_rate_hz` per second each, encoded once and shared by every client.
//!
//! A client may send `{"subscribe": ["telemetry", "runs", "stage", "images"]}` to receive only
//! those. A slow client skips messages and is told how many; it never slows the loop or the
//! other clients (the broadcast never waits, images are "latest only"). A client that accepts
//! nothing for 10 s is dropped.

use super::images::ws_frame;
use super::protocol::image_frame::{ImageKind, LAYOUT};
use super::protocol::{ClientMessage, ServerMessage, Topic};
use super::state::AppState;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::response::{IntoResponse, Response};
use std::time::{Duration, Instant};
use tokio::sync::broadcast::error::RecvError;

#[derive(Clone, Copy)]
struct Subs {
    telemetry: bool,
    runs: bool,
    stage: bool,
    images: bool,
}

impl Subs {
    const ALL: Subs = Subs { telemetry: true, runs: true, stage: true, images: true };
    /// Whether this client takes a broadcast message of `topic` (none: every client does).
    fn wants(&self, topic: Option<Topic>) -> bool {
        match topic {
            Some(Topic::Telemetry) => self.telemetry,
            Some(Topic::Runs) => self.runs,
            Some(Topic::Stage) => self.stage,
            Some(Topic::Images) => self.images,
            None => true,
        }
    }
}

/// The `bearer.<token>` subprotocols the client offered (a browser's only way to send a token
/// on a WebSocket without putting it in the URL). The server must name one back in
/// `Sec-WebSocket-Protocol`, or the browser drops the connection (RFC 6455 §4.1).
fn offered_bearer_protocols(headers: &axum::http::HeaderMap) -> Vec<String> {
    headers
        .get_all(axum::http::header::SEC_WEBSOCKET_PROTOCOL)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .map(str::trim)
        .filter(|p| p.starts_with("bearer."))
        .map(String::from)
        .collect()
}

/// Largest client message; a larger one gets close code 1009 (message too big).
pub const MAX_CLIENT_MESSAGE: usize = 64 * 1024;

pub async fn upgrade(
    State(st): State<AppState>,
    headers: axum::http::HeaderMap,
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Response {
    let ws = match ws {
        Ok(ws) => ws,
        // Not a WebSocket handshake: the same JSON error as every other route.
        Err(e) => {
            return super::http::ApiError::new(e.status(), format!("a WebSocket upgrade is expected: {e}"))
                .into_response();
        }
    };
    // A client's descriptor is held for as long as it stays: past the budget, refused.
    let Ok(slot) = st.websocket_slots.clone().try_acquire_owned() else {
        return super::http::ApiError::new(
            axum::http::StatusCode::SERVICE_UNAVAILABLE,
            format!("the server already streams to its limit of {} WebSocket clients", st.budget.websocket),
        )
        .into_response();
    };
    // The auth layer has checked the token; echo the protocol that carried it.
    ws.protocols(offered_bearer_protocols(&headers))
        .max_message_size(MAX_CLIENT_MESSAGE)
        .max_frame_size(MAX_CLIENT_MESSAGE)
        .on_upgrade(move |socket| async move {
            let _slot = slot;
            client(socket, st).await
        })
}

async fn send(socket: &mut WebSocket, msg: Message) -> bool {
    matches!(tokio::time::timeout(Duration::from_secs(10), socket.send(msg)).await, Ok(Ok(())))
}

fn stage_event(st: &AppState) -> String {
    let s = st.state.borrow();
    ServerMessage::Stage { pose: s.pose, motion: s.motion, run: s.run.clone(), moves: s.moves, busy: s.busy.clone() }
        .to_json()
}

async fn client(mut socket: WebSocket, st: AppState) {
    st.metrics.client_connected();
    let mut events = st.events.subscribe();
    let mut images = st.images.subscribe();
    let mut state = st.state.clone();
    let mut shutdown = st.shutdown.clone();
    let mut subs = Subs::ALL;
    let period = Duration::from_secs_f64(1.0 / st.image_rate_hz);
    let mut last_image = Instant::now() - period;
    let mut desired_sent: Option<usize> = None;
    let hello = ServerMessage::Hello {
        version: env!("CARGO_PKG_VERSION").into(),
        image_rate_hz: st.image_rate_hz,
        image_header: LAYOUT.into(),
    };
    let mut ok = send(&mut socket, Message::Text(hello.to_json().into())).await
        && send(&mut socket, Message::Text(stage_event(&st).into())).await;
    while ok {
        tokio::select! {
            ev = events.recv() => match ev {
                Ok(ev) => {
                    if subs.wants(ev.topic) {
                        ok = send(&mut socket, Message::Text((*ev.json).into())).await;
                        if let (true, Some(ended)) = (ok, ev.iteration_ended) {
                            st.metrics.record_telemetry_latency(ended.elapsed().as_secs_f64());
                        }
                    }
                }
                Err(RecvError::Lagged(n)) => {
                    st.metrics.frames_dropped(n);
                    ok = send(&mut socket, Message::Text(ServerMessage::Lagged { skipped: n }.to_json().into())).await;
                }
                Err(RecvError::Closed) => break,
            },
            changed = images.changed() => {
                if changed.is_err() {
                    break;
                }
                let frame = images.borrow_and_update().clone();
                if !subs.images || last_image.elapsed() < period {
                    continue;
                }
                last_image = Instant::now();
                if let Some(f) = frame {
                    // The desired image once per change, then current and error.
                    if let Some(d) = st.images.desired_png() {
                        let key = std::sync::Arc::as_ptr(&d) as usize;
                        if desired_sent != Some(key) {
                            desired_sent = Some(key);
                            ok = send(&mut socket, Message::Binary(ws_frame(ImageKind::Desired, f.seq, f.run_id, f.iteration, 0.0, &d).into())).await;
                        }
                    }
                    if ok {
                        ok = send(&mut socket, Message::Binary(f.current_ws.clone())).await;
                    }
                    if ok {
                        if let Some(e) = &f.error_ws {
                            ok = send(&mut socket, Message::Binary(e.clone())).await;
                        }
                    }
                }
            },
            changed = state.changed() => {
                if changed.is_err() {
                    break;
                }
                state.borrow_and_update();
                if subs.stage {
                    ok = send(&mut socket, Message::Text(stage_event(&st).into())).await;
                }
            },
            msg = socket.recv() => match msg {
                Some(Ok(Message::Text(t))) => {
                    match parse_subscribe(t.as_str()) {
                        Ok(s) => {
                            subs = s;
                            ok = send(&mut socket, Message::Text(ServerMessage::Subscribed { topics: topics(&s) }.to_json().into())).await;
                        }
                        Err(e) => {
                            ok = send(&mut socket, Message::Text(ServerMessage::Error { error: e }.to_json().into())).await;
                        }
                    }
                }
                Some(Ok(Message::Binary(_))) => {
                    ok = send(&mut socket, Message::Text(ServerMessage::Error { error: "binary messages are not accepted".into() }.to_json().into())).await;
                }
                Some(Err(e)) => {
                    // Say why before hanging up: 1009 for a message over the limit, 1002 else.
                    let (code, reason) = if too_big(e) {
                        (1009, format!("message too big: at most {MAX_CLIENT_MESSAGE} bytes"))
                    } else {
                        (1002, "protocol error".to_string())
                    };
                    let _ = send(&mut socket, Message::Close(Some(axum::extract::ws::CloseFrame { code, reason: reason.into() }))).await;
                    break;
                }
                // The peer closed: tungstenite has queued the answering close frame (1002 for a
                // code no endpoint may send, such as 999; the peer's own code else), which goes
                // out on the next flush, so flush before hanging up (RFC 6455 §7.4; dropping the
                // socket here cut the TCP connection without one).
                Some(Ok(Message::Close(_))) => {
                    let _ = tokio::time::timeout(Duration::from_secs(2), futures_util::SinkExt::flush(&mut socket)).await;
                    break;
                }
                None => break,
                Some(Ok(_)) => {}
            },
            _ = shutdown.changed() => {
                let _ = send(&mut socket, Message::Close(Some(axum::extract::ws::CloseFrame { code: 1001, reason: "server shutting down".into() }))).await;
                break;
            }
        }
    }
    st.metrics.client_left();
}

/// Whether the stream's error is a client message over [`MAX_CLIENT_MESSAGE`] (tungstenite's
/// capacity error, under axum's).
fn too_big(e: axum::Error) -> bool {
    use tungstenite::error::{CapacityError, Error};
    matches!(e.into_inner().downcast_ref::<Error>(), Some(Error::Capacity(CapacityError::MessageTooLong { .. })))
}

fn topics(s: &Subs) -> Vec<Topic> {
    let mut v = Vec::new();
    for (on, t) in
        [(s.telemetry, Topic::Telemetry), (s.runs, Topic::Runs), (s.stage, Topic::Stage), (s.images, Topic::Images)]
    {
        if on {
            v.push(t);
        }
    }
    v
}

/// `{"subscribe": [topics]}` → the subscription, or a message saying what is wrong.
fn parse_subscribe(text: &str) -> Result<Subs, String> {
    let m: ClientMessage =
        serde_json::from_str(text).map_err(|e| format!("expected {{\"subscribe\": [topics]}}: {e}"))?;
    let mut s = Subs { telemetry: false, runs: false, stage: false, images: false };
    for t in m.subscribe {
        match t {
            Topic::Telemetry => s.telemetry = true,
            Topic::Runs => s.runs = true,
            Topic::Stage => s.stage = true,
            Topic::Images => s.images = true,
        }
    }
    Ok(s)
}
