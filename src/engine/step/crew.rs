//! The threads of one step: the calling thread and K − 1 helpers that spin between the
//! phases of a run of steps, so that handing a helper its part of a phase costs a cache-line
//! exchange rather than a wake-up of a sleeping thread (which, on a virtual machine, can take
//! longer than a whole step of this model: about 60 µs).
//!
//! [`with_crew`] runs a closure with a [`Crew`] of K threads: [`Crew::each`] runs one closure
//! on every thread at once (thread t gets its index) and returns when all are done (like a
//! `rayon` scope, with helpers that never sleep while the run lasts). The helpers are scoped
//! threads: they end, and are joined, when the closure returns or panics. [`Signal`] lets one
//! thread tell the others that a part of its work is done.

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

/// Handle to the threads of a run (see the module doc): the caller and one helper per slot.
pub(crate) struct Crew<'s> {
    helpers: &'s [Shared],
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

impl Crew<'_> {
    /// Threads of the crew: the caller and its helpers.
    pub fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    /// Run `f(t)` on every thread t of the crew at once (t = 0 here, t ≥ 1 on helper t − 1);
    /// return the results in thread order. A panic in any is propagated after all have
    /// finished.
    pub fn each<F, R>(&self, f: F) -> Vec<R>
    where
        F: Fn(usize) -> R + Sync,
        R: Send,
    {
        let f = &f;
        if self.helpers.is_empty() {
            return vec![f(0)];
        }
        let mut payloads: Vec<_> = (1..self.threads()).map(|t| payload(move || f(t))).collect();
        // every payload in place before any pointer to it is published
        let jobs: Vec<Job> = payloads.iter_mut().map(job_for).collect();
        for (helper, job) in self.helpers.iter().zip(&jobs) {
            helper
                .slot
                .store(job as *const Job as *mut Job, Ordering::Release);
        }
        let mine = catch_unwind(AssertUnwindSafe(|| f(0)));
        // the helpers may still be using their payloads: wait for all whatever happened here
        for job in &jobs {
            let mut spins = 0u32;
            while !job.done.load(Ordering::Acquire) {
                backoff(&mut spins);
            }
        }
        let mine = match mine {
            Ok(v) => v,
            Err(p) => resume_unwind(p),
        };
        for job in &jobs {
            // SAFETY: the helper stored into `panic` before setting `done` (Release/Acquire)
            // and no longer touches the job.
            if let Some(p) = unsafe { (*job.panic.get()).take() } {
                resume_unwind(p);
            }
        }
        drop(jobs);
        let mut out = Vec::with_capacity(self.threads());
        out.push(mine);
        for p in &mut payloads {
            out.push(p.out.take().expect("a helper ran its job without a result"));
        }
        out
    }
}

fn payload<F: FnOnce() -> R, R>(f: F) -> Payload<F, R> {
    Payload {
        f: Some(f),
        out: None,
    }
}

/// The job that runs `p` on a helper (`p` must stay where it is until the job is done).
fn job_for<F: FnOnce() -> R + Send, R: Send>(p: &mut Payload<F, R>) -> Job {
    Job {
        run: trampoline::<F, R>,
        data: p as *mut Payload<F, R> as *mut (),
        done: AtomicBool::new(false),
        panic: std::cell::UnsafeCell::new(None),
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

    /// Whether the signal has been raised (what the raiser wrote before is then visible).
    pub fn is_raised(&self) -> bool {
        self.state.load(Ordering::Acquire) == RAISED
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

/// Run `f` with a crew of `threads` threads: this one and `threads − 1` spinning helpers
/// (none for 0 or 1; see the module doc).
pub(crate) fn with_crew<R>(threads: usize, f: impl FnOnce(&Crew<'_>) -> R) -> R {
    let helpers: Vec<Shared> = (1..threads.max(1))
        .map(|_| Shared {
            slot: AtomicPtr::new(std::ptr::null_mut()),
            quit: AtomicBool::new(false),
        })
        .collect();
    struct Quit<'a>(&'a [Shared]);
    impl Drop for Quit<'_> {
        fn drop(&mut self) {
            for h in self.0 {
                h.quit.store(true, Ordering::Release);
            }
        }
    }
    std::thread::scope(|s| {
        // raised however the scope is left (a helper that cannot start included), so that
        // the helpers already started end and the scope can join them
        let _quit = Quit(&helpers);
        for (k, shared) in helpers.iter().enumerate() {
            std::thread::Builder::new()
                .name(format!("fault-lab-step-helper-{}", k + 1))
                .spawn_scoped(s, move || helper_loop(shared))
                .expect("cannot start a step helper thread");
        }
        f(&Crew { helpers: &helpers })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `each` runs its closure once on every thread of the crew, each on its own thread,
    /// results in thread order; a panic on any helper reaches the caller, and the crew is
    /// still usable after it.
    #[test]
    fn each_runs_once_on_every_thread() {
        let main = std::thread::current().id();
        for k in [1, 2, 3, 5] {
            let out = with_crew(k, |crew| {
                assert_eq!(crew.threads(), k);
                let mut rounds = Vec::new();
                for round in 0..50usize {
                    rounds.push(crew.each(|t| (t * 1000 + round, std::thread::current().id())));
                }
                let r = catch_unwind(AssertUnwindSafe(|| {
                    crew.each(|t| {
                        if t + 1 == k {
                            panic!("the last thread fails");
                        }
                        t
                    })
                }));
                assert!(
                    r.is_err(),
                    "a panic on thread {} must reach the caller",
                    k - 1
                );
                assert_eq!(crew.each(|t| t), (0..k).collect::<Vec<_>>());
                rounds
            });
            for (round, r) in out.iter().enumerate() {
                let values: Vec<usize> = r.iter().map(|x| x.0).collect();
                assert_eq!(values, (0..k).map(|t| t * 1000 + round).collect::<Vec<_>>());
                let mut ids: Vec<_> = r.iter().map(|x| x.1).collect();
                assert_eq!(ids[0], main);
                ids.sort_by_key(|id| format!("{id:?}"));
                ids.dedup();
                assert_eq!(ids.len(), k, "{k} threads must be {k} distinct threads");
            }
        }
    }

    /// A raised signal lets the waiter through, with what was written before it visible;
    /// a guard dropped unraised (a panic on the way) tells the waiter not to wait.
    #[test]
    fn signal_is_raised_or_reports_failure() {
        let mut data = vec![0u64; 64];
        let signal = Signal::new();
        let data_ptr = std::sync::atomic::AtomicPtr::new(data.as_mut_ptr());
        let seen = with_crew(2, |crew| {
            crew.each(|t| {
                if t == 0 {
                    let g = signal.guard();
                    // SAFETY: only thread 0 writes, before raising; thread 1 reads after
                    let d = data_ptr.load(Ordering::Relaxed);
                    unsafe { std::slice::from_raw_parts_mut(d, 64) }.fill(7);
                    g.raise();
                    true
                } else {
                    let ok = signal.wait();
                    let d = data_ptr.load(Ordering::Relaxed);
                    // SAFETY: the writer raised the signal after its last write
                    ok && unsafe { std::slice::from_raw_parts(d, 64) }
                        .iter()
                        .all(|&x| x == 7)
                }
            })
        });
        assert_eq!(seen, [true, true]);
        assert!(data.iter().all(|&x| x == 7));
        let failed = Signal::new();
        let r = catch_unwind(AssertUnwindSafe(|| {
            let _g = failed.guard();
            panic!("fails before raising");
        }));
        assert!(r.is_err());
        assert!(!failed.wait(), "a failed signal must not block");
    }
}
