//! The states on the wire, as enums (their JSON: the snake_case names; TypeScript: unions of
//! those strings): a run's, a plan's, the stage's motion, and the caller's access.
//!
//! A record's method: a servo method's name, or `calibration`.
//!
//! Run states: running → converged | max_iterations | stalled | diverged | stopped | failed, and
//! `interrupted` for a run the process did not survive; a calibration's record (method
//! "calibration") ends calibrated | halted | stopped | failed. Plan states: running → completed |
//! stopped | failed, and `interrupted`.

use photoservo_hw::MotionState;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Declares a wire state: the enum, its names, `as_str`, `FromStr` and the database's
/// conversions (stored as its name).
macro_rules! wire_state {
    ($(#[$meta:meta])* $name:ident { $($(#[$vmeta:meta])* $variant:ident = $text:literal,)+ }) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
        pub enum $name {
            $($(#[$vmeta])* #[serde(rename = $text)] $variant,)+
        }
        impl $name {
            /// Every state, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];
            /// The name on the wire and in the database.
            pub fn as_str(self) -> &'static str {
                match self { $($name::$variant => $text,)+ }
            }
        }
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
        impl std::str::FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($text => Ok($name::$variant),)+
                    _ => Err(format!("{s:?} is not a {} ({})", stringify!($name), [$($text),+].join(", "))),
                }
            }
        }
        impl rusqlite::types::ToSql for $name {
            fn to_sql(&self) -> rusqlite::Result<rusqlite::types::ToSqlOutput<'_>> {
                Ok(self.as_str().into())
            }
        }
        impl rusqlite::types::FromSql for $name {
            fn column_result(v: rusqlite::types::ValueRef<'_>) -> rusqlite::types::FromSqlResult<Self> {
                v.as_str()?.parse().map_err(|e: String| rusqlite::types::FromSqlError::Other(e.into()))
            }
        }
    };
}

wire_state! {
    /// A run's (or a calibration record's) state.
    RunState {
        Running = "running",
        Converged = "converged",
        MaxIterations = "max_iterations",
        /// The steps fell below the stage's resolution short of the goal.
        Stalled = "stalled",
        Diverged = "diverged",
        Stopped = "stopped",
        Failed = "failed",
        /// The server stopped during the run (found so at the next start).
        Interrupted = "interrupted",
        /// A calibration that fitted.
        Calibrated = "calibrated",
        /// A calibration the operator halted.
        Halted = "halted",
    }
}

wire_state! {
    /// What a run record is: a run of a servo method, or a calibration.
    RecordMethod {
        Default = "default",
        Seed = "seed",
        SeedLiteral = "seed-literal",
        Visp = "visp",
        VispDct = "visp-dct",
        VispPca = "visp-pca",
        Pgm = "pgm",
        Calibration = "calibration",
    }
}

impl From<crate::config::Method> for RecordMethod {
    fn from(m: crate::config::Method) -> Self {
        use crate::config::Method as M;
        match m {
            M::Default => RecordMethod::Default,
            M::Seed => RecordMethod::Seed,
            M::SeedLiteral => RecordMethod::SeedLiteral,
            M::Visp => RecordMethod::Visp,
            M::VispDct => RecordMethod::VispDct,
            M::VispPca => RecordMethod::VispPca,
            M::Pgm => RecordMethod::Pgm,
        }
    }
}

wire_state! {
    /// A plan's state.
    PlanState {
        Running = "running",
        Completed = "completed",
        Stopped = "stopped",
        Failed = "failed",
        Interrupted = "interrupted",
    }
}

/// A plan is recorded running.
impl Default for PlanState {
    fn default() -> Self {
        PlanState::Running
    }
}

wire_state! {
    /// The stage's motion, as its controller reports it.
    Motion {
        Stopped = "stopped",
        Holding = "holding",
        Moving = "moving",
        /// At the target, the stage's control loop still ringing down: not settled yet.
        Settling = "settling",
        Calibrating = "calibrating",
        Referencing = "referencing",
        Standby = "standby",
    }
}

impl From<MotionState> for Motion {
    fn from(m: MotionState) -> Self {
        match m {
            MotionState::Stopped => Motion::Stopped,
            MotionState::Holding => Motion::Holding,
            MotionState::Moving => Motion::Moving,
            MotionState::Settling => Motion::Settling,
            MotionState::Calibrating => Motion::Calibrating,
            MotionState::Referencing => Motion::Referencing,
            MotionState::Standby => Motion::Standby,
        }
    }
}

wire_state! {
    /// What the caller's token allows.
    Access {
        /// Everything (the operator's token).
        Operator = "operator",
        /// Watching and the halt (the viewer's token).
        Viewer = "viewer",
        /// No token is configured: everything.
        Open = "open",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each state's JSON is its name, reads back, and parses from it: the wire, the database and
    /// the query filters agree.
    #[test]
    fn every_state_round_trips_through_json_and_its_name() {
        fn check<T>(all: &[T])
        where
            T: Copy + PartialEq + std::fmt::Debug + Serialize + for<'a> Deserialize<'a> + std::str::FromStr + ToString,
        {
            for s in all {
                let json = serde_json::to_string(s).unwrap();
                assert_eq!(json, format!("\"{}\"", s.to_string()));
                assert_eq!(serde_json::from_str::<T>(&json).unwrap(), *s);
                assert!(s.to_string().parse::<T>().is_ok_and(|p| p == *s));
            }
        }
        check(RunState::ALL);
        check(PlanState::ALL);
        check(Motion::ALL);
        check(Access::ALL);
        check(RecordMethod::ALL);
        assert!("Converged".parse::<RunState>().unwrap_err().contains("max_iterations"));
    }

    /// A run's record names its method as the method is spelled in configs and requests.
    #[test]
    fn a_records_method_is_the_servo_methods_name() {
        for name in crate::config::choices::METHODS {
            let m = crate::config::Method::parse(name, "method").unwrap();
            assert_eq!(RecordMethod::from(m).as_str(), name);
        }
        assert_eq!(RecordMethod::ALL.len(), crate::config::choices::METHODS.len() + 1, "the methods and calibration");
    }
}
