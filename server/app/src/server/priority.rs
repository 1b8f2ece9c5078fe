//! Thread priorities: the control thread first.

/// Lowers the calling thread's scheduling priority (nice +10, which needs no privilege; on
/// Linux nice is per thread): HTTP, WebSocket streaming, PNG encoding and the store yield the
/// CPU to the control thread, which keeps the default, so that watchers cannot slow the loop.
pub fn yield_to_the_loop() {
    #[cfg(target_os = "linux")]
    // SAFETY: plain system calls on the calling thread's own id.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 10);
    }
}
