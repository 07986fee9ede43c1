//! Keeping two busy threads on two cores: the calling thread pinned to the
//! CPU it runs on, a second thread to another CPU the process may use, for
//! as long as the pair works together (a burst of rings,
//! `method::track::burst`).
//!
//! Left to itself, the scheduler wakes a thread on the core of the thread
//! that woke it and is slow to move it off again (it counts the thread's
//! cache as hot): two threads that hand work to each other every half
//! millisecond end up sharing one core while the other idles. Pinning is
//! for Linux, where that was measured; elsewhere nothing is pinned.

/// The calling thread pinned to one CPU; dropping it gives the thread back
/// the CPUs it was allowed before.
#[derive(Debug)]
pub struct Pinned {
    #[cfg(target_os = "linux")]
    before: libc::cpu_set_t,
}

impl Drop for Pinned {
    fn drop(&mut self) {
        #[cfg(target_os = "linux")]
        // SAFETY: `before` is a whole `cpu_set_t` that `sched_getaffinity`
        // filled; pid 0 is the calling thread. A failure leaves the thread
        // pinned, which costs speed, never correctness.
        unsafe {
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.before);
        }
    }
}

/// The CPU the calling thread runs on and another CPU it is allowed: one
/// for it, one for a second thread, each pinned with [`pin_to`]; `None`
/// where the thread may use one CPU only, or off Linux. (A thread inherits
/// its parent's affinity: pin the parent only after the second thread is
/// spawned, or the second one starts queued behind it.)
pub fn cpu_pair() -> Option<(usize, usize)> {
    #[cfg(target_os = "linux")]
    {
        let allowed = allowed()?;
        // SAFETY: `sched_getcpu` takes no argument; it returns -1 on error.
        let here = usize::try_from(unsafe { libc::sched_getcpu() }).ok()?;
        let other = (0..libc::CPU_SETSIZE as usize)
            // SAFETY: `cpu` is below CPU_SETSIZE, inside the set.
            .find(|&cpu| cpu != here && unsafe { libc::CPU_ISSET(cpu, &allowed) })?;
        Some((here, other))
    }
    #[cfg(not(target_os = "linux"))]
    None
}

/// Pins the calling thread to `cpu`; `None` (nothing changed) where that
/// is refused.
pub fn pin_to(cpu: usize) -> Option<Pinned> {
    #[cfg(target_os = "linux")]
    {
        if cpu >= libc::CPU_SETSIZE as usize {
            return None;
        }
        let before = allowed()?;
        // SAFETY: an all-zero `cpu_set_t` is the empty set; `cpu` is below
        // CPU_SETSIZE; pid 0 is the calling thread.
        let done = unsafe {
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut one);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &one)
        };
        (done == 0).then_some(Pinned { before })
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = cpu;
        None
    }
}

/// The CPUs the calling thread may run on.
#[cfg(target_os = "linux")]
fn allowed() -> Option<libc::cpu_set_t> {
    // SAFETY: an all-zero `cpu_set_t` is a valid empty set for the call to
    // fill; pid 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let got = libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set);
        (got == 0).then_some(set)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pinned, a thread runs on its CPU only; dropped, it may run where it
    /// could before.
    #[test]
    #[cfg(target_os = "linux")]
    fn a_pin_holds_the_thread_and_gives_it_back() {
        let before = allowed().expect("affinity readable");
        let count = |s: &libc::cpu_set_t| unsafe { libc::CPU_COUNT(s) };
        std::thread::spawn(move || {
            let Some((here, other)) = cpu_pair() else {
                // a single CPU: nothing to pin
                assert_eq!(count(&before), 1);
                return;
            };
            assert_ne!(here, other);
            let pinned = pin_to(here).expect("the CPU it runs on");
            let now = allowed().expect("affinity readable");
            assert_eq!(count(&now), 1);
            // SAFETY: `other` is below CPU_SETSIZE (cpu_pair found it there)
            assert!(unsafe { libc::CPU_ISSET(other, &before) });
            assert!(!unsafe { libc::CPU_ISSET(other, &now) });
            drop(pinned);
            assert_eq!(
                count(&allowed().expect("affinity readable")),
                count(&before)
            );
            let second = pin_to(other).expect("an allowed CPU");
            // SAFETY: as above
            assert!(unsafe { libc::sched_getcpu() } == other as i32);
            drop(second);
        })
        .join()
        .expect("the pinned thread");
    }
}
