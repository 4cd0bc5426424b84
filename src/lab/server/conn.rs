//! The lab's TCP connections, bounded before HTTP sees them: at most [`MAX_CONNECTIONS`] open
//! at once and [`MAX_PER_CLIENT`] from one address (more are closed as they are accepted); a
//! connection that sends nothing within [`HEADER_TIMEOUT`] of opening, or carries no byte
//! either way for [`IDLE_TIMEOUT`], is closed. A WebSocket session stays alive through the
//! server's own pings (`ws.rs`), and an upload through its minimum rate (`mod.rs`).

use std::collections::HashMap;
use std::future::Future;
use std::net::{IpAddr, SocketAddr};
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::time::{Instant, Sleep};

/// Connections open at once.
pub const MAX_CONNECTIONS: usize = 1024;
/// Connections open at once from one client address (a browser opens about ten; the
/// WebSocket limit is 64 sessions).
pub const MAX_PER_CLIENT: usize = 128;
/// A new connection must send its first byte within this.
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(10);
/// A connection with no traffic either way for this long is closed.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(120);

/// The open connections, in all and by client address.
#[derive(Default)]
struct Open {
    total: usize,
    by_client: HashMap<IpAddr, usize>,
}

/// A TCP listener that keeps to the bounds of the module doc.
pub(crate) struct GuardedListener {
    inner: TcpListener,
    open: Arc<Mutex<Open>>,
}

impl GuardedListener {
    pub(crate) fn new(inner: TcpListener) -> Self {
        Self {
            inner,
            open: Arc::default(),
        }
    }

    /// A place for a connection from `ip`, if the bounds allow one.
    fn admit(&self, ip: IpAddr) -> Option<Slot> {
        let mut open = self.open.lock().ok()?;
        let mine = open.by_client.get(&ip).copied().unwrap_or(0);
        if open.total >= MAX_CONNECTIONS || mine >= MAX_PER_CLIENT {
            return None;
        }
        open.total += 1;
        *open.by_client.entry(ip).or_insert(0) += 1;
        Some(Slot {
            open: self.open.clone(),
            ip,
        })
    }
}

/// A connection's place among the open ones, given back when it closes.
struct Slot {
    open: Arc<Mutex<Open>>,
    ip: IpAddr,
}

impl Drop for Slot {
    fn drop(&mut self) {
        if let Ok(mut open) = self.open.lock() {
            open.total = open.total.saturating_sub(1);
            if let Some(n) = open.by_client.get_mut(&self.ip) {
                *n = n.saturating_sub(1);
                if *n == 0 {
                    open.by_client.remove(&self.ip);
                }
            }
        }
    }
}

impl axum::serve::Listener for GuardedListener {
    type Io = GuardedStream;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        loop {
            match self.inner.accept().await {
                Ok((io, addr)) => match self.admit(addr.ip()) {
                    Some(slot) => {
                        let _ = io.set_nodelay(true);
                        return (
                            GuardedStream {
                                io,
                                _slot: slot,
                                deadline: Box::pin(tokio::time::sleep(HEADER_TIMEOUT)),
                            },
                            addr,
                        );
                    }
                    // over a bound: the connection is closed as it is dropped
                    None => drop(io),
                },
                // too many open files, or a connection reset before it was accepted: wait a
                // little and go on (as axum's own listener does)
                Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
            }
        }
    }

    fn local_addr(&self) -> std::io::Result<Self::Addr> {
        self.inner.local_addr()
    }
}

/// A connection with its deadline: the first byte's at first, then the idle one, pushed on
/// by every byte read or written.
pub(crate) struct GuardedStream {
    io: TcpStream,
    _slot: Slot,
    deadline: Pin<Box<Sleep>>,
}

impl GuardedStream {
    fn expired(&mut self, cx: &mut Context<'_>) -> bool {
        self.deadline.as_mut().poll(cx).is_ready()
    }

    fn touched(&mut self) {
        self.deadline.as_mut().reset(Instant::now() + IDLE_TIMEOUT);
    }
}

fn timed_out() -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::TimedOut,
        "the connection carried nothing for too long",
    )
}

impl AsyncRead for GuardedStream {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        match Pin::new(&mut self.io).poll_read(cx, buf) {
            Poll::Ready(Ok(())) => {
                if buf.filled().len() > before {
                    self.touched();
                }
                Poll::Ready(Ok(()))
            }
            Poll::Ready(Err(e)) => Poll::Ready(Err(e)),
            // nothing yet: the deadline's timer wakes the task when it passes
            Poll::Pending if self.expired(cx) => Poll::Ready(Err(timed_out())),
            Poll::Pending => Poll::Pending,
        }
    }
}

impl AsyncWrite for GuardedStream {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        match Pin::new(&mut self.io).poll_write(cx, data) {
            Poll::Ready(Ok(n)) => {
                if n > 0 {
                    self.touched();
                }
                Poll::Ready(Ok(n))
            }
            Poll::Pending if self.expired(cx) => Poll::Ready(Err(timed_out())),
            other => other,
        }
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        match Pin::new(&mut self.io).poll_write_vectored(cx, bufs) {
            Poll::Ready(Ok(n)) => {
                if n > 0 {
                    self.touched();
                }
                Poll::Ready(Ok(n))
            }
            Poll::Pending if self.expired(cx) => Poll::Ready(Err(timed_out())),
            other => other,
        }
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }
}
