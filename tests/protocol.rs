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
