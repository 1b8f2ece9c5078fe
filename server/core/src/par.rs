//! Both cores (or all of them) on one image, without allocating and without changing a result:
//! an image's rows are cut into [`BANDS`] fixed bands, a persistent pool of worker threads and
//! the caller work through the bands, and the caller combines per-band partial results in band
//! order. The bands do not depend on the machine's core count, so every sum is added in the same
//! order on any machine: a result is bit-identical with 1 thread or 16.
//!
//! The pool is process-wide, started on first use with one worker fewer than the machine's
//! cores (none on one core). A call while another thread's call is running does its bands
//! itself, so concurrent servos (a study's trials on several threads) share the cores without
//! waiting for each other. A band that panics re-raises the panic in the caller.

use std::ops::Range;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, OnceLock};

/// How many bands an image is cut into (whatever the number of cores).
pub const BANDS: usize = 8;

/// How many times an idle worker polls for the next job before it sleeps (tens of µs).
const SPIN: usize = 20_000;

/// The rows of band `b` of `rows` (the last bands take the remainder, one row each).
pub fn band(rows: Range<usize>, b: usize) -> Range<usize> {
    let n = rows.end.saturating_sub(rows.start);
    let (q, r) = (n / BANDS, n % BANDS);
    let start = rows.start + b * q + b.min(r);
    start..start + q + usize::from(b < r)
}

type Job = dyn Fn(usize) + Sync;

/// A job as the workers see it: pointers into the caller's stack frame, valid until the caller
/// has seen every band finished and every worker out of the job (see [`for_each_band`]).
#[derive(Clone, Copy)]
struct Ptrs {
    job: *const Job,
    next: *const AtomicUsize,
    finished: *const AtomicUsize,
    panicked: *const AtomicBool,
}
// SAFETY: the pointees are Sync and outlive every use (the caller waits for the workers).
unsafe impl Send for Ptrs {}

#[derive(Default)]
struct Slot {
    job: Option<Ptrs>,
    epoch: u64,
    /// Workers inside the current job.
    inside: usize,
}

struct Pool {
    slot: Mutex<Slot>,
    start: Condvar,
    done: Condvar,
    /// Held by the one caller using the workers; others run their bands inline.
    caller: Mutex<()>,
    /// The slot's epoch, readable without the lock (for the workers' spin).
    epoch: std::sync::atomic::AtomicU64,
    workers: usize,
}

fn claim(p: &Ptrs) {
    // SAFETY: see `Ptrs`.
    let (job, next, finished, panicked) = unsafe { (&*p.job, &*p.next, &*p.finished, &*p.panicked) };
    loop {
        let b = next.fetch_add(1, Ordering::AcqRel);
        if b >= BANDS {
            return;
        }
        if catch_unwind(AssertUnwindSafe(|| job(b))).is_err() {
            panicked.store(true, Ordering::Release);
        }
        finished.fetch_add(1, Ordering::AcqRel);
    }
}

fn worker(pool: &'static Pool) {
    let mut seen = 0;
    loop {
        // A servo iteration hands out several jobs in a row: spin a little for the next one
        // before sleeping (a wake-up through the kernel costs more than the spin).
        for _ in 0..SPIN {
            if pool.epoch.load(Ordering::Acquire) != seen {
                break;
            }
            std::hint::spin_loop();
        }
        let ptrs = {
            let mut s = pool.slot.lock().unwrap_or_else(|p| p.into_inner());
            while s.job.is_none() || s.epoch == seen {
                s = pool.start.wait(s).unwrap_or_else(|p| p.into_inner());
            }
            seen = s.epoch;
            s.inside += 1;
            s.job.expect("checked above")
        };
        claim(&ptrs);
        let mut s = pool.slot.lock().unwrap_or_else(|p| p.into_inner());
        s.inside -= 1;
        pool.done.notify_all();
    }
}

fn pool() -> &'static Pool {
    static POOL: OnceLock<&'static Pool> = OnceLock::new();
    POOL.get_or_init(|| {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let workers = cores.min(BANDS) - 1;
        let pool: &'static Pool = Box::leak(Box::new(Pool {
            slot: Mutex::new(Slot::default()),
            start: Condvar::new(),
            done: Condvar::new(),
            caller: Mutex::new(()),
            epoch: std::sync::atomic::AtomicU64::new(0),
            workers,
        }));
        for i in 0..workers {
            std::thread::Builder::new()
                .name(format!("photoservo-par-{i}"))
                .spawn(move || worker(pool))
                .expect("spawn a worker thread");
        }
        pool
    })
}

thread_local! {
    static ALONE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with every band of this thread's parallel operations run on this thread alone, in
/// band order: what a one-core machine does (to check that results do not depend on it).
pub fn on_one_thread<R>(f: impl FnOnce() -> R) -> R {
    /// Restores the caller's mode however `f` ends, a panic included (else the thread would
    /// run alone for the rest of its life).
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            ALONE.with(|a| a.set(self.0));
        }
    }
    let _restore = Restore(ALONE.with(|a| a.replace(true)));
    f()
}

/// Runs `f(b)` for every band b in 0..[`BANDS`], on the pool's workers and the calling thread,
/// and returns when all have run. No allocation.
pub fn for_each_band(f: &(dyn Fn(usize) + Sync)) {
    let pool = pool();
    let alone = ALONE.with(|a| a.get());
    let guard = if pool.workers == 0 || alone { None } else { pool.caller.try_lock().ok() };
    let Some(_guard) = guard else {
        (0..BANDS).for_each(f);
        return;
    };
    let (next, finished, panicked) = (AtomicUsize::new(0), AtomicUsize::new(0), AtomicBool::new(false));
    // SAFETY: the lifetime is erased for the workers; this function does not return before
    // every band has finished and no worker is inside the job, and then clears it.
    let job: *const Job = unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), &'static Job>(f) };
    let ptrs = Ptrs { job, next: &next, finished: &finished, panicked: &panicked };
    {
        let mut s = pool.slot.lock().unwrap_or_else(|p| p.into_inner());
        s.job = Some(ptrs);
        s.epoch += 1;
        pool.epoch.store(s.epoch, Ordering::Release);
        pool.start.notify_all();
    }
    claim(&ptrs);
    let mut s = pool.slot.lock().unwrap_or_else(|p| p.into_inner());
    while finished.load(Ordering::Acquire) < BANDS || s.inside > 0 {
        s = pool.done.wait(s).unwrap_or_else(|p| p.into_inner());
    }
    s.job = None;
    drop(s);
    if panicked.load(Ordering::Acquire) {
        panic!("a band of a parallel image operation panicked");
    }
}

/// `f(rows)` on the rows of every band of `rows`, in parallel; the results in band order (for
/// the caller to add in that order, so that a sum does not depend on the core count).
pub fn map_bands<R: Send + Default>(rows: Range<usize>, f: &(dyn Fn(Range<usize>) -> R + Sync)) -> [R; BANDS] {
    let out: [Mutex<R>; BANDS] = std::array::from_fn(|_| Mutex::new(R::default()));
    for_each_band(&|b| {
        let r = f(band(rows.clone(), b));
        *out[b].lock().unwrap_or_else(|p| p.into_inner()) = r;
    });
    out.map(|m| m.into_inner().unwrap_or_else(|p| p.into_inner()))
}

/// What [`for_each_band_mut`] runs on each band: (band, its rows, its rows' data).
pub type BandMut<'a, T> = dyn Fn(usize, Range<usize>, &mut [T]) + Sync + 'a;

/// Cuts `data` (rows of `width`) into the bands of `0..height` and runs `f(band, rows, chunk)`
/// on each, in parallel: each band writes only its own rows.
pub fn for_each_band_mut<T: Send>(data: &mut [T], width: usize, height: usize, f: &BandMut<'_, T>) {
    let mut rest = data;
    let chunks: [Mutex<Option<&mut [T]>>; BANDS] = std::array::from_fn(|b| {
        let rows = band(0..height, b);
        let (mine, tail) = std::mem::take(&mut rest).split_at_mut(rows.len() * width);
        rest = tail;
        Mutex::new(Some(mine))
    });
    for_each_band(&|b| {
        if let Some(c) = chunks[b].lock().unwrap_or_else(|p| p.into_inner()).take() {
            f(b, band(0..height, b), c);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A panic inside `on_one_thread` leaves the thread as it was: its next band loop may use
    /// the pool again.
    #[test]
    fn on_one_thread_is_restored_after_a_panic() {
        let alone = || ALONE.with(|a| a.get());
        assert!(!alone());
        let r = std::panic::catch_unwind(|| on_one_thread(|| panic!("inside")));
        assert!(r.is_err());
        assert!(!alone(), "the thread still runs alone after the panic");
        on_one_thread(|| assert!(alone()));
    }

    #[test]
    fn bands_cover_the_rows_once_in_order() {
        for n in [0usize, 1, 7, 8, 9, 100, 511, 512, 2048] {
            let mut next = 3;
            for b in 0..BANDS {
                let r = band(3..3 + n, b);
                assert_eq!(r.start, next, "n = {n}");
                next = r.end;
            }
            assert_eq!(next, 3 + n);
        }
    }

    /// Every band runs once, from any number of callers at once, and a sum combined in band
    /// order is the same every time.
    #[test]
    fn every_band_runs_once_and_results_do_not_depend_on_timing() {
        let callers: Vec<_> = (0..4)
            .map(|_| {
                std::thread::spawn(|| {
                    for _ in 0..200 {
                        let hits: [AtomicUsize; BANDS] = std::array::from_fn(|_| AtomicUsize::new(0));
                        for_each_band(&|b| {
                            hits[b].fetch_add(1, Ordering::Relaxed);
                        });
                        assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1));
                    }
                })
            })
            .collect();
        for c in callers {
            c.join().unwrap();
        }
        let mut data = vec![0u32; 37 * 5];
        for_each_band_mut(&mut data, 5, 37, &|_, rows, chunk| {
            for (k, v) in chunk.iter_mut().enumerate() {
                *v = (rows.start * 5 + k) as u32;
            }
        });
        assert!(data.iter().enumerate().all(|(i, &v)| v == i as u32));
    }

    #[test]
    fn a_panicking_band_panics_in_the_caller_and_the_pool_goes_on() {
        let r = std::panic::catch_unwind(|| {
            for_each_band(&|b| {
                if b == 5 {
                    panic!("band 5");
                }
            })
        });
        assert!(r.is_err());
        let n = AtomicUsize::new(0);
        for_each_band(&|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), BANDS);
    }
}
