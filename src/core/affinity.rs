//! Keeping two busy threads off each other's core: the calling thread
//! pinned to the CPU it runs on, a second thread to every other CPU the
//! calling thread may use, for as long as the pair works together (a
//! burst of rings, `method::track::burst`).
//!
//! Left to itself, the scheduler wakes a thread on the core of the thread
//! that woke it and is slow to move it off again (it counts the thread's
//! cache as hot): two threads that hand work to each other every half
//! millisecond end up sharing one core while another idles. Pinning is
//! for Linux, where that was measured; elsewhere nothing is pinned.

/// The calling thread pinned; dropping it gives the thread back the CPUs
/// it was allowed before.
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

/// The CPU the calling thread runs on, where it may use another one too:
/// the CPU to pin it to ([`pin_to`]) and to keep a second thread off
/// ([`pin_away_from`]). `None` where the thread may use one CPU only,
/// where the system does not say, or off Linux. (A thread inherits its
/// parent's affinity, and may start queued on its parent's core: pin the
/// parent only once the second thread has pinned itself away, or the
/// second one waits behind it for the parent's time slice.)
pub fn shared_cpu() -> Option<usize> {
    #[cfg(target_os = "linux")]
    {
        let allowed = allowed()?;
        // SAFETY: `sched_getcpu` takes no argument; it returns -1 on error.
        let here = usize::try_from(unsafe { libc::sched_getcpu() }).ok()?;
        // SAFETY: `allowed` is a filled `cpu_set_t`.
        let count = unsafe { libc::CPU_COUNT(&allowed) };
        (count >= 2).then_some(here)
    }
    #[cfg(not(target_os = "linux"))]
    None
}

/// Pins the calling thread to `cpu`; `None` (nothing changed) where that
/// is refused.
pub fn pin_to(cpu: usize) -> Option<Pinned> {
    pin_with(|set| {
        #[cfg(target_os = "linux")]
        {
            // SAFETY: an all-zero `cpu_set_t` is the empty set; `cpu` is
            // checked below CPU_SETSIZE.
            unsafe {
                *set = std::mem::zeroed();
                if cpu < libc::CPU_SETSIZE as usize {
                    libc::CPU_SET(cpu, set);
                }
            }
        }
        #[cfg(not(target_os = "linux"))]
        let _ = (set, cpu);
    })
}

/// Pins the calling thread to every CPU it may use but `cpu`; `None`
/// (nothing changed) where that leaves none or is refused.
pub fn pin_away_from(cpu: usize) -> Option<Pinned> {
    pin_with(|set| {
        #[cfg(target_os = "linux")]
        if cpu < libc::CPU_SETSIZE as usize {
            // SAFETY: `set` is a filled `cpu_set_t`; `cpu` is below
            // CPU_SETSIZE.
            unsafe { libc::CPU_CLR(cpu, set) };
        }
        #[cfg(not(target_os = "linux"))]
        let _ = (set, cpu);
    })
}

/// The set of CPUs the calling thread may use, changed by `change`, made
/// its affinity; `None` where the set comes out empty or the call fails.
#[cfg(target_os = "linux")]
fn pin_with(change: impl FnOnce(&mut libc::cpu_set_t)) -> Option<Pinned> {
    let before = allowed()?;
    let mut set = before;
    change(&mut set);
    // SAFETY: `set` is a whole `cpu_set_t`; pid 0 is the calling thread.
    let done = unsafe {
        libc::CPU_COUNT(&set) > 0
            && libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    };
    done.then_some(Pinned { before })
}

#[cfg(not(target_os = "linux"))]
fn pin_with(change: impl FnOnce(&mut ())) -> Option<Pinned> {
    change(&mut ());
    None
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

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    fn count(set: &libc::cpu_set_t) -> i32 {
        // SAFETY: `set` is a filled `cpu_set_t`.
        unsafe { libc::CPU_COUNT(set) }
    }

    fn has(set: &libc::cpu_set_t, cpu: usize) -> bool {
        // SAFETY: `cpu` comes from `sched_getcpu`, below CPU_SETSIZE.
        unsafe { libc::CPU_ISSET(cpu, set) }
    }

    /// Pinned, a thread runs on its CPU only; pinned away from it, on the
    /// others only; each pin dropped, it may run where it could before.
    /// (Where the system refuses to pin, the test says so and stops.)
    #[test]
    fn a_pin_holds_the_thread_and_gives_it_back() {
        std::thread::spawn(|| {
            let before = allowed().expect("affinity readable");
            let Some(here) = shared_cpu() else {
                eprintln!("one CPU, or none said: nothing to pin");
                return;
            };
            assert!(count(&before) >= 2 && has(&before, here));
            let Some(pinned) = pin_to(here) else {
                eprintln!("pinning refused here");
                return;
            };
            let now = allowed().expect("affinity readable");
            assert_eq!(count(&now), 1);
            assert!(has(&now, here));
            drop(pinned);
            assert_eq!(allowed().map(|s| count(&s)), Some(count(&before)));
            let away = pin_away_from(here).expect("the other CPUs");
            let now = allowed().expect("affinity readable");
            assert_eq!(count(&now), count(&before) - 1);
            assert!(!has(&now, here));
            // SAFETY: `sched_getcpu` takes no argument.
            let running = unsafe { libc::sched_getcpu() };
            assert_ne!(running, here as i32);
            drop(away);
            assert_eq!(allowed().map(|s| count(&s)), Some(count(&before)));
        })
        .join()
        .expect("the pinned thread");
    }
}
