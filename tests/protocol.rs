//! The dashboard's TypeScript protocol types are generated from the Rust types: the committed
//! `web/src/protocol.gen.ts` must be exactly what they generate (regenerate with
//! `cargo run -- protocol-ts > web/src/protocol.gen.ts`). Messages the server sends parse back
//! into the Rust types.

use photoservo::server::protocol::{ServerMessage, Topic};

#[test]
fn typescript_protocol_is_up_to_date() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("web/src/protocol.gen.ts");
    let committed = std::fs::read_to_string(&path).expect("web/src/protocol.gen.ts");
    let generated = photoservo::server::protocol::typescript();
    assert!(
        committed == generated,
        "web/src/protocol.gen.ts is stale: run `cargo run -- protocol-ts > web/src/protocol.gen.ts`"
    );
}

#[test]
fn messages_round_trip_with_their_type_tag() {
    let m = ServerMessage::Subscribed { topics: vec![Topic::Telemetry, Topic::Images] };
    let s = m.to_json();
    assert!(s.starts_with("{\"type\":\"subscribed\""), "{s}");
    assert_eq!(serde_json::from_str::<ServerMessage>(&s).unwrap(), m);
}

/// A move request is one flat object, however it is held inside: what it serialises to parses
/// back to the same request; absent and null axes are the same; unknown fields are refused.
#[test]
fn move_requests_round_trip_flat_and_refuse_unknown_fields() {
    use photoservo::server::protocol::{Axes, MoveRequest};
    let m = MoveRequest {
        target: Axes::from_array([Some(5.0), None, Some(-1.5), None, None, Some(0.25)]),
        relative: Some(true),
    };
    let s = serde_json::to_string(&m).unwrap();
    assert!(!s.contains("target"), "flat on the wire: {s}");
    assert_eq!(serde_json::from_str::<MoveRequest>(&s).unwrap(), m);
    let sparse: MoveRequest =
        serde_json::from_str(r#"{"x_um": 5, "z_um": -1.5, "rz_deg": 0.25, "relative": true}"#).unwrap();
    assert_eq!(sparse, m);
    assert!(serde_json::from_str::<MoveRequest>(r#"{"x_um": 1, "target": {}}"#).is_err());
}
