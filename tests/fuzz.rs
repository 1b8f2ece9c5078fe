//! Fuzzing (property-based, proptest) of everything that parses outside input: scenario and
//! server config files (random text, and the shipped files mutated), the JSON request bodies
//! (random bytes and random JSON against each request type, then validation), the SmarPod
//! reply parser and the line reader (random bytes in random chunks). The property is the same
//! everywhere: no panic — a value or a typed error.

mod common;
use photoservo::config::{Method, ScenarioFile, ServeFile, ServoConfig};
use photoservo::server::http::parse_body;
use photoservo::server::protocol::{DesiredRequest, MoveRequest, NoiseRequest};
use photoservo_hw::smarpod::parse_reply;
use photoservo_hw::transport::LineReader;
use proptest::prelude::*;
use serde_json::Value;

fn config_texts(dir: &str) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(common::root().join(dir))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "toml"))
        .map(|e| std::fs::read_to_string(e.path()).unwrap())
        .collect();
    v.sort();
    v
}

/// A shipped file with `edits` random edits: cut a span, insert a token, or overwrite a value.
fn mutate(text: &str, edits: &[(usize, usize, usize)]) -> String {
    const TOKENS: &[&str] = &[
        "=",
        "[",
        "]",
        "\"",
        "\n",
        "-1",
        "1e309",
        "nan",
        "inf",
        "0",
        "[lab]",
        "[servo]",
        "x_um = ",
        "trials = 99999999",
        "{",
        "}",
        "\"\u{1F600}\"",
        "true",
        "''",
        "[[a]]",
        "=\"\"",
        "9999999999999999999999",
    ];
    let mut s: Vec<char> = text.chars().collect();
    for &(kind, at, tok) in edits {
        if s.is_empty() {
            break;
        }
        let at = at % s.len();
        match kind % 3 {
            0 => {
                let end = (at + tok % 40).min(s.len());
                s.drain(at..end);
            }
            1 => {
                for (k, c) in TOKENS[tok % TOKENS.len()].chars().enumerate() {
                    s.insert(at + k, c);
                }
            }
            _ => {
                // Overwrite the value after the next '='.
                if let Some(eq) = s[at..].iter().position(|&c| c == '=').map(|p| p + at) {
                    let end = s[eq..].iter().position(|&c| c == '\n').map_or(s.len(), |p| p + eq);
                    let t: Vec<char> = format!("= {}", TOKENS[tok % TOKENS.len()]).chars().collect();
                    s.splice(eq..end, t);
                }
            }
        }
    }
    s.into_iter().collect()
}

fn arb_json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(Value::from),
        any::<f64>().prop_filter("finite", |f| f.is_finite()).prop_map(Value::from),
        ".{0,12}".prop_map(Value::String),
        prop::sample::select(vec!["default", "seed", "lm", "gn", "mean", "plane", "x_um", "frames"])
            .prop_map(|s| Value::String(s.into())),
    ];
    leaf.prop_recursive(4, 48, 8, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            prop::collection::btree_map(
                prop::sample::select(vec![
                    "method",
                    "lambda",
                    "mu",
                    "frames",
                    "frames_fine",
                    "desired_frames",
                    "median_window",
                    "gaussian_sigma",
                    "pyramid_levels",
                    "border_px",
                    "max_step",
                    "x_um",
                    "rz_deg",
                    "relative",
                    "max_iterations",
                    "allowed_box",
                    "coarse_blur_sigma",
                    "global_steps",
                    "junk",
                ])
                .prop_map(String::from),
                inner,
                0..8
            )
            .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn scenario_files_never_panic(text in ".{0,300}", which in 0usize..64, edits in prop::collection::vec((0usize..3, 0usize..10_000, 0usize..100), 1..6)) {
        let base = common::root().join("configs/scenarios");
        for t in [text.clone(), mutate(&config_texts("configs/scenarios")[which % config_texts("configs/scenarios").len()], &edits)] {
            if let Ok(sf) = ScenarioFile::parse(&t) {
                let _ = sf.resolve(&base);
            }
        }
    }

    #[test]
    fn server_configs_never_panic(text in ".{0,300}", which in 0usize..64, edits in prop::collection::vec((0usize..3, 0usize..10_000, 0usize..100), 1..6)) {
        let files = config_texts("configs");
        for t in [text.clone(), mutate(&files[which % files.len()], &edits)] {
            if let Ok(sf) = ServeFile::parse(&t) {
                let _ = sf.resolve(&common::root(), None);
            }
        }
    }

    #[test]
    fn request_bodies_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..200), v in arb_json()) {
        let text = serde_json::to_vec(&v).unwrap();
        for b in [&bytes, &text] {
            let _ = parse_body::<MoveRequest>(b);
            let _ = parse_body::<DesiredRequest>(b);
            let _ = parse_body::<NoiseRequest>(b);
            if let Ok(c) = parse_body::<ServoConfig>(b) {
                // And what the control thread does with it.
                let merged = ServoConfig::default().overlay(&c);
                let _ = merged.resolve(merged.method_or(Method::Default), "");
            }
        }
    }

    #[test]
    fn smarpod_replies_never_panic(line in ".{0,80}", bytes in prop::collection::vec(any::<u8>(), 0..80)) {
        let _ = parse_reply(&line);
        let _ = parse_reply(&String::from_utf8_lossy(&bytes));
        for prefix in ["!", "! ", "!-", "!99999999999999999999", "1 2 3 4 5 6 7", " nan inf -inf 1e999 "] {
            let _ = parse_reply(&format!("{prefix}{line}"));
        }
    }

    #[test]
    fn line_reader_never_panics(chunks in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..600), 0..12)) {
        let mut r = LineReader::default();
        for c in &chunks {
            r.push(c);
            while r.take_line().is_some() {}
        }
        let mut src = std::io::Cursor::new(chunks.concat());
        let _ = r.read_line(&mut src, std::time::Duration::from_millis(1));
    }
}
