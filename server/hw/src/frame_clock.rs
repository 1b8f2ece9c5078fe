//! When a paced camera exposes and delivers its frames: the schedule the simulated camera keeps,
//! apart from what it renders, so that it can be tested on its own.
//!
//! A frame is exposed for `exposure` E, then read out for `readout` R, and is in the caller's
//! hands at start + E + R. Two ways to start an exposure, as real cameras have:
//! - [`Trigger::Software`]: a grab triggers the exposure (GenICam's `TriggerSoftware`), no
//!   sooner than one frame period after the last trigger. A frame never predates its grab.
//! - [`Trigger::FreeRunning`]: the sensor exposes frame k at epoch + k T (T = 1 / fps) from the
//!   first grab on, whether anyone grabs or not, into a queue of `buffers` frames (V4L2's and
//!   Aravis's buffer queues): a frame that arrives with the queue full is dropped, and a grab
//!   takes the oldest queued frame. After a long move the queue holds frames exposed during the
//!   move: stale frames, unless [`FrameClock::discard_before`] drops them.
//!
//! [`FrameClock::discard_before`] t: no frame whose exposure began before t is delivered from
//! then on (queued ones are dropped, later arrivals exposed in part before t are skipped).

use crate::camera::Exposure;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// How a paced camera starts its exposures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trigger {
    Software,
    FreeRunning { buffers: usize },
}

/// Exposure, readout and trigger of a paced camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameTiming {
    pub exposure: Duration,
    pub readout: Duration,
    pub trigger: Trigger,
}

impl FrameTiming {
    /// A machine-vision camera's order of magnitude: 10 ms of exposure, 15 ms of readout and
    /// transfer, triggered by software.
    pub const DEFAULT: FrameTiming = FrameTiming {
        exposure: Duration::from_millis(10),
        readout: Duration::from_millis(15),
        trigger: Trigger::Software,
    };
}

impl Default for FrameTiming {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// The next frame's exposure and when it is delivered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Planned {
    pub exposure: Exposure,
    pub delivered: Instant,
}

/// Free-running: when frame k's exposure starts.
fn exposure_start(epoch: Instant, period: Duration, k: u64) -> Instant {
    epoch + period.mul_f64(k as f64)
}

/// The schedule (see the module doc).
#[derive(Clone, Debug)]
pub struct FrameClock {
    timing: FrameTiming,
    period: Duration,
    /// Software: the last trigger. Free-running: the first frame's exposure start.
    last_trigger: Option<Instant>,
    epoch: Option<Instant>,
    /// Free-running: the frames queued (their indices), and the last index whose arrival was
    /// handled.
    queue: VecDeque<u64>,
    handled: Option<u64>,
    not_before: Option<Instant>,
}

impl FrameClock {
    pub fn new(timing: FrameTiming, fps: f64) -> Self {
        FrameClock {
            timing,
            period: Duration::from_secs_f64(1.0 / fps.max(1e-3)),
            last_trigger: None,
            epoch: None,
            queue: VecDeque::new(),
            handled: None,
            not_before: None,
        }
    }

    pub fn timing(&self) -> &FrameTiming {
        &self.timing
    }

    fn frame(&self, epoch: Instant, k: u64) -> Planned {
        let start = exposure_start(epoch, self.period, k);
        let end = start + self.timing.exposure;
        Planned { exposure: Exposure { start, end }, delivered: end + self.timing.readout }
    }

    fn fresh(&self, p: &Planned) -> bool {
        self.not_before.is_none_or(|t| p.exposure.start >= t)
    }

    /// The frame a grab at `now` gets; the caller waits until its `delivered`.
    pub fn next(&mut self, now: Instant) -> Planned {
        match self.timing.trigger {
            Trigger::Software => {
                let mut start = now;
                if let Some(t) = self.last_trigger {
                    start = start.max(t + self.period);
                }
                self.last_trigger = Some(start);
                let end = start + self.timing.exposure;
                Planned { exposure: Exposure { start, end }, delivered: end + self.timing.readout }
            }
            Trigger::FreeRunning { buffers } => {
                let epoch = *self.epoch.get_or_insert(now);
                // The arrivals since the last grab, into the queue while it has room.
                let mut k = self.handled.map_or(0, |h| h + 1);
                loop {
                    let p = self.frame(epoch, k);
                    if p.delivered > now {
                        break;
                    }
                    if self.fresh(&p) && self.queue.len() < buffers.max(1) {
                        self.queue.push_back(k);
                    }
                    self.handled = Some(k);
                    k += 1;
                }
                if let Some(q) = self.queue.pop_front() {
                    return self.frame(epoch, q);
                }
                // Nothing queued: the next fresh frame to arrive.
                loop {
                    let p = self.frame(epoch, k);
                    self.handled = Some(k);
                    if self.fresh(&p) {
                        return p;
                    }
                    k += 1;
                }
            }
        }
    }

    /// Delivers no frame exposed (in part) before `t` from now on.
    pub fn discard_before(&mut self, t: Instant) {
        self.not_before = Some(self.not_before.map_or(t, |n| n.max(t)));
        if let Some(epoch) = self.epoch {
            let period = self.period;
            self.queue.retain(|&k| exposure_start(epoch, period, k) >= t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    fn timing(trigger: Trigger) -> FrameTiming {
        FrameTiming { exposure: 10 * MS, readout: 15 * MS, trigger }
    }

    /// A software trigger exposes at the grab, no sooner than a period after the last one,
    /// and delivers after exposure and readout.
    #[test]
    fn a_software_trigger_exposes_at_the_grab_one_period_apart() {
        let t0 = Instant::now();
        let mut c = FrameClock::new(timing(Trigger::Software), 25.0);
        let a = c.next(t0);
        assert_eq!(a.exposure, Exposure { start: t0, end: t0 + 10 * MS });
        assert_eq!(a.delivered, t0 + 25 * MS);
        let b = c.next(a.delivered);
        assert_eq!(b.exposure.start, t0 + 40 * MS, "a period after the last trigger");
        let later = t0 + 500 * MS;
        assert_eq!(c.next(later).exposure.start, later, "a late grab triggers at once");
    }

    /// A free-running camera's queue, read after a long pause, holds the oldest frames (its
    /// buffers filled, the rest dropped): stale by the whole pause. discard_before drops them and
    /// skips a frame whose exposure straddles the instant.
    #[test]
    fn a_free_running_queue_holds_stale_frames_until_discarded() {
        let t0 = Instant::now();
        let mut c = FrameClock::new(timing(Trigger::FreeRunning { buffers: 4 }), 25.0);
        let first = c.next(t0);
        assert_eq!(first.exposure.start, t0);
        // 300 ms later: frames 1.. arrived every 40 ms; four are queued, the oldest first.
        let late = t0 + 300 * MS;
        let stale = c.next(late);
        assert_eq!(stale.exposure.start, t0 + 40 * MS, "the oldest queued frame, 260 ms old");
        assert!(stale.delivered <= late);
        // The stage settled at 305 ms: frames exposed from 320 ms on only.
        let settled = t0 + 305 * MS;
        c.discard_before(settled);
        let fresh = c.next(settled);
        assert_eq!(fresh.exposure.start, t0 + 320 * MS);
        assert!(fresh.exposure.start >= settled && fresh.delivered > settled);
        let next = c.next(fresh.delivered);
        assert_eq!(next.exposure.start, t0 + 360 * MS, "then every frame in turn");
    }

    /// Without discard_before, every queued frame is delivered in order, none newer skipped
    /// while the queue has room.
    #[test]
    fn a_free_running_camera_read_in_time_loses_no_frame() {
        let t0 = Instant::now();
        let mut c = FrameClock::new(timing(Trigger::FreeRunning { buffers: 2 }), 50.0);
        let mut now = t0;
        for k in 0..20u32 {
            let p = c.next(now);
            assert_eq!(p.exposure.start, t0 + 20 * MS * k);
            now = p.delivered.max(now);
        }
    }
}
