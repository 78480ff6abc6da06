//! The Modbus TCP server (tokio-modbus) that serves the register map.
//!
//! Every read copies from one encoded [`InputImage`] (swapped whole by the pipeline), so a
//! request never mixes two results. Writes reach only the command block, only from addresses
//! in the allow-list (others get exception 01). Connections are capped: when a new client
//! comes and `max_clients` are connected, the one idle longest is closed. A connection that
//! completes no request for `idle_timeout` (silent, or trickling a byte at a time) is closed.
//! Nothing on an error path sleeps or panics the server: requests pass the
//! [`FrameFilter`] (counts the codec would trust made consistent) before tokio-modbus decodes
//! them, and a connection whose bytes cannot be decoded is dropped while the others carry on.

use std::future::Future;
use std::io;
use std::net::{IpAddr, SocketAddr};
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio_modbus::prelude::{ExceptionCode, Request, Response, SlaveRequest};
use tokio_modbus::server::Service;
use tokio_modbus::server::tcp::Server;
use tokio_util::sync::{CancellationToken, WaitForCancellationFutureOwned};

use super::registers::{COMMAND_BLOCK, CommandBlock, InputImage, MapException};
use super::wire::FrameFilter;

/// Server settings (the `[modbus]` section).
#[derive(Clone, Debug, PartialEq)]
pub struct ServerSettings {
    /// Addresses allowed to write the command block (empty: nobody).
    pub write_allow: Vec<IpAddr>,
    /// Most clients connected at once.
    pub max_clients: usize,
    /// A connection that completes no request for this long is closed.
    pub idle_timeout: Duration,
    /// The unit id this device answers to (besides 0 and 255, which Modbus TCP clients use
    /// for "the device at this address"); requests for another get exception 0B, as a
    /// gateway answers for a unit it does not have.
    pub unit_id: u8,
}

impl Default for ServerSettings {
    fn default() -> Self {
        ServerSettings {
            write_allow: vec![IpAddr::from([127, 0, 0, 1])],
            max_clients: 8,
            idle_timeout: Duration::from_secs(60),
            unit_id: 1,
        }
    }
}

/// What the server serves: the latest result image and the command block.
#[derive(Debug)]
pub struct PlcState {
    image: Mutex<Arc<InputImage>>,
    commands: Mutex<CommandBlock>,
    /// Requests answered (for the status line and tests).
    pub requests: AtomicU64,
    /// Clients connected now (`/metrics`).
    pub clients: AtomicUsize,
}

impl PlcState {
    /// State with an initial image.
    pub fn new(image: InputImage) -> Self {
        PlcState {
            image: Mutex::new(Arc::new(image)),
            commands: Mutex::new(CommandBlock::default()),
            requests: AtomicU64::new(0),
            clients: AtomicUsize::new(0),
        }
    }

    /// Publishes a new result image (what every following read sees).
    pub fn publish(&self, image: InputImage) {
        // The lock is held for a pointer swap only: the server's real-time thread never waits
        // on a lower-priority publisher that was preempted while allocating or freeing.
        let image = Arc::new(image);
        let old = std::mem::replace(
            &mut *self.image.lock().unwrap_or_else(|p| p.into_inner()),
            image,
        );
        drop(old);
    }

    /// Runs `f` on the command block (the pipeline takes pending commands here).
    pub fn with_commands<R>(&self, f: impl FnOnce(&mut CommandBlock) -> R) -> R {
        f(&mut self.commands.lock().unwrap_or_else(|p| p.into_inner()))
    }

    fn read(&self, addr: u16, qty: u16, holding: bool) -> Result<Vec<u16>, MapException> {
        if holding && addr >= COMMAND_BLOCK.0 {
            return self.with_commands(|c| c.read(addr, qty));
        }
        let image = self.image.lock().unwrap_or_else(|p| p.into_inner()).clone();
        image.read(addr, qty)
    }
}

fn exception(e: MapException) -> ExceptionCode {
    match e {
        MapException::IllegalFunction => ExceptionCode::IllegalFunction,
        MapException::IllegalDataAddress => ExceptionCode::IllegalDataAddress,
        MapException::IllegalDataValue => ExceptionCode::IllegalDataValue,
    }
}

/// One connection's service.
struct Connection {
    state: Arc<PlcState>,
    may_write: bool,
    unit_id: u8,
    activity: Arc<Mutex<Instant>>,
}

impl Service for Connection {
    type Request = SlaveRequest<'static>;
    type Response = Response;
    type Exception = ExceptionCode;
    type Future = std::future::Ready<Result<Response, ExceptionCode>>;

    fn call(&self, req: SlaveRequest<'static>) -> Self::Future {
        *self.activity.lock().unwrap_or_else(|p| p.into_inner()) = Instant::now();
        self.state.requests.fetch_add(1, Ordering::Relaxed);
        if ![0, 255, self.unit_id].contains(&req.slave) {
            return std::future::ready(Err(ExceptionCode::GatewayTargetDevice));
        }
        let s = &self.state;
        let result = match req.request {
            Request::ReadHoldingRegisters(a, q) => {
                s.read(a, q, true).map(Response::ReadHoldingRegisters)
            }
            Request::ReadInputRegisters(a, q) => {
                s.read(a, q, false).map(Response::ReadInputRegisters)
            }
            Request::WriteSingleRegister(a, v) => self
                .check_write()
                .and_then(|()| s.with_commands(|c| c.write(a, &[v])))
                .map(|()| Response::WriteSingleRegister(a, v)),
            Request::WriteMultipleRegisters(a, values) => self
                .check_write()
                .and_then(|()| s.with_commands(|c| c.write(a, &values)))
                .map(|()| Response::WriteMultipleRegisters(a, values.len() as u16)),
            _ => Err(MapException::IllegalFunction),
        };
        std::future::ready(result.map_err(exception))
    }
}

impl Connection {
    fn check_write(&self) -> Result<(), MapException> {
        if self.may_write {
            Ok(())
        } else {
            Err(MapException::IllegalFunction)
        }
    }
}

/// A connection in the table, for the client cap.
struct Entry {
    id: u64,
    activity: Arc<Mutex<Instant>>,
    close: CancellationToken,
}

/// The TCP stream of one client, closed when its token is cancelled (evicted, shut down) or
/// when no request completes for the idle timeout; what it reads goes through the
/// [`FrameFilter`] before the codec sees it.
struct Guarded {
    inner: TcpStream,
    filter: FrameFilter,
    /// Filtered bytes not yet handed to the codec, and how many of them were.
    ready: Vec<u8>,
    ready_at: usize,
    token: CancellationToken,
    closed: Pin<Box<WaitForCancellationFutureOwned>>,
    idle: Pin<Box<tokio::time::Sleep>>,
    idle_timeout: Duration,
    activity: Arc<Mutex<Instant>>,
    seen: Instant,
    /// Counts this connection in `clients` while it lives.
    state: Arc<PlcState>,
}

impl Drop for Guarded {
    fn drop(&mut self) {
        // Marks the table entry dead, whatever ended the connection.
        self.token.cancel();
        self.state.clients.fetch_sub(1, Ordering::Relaxed);
    }
}

impl AsyncRead for Guarded {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        if self.closed.as_mut().poll(cx).is_ready() {
            return Poll::Ready(Ok(())); // end of stream: the server drops the connection
        }
        // Activity is a completed request (the service stamps it), not a byte.
        let last = *self.activity.lock().unwrap_or_else(|p| p.into_inner());
        if last != self.seen {
            self.seen = last;
            let deadline = tokio::time::Instant::from_std(last + self.idle_timeout);
            self.idle.as_mut().reset(deadline);
        }
        if self.idle.as_mut().poll(cx).is_ready() {
            return Poll::Ready(Err(io::Error::new(io::ErrorKind::TimedOut, "idle timeout")));
        }
        let this = self.get_mut();
        loop {
            if this.ready_at < this.ready.len() {
                let n = buf.remaining().min(this.ready.len() - this.ready_at);
                buf.put_slice(&this.ready[this.ready_at..this.ready_at + n]);
                this.ready_at += n;
                return Poll::Ready(Ok(()));
            }
            let mut raw = [0u8; 512];
            let mut read = ReadBuf::new(&mut raw);
            match Pin::new(&mut this.inner).poll_read(cx, &mut read) {
                Poll::Ready(Ok(())) if read.filled().is_empty() => return Poll::Ready(Ok(())),
                Poll::Ready(Ok(())) => match this.filter.push(read.filled()) {
                    Ok(bytes) => {
                        this.ready = bytes;
                        this.ready_at = 0;
                    }
                    Err(e) => {
                        return Poll::Ready(Err(io::Error::new(io::ErrorKind::InvalidData, e)));
                    }
                },
                other => return other,
            }
        }
    }
}

impl AsyncWrite for Guarded {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// Serves `state` on `listener` until `shutdown` completes.
pub async fn serve(
    listener: TcpListener,
    state: Arc<PlcState>,
    settings: ServerSettings,
    shutdown: impl Future<Output = ()> + Send + Sync + 'static,
) -> io::Result<()> {
    let table: Arc<Mutex<Vec<Entry>>> = Arc::new(Mutex::new(Vec::new()));
    let next_id = Arc::new(AtomicU64::new(0));
    let all = CancellationToken::new();
    let on_connected = {
        let (table, all) = (table.clone(), all.clone());
        move |stream: TcpStream, peer: SocketAddr| {
            let id = next_id.fetch_add(1, Ordering::Relaxed);
            let now = Instant::now();
            let activity = Arc::new(Mutex::new(now));
            let close = all.child_token();
            {
                let mut t = table.lock().unwrap_or_else(|p| p.into_inner());
                t.retain(|e| !e.close.is_cancelled());
                while t.len() >= settings.max_clients.max(1) {
                    // Close the client idle longest.
                    let oldest = t
                        .iter()
                        .enumerate()
                        .min_by_key(|(_, e)| *e.activity.lock().unwrap_or_else(|p| p.into_inner()))
                        .map(|(i, _)| i)
                        .expect("table is not empty");
                    let e = t.remove(oldest);
                    tracing::info!(peer = %peer, "modbus: {} clients connected, closing the one idle longest (#{})", settings.max_clients, e.id);
                    e.close.cancel();
                }
                t.push(Entry {
                    id,
                    activity: activity.clone(),
                    close: close.clone(),
                });
            }
            let service = Connection {
                state: state.clone(),
                may_write: settings.write_allow.contains(&peer.ip()),
                unit_id: settings.unit_id,
                activity: activity.clone(),
            };
            let transport = Guarded {
                inner: stream,
                filter: FrameFilter::new(),
                ready: Vec::new(),
                ready_at: 0,
                token: close.clone(),
                closed: Box::pin(close.cancelled_owned()),
                idle: Box::pin(tokio::time::sleep(settings.idle_timeout)),
                idle_timeout: settings.idle_timeout,
                activity,
                seen: now,
                state: state.clone(),
            };
            state.clients.fetch_add(1, Ordering::Relaxed);
            std::future::ready(Ok(Some((service, transport))))
        }
    };
    let server = Server::new(listener);
    let result = server
        .serve_until(
            &on_connected,
            |e| tracing::debug!("modbus: connection closed: {e}"),
            shutdown,
        )
        .await;
    all.cancel();
    result.map(|_| ())
}
