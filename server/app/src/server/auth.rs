//! Who may do what: the [`Gate`] every request passes. Its checks, in order: the `Host` (against
//! DNS rebinding, see [`HostRule`]), then on the guarded routes (`/api/*` but health, and
//! `/metrics`) the browser's `Origin`, the refusal of form bodies (a web page cannot post them
//! cross-site), and the bearer tokens: the operator's for everything, the viewer's for GET and
//! HEAD and for the halt (anyone who may watch the stage may stop it, like a lab's emergency
//! stop). Tokens are compared in constant time, both always.

use super::http::ApiError;
use super::protocol::Access;
use axum::extract::Request;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

/// The tokens, origins and hosts a request is held against.
#[derive(Clone, Debug, Default)]
pub struct Gate {
    pub token: Option<Arc<str>>,
    pub viewer_token: Option<Arc<str>>,
    /// Browser origins allowed besides the server's own.
    pub allowed_origins: Arc<[String]>,
    pub hosts: HostRule,
}

impl Gate {
    /// Ok with the caller's role (None when no token is configured: everything is open), or
    /// the refusal to send back.
    pub fn check(&self, req: &Request) -> Result<Option<Role>, Response> {
        if let Err((status, e)) = host_allowed(self, req) {
            return Err(ApiError::field(status, "Host", e).into_response());
        }
        let path = req.uri().path();
        let guarded = (path.starts_with("/api/") && path != "/api/health") || path == "/metrics";
        if !guarded {
            return Ok(None);
        }
        if let Err(e) = origin_allowed(self, req) {
            return Err(ApiError::field(StatusCode::FORBIDDEN, "Origin", e).into_response());
        }
        let read_only = matches!(*req.method(), axum::http::Method::GET | axum::http::Method::HEAD);
        if !read_only && !json_or_none(req) {
            return Err(ApiError::field(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "Content-Type",
                "send JSON with Content-Type: application/json",
            )
            .into_response());
        }
        if self.token.is_none() {
            return Ok(None);
        }
        match role(self, req) {
            None => {
                let mut r = ApiError::new(StatusCode::UNAUTHORIZED, "missing or wrong bearer token").into_response();
                r.headers_mut().insert(header::WWW_AUTHENTICATE, header::HeaderValue::from_static("Bearer"));
                Err(r)
            }
            Some(Role::Viewer) if !read_only && path != "/api/stage/halt" => Err(ApiError::new(
                StatusCode::FORBIDDEN,
                "this token is read-only: moving, capturing and runs need the operator's token",
            )
            .into_response()),
            Some(role) => Ok(Some(role)),
        }
    }
}

/// Compares in time independent of where the strings differ.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let mut diff = (a.len() ^ b.len()) as u8;
    for i in 0..a.len().max(b.len()) {
        let x = a.get(i).copied().unwrap_or(0);
        let y = b.get(i).copied().unwrap_or(0);
        diff |= x ^ y;
    }
    diff == 0
}

/// The token of an `Authorization: Bearer <token>` header; the scheme is case-insensitive
/// (RFC 7235 §2.1).
fn bearer_token(value: &str) -> Option<&str> {
    let (scheme, token) = value.trim_start().split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

fn presented_token(req: &Request) -> Option<String> {
    if let Some(v) = req.headers().get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()) {
        if let Some(t) = bearer_token(v) {
            return Some(t.to_string());
        }
    }
    if req.uri().path() != "/api/ws" {
        return None;
    }
    // The WebSocket: a `token` query parameter or a `bearer.<token>` subprotocol.
    if let Some(q) = req.uri().query() {
        for pair in q.split('&') {
            if let Some(t) = pair.strip_prefix("token=") {
                return Some(t.to_string());
            }
        }
    }
    if let Some(p) = req.headers().get(header::SEC_WEBSOCKET_PROTOCOL).and_then(|v| v.to_str().ok()) {
        for proto in p.split(',') {
            if let Some(t) = proto.trim().strip_prefix("bearer.") {
                return Some(t.to_string());
            }
        }
    }
    None
}

/// Who presented which token (a request extension on guarded routes when tokens are set).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Operator,
    Viewer,
}

impl Role {
    /// What it allows, as the state reports it.
    pub fn access(self) -> Access {
        match self {
            Role::Operator => Access::Operator,
            Role::Viewer => Access::Viewer,
        }
    }
}

/// The role of the presented token, compared in constant time against both tokens.
fn role(gate: &Gate, req: &Request) -> Option<Role> {
    let t = presented_token(req)?;
    let is = |k: &Option<Arc<str>>| k.as_ref().is_some_and(|k| constant_time_eq(t.as_bytes(), k.as_bytes()));
    // Both comparisons always run: the time does not tell which token was close.
    let (op, viewer) = (is(&gate.token), is(&gate.viewer_token));
    if op {
        Some(Role::Operator)
    } else if viewer {
        Some(Role::Viewer)
    } else {
        None
    }
}

/// Which `Host` headers the server answers. A page on any domain that re-points its name at
/// 127.0.0.1 (DNS rebinding) would otherwise reach a loopback server as its own origin: its
/// requests carry that domain in Host. So a loopback listener answers only Host values naming
/// the loopback (127.0.0.1, localhost, [::1], any port) or listed in `auth.allowed_hosts`; a
/// listener beyond the loopback (which needs a token anyway) checks Host only when
/// `auth.allowed_hosts` is set. Requests without a Host (not from a browser) pass.
#[derive(Clone, Debug, Default)]
pub struct HostRule {
    pub loopback_only: bool,
    /// Names (`lab-pc.local`) or names with a port (`lab-pc.local:8080`), lower case.
    pub allowed: Vec<String>,
}

impl HostRule {
    pub fn new(listen: std::net::SocketAddr, allowed: &[String]) -> Self {
        HostRule {
            loopback_only: listen.ip().is_loopback(),
            allowed: allowed.iter().map(|h| h.to_ascii_lowercase()).collect(),
        }
    }

    /// Whether a Host header value is answered.
    pub fn allows(&self, host: &str) -> bool {
        let host = host.trim().to_ascii_lowercase();
        // The name without the port: `[::1]:8080` → `[::1]`, `localhost:8080` → `localhost`.
        let name = if host.starts_with('[') {
            host.split_inclusive(']').next().unwrap_or("")
        } else {
            host.split(':').next().unwrap_or("")
        };
        let port_ok = {
            let rest = &host[name.len()..];
            rest.is_empty()
                || rest.strip_prefix(':').is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()))
        };
        if !port_ok {
            return false;
        }
        if self.allowed.iter().any(|a| *a == host || *a == name) {
            return true;
        }
        if self.loopback_only {
            return matches!(name, "localhost" | "[::1]")
                || name.parse::<std::net::Ipv4Addr>().is_ok_and(|ip| ip.is_loopback());
        }
        self.allowed.is_empty()
    }
}

fn host_allowed(gate: &Gate, req: &Request) -> Result<(), (StatusCode, String)> {
    // RFC 9112 §3.2: a request with more than one Host is refused (which would count: the
    // first, the last, the one a proxy saw?).
    if req.headers().get_all(header::HOST).iter().nth(1).is_some() {
        return Err((
            StatusCode::BAD_REQUEST,
            "more than one Host header: a request names one host (RFC 9112 §3.2)".into(),
        ));
    }
    let Some(host) = req.headers().get(header::HOST) else {
        return Ok(());
    };
    let host = host.to_str().unwrap_or("");
    if gate.hosts.allows(host) {
        Ok(())
    } else {
        Err((
            StatusCode::FORBIDDEN,
            format!(
                "host {host:?} is not served here: this server answers to the loopback names (127.0.0.1, localhost, [::1]) \
                 and to auth.allowed_hosts"
            ),
        ))
    }
}

/// A browser's Origin is allowed when it is this server's own (same host and port as the Host
/// header) or listed in `http.allowed_origins`; requests without an Origin (scripts, curl) pass.
fn origin_allowed(gate: &Gate, req: &Request) -> Result<(), String> {
    let Some(origin) = req.headers().get(header::ORIGIN) else {
        return Ok(());
    };
    let origin = origin.to_str().unwrap_or("");
    let host = req.headers().get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("");
    let own = origin.split_once("://").is_some_and(|(_, rest)| !host.is_empty() && rest.eq_ignore_ascii_case(host));
    if own || gate.allowed_origins.iter().any(|o| o.eq_ignore_ascii_case(origin)) {
        Ok(())
    } else {
        Err(format!("origin {origin:?} is not allowed (add it to http.allowed_origins)"))
    }
}

/// A body that says it is JSON (`application/json`, `application/*+json`, any parameters), or
/// says nothing. Everything else is refused: the types a browser may send cross-site without
/// asking first (`text/plain`, forms), so that a web page cannot post to the lab behind its
/// operator's back, and any other (`text/html`, `application/octet-stream`), which a JSON API
/// must not parse as JSON.
fn json_or_none(req: &Request) -> bool {
    let Some(ct) = req.headers().get(header::CONTENT_TYPE) else {
        return true;
    };
    let ct = ct.to_str().unwrap_or("").split(';').next().unwrap_or("").trim().to_ascii_lowercase();
    ct == "application/json" || (ct.starts_with("application/") && ct.ends_with("+json"))
}
