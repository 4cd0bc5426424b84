//! The lab's background work: jobs on copies of the live world, one shape for every kind.
//!
//! A job kind — one file each: the replica spectrum (`spectrum`), the resonance scan (`scan`),
//! the knock (`knock`), the normal mode (`mode`), the twin faults (`twins`) — says how a request
//! becomes work on a copy of the live world (a closure run on a thread of its own, handed a
//! cancel flag and a way to report progress), its budget, what progress and the end change in
//! what the lab shows (events, the recording, the kind's shelf), and what `GET` answers (its
//! status type, the one the OpenAPI document describes). The [`Slot`] every kind runs in is the
//! same: ids, how many at once, the cancel, a thread that reports back whatever becomes of it
//! (a result, an error or a panic), what a new run does to it, and the shutdown.
//!
//! The work itself is the measurement's own function (`measure::spectrum`,
//! `measure::scan::scan`, `measure::acoustics::ringdown::ring_state_observed`,
//! `measure::acoustics::modes`, `measure::trigger::CopyRun`), the one the command line's
//! `spectrum`, `scan`, `ringdown`, `modes` and `trigger` run.
//!
//! May use: the engine, the measurements and the lab's `api`, `error` and `recorder`; never
//! the worker or the server (the worker hands a job what it needs in a [`Lab`]).

pub mod announce;
pub mod budget;
pub mod knock;
pub mod mode;
pub mod scan;
pub mod spectrum;
pub mod twins;

use crate::engine::World;
use crate::lab::api::Event;
use crate::lab::error::CommandError;
use crate::lab::recorder::Recorder;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::broadcast;

pub(crate) use budget::copy_bytes;
pub use budget::JobBudget;

/// What a job's thread sends back to the worker: progress, then exactly one end.
pub enum Report<J: Job> {
    /// A piece of progress.
    Progress(J::Progress),
    /// The end: the output, `None` when cancelled, or why it failed (a panic's message too).
    Done(Result<Option<J::Output>, String>),
}

/// A report, routed to its kind's slot by the worker.
pub enum JobReport {
    /// Of a replica spectrum.
    Spectrum(u64, Report<spectrum::SpectrumJob>),
    /// Of a resonance scan.
    Scan(u64, Report<scan::ScanJob>),
    /// Of a knock.
    Knock(u64, Report<knock::KnockJob>),
    /// Of a normal mode.
    Mode(u64, Report<mode::ModeJob>),
    /// Of twin faults.
    Twins(u64, Report<twins::TwinsJob>),
    /// Of the slot's test kind.
    #[cfg(test)]
    Probe(u64, Report<tests::Probe>),
}

impl std::fmt::Debug for JobReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (kind, id, done) = match self {
            Self::Spectrum(id, r) => ("spectrum", id, matches!(r, Report::Done(_))),
            Self::Scan(id, r) => ("scan", id, matches!(r, Report::Done(_))),
            Self::Knock(id, r) => ("knock", id, matches!(r, Report::Done(_))),
            Self::Mode(id, r) => ("mode", id, matches!(r, Report::Done(_))),
            Self::Twins(id, r) => ("twins", id, matches!(r, Report::Done(_))),
            #[cfg(test)]
            Self::Probe(id, r) => ("probe", id, matches!(r, Report::Done(_))),
        };
        let what = if done { "end" } else { "progress" };
        write!(f, "{kind} {id}: {what}")
    }
}

/// How a job's thread reaches the worker (a blocking send on its command channel).
pub type Reports = Arc<dyn Fn(JobReport) + Send + Sync>;

/// What a job's thread runs: the work on its copy, given the cancel flag (checked by the
/// measurement at least every `measure::CANCEL_STEPS` steps; the modes' eigensolve only when
/// it returns) and the progress callback.
pub type Work<J> = Box<
    dyn FnOnce(
            &Arc<AtomicBool>,
            &mut dyn FnMut(<J as Job>::Progress),
        ) -> Result<Option<<J as Job>::Output>, String>
        + Send,
>;

/// What a job sees of the lab when it starts, progresses and ends.
pub struct Lab<'a> {
    /// The live world (a job copies what it needs; it never changes it).
    pub world: &'a World,
    /// The lab's run now (a reset or a restore starts another).
    pub run: u64,
    /// The lab's events.
    pub events: &'a broadcast::Sender<Event>,
    /// The session's recording, if one is written.
    pub recorder: Option<&'a mut Recorder>,
    /// The live fault is in a slip now.
    pub slipping: bool,
    /// The fault's ω_ring the lab knows [rad/time], and where it comes from (`knock`,
    /// `preset`).
    pub ring: Option<(f64, &'static str)>,
}

impl Lab<'_> {
    /// Announce `message` as an error event.
    pub fn error(&self, message: String) {
        let _ = self.events.send(Event::Error { message });
    }
}

/// What the slot knows of one job: shown to its kind's status and end.
pub struct JobInfo {
    /// Its number among the kind's jobs.
    pub id: u64,
    /// Its state belongs to the lab's run now.
    pub current_run: bool,
    /// Cancel asked.
    pub cancelling: bool,
    /// Wall-clock time since it started [s].
    pub elapsed_s: f64,
    /// Its budget.
    pub budget: JobBudget,
}

/// What a new run (a reset or a restore) does to a kind's running jobs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnNewRun {
    /// They go on; their status says they are of an earlier run.
    Keep,
    /// They are cancelled and count until they report back; their end is dropped.
    Cancel,
    /// They are cancelled and forgotten at once (the kind announces it), so a new one can
    /// start while the old thread finishes (it no longer counts; what it reports is dropped).
    Forget,
}

/// One kind of background work (see the module doc).
pub trait Job: Sized + 'static {
    /// The kind's name, as notes and threads name it (`knock`).
    const KIND: &'static str;
    /// How many may run at once (forgotten ones not counted, see [`OnNewRun::Forget`]).
    const AT_ONCE: usize = 1;
    /// What a new run does to it.
    const ON_NEW_RUN: OnNewRun = OnNewRun::Keep;
    /// What `DELETE` answers when none runs.
    const NONE_RUNNING: &'static str;
    /// What is asked.
    type Request;
    /// A piece of progress from its thread.
    type Progress: Send + 'static;
    /// What its thread ends with.
    type Output: Send + 'static;
    /// What `GET` shows of it.
    type Status;
    /// What its progress announces (`announce` makes it the lab's event).
    type Tick;
    /// What its end announces (`announce` makes it the lab's event and records it).
    type Ended;
    /// What the kind keeps between its jobs (the knock's ring, the spectra's series).
    type Shelf: Default;

    /// The request checked on its own (before the slot looks whether one runs: a wrong
    /// request is answered as wrong whatever runs), without copying anything.
    fn check(req: &Self::Request, lab: &Lab) -> Result<(), CommandError>;
    /// The checked request against the live lab: the job the worker keeps, its budget and
    /// the work for its thread (on a copy of the live world).
    fn start(
        req: Self::Request,
        id: u64,
        lab: &Lab,
    ) -> Result<(Self, JobBudget, Work<Self>), CommandError>;
    /// Progress has come: update what the status shows; what to announce.
    fn progress(&mut self, info: &JobInfo, p: Self::Progress, lab: &Lab) -> Option<Self::Tick>;
    /// The end has come: keep the outcome; the note the lab writes (none if empty). A failure
    /// has already been announced as an `error` event by the slot.
    fn finish(
        &mut self,
        info: &JobInfo,
        result: Result<Option<Self::Output>, String>,
        shelf: &mut Self::Shelf,
        lab: &mut Lab,
    ) -> String;
    /// What its end announces, once finished (nothing for an end that has nothing to show).
    fn ended(&self, info: &JobInfo) -> Option<Self::Ended>;
    /// The status now.
    fn status(&self, info: &JobInfo) -> Self::Status;
    /// What the lab notes when it has started (its budget is appended); none if empty.
    fn started_note(&self, info: &JobInfo) -> String;
    /// The refusal of a new one while this one runs.
    fn busy(&self, info: &JobInfo) -> CommandError;
    /// The report routed back to this kind.
    fn wrap(id: u64, report: Report<Self>) -> JobReport;
    /// A new run has started: what the shelf forgets, and for [`OnNewRun::Forget`] what the
    /// end of a forgotten running job announces.
    fn new_run(
        shelf: &mut Self::Shelf,
        forgotten: Option<(&Self, &JobInfo)>,
    ) -> Option<Self::Ended> {
        let _ = (shelf, forgotten);
        None
    }
}

/// A job the slot holds: the kind's state and the slot's flags.
struct Entry<J> {
    job: J,
    id: u64,
    cancel: Arc<AtomicBool>,
    run: u64,
    started: Instant,
    budget: JobBudget,
}

impl<J> Entry<J> {
    fn info(&self, run: u64) -> JobInfo {
        JobInfo {
            id: self.id,
            current_run: self.run == run,
            cancelling: self.cancel.load(Ordering::Relaxed),
            elapsed_s: self.started.elapsed().as_secs_f64(),
            budget: self.budget,
        }
    }
}

/// Where a kind's jobs run: the running ones (at most [`Job::AT_ONCE`]), the last finished
/// one, and the kind's shelf.
pub struct Slot<J: Job> {
    running: Vec<Entry<J>>,
    last: Option<Entry<J>>,
    started: u64,
    /// What the kind keeps between its jobs.
    pub shelf: J::Shelf,
}

impl<J: Job> Default for Slot<J> {
    fn default() -> Self {
        Self {
            running: Vec::new(),
            last: None,
            started: 0,
            shelf: J::Shelf::default(),
        }
    }
}

impl<J: announce::Announce> Slot<J> {
    /// Start a job of the request on its own thread (a wrong request refused first, then
    /// any while [`Job::AT_ONCE`] run); its thread reports back through `reports` whatever
    /// becomes of it. The note that announces it (its budget appended; none for a kind that
    /// notes nothing) and the new job's id and budget.
    pub fn start(
        &mut self,
        req: J::Request,
        lab: &Lab,
        reports: &Reports,
    ) -> Result<(Option<String>, u64, JobBudget), CommandError> {
        // a request that is wrong is told so whatever runs (400 before 409)
        J::check(&req, lab)?;
        if self.running.len() >= J::AT_ONCE {
            let busy = &self.running[0];
            return Err(busy.job.busy(&busy.info(lab.run)));
        }
        let id = self.started + 1;
        let (job, budget, work) = J::start(req, id, lab)?;
        let cancel = Arc::new(AtomicBool::new(false));
        spawn::<J>(id, cancel.clone(), work, reports.clone()).map_err(|e| {
            CommandError::internal(format!("cannot start the {} {id}: {e}", J::KIND))
        })?;
        self.started = id;
        let entry = Entry {
            job,
            id,
            cancel,
            run: lab.run,
            started: Instant::now(),
            budget,
        };
        let note = entry.job.started_note(&entry.info(lab.run));
        self.running.push(entry);
        let note = (!note.is_empty()).then(|| {
            format!(
                "{note} (at most {:.2e} grain-steps and {:.0} MB on {} thread{})",
                budget.grain_steps,
                budget.memory_bytes / 1e6,
                budget.threads,
                if budget.threads == 1 { "" } else { "s" }
            )
        });
        Ok((note, id, budget))
    }

    /// A report of job `id`: progress applied, or its end (the job kept as the last; the
    /// note the lab writes). A report of a job the slot no longer holds is dropped.
    pub fn report(&mut self, id: u64, report: Report<J>, lab: &mut Lab) -> Option<String> {
        let k = self.running.iter().position(|e| e.id == id)?;
        match report {
            Report::Progress(p) => {
                let e = &mut self.running[k];
                let info = e.info(lab.run);
                if let Some(tick) = e.job.progress(&info, p, lab) {
                    let _ = lab.events.send(J::progress_event(id, tick));
                }
                None
            }
            Report::Done(result) => {
                let mut e = self.running.remove(k);
                let info = e.info(lab.run);
                if J::ON_NEW_RUN == OnNewRun::Cancel && !info.current_run {
                    return Some(format!("{} {id} was of an earlier run: dropped", J::KIND));
                }
                // a failure is announced alike for every kind, before the kind's own end
                if let Err(why) = &result {
                    lab.error(format!("{} {id} failed: {why}", J::KIND));
                }
                let note = e.job.finish(&info, result, &mut self.shelf, lab);
                if let Some(rec) = lab.recorder.as_deref_mut() {
                    e.job.record(&info, rec, lab.world);
                }
                if let Some(ended) = e.job.ended(&info) {
                    let _ = lab.events.send(J::ended_event(id, ended));
                }
                self.last = Some(e);
                Some(note).filter(|n| !n.is_empty())
            }
        }
    }

    /// Cancel every running job (each reports back when its work sees the flag); the status
    /// of the first, or why there is nothing to cancel.
    pub fn cancel(&self, run: u64) -> Result<J::Status, CommandError> {
        let first = self
            .running
            .first()
            .ok_or_else(|| CommandError::conflict(J::NONE_RUNNING))?;
        for e in &self.running {
            e.cancel.store(true, Ordering::Relaxed);
        }
        Ok(first.job.status(&first.info(run)))
    }

    /// Cancel every running job, quietly (the lab shuts down, or a new run starts).
    pub fn cancel_all(&self) {
        for e in &self.running {
            e.cancel.store(true, Ordering::Relaxed);
        }
    }

    /// The status of the running job (the newest), else of the last one.
    pub fn status(&self, run: u64) -> Option<J::Status> {
        self.running
            .last()
            .or(self.last.as_ref())
            .map(|e| e.job.status(&e.info(run)))
    }

    /// Jobs running now.
    pub fn running(&self) -> usize {
        self.running.len()
    }

    /// A new run has started (`lab.run` is the new one's): what [`Job::ON_NEW_RUN`] says.
    pub fn new_run(&mut self, lab: &Lab) {
        if J::ON_NEW_RUN != OnNewRun::Keep {
            self.cancel_all();
        }
        if J::ON_NEW_RUN != OnNewRun::Forget {
            let _ = J::new_run(&mut self.shelf, None);
            return;
        }
        let running = std::mem::take(&mut self.running);
        self.last = None;
        if running.is_empty() {
            let _ = J::new_run(&mut self.shelf, None);
        }
        for e in &running {
            if let Some(ended) = J::new_run(&mut self.shelf, Some((&e.job, &e.info(lab.run)))) {
                let _ = lab.events.send(J::ended_event(e.id, ended));
            }
        }
    }
}

/// Run `work` on a thread of its own named after the job. Whatever becomes of it — a result,
/// an error or a panic (its message) — it reports back exactly once, so nothing started this
/// way can leave the worker waiting for it or counting it as running.
fn spawn<J: announce::Announce>(
    id: u64,
    cancel: Arc<AtomicBool>,
    work: Work<J>,
    reports: Reports,
) -> std::io::Result<()> {
    std::thread::Builder::new()
        .name(format!("{}-{id}", J::KIND.replace(' ', "-")))
        .spawn(move || {
            let send = reports.clone();
            let mut progress = move |p: J::Progress| send(J::wrap(id, Report::Progress(p)));
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                work(&cancel, &mut progress)
            }))
            .map_err(|p| panic_message(p.as_ref()))
            .and_then(|r| r);
            reports(J::wrap(id, Report::Done(result)));
        })
        .map(|_| ())
}

/// The message of a caught panic.
pub(crate) fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "unknown panic".into())
}

/// The live world's step at an earlier time `t` [time units], from its time and step now (a
/// result is logged at the time of the state it describes).
pub(crate) fn step_at(live: &World, t: f64) -> u64 {
    live.step
        .saturating_sub(((live.time() - t).max(0.0) / live.dt()).round() as u64)
}

/// A copy of the live world with its perturbation switched off and its pressure back at p₀;
/// the factor the perturbation had, if it was on.
pub(crate) fn unperturbed(world: &World) -> (World, Option<f64>) {
    let mut copy = world.clone();
    let removed = copy.perturbation.is_active().then(|| {
        let factor = copy.perturbation.factor();
        copy.perturbation = crate::engine::state::plates::Perturbation::off(
            copy.perturbation.omega,
            copy.perturbation.ramp_time,
        );
        let p0 = copy.pressure();
        copy.set_pressure(p0);
        factor
    });
    (copy, removed)
}

#[cfg(test)]
mod tests {
    //! The slot's rules on a kind of job made for the test: its work waits for its cancel,
    //! or panics, as the request says.
    use super::*;
    use crate::lab::error::ErrorKind;
    use std::sync::mpsc;
    use std::time::Duration;

    /// What the test job's thread does.
    pub enum Act {
        /// Report one piece of progress, then wait for the cancel (at most 10 s).
        WaitForCancel,
        /// Panic.
        Panic,
        /// End with a number.
        Answer(u32),
        /// A request the kind refuses.
        Wrong,
    }

    pub struct Probe {
        ended: Option<String>,
    }

    impl Job for Probe {
        const KIND: &'static str = "probe";
        const NONE_RUNNING: &'static str = "no probe is running";
        const ON_NEW_RUN: OnNewRun = OnNewRun::Forget;
        type Request = Act;
        type Progress = u32;
        type Output = u32;
        type Status = Option<String>;
        type Tick = u32;
        type Ended = String;
        type Shelf = Vec<u32>;

        fn start(
            act: Act,
            _: u64,
            lab: &Lab,
        ) -> Result<(Self, JobBudget, Work<Self>), CommandError> {
            let budget = JobBudget {
                grain_steps: lab.world.n_grains() as f64,
                memory_bytes: 0.0,
                threads: 1,
            };
            let work: Work<Self> = Box::new(move |cancel, progress| match act {
                Act::WaitForCancel => {
                    progress(7);
                    for _ in 0..1000 {
                        if cancel.load(Ordering::Relaxed) {
                            return Ok(None);
                        }
                        std::thread::sleep(Duration::from_millis(10));
                    }
                    Err("never cancelled".into())
                }
                Act::Panic => panic!("the probe broke"),
                Act::Answer(n) => Ok(Some(n)),
                Act::Wrong => Err("refused before it ran".into()),
            });
            Ok((Self { ended: None }, budget, work))
        }
        fn check(act: &Act, _: &Lab) -> Result<(), CommandError> {
            match act {
                Act::Wrong => Err(CommandError::bad("a wrong probe")),
                _ => Ok(()),
            }
        }
        fn started_note(&self, info: &JobInfo) -> String {
            format!("probe {} started", info.id)
        }
        fn progress(&mut self, _: &JobInfo, p: u32, _: &Lab) -> Option<u32> {
            Some(p)
        }
        fn finish(
            &mut self,
            info: &JobInfo,
            result: Result<Option<u32>, String>,
            shelf: &mut Vec<u32>,
            _: &mut Lab,
        ) -> String {
            let text = match result {
                Ok(Some(n)) => {
                    shelf.push(n);
                    format!("answered {n}")
                }
                Ok(None) => "cancelled".to_string(),
                Err(e) => format!("failed: {e}"),
            };
            self.ended = Some(text.clone());
            format!("probe {}: {text}", info.id)
        }
        fn ended(&self, _: &JobInfo) -> Option<String> {
            self.ended.clone()
        }
        fn status(&self, _: &JobInfo) -> Option<String> {
            self.ended.clone()
        }
        fn busy(&self, _: &JobInfo) -> CommandError {
            CommandError::conflict("a probe is running")
        }
        fn wrap(id: u64, report: Report<Self>) -> JobReport {
            JobReport::Probe(id, report)
        }
        fn new_run(_: &mut Vec<u32>, forgotten: Option<(&Self, &JobInfo)>) -> Option<String> {
            forgotten.map(|(_, info)| format!("probe {} dropped", info.id))
        }
    }

    impl announce::Announce for Probe {
        fn progress_event(id: u64, tick: u32) -> Event {
            Event::State {
                what: format!("probe {id} at {tick}"),
                t: 0.0,
            }
        }
        fn ended_event(id: u64, ended: String) -> Event {
            Event::State {
                what: format!("probe {id} ended: {ended}"),
                t: 0.0,
            }
        }
        fn record(&self, _: &JobInfo, _: &mut Recorder, _: &World) {}
    }

    /// The slot's threads report here instead of to the worker.
    fn reports() -> (Reports, mpsc::Receiver<JobReport>) {
        let (tx, rx) = mpsc::channel();
        let tx = std::sync::Mutex::new(tx);
        let reports: Reports = Arc::new(move |r| {
            let _ = tx.lock().map(|t| t.send(r));
        });
        (reports, rx)
    }

    /// The next report of the probe kind, within 10 s.
    fn next(rx: &mpsc::Receiver<JobReport>) -> (u64, Report<Probe>) {
        match rx.recv_timeout(Duration::from_secs(10)) {
            Ok(JobReport::Probe(id, r)) => (id, r),
            Ok(other) => panic!("a report of another kind: {other:?}"),
            Err(e) => panic!("no report within 10 s: {e}"),
        }
    }

    fn said(events: &mut broadcast::Receiver<Event>) -> String {
        match events.try_recv() {
            Ok(Event::State { what, .. }) => what,
            Ok(Event::Error { message }) => format!("error: {message}"),
            Ok(_) => "another event".into(),
            Err(e) => format!("no event ({e})"),
        }
    }

    /// The slot's rules, on a kind that forgets its jobs on a new run (the other two
    /// rules are the server tests' spectra and knocks): one at a time (the second refused as the kind says, a wrong
    /// request refused as wrong whatever runs), its
    /// progress announced, a cancel seen by its work and reported back as a cancel, a panic
    /// reported back as a failure with its message (the slot free again after each), what
    /// the kind keeps, and a new run that forgets a running job at once (announcing it) and
    /// drops its late report.
    #[test]
    fn a_slot_runs_cancels_reports_and_forgets_its_jobs() {
        let world = crate::engine::io::shipped::preset("spec-default")
            .and_then(|p| p.world().map_err(|e| e.to_string()))
            .expect("the shipped state loads");
        let (events_tx, mut events) = broadcast::channel(64);
        let (reports, rx) = reports();
        let mut lab = Lab {
            world: &world,
            run: 1,
            events: &events_tx,
            recorder: None,
            slipping: false,
            ring: None,
        };
        let mut slot = Slot::<Probe>::default();

        let (note, id, budget) = slot
            .start(Act::WaitForCancel, &lab, &reports)
            .expect("starts");
        assert_eq!((id, budget.grain_steps), (1, world.n_grains() as f64));
        assert_eq!(
            note.as_deref(),
            Some("probe 1 started (at most 1.10e3 grain-steps and 0 MB on 1 thread)")
        );
        let refused = slot.start(Act::Answer(1), &lab, &reports).unwrap_err();
        assert_eq!(
            (refused.kind, refused.error.as_str()),
            (ErrorKind::Conflict, "a probe is running")
        );
        let wrong = slot.start(Act::Wrong, &lab, &reports).unwrap_err();
        assert_eq!(
            (wrong.kind, wrong.error.as_str()),
            (ErrorKind::BadInput, "a wrong probe"),
            "a wrong request is told so first"
        );
        assert_eq!(slot.running(), 1);
        let (pid, progress) = next(&rx);
        assert_eq!(slot.report(pid, progress, &mut lab), None);
        assert_eq!(said(&mut events), "probe 1 at 7");
        slot.cancel(lab.run)
            .expect("a running probe can be cancelled");
        let (did, done) = next(&rx);
        assert!(
            matches!(done, Report::Done(Ok(None))),
            "a cancel ends as one"
        );
        assert_eq!(
            slot.report(did, done, &mut lab).as_deref(),
            Some("probe 1: cancelled")
        );
        assert_eq!(said(&mut events), "probe 1 ended: cancelled");
        assert_eq!(slot.running(), 0);
        assert_eq!(slot.status(lab.run), Some(Some("cancelled".to_string())));
        assert_eq!(slot.cancel(lab.run).unwrap_err().error, Probe::NONE_RUNNING);

        slot.start(Act::Panic, &lab, &reports)
            .expect("starts again");
        let (id2, done) = next(&rx);
        assert_eq!(id2, 2);
        let note = slot.report(id2, done, &mut lab).unwrap_or_default();
        assert!(note.contains("failed: the probe broke"), "{note}");
        assert_eq!(said(&mut events), "error: probe 2 failed: the probe broke");
        assert_eq!(said(&mut events), "probe 2 ended: failed: the probe broke");

        slot.start(Act::Answer(42), &lab, &reports)
            .expect("starts after a panic");
        let (id3, done) = next(&rx);
        assert_eq!(
            slot.report(id3, done, &mut lab).as_deref(),
            Some("probe 3: answered 42")
        );
        assert_eq!(slot.shelf, vec![42]);
        assert_eq!(said(&mut events), "probe 3 ended: answered 42");

        slot.start(Act::WaitForCancel, &lab, &reports)
            .expect("starts");
        let (id4, progress) = next(&rx);
        slot.report(id4, progress, &mut lab);
        assert_eq!(said(&mut events), "probe 4 at 7");
        lab.run = 2;
        slot.new_run(&lab);
        assert_eq!(said(&mut events), "probe 4 ended: probe 4 dropped");
        assert_eq!((slot.running(), slot.status(lab.run)), (0, None));
        let (late, done) = next(&rx);
        assert_eq!(late, 4);
        assert!(
            matches!(done, Report::Done(Ok(None))),
            "the new run cancelled the forgotten job's work"
        );
        assert_eq!(
            slot.report(late, done, &mut lab),
            None,
            "a forgotten job's end is dropped"
        );
        assert!(
            said(&mut events).starts_with("no event"),
            "and says nothing"
        );
        let (_, id5, _) = slot
            .start(Act::Answer(5), &lab, &reports)
            .expect("a new run's probe");
        assert_eq!(id5, 5, "ids go on across runs");
        let (_, done) = next(&rx);
        assert_eq!(
            slot.report(id5, done, &mut lab).as_deref(),
            Some("probe 5: answered 5")
        );
        // every job reported back exactly once: nothing more comes
        assert!(rx.recv_timeout(Duration::from_millis(200)).is_err());
    }
}
