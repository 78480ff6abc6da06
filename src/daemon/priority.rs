//! Thread priorities: the PLC must get its answer in a millisecond or two while the pipeline
//! keeps both cores busy. The Modbus server and the heartbeat keep the process's priority; the
//! pipeline worker and the capture thread lower their own (a higher nice value), which needs no
//! privilege, so the scheduler runs a waiting Modbus request ahead of pose estimation. On a
//! machine with idle cores nothing changes; under load the pipeline yields, and what it then
//! skips shows as dropped frames (registers 37–38), never as a late or wrong Modbus answer.

/// Nice increment of the pipeline worker.
pub const PIPELINE_NICE: i32 = 10;
/// Nice increment of the capture thread (above the pipeline: a frame is cheap to take and the
/// slot must hold the newest one).
pub const CAPTURE_NICE: i32 = 5;

/// Raises the calling thread's nice value by `increment` (Linux: nice is per thread). A
/// failure is logged and ignored: the daemon runs, only with equal priorities.
#[allow(unsafe_code)]
pub fn lower_this_thread(increment: i32) {
    // SAFETY: gettid and setpriority take plain integers and touch no memory of ours.
    let result = unsafe {
        let tid = libc::gettid();
        let now = libc::getpriority(libc::PRIO_PROCESS, tid as libc::id_t);
        libc::setpriority(
            libc::PRIO_PROCESS,
            tid as libc::id_t,
            (now + increment).min(19),
        )
    };
    if result != 0 {
        tracing::warn!(
            "cannot lower the priority of thread {:?}: {}",
            std::thread::current().name(),
            std::io::Error::last_os_error()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[allow(unsafe_code)]
    fn nice_of_this_thread() -> i32 {
        // SAFETY: as above.
        unsafe { libc::getpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t) }
    }

    #[test]
    fn lowers_only_the_calling_thread() {
        let before = nice_of_this_thread();
        let inside = std::thread::spawn(|| {
            let start = nice_of_this_thread();
            lower_this_thread(PIPELINE_NICE);
            nice_of_this_thread() - start
        })
        .join()
        .unwrap();
        assert_eq!(inside, PIPELINE_NICE.min(19 - before));
        assert_eq!(
            nice_of_this_thread(),
            before,
            "the caller's thread is untouched"
        );
    }
}
