//! Two threads for one step: the calling thread and a helper that spins between the phases
//! of a run of steps, so that handing it half of a phase costs a cache-line exchange rather
//! than a wake-up of a sleeping thread (which, on a virtual machine, can take longer than a
//! whole step of this model: about 60 µs).
//!
//! [`with_helper`] runs a closure with a [`Duo`] whose [`Duo::join`] runs two closures at
//! once, one on each thread, and returns when both are done (like `rayon::join`, with a
//! helper that never sleeps while the run lasts). The helper is a scoped thread: it ends,
//! and is joined, when the closure returns or panics.

use std::any::Any;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU8, Ordering};

/// One half of a join, published to the helper. Lives on the caller's stack until `done`.
struct Job {
    /// Runs the closure behind `data` and stores its result there.
    run: unsafe fn(*mut ()),
    data: *mut (),
    done: AtomicBool,
    panic: std::cell::UnsafeCell<Option<Box<dyn Any + Send>>>,
}

struct Shared {
    slot: AtomicPtr<Job>,
    quit: AtomicBool,
}

/// Handle to the helper thread of a run (see the module doc).
pub(crate) struct Duo<'s> {
    shared: &'s Shared,
}

/// What a published job points at: the closure (taken when run) and its result.
struct Payload<F, R> {
    f: Option<F>,
    out: Option<R>,
}

/// # Safety
/// `data` must point at a live `Payload<F, R>` that nothing else accesses meanwhile.
unsafe fn trampoline<F: FnOnce() -> R, R>(data: *mut ()) {
    let p = &mut *(data as *mut Payload<F, R>);
    if let Some(f) = p.f.take() {
        p.out = Some(f());
    }
}

impl Duo<'_> {
    /// Run `a` on this thread and `b` on the helper at the same time; return both results.
    /// A panic in either is propagated after both have finished.
    pub fn join<A, B, RA, RB>(&self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA,
        B: FnOnce() -> RB + Send,
        RB: Send,
    {
        let mut payload = Payload::<B, RB> {
            f: Some(b),
            out: None,
        };
        let job = Job {
            run: trampoline::<B, RB>,
            data: &mut payload as *mut Payload<B, RB> as *mut (),
            done: AtomicBool::new(false),
            panic: std::cell::UnsafeCell::new(None),
        };
        self.shared
            .slot
            .store(&job as *const Job as *mut Job, Ordering::Release);
        let ra = catch_unwind(AssertUnwindSafe(a));
        // the helper may still be using `payload`: wait for it whatever happened to `a`
        let mut spins = 0u32;
        while !job.done.load(Ordering::Acquire) {
            backoff(&mut spins);
        }
        // SAFETY: the helper stored into `panic` before setting `done` (Release/Acquire)
        // and no longer touches the job.
        if let Some(p) = unsafe { (*job.panic.get()).take() } {
            resume_unwind(p);
        }
        let ra = match ra {
            Ok(v) => v,
            Err(p) => resume_unwind(p),
        };
        let rb = payload
            .out
            .take()
            .expect("the helper ran the job without a result");
        (ra, rb)
    }
}

/// A one-way signal from one half of a join to the other: "my first part is done" (so the
/// other half may go on with what depended on it), or "I failed before it" (so it must not
/// wait for ever). Raised with Release, seen with Acquire.
pub(crate) struct Signal {
    state: AtomicU8,
}

const PENDING: u8 = 0;
const RAISED: u8 = 1;
const FAILED: u8 = 2;

impl Default for Signal {
    fn default() -> Self {
        Self::new()
    }
}

impl Signal {
    /// A signal not yet raised.
    pub fn new() -> Self {
        Self {
            state: AtomicU8::new(PENDING),
        }
    }

    /// A guard that raises the signal with [`Raise::raise`], or marks it failed if dropped
    /// first (a panic on the way).
    pub(crate) fn guard(&self) -> Raise<'_> {
        Raise(self)
    }

    /// Wait until the signal is raised (true) or its guard was dropped without raising it
    /// (false).
    pub fn wait(&self) -> bool {
        let mut spins = 0u32;
        loop {
            match self.state.load(Ordering::Acquire) {
                RAISED => return true,
                FAILED => return false,
                _ => backoff(&mut spins),
            }
        }
    }
}

/// See [`Signal::guard`].
pub(crate) struct Raise<'s>(&'s Signal);

impl Raise<'_> {
    /// Raise the signal: everything this thread wrote before is visible to the waiter.
    pub(crate) fn raise(self) {
        self.0.state.store(RAISED, Ordering::Release);
        std::mem::forget(self);
    }
}

impl Drop for Raise<'_> {
    fn drop(&mut self) {
        self.0.state.store(FAILED, Ordering::Release);
    }
}

/// Spin, then (after some 50 µs without news — longer than any phase of a step but a
/// list rebuild) yield the CPU at each round, so that an oversubscribed machine still makes
/// progress.
#[inline]
fn backoff(spins: &mut u32) {
    *spins = spins.saturating_add(1);
    if *spins < 2048 {
        std::hint::spin_loop();
    } else {
        std::thread::yield_now();
    }
}

fn helper_loop(shared: &Shared) {
    let mut spins = 0u32;
    loop {
        // look before taking: spinning on a swap would keep the line away from the caller
        let p = if shared.slot.load(Ordering::Relaxed).is_null() {
            std::ptr::null_mut()
        } else {
            shared.slot.swap(std::ptr::null_mut(), Ordering::Acquire)
        };
        if !p.is_null() {
            // SAFETY: `join` published a pointer to a job that stays alive until `done`.
            let job = unsafe { &*p };
            // SAFETY: the payload is only touched by this thread until `done` is set.
            let r = catch_unwind(AssertUnwindSafe(|| unsafe { (job.run)(job.data) }));
            if let Err(e) = r {
                // SAFETY: as above; `join` reads it only after `done`.
                unsafe { *job.panic.get() = Some(e) };
            }
            job.done.store(true, Ordering::Release);
            spins = 0;
            continue;
        }
        if shared.quit.load(Ordering::Acquire) {
            return;
        }
        backoff(&mut spins);
    }
}

/// Run `f` with a spinning helper thread (see the module doc).
pub(crate) fn with_helper<R>(f: impl FnOnce(&Duo<'_>) -> R) -> R {
    let shared = Shared {
        slot: AtomicPtr::new(std::ptr::null_mut()),
        quit: AtomicBool::new(false),
    };
    struct Quit<'a>(&'a Shared);
    impl Drop for Quit<'_> {
        fn drop(&mut self) {
            self.0.quit.store(true, Ordering::Release);
        }
    }
    std::thread::scope(|s| {
        std::thread::Builder::new()
            .name("fault-lab-step-helper".into())
            .spawn_scoped(s, || helper_loop(&shared))
            .expect("cannot start the step helper thread");
        let _quit = Quit(&shared);
        f(&Duo { shared: &shared })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both halves run, on two different threads, and see their own borrowed data.
    #[test]
    fn join_runs_both_halves_on_two_threads() {
        let mut left = vec![0u64; 1000];
        let mut right = vec![0u64; 1000];
        let main = std::thread::current().id();
        let ids = with_helper(|duo| {
            let mut ids = Vec::new();
            for round in 0..100u64 {
                let (a, b) = duo.join(
                    || {
                        left.iter_mut().for_each(|x| *x += round);
                        std::thread::current().id()
                    },
                    || {
                        right.iter_mut().for_each(|x| *x += 2 * round);
                        std::thread::current().id()
                    },
                );
                ids.push((a, b));
            }
            ids
        });
        let s: u64 = (0..100).sum();
        assert!(left.iter().all(|&x| x == s));
        assert!(right.iter().all(|&x| x == 2 * s));
        assert!(ids.iter().all(|&(a, b)| a == main && b != main));
    }

    /// A raised signal lets the waiter through, with what was written before it visible;
    /// a guard dropped unraised (a panic on the way) tells the waiter not to wait.
    #[test]
    fn signal_is_raised_or_reports_failure() {
        let mut data = vec![0u64; 64];
        let signal = Signal::new();
        with_helper(|duo| {
            let (_, seen) = duo.join(
                || {
                    let g = signal.guard();
                    data.iter_mut().for_each(|x| *x = 7);
                    g.raise();
                },
                || signal.wait(),
            );
            assert!(seen);
        });
        assert!(data.iter().all(|&x| x == 7));
        let failed = Signal::new();
        let r = catch_unwind(AssertUnwindSafe(|| {
            let _g = failed.guard();
            panic!("fails before raising");
        }));
        assert!(r.is_err());
        assert!(!failed.wait(), "a failed signal must not block");
    }

    /// A panic on the helper reaches the caller, after which the helper is still usable.
    #[test]
    fn a_panic_in_the_helper_is_propagated() {
        with_helper(|duo| {
            let r = catch_unwind(AssertUnwindSafe(|| {
                duo.join(|| 1, || -> i32 { panic!("helper half fails") })
            }));
            assert!(r.is_err());
            assert_eq!(duo.join(|| 1, || 2), (1, 2));
        });
    }
}
