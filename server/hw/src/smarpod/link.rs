//! One conversation with the controller: a request line out, its reply lines back, and the
//! bookkeeping that keeps replies with their requests.
//!
//! - A single-line reply is the next non-empty line.
//! - A multi-line reply (`%info version` answers `Versions:` and three lines, `%info status`
//!   about ten) is read up to a marker: the request is followed by `%echo <marker>`, and every
//!   line before the marker's echo is the reply, however many there are.
//! - A long operation (`ref`, `cal`: the controller answers only when done, in seconds) has its
//!   own timeout, and is followed by a marker as the EPICS driver does; its status and the
//!   marker are taken in either order.
//! - A request that timed out leaves a reply **owed**. Before the next request the link
//!   resynchronises: `%echo <marker>`, and whatever comes before the marker's echo pays the
//!   debts; a reply not in by then was dropped by the controller (one that answers in order
//!   would have sent it first). A long operation's status may still be owed after the marker
//!   (a controller that answers `%` commands at once while `ref` runs): then `mst?` follows,
//!   the statuses before its reply pay, and while the controller reports referencing or
//!   calibrating, requests are refused as busy. So a late reply is not taken for the answer to
//!   the next request. Markers are unique, and a stale one, wherever it turns up, is dropped.

use super::reply::{Reply, code_error, parse_reply};
use crate::stage::StageError;
use crate::transport::{LineTransport, TransportError};
use std::time::{Duration, Instant};

const MARKER: &str = "photoservo:sync:";

pub(crate) struct Link<T> {
    transport: T,
    /// Per request.
    pub timeout: Duration,
    /// Replies owed by requests that timed out.
    owed: u32,
    /// Statuses owed by long operations (`ref`, `cal`) that timed out.
    owed_long: u32,
    seq: u64,
}

fn transport_error(e: TransportError, timeout: Duration) -> StageError {
    match e {
        TransportError::Timeout(_) => StageError::Timeout(timeout),
        TransportError::Disconnected(m) => StageError::Disconnected(m),
        TransportError::LineTooLong(n) => {
            StageError::Controller { code: -1, text: format!("reply longer than {n} bytes") }
        }
    }
}

fn is_marker(line: &str) -> bool {
    line.trim().starts_with(MARKER)
}

impl<T: LineTransport> Link<T> {
    pub fn new(transport: T, timeout: Duration) -> Self {
        Link { transport, timeout, owed: 0, owed_long: 0, seq: 0 }
    }

    /// Replies owed now (for tests and the README's claims).
    pub fn owed(&self) -> u32 {
        self.owed + self.owed_long
    }

    fn send(&mut self, line: &str) -> Result<(), StageError> {
        self.transport.send_line(line).map_err(|e| transport_error(e, self.timeout))
    }

    /// The next line by `deadline` that is neither empty nor a stale marker: `Some(line)`, or
    /// `None` when it is the echo of `awaited`. A disconnect forgets the debts (a new
    /// connection owes nothing).
    fn line(
        &mut self,
        deadline: Instant,
        timeout: Duration,
        awaited: Option<&str>,
    ) -> Result<Option<String>, StageError> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(StageError::Timeout(timeout));
            }
            match self.transport.read_line(left) {
                Ok(l) if awaited.is_some_and(|m| l.trim() == m) => return Ok(None),
                Ok(l) if l.trim().is_empty() || is_marker(&l) => continue,
                Ok(l) => return Ok(Some(l)),
                Err(TransportError::Timeout(_)) => return Err(StageError::Timeout(timeout)),
                Err(e) => {
                    self.forgive();
                    return Err(transport_error(e, timeout));
                }
            }
        }
    }

    /// The next reply line (see [`Link::line`]).
    fn next_line(&mut self, deadline: Instant, timeout: Duration) -> Result<String, StageError> {
        Ok(self.line(deadline, timeout, None)?.expect("no marker awaited"))
    }

    /// Lines up to the echo of `marker`, by `deadline`.
    fn lines_to(&mut self, marker: &str, deadline: Instant, timeout: Duration) -> Result<Vec<String>, StageError> {
        let mut out = Vec::new();
        while let Some(l) = self.line(deadline, timeout, Some(marker))? {
            out.push(l);
        }
        Ok(out)
    }

    /// `r`, with its request's reply owed when it timed out.
    fn owing<R>(&mut self, r: Result<R, StageError>) -> Result<R, StageError> {
        if matches!(r, Err(StageError::Timeout(_))) {
            self.owed += 1;
        }
        r
    }

    fn marker(&mut self) -> String {
        self.seq += 1;
        format!("{MARKER}{}", self.seq)
    }

    /// Pays the debts before a request (see the module doc).
    fn resync(&mut self) -> Result<(), StageError> {
        if self.owed == 0 && self.owed_long == 0 {
            return Ok(());
        }
        let m = self.marker();
        self.send(&format!("%echo {m}"))?;
        for l in self.lines_to(&m, Instant::now() + self.timeout, self.timeout)? {
            match parse_reply(&l) {
                Reply::Status(_) if self.owed_long > 0 => self.owed_long -= 1,
                _ => self.owed = self.owed.saturating_sub(1),
            }
        }
        // What a controller that answers in order has not answered before the marker, it dropped.
        self.owed = 0;
        if self.owed_long == 0 {
            return Ok(());
        }
        // The marker came back ahead of a long operation's status: the controller answers `%`
        // commands at once while `ref` or `cal` runs. `mst?` says whether it still runs; the
        // statuses before its reply are the ones owed.
        self.send("mst?")?;
        let deadline = Instant::now() + self.timeout;
        loop {
            let l = match self.next_line(deadline, self.timeout) {
                Ok(l) => l,
                Err(e) => {
                    self.owed += 1;
                    return Err(e);
                }
            };
            match parse_reply(&l) {
                Reply::Status(_) => self.owed_long = self.owed_long.saturating_sub(1),
                Reply::Values(v) if v.len() == 1 => {
                    return match v[0] as i64 {
                        3 | 4 => Err(StageError::Controller {
                            code: 515,
                            text: "busy: the controller is still referencing or calibrating".into(),
                        }),
                        _ => {
                            self.owed_long = 0;
                            Ok(())
                        }
                    };
                }
                _ => {}
            }
        }
    }

    /// One request, one reply line.
    pub fn request(&mut self, cmd: &str) -> Result<Reply, StageError> {
        self.resync()?;
        self.send(cmd)?;
        let r = self.next_line(Instant::now() + self.timeout, self.timeout);
        self.owing(r).map(|l| parse_reply(&l))
    }

    /// One request whose reply is several lines, read up to a marker. A first line `!N` with
    /// N ≠ 0 is the controller's refusal.
    pub fn request_lines(&mut self, cmd: &str) -> Result<Vec<String>, StageError> {
        self.resync()?;
        let m = self.marker();
        self.send(cmd)?;
        self.send(&format!("%echo {m}"))?;
        let r = self.lines_to(&m, Instant::now() + self.timeout, self.timeout);
        let lines = self.owing(r)?;
        match lines.first().map(|l| parse_reply(l)) {
            Some(Reply::Status(c)) if c != 0 => Err(code_error(c)),
            _ => Ok(lines),
        }
    }

    /// A long operation answered `!N` only when done, within `long`; its marker may be echoed
    /// before or after the status (a stale marker is dropped wherever it comes).
    pub fn long_command(&mut self, cmd: &str, long: Duration) -> Result<(), StageError> {
        self.resync()?;
        let m = self.marker();
        self.send(cmd)?;
        self.send(&format!("%echo {m}"))?;
        let l = match self.next_line(Instant::now() + long, long) {
            Err(e @ StageError::Timeout(_)) => {
                self.owed_long += 1;
                return Err(e);
            }
            r => r?,
        };
        match parse_reply(&l) {
            Reply::Status(0) => Ok(()),
            Reply::Status(c) => Err(code_error(c)),
            other => Err(StageError::Controller { code: -1, text: format!("unexpected reply to {cmd:?}: {other:?}") }),
        }
    }

    /// Drops whatever is buffered, and the debts with it (at start-up, before the first request).
    pub fn discard_input(&mut self) {
        self.transport.discard_input();
        self.forgive();
    }

    /// A new connection owes nothing.
    fn forgive(&mut self) {
        self.owed = 0;
        self.owed_long = 0;
    }
}
