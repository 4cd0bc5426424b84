//! The recording's way to a running Rerun viewer: a sink that never holds the recording (nor
//! the simulation) back. Rerun's own gRPC sink blocks its caller when the viewer is slow or
//! not there; here messages go into a queue bounded in bytes, a thread of its own hands them
//! to the gRPC sink, and what does not fit is dropped and counted. The file beside it is
//! never delayed, and a viewer started later receives what follows.

use rerun::external::re_log_types::LogMsg;
use rerun::sink::{GrpcSink, LogSink, SinkFlushError};
use rerun::SizeBytes as _;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;

/// Largest amount of recording waiting for the viewer [bytes] (about 25 time units of the
/// shipped system, checkpoints included).
pub(crate) const VIEWER_QUEUE_BYTES: u64 = 64 << 20;
/// Longest a flush waits for the viewer (a viewer that is gone must not delay shutdown).
pub(crate) const VIEWER_FLUSH_TIMEOUT: Duration = Duration::from_secs(3);
/// How long a flush waits for a viewer that takes nothing.
pub(crate) const STALL: Duration = Duration::from_millis(300);

enum Forward {
    Message(LogMsg, u64),
    Flush(std::sync::mpsc::Sender<Result<(), String>>, Duration),
}

/// A non-blocking sink in front of Rerun's gRPC sink.
pub(crate) struct ViewerSink {
    queue: SyncSender<Forward>,
    queued_bytes: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
}

impl ViewerSink {
    /// Start the forwarding thread towards the viewer at `uri`.
    pub(crate) fn new(uri: rerun::external::re_uri::ProxyUri) -> std::io::Result<Self> {
        let (queue, rx) = sync_channel::<Forward>(4096);
        let queued_bytes = Arc::new(AtomicU64::new(0));
        let bytes = queued_bytes.clone();
        std::thread::Builder::new()
            .name("rerun-viewer-sink".into())
            .spawn(move || {
                let grpc = GrpcSink::new(uri);
                for f in rx {
                    match f {
                        Forward::Message(m, size) => {
                            grpc.send(m);
                            bytes.fetch_sub(size, Ordering::Relaxed);
                        }
                        Forward::Flush(done, timeout) => {
                            let _ =
                                done.send(grpc.flush_blocking(timeout).map_err(|e| e.to_string()));
                        }
                    }
                }
            })?;
        Ok(Self {
            queue,
            queued_bytes,
            dropped: Arc::new(AtomicU64::new(0)),
        })
    }

    /// Messages dropped so far (the viewer was not keeping up, or not there).
    pub(crate) fn dropped(&self) -> Arc<AtomicU64> {
        self.dropped.clone()
    }
}

impl LogSink for ViewerSink {
    fn send(&self, msg: LogMsg) {
        let size = msg.total_size_bytes();
        if self.queued_bytes.load(Ordering::Relaxed) + size > VIEWER_QUEUE_BYTES {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        self.queued_bytes.fetch_add(size, Ordering::Relaxed);
        match self.queue.try_send(Forward::Message(msg, size)) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.queued_bytes.fetch_sub(size, Ordering::Relaxed);
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Waits while the viewer takes what is queued, but gives up as soon as it stops taking
    /// (for [`STALL`]): a viewer that is gone costs the caller (the recording's one forwarding
    /// thread, which the file shares) at most that.
    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        let start = std::time::Instant::now();
        let timeout = timeout.min(VIEWER_FLUSH_TIMEOUT);
        let mut last = self.queued_bytes.load(Ordering::Relaxed);
        let mut last_progress = start;
        while last > 0 {
            std::thread::sleep(Duration::from_millis(20));
            let now = self.queued_bytes.load(Ordering::Relaxed);
            if now < last {
                last_progress = std::time::Instant::now();
            }
            last = now;
            if last_progress.elapsed() > STALL || start.elapsed() > timeout {
                return Err(SinkFlushError::failed(
                    "the Rerun viewer is not taking the stream (not there, or not keeping up)",
                ));
            }
        }
        let (done, answer) = std::sync::mpsc::channel();
        let left = timeout.saturating_sub(start.elapsed());
        if self.queue.try_send(Forward::Flush(done, left)).is_err() {
            return Err(SinkFlushError::failed("the viewer's stream is closed"));
        }
        match answer.recv_timeout(left) {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(SinkFlushError::failed(e)),
            Err(_) => Err(SinkFlushError::Timeout),
        }
    }
}
