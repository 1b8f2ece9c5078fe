//! The control thread's mailbox: a request either is carried out and answered, or is never
//! carried out at all.
//!
//! A handler that sends a [`Command`] and stops waiting (its client went away, or the thread was
//! busy for longer than the handler would wait) must not have it carried out later: a move
//! answered 503 and then executed twenty seconds on is a stage that moves when its operator
//! believes it will not. So each command travels in an [`Envelope`] with a [`Claim`] that one of
//! two sides wins, once:
//!
//! - the control thread **takes** it when it reads it ([`Inbox`]), before it acts; from then on
//!   the handler waits for the answer however long the operation takes (the thread always
//!   answers: it ends every operation on a halt, and a panic drops the reply, which is 503);
//! - the handler **withdraws** it when it gives up before that ([`Handle::ask`] after
//!   [`TAKE_WITHIN`], or its future dropped with its connection); the thread then skips it
//!   unread, and the answer says it was not carried out.

use super::command::{Command, CommandError, Reply};
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::time::{Duration, Instant};
use tokio::sync::{Notify, oneshot};

/// How long a handler waits for the control thread to take its request (the thread reads its
/// mailbox every 20 ms when idle and between a run's iterations; only a long acquisition, a
/// noise map or a calibration keeps it away this long).
pub const TAKE_WITHIN: Duration = Duration::from_secs(10);

const PENDING: u8 = 0;
const TAKEN: u8 = 1;
const WITHDRAWN: u8 = 2;

/// Who won a request: the thread (taken) or its sender (withdrawn).
#[derive(Default)]
pub struct Claim {
    state: AtomicU8,
    taken: Notify,
}

impl Claim {
    /// The thread's side: true if the request is now the thread's to carry out.
    fn take(&self) -> bool {
        let won = self.state.compare_exchange(PENDING, TAKEN, Ordering::AcqRel, Ordering::Acquire).is_ok();
        if won {
            self.taken.notify_one();
        }
        won
    }
    /// The sender's side: true if the request will never be carried out.
    fn withdraw(&self) -> bool {
        self.state.compare_exchange(PENDING, WITHDRAWN, Ordering::AcqRel, Ordering::Acquire).is_ok()
            || self.state.load(Ordering::Acquire) == WITHDRAWN
    }
}

/// A command and its claim.
pub struct Envelope {
    claim: Arc<Claim>,
    cmd: Command,
}

/// Withdraws a request whose handler is dropped before the thread took it.
struct WithdrawOnDrop(Arc<Claim>);
impl Drop for WithdrawOnDrop {
    fn drop(&mut self) {
        self.0.withdraw();
    }
}

/// Why a request got no answer from the thread.
#[derive(Debug, Clone, PartialEq)]
pub enum AskError {
    /// The thread refused or failed it.
    Refused(CommandError),
    /// The thread has ended (shutdown).
    Gone,
    /// The thread did not take it within the wait; it was withdrawn and will not be carried out.
    NotTaken(Duration),
    /// The thread took it and dropped the answer (an internal error; the stage was stopped).
    Dropped,
}

/// The sending side, one per server, cheap to clone.
#[derive(Clone)]
pub struct Handle {
    tx: Sender<Envelope>,
}

/// The thread's side: reads the commands its senders still wait for.
pub struct Inbox {
    rx: Receiver<Envelope>,
}

pub fn channel() -> (Handle, Inbox) {
    let (tx, rx) = mpsc::channel();
    (Handle { tx }, Inbox { rx })
}

impl Handle {
    /// A command no one waits for (shutdown). False if the thread has ended.
    pub fn tell(&self, cmd: Command) -> bool {
        self.tx.send(Envelope { claim: Arc::default(), cmd }).is_ok()
    }

    /// Sends the command `make` builds around its reply; waits at most `take_within` for the
    /// thread to take it, then for its answer, however long.
    pub async fn ask<T>(&self, take_within: Duration, make: impl FnOnce(Reply<T>) -> Command) -> Result<T, AskError> {
        let (tx, rx) = oneshot::channel();
        let claim = Arc::new(Claim::default());
        let _withdraw_if_dropped = WithdrawOnDrop(claim.clone());
        self.tx.send(Envelope { claim: claim.clone(), cmd: make(tx) }).map_err(|_| AskError::Gone)?;
        tokio::select! {
            _ = claim.taken.notified() => {}
            _ = tokio::time::sleep(take_within) => {
                if claim.withdraw() {
                    return Err(AskError::NotTaken(take_within));
                }
                // Taken just now: its fate is the answer's.
            }
        }
        match rx.await {
            Ok(r) => r.map_err(AskError::Refused),
            Err(_) => Err(AskError::Dropped),
        }
    }
}

impl Inbox {
    /// The next command still waited for, within `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Command, RecvTimeoutError> {
        let deadline = Instant::now() + timeout;
        loop {
            let env = self.rx.recv_timeout(deadline.saturating_duration_since(Instant::now()))?;
            if env.claim.take() {
                return Ok(env.cmd);
            }
        }
    }

    /// The next command still waited for, if one is there now.
    pub fn try_recv(&self) -> Result<Command, TryRecvError> {
        loop {
            let env = self.rx.try_recv()?;
            if env.claim.take() {
                return Ok(env.cmd);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stop(id: i64) -> impl FnOnce(Reply<()>) -> Command {
        move |reply| Command::StopRun { id, reply }
    }

    fn rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap()
    }

    /// A request the thread did not read within the wait is withdrawn: the sender hears so,
    /// and the thread, reading later, never sees it.
    #[test]
    fn a_request_not_taken_in_time_is_never_carried_out() {
        let (h, inbox) = channel();
        let r = rt().block_on(h.ask(Duration::from_millis(30), stop(1)));
        assert_eq!(r, Err(AskError::NotTaken(Duration::from_millis(30))));
        assert!(matches!(inbox.try_recv(), Err(TryRecvError::Empty)), "the withdrawn request is skipped");
    }

    /// A request whose sender is dropped before the thread reads it (its client went away) is
    /// skipped too.
    #[test]
    fn a_request_whose_sender_went_away_is_skipped() {
        let (h, inbox) = channel();
        rt().block_on(async {
            let _ = tokio::time::timeout(Duration::from_millis(20), h.ask(Duration::from_secs(60), stop(2))).await;
        });
        assert!(matches!(inbox.recv_timeout(Duration::from_millis(20)), Err(RecvTimeoutError::Timeout)));
    }

    /// Once taken, the sender waits past its take deadline for the answer: the answer it gives
    /// is the one the thread sent (no 503 for something that happened).
    #[test]
    fn a_taken_request_is_answered_however_long_it_takes() {
        let (h, inbox) = channel();
        let thread = std::thread::spawn(move || {
            let Ok(Command::StopRun { id, reply }) = inbox.recv_timeout(Duration::from_secs(5)) else { panic!() };
            std::thread::sleep(Duration::from_millis(200));
            reply.send(Err(CommandError::NotFound(format!("run {id}")))).unwrap();
        });
        let r = rt().block_on(h.ask(Duration::from_millis(50), stop(3)));
        assert_eq!(r, Err(AskError::Refused(CommandError::NotFound("run 3".into()))));
        thread.join().unwrap();
    }

    /// Between the two sides exactly one wins, however they interleave.
    #[test]
    fn exactly_one_side_wins_a_claim() {
        for _ in 0..2000 {
            let c = Arc::new(Claim::default());
            let c2 = c.clone();
            let t = std::thread::spawn(move || c2.take());
            let withdrawn = c.withdraw();
            let taken = t.join().unwrap();
            assert!(taken != withdrawn, "taken {taken}, withdrawn {withdrawn}");
        }
    }
}
