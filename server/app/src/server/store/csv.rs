//! How a number is written in the records' CSV files: the shortest decimal that reads back as
//! the same `f64` (Rust's `{:?}`), in exponent form when very small or large. Rust's `{}` never
//! uses an exponent, which wrote 6.0521e-33 as 0.0000000000000000000000000000000060521.

use std::fmt::Write;

/// Appends `,` and `x` in its shortest round-trip form; an absent value leaves the cell empty.
pub fn cell(s: &mut String, x: Option<f64>) {
    s.push(',');
    if let Some(x) = x {
        let _ = write!(s, "{x:?}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value reads back bit for bit, and tiny or huge ones take an exponent, not 30 zeros.
    #[test]
    fn cells_round_trip_and_stay_short() {
        for x in [0.0, -0.0, 1.0, 0.1, 1.0 / 3.0, 6.0521e-33, 1.7e308, 5e-324, -2.5e-7, 1_734_470_000.123] {
            let mut s = String::new();
            cell(&mut s, Some(x));
            let back: f64 = s[1..].parse().unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{s}");
            assert!(s.len() <= 26, "{s}");
        }
        let mut s = String::new();
        cell(&mut s, None);
        assert_eq!(s, ",");
    }
}
