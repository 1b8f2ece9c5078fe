//! The control thread: the one owner of the stage and the camera.
//!
//! An actor: handlers hold a [`Control`], a typed handle with one async method per command,
//! which sends the [`Command`] through the [`mailbox`] and awaits its answer; the thread owns
//! the devices and the lab's belief and answers each command once. It runs at most one servo
//! run at a time, inside itself; during a run it keeps reading commands
//! between iterations and while the stage settles: `stop` ends the run after the current step,
//! anything that would touch the devices gets `Busy`.
//!
//! A halt does not queue here: the handler stops the stage itself through the
//! [`HaltLatch`](photoservo_hw::halt::HaltLatch). The thread's stage and camera are
//! [`Guarded`](photoservo_hw::halt::Guarded), and each command carries the halt epoch of its
//! request, so that whatever the thread is doing (a capture, a noise map, a settle wait, a run,
//! a command that was queued before the halt) ends at its next device call, answered
//! [`CommandError::Halted`] or recorded "halted by the operator".
//! It publishes the state on a watch channel, hands images to the encoder thread, and sends
//! every iteration to the store thread, which records it before it is streamed.
//!
//! Its modules, each using only those listed before it:
//!
//! - [`command`]: the commands with their payloads (a move, an acquisition, a target capture, a
//!   plan) and typed answers, their refusals, and the busy answers a command gets during a run
//!   or a plan;
//! - [`mailbox`]: the channel, where each request is either taken by the thread and answered or
//!   withdrawn by its sender and never carried out;
//! - [`handle`]: [`Control`], the handlers' side;
//! - [`thread`]: the thread, what it owns, its command loop and its one dispatch; the modules
//!   below carry the commands out, each an `impl Thread` block:
//! - [`devices`]: device operations on request (move, capture the desired image, noise map);
//! - [`training`]: a run's servo, a pca feature's basis learned in the lab first;
//! - [`run`]: the run state machine, from the request to the recorded end;
//! - [`publish`]: what the thread publishes while idle (the stage's pose and motion, the live
//!   view);
//! - [`targets`]: stored targets (capture, delete, load for a run);
//! - [`plan`]: plans, a series of target visits and moves run here step by step;
//! - this file only names them.
//!
//! The states (run, plan) are `protocol::RunState` and `protocol::PlanState`.

mod command;
mod devices;
mod handle;
pub mod mailbox;
pub mod plan;
pub mod publish;
mod run;
pub mod targets;
#[cfg(test)]
mod tests;
mod thread;
mod training;

pub use command::{Acquisition, Action, Command, CommandError, DeviceOp, MoveOrder, Plan, Reply, Step, TargetCapture};
pub use handle::Control;
pub use thread::{ControlParts, spawn};
