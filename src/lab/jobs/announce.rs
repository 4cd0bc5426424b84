//! How each kind of job shows in the lab's vocabulary: its progress and its end as the lab's
//! events (`lab::api::Event`, the WebSocket's `*_progress` and `*_ended` messages) and its
//! result as the recording's entities (`lab::recorder`). A kind's own file says what it
//! measures and keeps; this one, which names the events and the recorder beside the kinds'
//! types, says how that is announced, so that the kinds need not name the events whose
//! messages carry their statuses.

use super::knock::KnockJob;
use super::mode::ModeJob;
use super::scan::ScanJob;
use super::spectrum::SpectrumJob;
use super::twins::TwinsJob;
use super::{step_at, Job, JobInfo};
use crate::engine::World;
use crate::lab::api::Event;
use crate::lab::recorder::Recorder;

/// A kind's events and recording.
pub trait Announce: Job {
    /// The event of a piece of progress of job `id`.
    fn progress_event(id: u64, tick: Self::Tick) -> Event;
    /// The event of the end of job `id`.
    fn ended_event(id: u64, ended: Self::Ended) -> Event;
    /// Write the finished job into the recording (`live` the live world now).
    fn record(&self, info: &JobInfo, rec: &mut Recorder, live: &World);
}

impl Announce for SpectrumJob {
    fn progress_event(_: u64, tick: std::convert::Infallible) -> Event {
        // a replica announces no progress
        match tick {}
    }
    fn ended_event(id: u64, spectrum: Self::Ended) -> Event {
        Event::SpectrumDone { id, spectrum }
    }
    fn record(&self, info: &JobInfo, rec: &mut Recorder, live: &World) {
        if let Some(s) = self.ended(info) {
            rec.log_spectrum(&s, live.step);
        }
    }
}

impl Announce for ScanJob {
    fn progress_event(id: u64, (done, total): (usize, usize)) -> Event {
        Event::ScanProgress { id, done, total }
    }
    fn ended_event(_: u64, status: Self::Ended) -> Event {
        Event::ScanEnded {
            status: Box::new(status),
        }
    }
    fn record(&self, info: &JobInfo, rec: &mut Recorder, live: &World) {
        let s = self.status(info);
        if let Some(r) = &s.result {
            let from = s.started_at;
            rec.log_scan(r, from, step_at(live, from), live.time());
        }
    }
}

impl Announce for KnockJob {
    fn progress_event(id: u64, (followed, horizon): (f64, f64)) -> Event {
        Event::KnockProgress {
            id,
            followed,
            horizon,
        }
    }
    fn ended_event(_: u64, status: Self::Ended) -> Event {
        Event::KnockEnded {
            status: Box::new(status),
        }
    }
    fn record(&self, info: &JobInfo, rec: &mut Recorder, live: &World) {
        let s = self.status(info);
        let Some(r) = &s.result else {
            return;
        };
        // only a clean ring of this run stands for the fault's
        if let (Some(w), true, true) = (r.omega_ring, r.clean, info.current_run) {
            rec.log_omega_ring(&format!(
                "ω_ring = {w:.4} rad/time, measured by knock {} of the session at t = {:.2}",
                info.id, r.t
            ));
        }
        rec.log_knock(r, r.t, step_at(live, r.t), live.time());
    }
}

impl Announce for ModeJob {
    fn progress_event(id: u64, (phase, elapsed_s): Self::Tick) -> Event {
        Event::ModeProgress {
            id,
            phase,
            elapsed_s,
        }
    }
    fn ended_event(_: u64, status: Self::Ended) -> Event {
        Event::ModeEnded {
            status: Box::new(status),
        }
    }
    fn record(&self, info: &JobInfo, rec: &mut Recorder, live: &World) {
        // a mode of an earlier run is not drawn on this one's grains
        let s = self.status(info);
        if let (Some(r), true) = (&s.result, info.current_run) {
            rec.log_mode(r, r.t, step_at(live, r.t), live.time());
        }
    }
}

impl Announce for TwinsJob {
    fn progress_event(id: u64, (followed, horizon): (f64, f64)) -> Event {
        Event::TwinsProgress {
            id,
            followed,
            horizon,
        }
    }
    fn ended_event(_: u64, status: Self::Ended) -> Event {
        Event::TwinsEnded {
            status: Box::new(status),
        }
    }
    fn record(&self, info: &JobInfo, rec: &mut Recorder, live: &World) {
        rec.log_twins(&self.status(info), live.dt());
    }
}
