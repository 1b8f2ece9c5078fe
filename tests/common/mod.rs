//! Helpers for the server tests, by concern:
//!
//! - [`fs`]: the repository's root, temporary directories, a real tmpfs to fill;
//! - [`lab`]: the lab in-process (its router called directly, a stalling camera);
//! - [`server`]: the binary as its own process, on a socket the test binds and hands over;
//! - [`http`]: requests over real sockets (reqwest, raw bytes), the WebSocket type;
//! - [`cli`]: the binary's `scenario` command, its JSON, a file that must fail naming a field.
#![allow(dead_code, unused_imports)]

pub mod cli;
pub mod fs;
pub mod http;
pub mod lab;
pub mod server;

pub use fs::*;
pub use http::*;
pub use lab::*;
pub use server::*;

pub const FIG5: &str = r#"{"x_um": 500, "y_um": 500, "z_um": -1000, "rx_deg": 2, "ry_deg": -2, "rz_deg": -2}"#;

pub const OPERATOR: &str = "operator-token-0123456789";
pub const VIEWER: &str = "viewer-token-0123456789ab";
