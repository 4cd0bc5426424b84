//! Stepping work spread over the machine's cores: independent worlds (a main run, its
//! replicas, grain windows, copies of a scan), each stepped on one thread, as many at a time
//! as there are cores.
//!
//! A [`Cores`] runs a *lead* task on the calling thread (typically the main run, which hands
//! out copies of itself as it goes) while `threads − 1` workers (the threads of a rayon pool
//! kept for the `Cores`' lifetime) take the tasks it queues;
//! once the lead is done the calling thread works through the queue too, so every core stays
//! busy until the last task ends. The queue holds at most [`Cores::queue_limit`] tasks: a
//! lead that would exceed it runs the task itself instead (it never waits, and the copies
//! waiting in memory stay bounded whatever the number of tasks).
//!
//! Results never depend on the schedule: a task owns its world and is stepped on one thread,
//! so the same tasks give the same numbers with one core or many (tested).

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// A task on the queue: runs once, on whichever thread takes it.
type Task<'a> = Box<dyn FnOnce() + Send + 'a>;

/// How many worlds step at once (see the module doc).
#[derive(Debug, Clone)]
pub struct Cores {
    threads: usize,
    /// The `threads − 1` workers beside the calling thread (none for one thread).
    workers: Option<std::sync::Arc<rayon::ThreadPool>>,
}

/// Largest thread count accepted (a bound on what a caller can ask for).
pub(crate) const MAX_THREADS: usize = 256;

impl Cores {
    /// `threads` worlds at a time (default: the number of cores), at most [`MAX_THREADS`].
    pub fn new(threads: Option<usize>) -> Result<Self, String> {
        let threads = threads.unwrap_or_else(Self::available);
        if threads == 0 || threads > MAX_THREADS {
            return Err(format!(
                "threads must be in [1, {MAX_THREADS}] (got {threads})"
            ));
        }
        let workers = if threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads - 1)
                .thread_name(|k| format!("core-{}", k + 1))
                .build()
                .map_err(|e| format!("cannot start {} worker threads: {e}", threads - 1))?;
            Some(std::sync::Arc::new(pool))
        } else {
            None
        };
        Ok(Self { threads, workers })
    }

    fn available() -> usize {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(MAX_THREADS)
    }

    /// Threads stepping at once.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Tasks waiting at most (two per thread: a worker finishing one always finds another).
    pub(crate) fn queue_limit(&self) -> usize {
        2 * self.threads
    }

    /// Run `lead` on this thread with a [`Queue`] for its tasks, then help with the queue
    /// until every task has run. `idle` is called on this thread after each task it ran and
    /// whenever it waits for the workers (at most every 50 ms), e.g. to report progress.
    /// A panicking task is caught and counted ([`Outcome::panics`]); the others go on.
    pub fn run<'env, R>(
        &self,
        lead: impl FnOnce(&Queue<'env>) -> R,
        mut idle: impl FnMut(),
    ) -> Outcome<R> {
        let queue = Queue {
            state: Mutex::new(QueueState {
                tasks: VecDeque::new(),
                running: 0,
                lead_done: false,
                panics: Vec::new(),
            }),
            changed: Condvar::new(),
            limit: self.queue_limit(),
        };
        let lead_and_help = |queue: &Queue<'env>| {
            // the workers end once the lead is done: mark it so even if the lead panics (the
            // panic then goes on to the caller, after the workers have stopped)
            struct LeadDone<'q, 'e>(&'q Queue<'e>);
            impl Drop for LeadDone<'_, '_> {
                fn drop(&mut self) {
                    self.0.lock().lead_done = true;
                    self.0.changed.notify_all();
                }
            }
            let value = {
                let _done = LeadDone(queue);
                lead(queue)
            };
            queue.help(&mut idle);
            value
        };
        let value = match &self.workers {
            // each worker thread takes tasks until the lead is done and the queue empty; the
            // scope returns once they all have
            Some(pool) => pool.in_place_scope(|s| {
                for _ in 1..self.threads {
                    let q = &queue;
                    s.spawn(move |_| q.work());
                }
                lead_and_help(&queue)
            }),
            None => lead_and_help(&queue),
        };
        let panics = std::mem::take(&mut queue.lock().panics);
        Outcome { value, panics }
    }

    /// Run independent tasks, each on one thread, and return their results in order (an
    /// error for a task that panicked).
    pub fn map<'env, T: Send + 'env>(
        &self,
        tasks: Vec<Box<dyn FnOnce() -> T + Send + 'env>>,
    ) -> Vec<Result<T, String>> {
        let n = tasks.len();
        let slots: Vec<Mutex<Option<T>>> = (0..n).map(|_| Mutex::new(None)).collect();
        let slots = &slots;
        let out = self.run(
            |q| {
                for (k, task) in tasks.into_iter().enumerate() {
                    q.push_unbounded(Box::new(move || {
                        let v = task();
                        *slots[k].lock().unwrap_or_else(|p| p.into_inner()) = Some(v);
                    }));
                }
            },
            || {},
        );
        let why = out.panics.first().cloned().unwrap_or_default();
        slots
            .iter()
            .map(|s| {
                s.lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .take()
                    .ok_or_else(|| format!("task panicked: {why}"))
            })
            .collect()
    }
}

/// What [`Cores::run`] returns: the lead's value and the messages of tasks that panicked.
#[derive(Debug)]
pub struct Outcome<R> {
    pub value: R,
    pub panics: Vec<String>,
}

/// The tasks a lead hands out (see [`Cores::run`]).
pub struct Queue<'env> {
    state: Mutex<QueueState<'env>>,
    changed: Condvar,
    limit: usize,
}

struct QueueState<'env> {
    tasks: VecDeque<Task<'env>>,
    running: usize,
    lead_done: bool,
    panics: Vec<String>,
}

impl<'env> Queue<'env> {
    fn lock(&self) -> MutexGuard<'_, QueueState<'env>> {
        // a task's panic is caught before it could poison the lock; take it anyway
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Queue `task`, or run it here at once when the queue is full (the caller never waits
    /// for a worker, and at most [`Cores::queue_limit`] tasks wait in memory).
    pub(crate) fn push_or_run(&self, task: impl FnOnce() + Send + 'env) {
        let mut st = self.lock();
        if st.tasks.len() >= self.limit {
            drop(st);
            self.run_caught(Box::new(task));
        } else {
            st.tasks.push_back(Box::new(task));
            drop(st);
            self.changed.notify_one();
        }
    }

    fn push_unbounded(&self, task: Task<'env>) {
        self.lock().tasks.push_back(task);
        self.changed.notify_one();
    }

    fn run_caught(&self, task: Task<'env>) {
        if let Err(p) = std::panic::catch_unwind(std::panic::AssertUnwindSafe(task)) {
            let msg = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a task panicked".into());
            self.lock().panics.push(msg);
        }
    }

    /// A worker: take tasks until the lead is done and nothing is queued.
    fn work(&self) {
        loop {
            let task = {
                let mut st = self.lock();
                loop {
                    if let Some(t) = st.tasks.pop_front() {
                        st.running += 1;
                        break Some(t);
                    }
                    if st.lead_done {
                        break None;
                    }
                    st = self.changed.wait(st).unwrap_or_else(|p| p.into_inner());
                }
            };
            let Some(task) = task else { return };
            self.run_caught(task);
            self.lock().running -= 1;
            self.changed.notify_all();
        }
    }

    /// The calling thread after its lead: take tasks like a worker, then wait for the
    /// workers' last tasks, calling `idle` between.
    fn help(&self, idle: &mut impl FnMut()) {
        loop {
            let task = {
                let mut st = self.lock();
                match st.tasks.pop_front() {
                    Some(t) => Some(t),
                    None if st.running == 0 => return,
                    None => {
                        let _ = self
                            .changed
                            .wait_timeout(st, Duration::from_millis(50))
                            .unwrap_or_else(|p| p.into_inner());
                        None
                    }
                }
            };
            if let Some(task) = task {
                self.run_caught(task);
            }
            idle();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn map_returns_every_result_in_order_for_any_thread_count() {
        for threads in [1, 2, 3, 8] {
            let cores = Cores::new(Some(threads)).expect("threads in range");
            let tasks: Vec<Box<dyn FnOnce() -> u64 + Send>> = (0..37u64)
                .map(|k| Box::new(move || (0..=k).sum::<u64>()) as Box<dyn FnOnce() -> u64 + Send>)
                .collect();
            let got: Vec<u64> = cores
                .map(tasks)
                .into_iter()
                .map(|r| r.expect("no task panics"))
                .collect();
            let want: Vec<u64> = (0..37u64).map(|k| k * (k + 1) / 2).collect();
            assert_eq!(got, want, "threads = {threads}");
        }
    }

    #[test]
    fn a_full_queue_runs_the_task_on_the_lead_and_every_task_runs_once() {
        // one worker blocked on a gate: the lead's pushes beyond the limit must run on the
        // lead itself, so the lead finishes although no worker takes anything
        let cores = Cores::new(Some(2)).expect("threads in range");
        let gate = Mutex::new(());
        let ran = AtomicUsize::new(0);
        let on_lead = AtomicUsize::new(0);
        let started = std::sync::atomic::AtomicBool::new(false);
        let held = gate.lock().expect("fresh lock");
        let lead_thread = std::thread::current().id();
        let out = cores.run(
            |q| {
                q.push_or_run(|| {
                    started.store(true, Ordering::SeqCst);
                    let _g = gate.lock();
                    ran.fetch_add(1, Ordering::SeqCst);
                });
                // wait until the worker has taken the first task (and blocks on the gate)
                while !started.load(Ordering::SeqCst) {
                    std::thread::yield_now();
                }
                for _ in 0..10 {
                    q.push_or_run(|| {
                        if std::thread::current().id() == lead_thread {
                            on_lead.fetch_add(1, Ordering::SeqCst);
                        }
                        ran.fetch_add(1, Ordering::SeqCst);
                    });
                }
                let ran_by_lead = on_lead.load(Ordering::SeqCst);
                drop(held);
                ran_by_lead
            },
            || {},
        );
        // the limit is 4 queued: of the ten, the last six ran on the lead before the gate
        // opened (the first task is running, not queued)
        assert_eq!(out.value, 6);
        assert_eq!(ran.load(Ordering::SeqCst), 11);
        assert!(out.panics.is_empty());
    }

    #[test]
    fn a_panicking_task_is_reported_and_the_rest_run() {
        let cores = Cores::new(Some(2)).expect("threads in range");
        let tasks: Vec<Box<dyn FnOnce() -> u32 + Send>> =
            vec![Box::new(|| 1), Box::new(|| panic!("boom")), Box::new(|| 3)];
        let got = cores.map(tasks);
        assert_eq!(got[0], Ok(1));
        assert!(
            got[1].as_ref().is_err_and(|e| e.contains("boom")),
            "{:?}",
            got[1]
        );
        assert_eq!(got[2], Ok(3));
    }

    #[test]
    fn thread_counts_are_bounded() {
        assert!(Cores::new(Some(0)).is_err());
        assert!(Cores::new(Some(MAX_THREADS + 1)).is_err());
        assert!(Cores::new(None).is_ok_and(|c| c.threads() >= 1));
        assert!(Cores::new(Some(1)).is_ok_and(|c| c.workers.is_none()));
    }
}
