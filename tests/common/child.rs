//! Child processes of the tests: every one in a process group of its own ([`Group`]), ended
//! with all it started when its guard drops (at the end of a test or while the test panics),
//! and by the kernel when the test process dies without unwinding;
//! the release binary as `fault-lab serve --port 0`; its resident memory. Shared by the tests
//! (`mod common`) and the lab bench (`#[path]`).
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A child started in a new process group (its pid is the group's id), so that whatever it
/// starts (a browser under its driver, the native viewer under rerun's Python entry point, the
/// task processes of a sweep) is in the group too. Dropping the guard sends SIGKILL to the
/// whole group, reaps the child and waits until no member is left: nothing a test starts
/// outlives it, whether the test passes or panics.
pub struct Group {
    child: Child,
    ended: bool,
}

impl Group {
    /// Start `cmd` in a process group of its own, killed by the kernel if the test process
    /// dies without unwinding (an abort or a signal: no guard drops then).
    pub fn spawn(cmd: &mut Command) -> std::io::Result<Group> {
        extern "C" {
            fn prctl(option: i32, ...) -> i32;
        }
        /// prctl's PR_SET_PDEATHSIG: the signal the child gets when its parent thread ends.
        const PR_SET_PDEATHSIG: i32 = 1;
        const SIGKILL: i32 = 9;
        // SAFETY: between fork and exec only prctl (async-signal-safe) runs
        unsafe {
            cmd.pre_exec(|| {
                if prctl(PR_SET_PDEATHSIG, SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = cmd.process_group(0).spawn()?;
        Ok(Group {
            child,
            ended: false,
        })
    }

    /// The group's id (the child's pid).
    pub fn pgid(&self) -> u32 {
        self.child.id()
    }

    /// Whether any process of the group is alive (`kill -0` to the group; a zombie that no
    /// one has reaped yet counts).
    pub fn alive(&self) -> bool {
        group_alive(self.pgid())
    }

    /// End the group now: SIGKILL to every member, reap the child, and wait (≤ 10 s) until
    /// no member is left. Returns whether the group is gone.
    pub fn end(&mut self) -> bool {
        if !self.ended {
            self.ended = true;
            let _ = Command::new("kill")
                .args(["-KILL", "--", &format!("-{}", self.pgid())])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status();
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        let t0 = Instant::now();
        while self.alive() {
            if t0.elapsed() > Duration::from_secs(10) {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        true
    }

    /// End the group and fail the test if any member survives.
    pub fn end_and_check(mut self) {
        let pgid = self.pgid();
        assert!(
            self.end(),
            "process group {pgid} still has members 10 s after SIGKILL"
        );
    }
}

impl std::ops::Deref for Group {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.child
    }
}

impl std::ops::DerefMut for Group {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.child
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        if !self.end() {
            eprintln!(
                "process group {} still has members 10 s after SIGKILL",
                self.pgid()
            );
        }
    }
}

/// Whether any process of group `pgid` exists.
pub fn group_alive(pgid: u32) -> bool {
    Command::new("kill")
        .args(["-0", "--", &format!("-{pgid}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// A TCP port on 127.0.0.1 that was free a moment ago (for a child process to listen at).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free local port")
        .port()
}

/// `fault-lab serve --port 0` with `args` in a process group of its own; returns its guard
/// (which ends it when dropped) and its base URL.
pub fn spawn_server(args: &[&str]) -> (Group, String) {
    let mut child = Group::spawn(
        Command::new(env!("CARGO_BIN_EXE_fault-lab"))
            .args(["serve", "--port", "0", "--threads", "1"])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    )
    .expect("start fault-lab serve");
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    // keep both pipes drained, so the server never blocks on (or dies of) a full pipe
    std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
    let mut err = child.stderr.take().unwrap();
    std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .trim_end_matches('/')
        .to_string();
    (child, url)
}

/// Resident memory now and at its peak [MB].
pub fn rss_mb(pid: u32) -> (f64, f64) {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let kb = |key: &str| -> f64 {
        s.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::NAN)
    };
    (kb("VmRSS:") / 1024.0, kb("VmHWM:") / 1024.0)
}

/// Send `sig` (e.g. "-INT") to the child.
pub fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig} failed");
}

/// The child's exit status if it exits within `within`.
pub fn wait_exit(child: &mut Child, within: Duration) -> Option<std::process::ExitStatus> {
    let t0 = Instant::now();
    while t0.elapsed() < within {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    None
}
