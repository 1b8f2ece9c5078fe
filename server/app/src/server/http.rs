//! HTTP at the edge of the handlers: [`ApiError`] (a status and `{error, field?}`, made from the
//! control thread's and the record store's errors) and the strict JSON [`Body`] extractor.

use super::control::CommandError;
use super::control::mailbox::AskError;
use super::store;
use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;

/// An error response: status and `{error, field?}`.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    pub error: String,
    pub field: Option<String>,
}

impl ApiError {
    pub fn new(status: StatusCode, error: impl Into<String>) -> Self {
        ApiError { status, error: error.into(), field: None }
    }
    pub fn field(status: StatusCode, field: impl Into<String>, error: impl Into<String>) -> Self {
        ApiError { status, error: error.into(), field: Some(field.into()) }
    }
    pub fn not_found(what: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, what)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.status, axum::Json(super::protocol::ErrorBody { error: self.error, field: self.field })).into_response()
    }
}

impl From<CommandError> for ApiError {
    fn from(e: CommandError) -> Self {
        match e {
            CommandError::Busy(m) => ApiError::new(StatusCode::CONFLICT, m),
            CommandError::Precondition(m) => ApiError::new(StatusCode::PRECONDITION_FAILED, m),
            CommandError::Invalid { field, message } => {
                ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, field, message)
            }
            CommandError::NotFound(m) => ApiError::not_found(m),
            CommandError::Unavailable(m) => ApiError::new(StatusCode::SERVICE_UNAVAILABLE, m),
            CommandError::Storage(m) => ApiError::new(StatusCode::INSUFFICIENT_STORAGE, m),
            CommandError::Halted(m) => ApiError::new(StatusCode::CONFLICT, m),
        }
    }
}

/// A value out of its range or of the wrong kind: 422 naming the field.
impl From<crate::config::ConfigError> for ApiError {
    fn from(e: crate::config::ConfigError) -> Self {
        ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, e.field, e.message)
    }
}

/// A command the control thread refused, or never answered: 503 unless it refused it.
impl From<AskError> for ApiError {
    fn from(e: AskError) -> Self {
        let unavailable = |m: String| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, m);
        match e {
            AskError::Refused(e) => ApiError::from(e),
            AskError::Gone => unavailable("the control thread has stopped".into()),
            AskError::NotTaken(d) => unavailable(format!(
                "the control thread was busy and did not take this request within {} s: it was withdrawn and will not be carried out",
                d.as_secs()
            )),
            AskError::Dropped => {
                unavailable("the control thread dropped the request (an internal error; the stage was stopped)".into())
            }
        }
    }
}

impl From<store::StoreError> for ApiError {
    fn from(e: store::StoreError) -> Self {
        ApiError::new(StatusCode::SERVICE_UNAVAILABLE, e.to_string())
    }
}

/// A JSON body: malformed → 400, wrong types or unknown fields → 422 naming the field,
/// too large → 413. No body at all is `{}`; only whitespace is malformed.
pub struct Body<T>(pub T);

impl<T: DeserializeOwned + serde::Serialize, S: Send + Sync> FromRequest<S> for Body<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let bytes = Bytes::from_request(req, state).await.map_err(|e| {
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::new(StatusCode::PAYLOAD_TOO_LARGE, "request body too large")
            } else {
                ApiError::new(StatusCode::BAD_REQUEST, format!("cannot read the body: {e}"))
            }
        })?;
        parse_body(&bytes).map(Body)
    }
}

/// Where the body has an array and the request, read back, has an object: serde's derived
/// structs also read a JSON array as their fields in order (schemathesis found
/// `"servo": [null, null]` starting a plan), which no JSON schema of ours allows.
fn array_for_object(input: &serde_json::Value, read: &serde_json::Value, path: &str) -> Option<String> {
    use serde_json::Value;
    match (input, read) {
        (Value::Array(_), Value::Object(_)) => Some(path.to_string()),
        (Value::Object(i), Value::Object(r)) => i.iter().find_map(|(k, v)| {
            let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
            r.get(k).and_then(|rv| array_for_object(v, rv, &p))
        }),
        (Value::Array(i), Value::Array(r)) => {
            i.iter().zip(r).enumerate().find_map(|(n, (iv, rv))| array_for_object(iv, rv, &format!("{path}[{n}]")))
        }
        _ => None,
    }
}

/// Parses a request body (see [`Body`]).
pub fn parse_body<T: DeserializeOwned + serde::Serialize>(bytes: &[u8]) -> Result<T, ApiError> {
    // No body at all is `{}`; a body that is only whitespace is not JSON (schemathesis found
    // `\r` starting a run).
    if !bytes.is_empty() && bytes.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "malformed JSON: the body is only whitespace (send {} or no body)",
        ));
    }
    let text: &[u8] = if bytes.is_empty() { b"{}" } else { bytes };
    if text.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        return Err(ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "the body must be a JSON object"));
    }
    let de = &mut serde_json::Deserializer::from_slice(text);
    let value = serde_path_to_error::deserialize(&mut *de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.inner();
        match inner.classify() {
            serde_json::error::Category::Data => {
                let msg = inner.to_string();
                // Unknown fields are named in the message, not the path.
                let field = if msg.starts_with("unknown field") {
                    let name = msg.split('`').nth(1).unwrap_or("").to_string();
                    if path == "." || path.is_empty() || path == name || path.ends_with(&format!(".{name}")) {
                        if path.is_empty() || path == "." { name } else { path }
                    } else {
                        format!("{path}.{name}")
                    }
                } else {
                    path
                };
                ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, field, msg)
            }
            _ => ApiError::new(StatusCode::BAD_REQUEST, format!("malformed JSON: {inner}")),
        }
    })?;
    // One JSON value and nothing after it: `{..}garbage` or two objects are not a request.
    de.end()
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("malformed JSON: data after the object ({e})")))?;
    if let (Ok(input), Ok(read)) = (serde_json::from_slice::<serde_json::Value>(text), serde_json::to_value(&value)) {
        if let Some(field) = array_for_object(&input, &read, "") {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                field,
                "invalid type: an array, expected an object",
            ));
        }
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::server::protocol::{PlanRequest, RunRequest};

    /// `POST /api/runs` is one flat object, read strictly through one type: the target beside
    /// the servo settings, an unknown field, a wrong type and a bad target each refused by name.
    #[test]
    fn a_run_request_is_read_strictly_and_names_the_field() {
        let r = parse_body::<RunRequest>(br#"{"target": "site-a", "lambda": 0.5, "frames": 4}"#).unwrap();
        assert_eq!((r.target.as_deref(), r.servo.lambda, r.servo.frames), (Some("site-a"), Some(0.5), Some(4)));
        let r = parse_body::<RunRequest>(br#"{"target": null}"#).unwrap();
        assert_eq!(r, RunRequest::default());
        assert_eq!(parse_body::<RunRequest>(b"").unwrap(), RunRequest::default());
        for (body, field) in [
            (&br#"{"lambda": 0.5, "lamda": 1}"#[..], "lamda"),
            (br#"{"target": 3}"#, "target"),
            (br#"{"target": "a", "max_step": {"x_um": "far"}}"#, "max_step.x_um"),
            (br#"{"frames": 2.5}"#, "frames"),
        ] {
            let e = parse_body::<RunRequest>(body).unwrap_err();
            assert_eq!(
                (e.status, e.field.as_deref()),
                (StatusCode::UNPROCESSABLE_ENTITY, Some(field)),
                "{}: {e:?}",
                String::from_utf8_lossy(body)
            );
        }
    }

    /// A JSON array where the request has an object is refused naming the field, at any depth
    /// (serde's derived structs read an array as their fields in order); arrays where the
    /// request has one, and objects, pass.
    #[test]
    fn an_array_in_place_of_an_object_is_refused_by_name() {
        let body = br#"{"servo": [null, null], "steps": [{"dwell_s": 1}]}"#;
        let e = parse_body::<PlanRequest>(body).unwrap_err();
        assert_eq!((e.status, e.field.as_deref()), (StatusCode::UNPROCESSABLE_ENTITY, Some("servo")), "{e:?}");
        let body = br#"{"steps": [{"dwell_s": 1}, {"target": "a", "servo": [null]}]}"#;
        let e = parse_body::<PlanRequest>(body).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("steps[1].servo"), "{e:?}");
        let ok = parse_body::<PlanRequest>(br#"{"servo": {"lambda": 0.5}, "steps": [{"dwell_s": 1}]}"#).unwrap();
        assert_eq!(ok.steps.len(), 1);
    }
}
