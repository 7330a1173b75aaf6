//! The API's own accept loop: what `axum::serve` does, plus the limits a long-running daemon on a
//! bridge needs against slow or hostile clients (issue 15, item 6).
//!
//! `axum::serve` has no header-read timeout, no idle timeout, no connection cap and a graceful
//! shutdown without a deadline: 3,000 half-open connections were never closed, 1,100 exhausted a
//! 1,024 fd limit, and a client holding a half-sent request kept SIGTERM from completing. Here
//! every connection is served by hyper's HTTP/1 connection with
//!
//! - a **header-read timeout** ([`ApiConfig::header_timeout`]): the request head must be complete
//!   within it from the moment the server waits for one (a new connection, or the next request
//!   on a kept-alive one), so it also bounds keep-alive idleness;
//! - an **idle timeout** ([`ApiConfig::idle_timeout`]): a connection on which no byte moves in
//!   either direction for that long is closed (a client that stops reading its response, or
//!   stalls for longer than the body timeout's 408 could be sent);
//! - a **connection cap** ([`ApiConfig::max_connections`]): a connection over it is answered with
//!   a JSON 503 and closed at once (it never holds a slot), with a warning in the log at most
//!   every 10 s saying how many were refused;
//! - a **graceful shutdown with a deadline** ([`ApiConfig::shutdown_timeout`]): on shutdown the
//!   listener closes, idle connections close, requests in flight may finish, and whatever is
//!   still open at the deadline is dropped.
//!
//! hyper answers a request it cannot parse (400), whose URI is too long (414) or whose head is
//! too large (431) by itself, with an empty body. [`ErrorBodyIo`] rewrites exactly those
//! automatic responses (a 400/414/431 head with `content-length: 0`; the router never sends an
//! error without a JSON body) into the API's JSON error body, built in `error.rs`.

use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::task::{Context, Poll, ready};
use std::time::{Duration, Instant};

use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use super::error;
use super::state::ApiConfig;

/// Largest request head (request line and headers) accepted, bytes; a larger one is 431. Above
/// hyper's 65,534-byte URI limit (414), so a long URI is named as such.
pub(crate) const MAX_HEAD_BYTES: usize = 96 * 1024;

/// Serves `app` on `listener` with the limits of `config` until `shutdown` completes; then stops
/// accepting, lets the connections finish for at most `config.shutdown_timeout` and drops the
/// rest.
pub(crate) async fn serve_with_limits(
    listener: TcpListener,
    app: Router,
    config: &ApiConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> io::Result<()> {
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(config.header_timeout)
        // Without it hyper waits for a head over its ~400 kB buffer until the header timeout.
        .max_header_size(MAX_HEAD_BYTES)
        .keep_alive(true);
    let http = Arc::new(http);
    let slots = Arc::new(Semaphore::new(config.max_connections.max(1)));
    let graceful = GracefulShutdown::new();
    let mut tasks = JoinSet::new();
    let mut refused = Refused::default();
    let mut accept_errors = RateLimited::default();
    let idle = config.idle_timeout;
    let epoch = Instant::now();
    tokio::pin!(shutdown);
    loop {
        let stream = tokio::select! {
            _ = &mut shutdown => break,
            // Reap finished connection tasks so the set does not grow.
            Some(_) = tasks.join_next(), if !tasks.is_empty() => continue,
            r = listener.accept() => match r {
                Ok((s, _)) => s,
                Err(e) => {
                    // EMFILE/ENFILE: out of descriptors. Wait a little instead of spinning; the
                    // timeouts free descriptors.
                    if let Some(n) = accept_errors.tick() {
                        tracing::error!(error = %e, repeated = n, "the API cannot accept connections (out of file descriptors? see LimitNOFILE and max_connections)");
                    }
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
        };
        let Ok(permit) = slots.clone().try_acquire_owned() else {
            refused.refuse(stream, config.max_connections);
            continue;
        };
        let _ = stream.set_nodelay(true);
        let activity = Arc::new(AtomicU64::new(0));
        let io = TokioIo::new(ErrorBodyIo::new(stream, activity.clone(), epoch));
        let conn = http.serve_connection(io, TowerToHyperService::new(app.clone()));
        let conn = graceful.watch(conn);
        tasks.spawn(async move {
            tokio::select! {
                r = conn => {
                    if let Err(e) = r {
                        tracing::debug!(error = %e, "API connection ended with an error");
                    }
                }
                _ = idle_expired(&activity, epoch, idle) => {
                    tracing::debug!(idle_s = idle.as_secs_f64(), "closing an idle API connection");
                }
            }
            drop(permit);
        });
    }
    drop(listener);
    let open = graceful.count();
    tracing::info!(
        open,
        deadline_s = config.shutdown_timeout.as_secs_f64(),
        "API shutting down: no new connections; waiting for the open ones"
    );
    if tokio::time::timeout(config.shutdown_timeout, graceful.shutdown())
        .await
        .is_err()
    {
        tracing::warn!(
            still_open = tasks.len(),
            "API shutdown deadline reached: dropping the connections still open"
        );
    }
    tasks.abort_all();
    while tasks.join_next().await.is_some() {}
    Ok(())
}

/// Completes once nothing has moved on the connection for `idle`.
async fn idle_expired(activity: &AtomicU64, epoch: Instant, idle: Duration) {
    loop {
        let last = epoch + Duration::from_millis(activity.load(Ordering::Relaxed));
        let due = last + idle;
        let now = Instant::now();
        if now >= due {
            return;
        }
        tokio::time::sleep(due - now).await;
    }
}

/// At most one log line per interval, counting the events in between.
#[derive(Default)]
struct RateLimited {
    last: Option<Instant>,
    since: u64,
}

impl RateLimited {
    const EVERY: Duration = Duration::from_secs(10);

    /// `Some(n)` when a line is due, with the number of events since the last one.
    fn tick(&mut self) -> Option<u64> {
        self.since += 1;
        let due = self.last.is_none_or(|t| t.elapsed() >= Self::EVERY);
        due.then(|| {
            self.last = Some(Instant::now());
            std::mem::take(&mut self.since)
        })
    }
}

/// Connections refused over the cap.
#[derive(Default)]
struct Refused(RateLimited);

impl Refused {
    /// Writes a JSON 503 without waiting (a fresh socket's send buffer takes it) and closes.
    fn refuse(&mut self, stream: TcpStream, cap: usize) {
        if let Some(n) = self.0.tick() {
            tracing::warn!(
                max_connections = cap,
                refused = n,
                "API connection limit reached: refusing new connections (max_connections in [daemon] api_max_connections)"
            );
        }
        let _ = stream.try_write(&error::over_capacity_response(cap));
        drop(stream);
    }
}

/// The socket, recording when bytes last moved (for the idle timeout) and giving hyper's
/// automatic 400/414/431 responses the JSON error body.
pub(crate) struct ErrorBodyIo {
    inner: TcpStream,
    activity: Arc<AtomicU64>,
    epoch: Instant,
    /// A rewritten response still to be written, and how much of it is.
    pending: Vec<u8>,
    pending_at: usize,
}

impl ErrorBodyIo {
    fn new(inner: TcpStream, activity: Arc<AtomicU64>, epoch: Instant) -> Self {
        let s = Self {
            inner,
            activity,
            epoch,
            pending: Vec::new(),
            pending_at: 0,
        };
        s.touch();
        s
    }

    fn touch(&self) {
        let ms = self.epoch.elapsed().as_millis() as u64;
        self.activity.store(ms, Ordering::Relaxed);
    }

    fn drain(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        while self.pending_at < self.pending.len() {
            let n =
                ready!(Pin::new(&mut self.inner).poll_write(cx, &self.pending[self.pending_at..]))?;
            if n == 0 {
                return Poll::Ready(Err(io::ErrorKind::WriteZero.into()));
            }
            self.pending_at += n;
            self.touch();
        }
        self.pending.clear();
        self.pending_at = 0;
        Poll::Ready(Ok(()))
    }
}

/// hyper's automatic response for a request it could not parse: a 400, 414 or 431 status line
/// with `content-length: 0`. Returns the status.
fn automatic_error_status(buf: &[u8]) -> Option<u16> {
    let status = match buf.get(..12)? {
        b"HTTP/1.1 400" => 400,
        b"HTTP/1.1 414" => 414,
        b"HTTP/1.1 431" => 431,
        _ => return None,
    };
    let end = buf.windows(4).position(|w| w == b"\r\n\r\n")?;
    let head = &buf[..end + 2];
    let empty = head
        .windows(19)
        .any(|w| w.eq_ignore_ascii_case(b"\r\ncontent-length: 0"))
        && head.len() + 2 == buf.len();
    empty.then_some(status)
}

impl AsyncRead for ErrorBodyIo {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.inner).poll_read(cx, buf);
        if matches!(r, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            self.touch();
        }
        r
    }
}

impl AsyncWrite for ErrorBodyIo {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        ready!(self.drain(cx))?;
        if let Some(status) = automatic_error_status(buf) {
            tracing::debug!(status, "HTTP-layer error answered with a JSON body");
            self.pending = error::http_layer_response(status);
            self.pending_at = 0;
            // The original bytes are taken; the rewritten ones go out now or on flush.
            let _ = self.drain(cx)?;
            return Poll::Ready(Ok(buf.len()));
        }
        let r = Pin::new(&mut self.inner).poll_write(cx, buf);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            self.touch();
        }
        r
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        ready!(self.drain(cx))?;
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        ready!(self.drain(cx))?;
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    // Not vectored: hyper then hands each response head to `poll_write` in one piece, which the
    // rewrite of its automatic error responses relies on.
    fn is_write_vectored(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_hypers_empty_400_414_431_are_rewritten() {
        let auto = b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-length: 0\r\ndate: Fri, 18 Dec 2026 07:00:00 GMT\r\n\r\n";
        assert_eq!(automatic_error_status(auto), Some(431));
        let uri = b"HTTP/1.1 414 URI Too Long\r\ncontent-length: 0\r\n\r\n";
        assert_eq!(automatic_error_status(uri), Some(414));
        // The router's own errors carry a JSON body.
        let ours = b"HTTP/1.1 400 Bad Request\r\ncontent-type: application/json\r\ncontent-length: 10\r\n\r\n";
        assert_eq!(automatic_error_status(ours), None);
        // A 10-byte body is not "0".
        let ten = b"HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\n\r\n0123456789";
        assert_eq!(automatic_error_status(ten), None);
        let ok = b"HTTP/1.1 200 OK\r\ncontent-length: 0\r\n\r\n";
        assert_eq!(automatic_error_status(ok), None);
    }

    #[test]
    fn rate_limited_counts_between_lines() {
        let mut r = RateLimited::default();
        assert_eq!(r.tick(), Some(1));
        assert_eq!(r.tick(), None);
        assert_eq!(r.tick(), None);
        r.last = Some(Instant::now() - RateLimited::EVERY);
        assert_eq!(r.tick(), Some(3));
    }
}
