//! The error a command to the worker answers: its kind (which the server maps to an HTTP
//! status) and a message naming the field. Used by the worker's API types, the scan's request
//! and the server.

use serde::Serialize;

/// Why a command was refused or failed (the server maps each kind to its HTTP status).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorKind {
    /// The request itself is wrong (a value out of range, a state file refused).
    BadInput,
    /// The request is fine but conflicts with what is going on (two spectra running, nothing
    /// to cancel, a preparation already running).
    Conflict,
    /// Handling the command failed inside the program; the worker goes on.
    Internal,
    /// The worker is gone.
    Stopped,
}

/// An error answered to a command: its kind and a message naming the field.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CommandError {
    /// What sort of error.
    pub kind: ErrorKind,
    /// What is wrong.
    pub error: String,
}

impl CommandError {
    /// A bad-input error.
    pub fn bad(msg: impl Into<String>) -> Self {
        Self {
            kind: ErrorKind::BadInput,
            error: msg.into(),
        }
    }
    pub(crate) fn conflict(msg: impl Into<String>) -> Self {
        Self {
            kind: ErrorKind::Conflict,
            error: msg.into(),
        }
    }
    pub(crate) fn internal(msg: impl Into<String>) -> Self {
        Self {
            kind: ErrorKind::Internal,
            error: msg.into(),
        }
    }
    pub(crate) fn stopped(msg: impl Into<String>) -> Self {
        Self {
            kind: ErrorKind::Stopped,
            error: msg.into(),
        }
    }
}
