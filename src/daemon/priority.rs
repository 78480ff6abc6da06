//! Thread priorities: the PLC must get its answer in a millisecond or two while the pipeline
//! keeps both cores busy. The pipeline worker and the capture thread lower their own priority
//! (a higher nice value), which needs no privilege. The Modbus server's thread asks for the
//! real-time FIFO class (`[modbus] realtime_priority`, allowed by `LimitRTPRIO` in the unit):
//! nice values only weigh shares of the CPU, so a woken server thread still waited behind the
//! pipeline's time slice (read p99 4.6–5.9 ms with 64 clients × 100 Hz; 0.8–1.9 ms in the
//! FIFO class, `scripts/daemon_load.sh`). A request is a copy of one register image, so the
//! real-time thread cannot starve the pipeline: `max_clients` bounds the requests, and the
//! kernel's real-time throttling leaves 5 % of each core to the others whatever happens. On a
//! machine with idle cores nothing changes; under load the pipeline yields, and what it then
//! skips shows as dropped frames (registers 37–38), never as a late or wrong Modbus answer.

/// Nice increment of the pipeline worker.
pub const PIPELINE_NICE: i32 = 10;
/// Nice increment of the capture thread (above the pipeline: a frame is cheap to take and the
/// slot must hold the newest one).
pub const CAPTURE_NICE: i32 = 5;
/// Nice increment of the web server's thread (below the pipeline: a viewer must never slow
/// it; the page's pictures are encoded on this thread).
pub const WEB_NICE: i32 = 15;
/// Nice increment of the MQTT connection thread (below the pipeline: its queue is bounded and
/// a late message is better than a slower pipeline).
pub const MQTT_NICE: i32 = 15;
/// Nice increment of the OPC UA server's thread (below the pipeline, like the page).
pub const OPCUA_NICE: i32 = 15;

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

/// Puts the calling thread in the real-time FIFO class at `priority` (1–99). Needs
/// `CAP_SYS_NICE` or an `RLIMIT_RTPRIO` of at least `priority` (systemd: `LimitRTPRIO=`).
#[allow(unsafe_code)]
pub fn make_this_thread_realtime(priority: u8) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: `param` lives across the call, which only reads it; pid 0 is the calling thread.
    let result = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if result == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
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

    #[allow(unsafe_code)]
    fn policy_of_this_thread() -> i32 {
        // SAFETY: a plain query of the calling thread.
        unsafe { libc::sched_getscheduler(0) }
    }

    #[test]
    fn realtime_is_asked_for_the_calling_thread_only() {
        let (asked, policy) = std::thread::spawn(|| {
            let asked = make_this_thread_realtime(1);
            (asked, policy_of_this_thread())
        })
        .join()
        .unwrap();
        match asked {
            // Root or an RTPRIO limit: the thread is in the FIFO class.
            Ok(()) => assert_eq!(policy, libc::SCHED_FIFO),
            // Neither: refused with EPERM, the thread is left as it was.
            Err(e) => {
                assert_eq!(e.raw_os_error(), Some(libc::EPERM), "{e}");
                assert_eq!(policy, libc::SCHED_OTHER);
            }
        }
        assert_eq!(
            policy_of_this_thread(),
            libc::SCHED_OTHER,
            "the caller is untouched"
        );
    }
}
