//! The server thread: a tokio current-thread runtime that accepts viewers
//! (`foxglove.websocket.v1` over WebSocket), encodes each sample the drain
//! hands it once, and fans it out to the viewers' queues ([`Hub`]).

use std::collections::HashMap;
use std::net::SocketAddr;
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tokio::net::{TcpListener, TcpSocket, TcpStream};
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{HeaderValue, StatusCode};
use topic_json::{N_TOPICS, Sample, TOPICS};

use crate::hub::{Client, Hub};
use crate::protocol::{self, Request as ClientRequest, SUBPROTOCOL};

/// How the server runs.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Where to listen.
    pub addr: SocketAddr,
    /// Per topic, whether it is advertised.
    pub advertised: [bool; N_TOPICS],
    /// Messages queued per viewer.
    pub client_queue: usize,
    /// Each viewer socket's send buffer (bytes).
    pub send_buffer: u32,
    /// A viewer whose socket takes nothing for this long is disconnected.
    pub client_timeout: Duration,
    /// Viewers served at once.
    pub max_clients: usize,
    /// `serverInfo`'s name.
    pub name: String,
    /// `serverInfo`'s session id.
    pub session_id: String,
    /// `serverInfo`'s metadata.
    pub metadata: HashMap<String, String>,
    /// Added to a sample's monotonic stamp: its log time on the wall clock.
    pub wall_offset_ns: i128,
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The runtime could not be made.
    #[error("cannot start the server's runtime: {0}")]
    Runtime(std::io::Error),
    /// The address could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
}

/// A running server.
pub struct Server {
    /// Where it listens (the bound port, when 0 was asked).
    pub local_addr: SocketAddr,
    /// Its viewers and counters.
    pub hub: Arc<Hub>,
    /// Samples to serve (the drain's end: `try_send`, never waits).
    pub feed: mpsc::Sender<Sample>,
    thread: Option<JoinHandle<()>>,
}

impl Server {
    /// Binds `cfg.addr` and starts the server thread; samples go in
    /// through [`Server::feed`], which holds `feed_capacity`.
    pub fn start(cfg: ServerConfig, feed_capacity: usize) -> Result<Self, ServeError> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()
            .map_err(ServeError::Runtime)?;
        let listener = {
            let _guard = rt.enter();
            bind(cfg.addr, cfg.send_buffer).map_err(|source| ServeError::Bind {
                addr: cfg.addr,
                source,
            })?
        };
        let local_addr = listener.local_addr().map_err(|source| ServeError::Bind {
            addr: cfg.addr,
            source,
        })?;
        let hub = Arc::new(Hub::default());
        let (feed, rx) = mpsc::channel(feed_capacity.max(1));
        let h = Arc::clone(&hub);
        let thread = std::thread::Builder::new()
            .name("foxglove-server".into())
            .spawn(move || rt.block_on(serve(listener, rx, h, Arc::new(cfg))))
            .map_err(ServeError::Runtime)?;
        Ok(Self {
            local_addr,
            hub,
            feed,
            thread: Some(thread),
        })
    }

    /// Closes the feed: the server says goodbye to its viewers and ends.
    pub fn stop(mut self, wait: Duration) {
        let Some(thread) = self.thread.take() else {
            return;
        };
        drop(self.feed);
        let deadline = std::time::Instant::now() + wait;
        while !thread.is_finished() && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        if thread.is_finished() {
            let _ = thread.join();
        }
    }
}

fn bind(addr: SocketAddr, send_buffer: u32) -> std::io::Result<TcpListener> {
    let socket = if addr.is_ipv4() {
        TcpSocket::new_v4()?
    } else {
        TcpSocket::new_v6()?
    };
    socket.set_reuseaddr(true)?;
    // Accepted sockets inherit it: a viewer that reads nothing holds this
    // much in the kernel before its queue starts to drop.
    socket.set_send_buffer_size(send_buffer)?;
    socket.bind(addr)?;
    socket.listen(64)
}

/// Sets a socket's send buffer (accepted sockets inherit the listener's
/// on Linux; set again so that it holds on any system).
fn set_send_buffer(stream: &TcpStream, bytes: u32) {
    let v = bytes as libc::c_int;
    // SAFETY: plain setsockopt on an open descriptor with a c_int value.
    let r = unsafe {
        libc::setsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            (&v as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r != 0 {
        tracing::debug!("SO_SNDBUF not set: {}", std::io::Error::last_os_error());
    }
}

async fn serve(
    listener: TcpListener,
    mut feed: mpsc::Receiver<Sample>,
    hub: Arc<Hub>,
    cfg: Arc<ServerConfig>,
) {
    let (bye_tx, bye_rx) = tokio::sync::watch::channel(false);
    loop {
        tokio::select! {
            s = feed.recv() => match s {
                Some(s) => fan_out(&hub, &cfg, &s),
                None => break,
            },
            a = listener.accept() => match a {
                Ok((stream, peer)) => {
                    let _ = stream.set_nodelay(true);
                    set_send_buffer(&stream, cfg.send_buffer);
                    tokio::spawn(viewer(stream, peer, Arc::clone(&hub), Arc::clone(&cfg), bye_rx.clone()));
                }
                Err(e) => {
                    tracing::warn!("accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            },
        }
    }
    // The cell stops: every viewer gets a Close, briefly.
    let _ = bye_tx.send(true);
    let deadline = tokio::time::Instant::now() + Duration::from_millis(500);
    while hub.totals().clients > 0 && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Encodes a sample once for the viewers subscribed to its topic.
fn fan_out(hub: &Hub, cfg: &ServerConfig, s: &Sample) {
    let topic = s.topic();
    if !cfg.advertised[topic] || !hub.wanted(topic) {
        return;
    }
    let stamp = match s.stamp_ns() {
        0 => runtime::clock::monotonic_ns(),
        t => t,
    };
    let time = topic_json::wall_time_ns(stamp, cfg.wall_offset_ns);
    let payload = serde_json::to_vec(&s.encode()).expect("a JSON value serialises");
    hub.publish(topic, time, &payload);
}

type Ws = tokio_tungstenite::WebSocketStream<TcpStream>;

/// The handshake: the client must offer `foxglove.websocket.v1`.
fn negotiate(req: &Request, mut resp: Response) -> Result<Response, ErrorResponse> {
    let offered = req
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == SUBPROTOCOL);
    if offered {
        resp.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static(SUBPROTOCOL),
        );
        Ok(resp)
    } else {
        let mut e = ErrorResponse::new(Some(format!(
            "this server speaks the WebSocket subprotocol {SUBPROTOCOL} only"
        )));
        *e.status_mut() = StatusCode::BAD_REQUEST;
        Err(e)
    }
}

async fn viewer(
    stream: TcpStream,
    peer: SocketAddr,
    hub: Arc<Hub>,
    cfg: Arc<ServerConfig>,
    bye: tokio::sync::watch::Receiver<bool>,
) {
    let handshake = tokio_tungstenite::accept_hdr_async(stream, negotiate);
    let mut ws = match tokio::time::timeout(cfg.client_timeout, handshake).await {
        Ok(Ok(ws)) => ws,
        Ok(Err(e)) => {
            hub.refused.fetch_add(1, Ordering::Relaxed);
            tracing::info!("viewer {peer} refused: {e}");
            return;
        }
        Err(_) => {
            hub.refused.fetch_add(1, Ordering::Relaxed);
            tracing::info!("viewer {peer} refused: no handshake within the client timeout");
            return;
        }
    };
    let Some(client) = hub.add(peer, cfg.client_queue, cfg.max_clients) else {
        let why = format!(
            "{} viewers are connected, the most foxglove.max_clients allows",
            cfg.max_clients
        );
        tracing::info!("viewer {peer} refused: {why}");
        let _ = send(&mut ws, Message::text(protocol::error(&why)), &cfg).await;
        let _ = ws.close(None).await;
        return;
    };
    tracing::info!("viewer {peer} connected");
    let started = std::time::Instant::now();
    let why = serve_viewer(&mut ws, &client, &hub, &cfg, bye).await;
    hub.remove(&client);
    let c = &client.counters;
    tracing::info!(
        "viewer {peer} left after {:.1} s ({why}): sent {}, dropped {}",
        started.elapsed().as_secs_f64(),
        c.sent.load(Ordering::Relaxed),
        c.dropped.load(Ordering::Relaxed)
    );
}

/// Why a viewer's connection ended.
#[derive(Debug)]
enum Left {
    Closed,
    Error(String),
    TimedOut,
    Shutdown,
}

impl std::fmt::Display for Left {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Left::Closed => f.write_str("closed by the viewer"),
            Left::Error(e) => write!(f, "{e}"),
            Left::TimedOut => f.write_str("its socket took nothing within the client timeout"),
            Left::Shutdown => f.write_str("the cell stops"),
        }
    }
}

/// Sends one message within the client timeout.
async fn send(ws: &mut Ws, m: Message, cfg: &ServerConfig) -> Result<(), Left> {
    match tokio::time::timeout(cfg.client_timeout, ws.send(m)).await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(Left::Error(e.to_string())),
        Err(_) => Err(Left::TimedOut),
    }
}

async fn serve_viewer(
    ws: &mut Ws,
    client: &Arc<Client>,
    hub: &Hub,
    cfg: &ServerConfig,
    mut bye: tokio::sync::watch::Receiver<bool>,
) -> Left {
    let hello = [
        protocol::server_info(&cfg.name, &cfg.session_id, cfg.metadata.clone()),
        protocol::advertise(&cfg.advertised),
    ];
    for m in hello {
        if let Err(why) = send(ws, Message::text(m), cfg).await {
            if matches!(why, Left::TimedOut) {
                hub.timed_out.fetch_add(1, Ordering::Relaxed);
            }
            return why;
        }
    }
    let (mut sink, mut stream) = ws.split();
    loop {
        tokio::select! {
            m = stream.next() => match m {
                Some(Ok(Message::Text(t))) => {
                    for reply in answer(client, cfg, t.as_str()) {
                        let r = tokio::time::timeout(cfg.client_timeout, sink.send(Message::text(reply))).await;
                        match r {
                            Ok(Ok(())) => {}
                            Ok(Err(e)) => return Left::Error(e.to_string()),
                            Err(_) => {
                                hub.timed_out.fetch_add(1, Ordering::Relaxed);
                                return Left::TimedOut;
                            }
                        }
                    }
                }
                Some(Ok(Message::Close(_))) | None => return Left::Closed,
                Some(Ok(_)) => {}
                Some(Err(e)) => return Left::Error(e.to_string()),
            },
            out = client.next() => {
                let r = tokio::time::timeout(cfg.client_timeout, sink.send(Message::binary(out))).await;
                match r {
                    Ok(Ok(())) => {
                        client.counters.sent.fetch_add(1, Ordering::Relaxed);
                    }
                    Ok(Err(e)) => return Left::Error(e.to_string()),
                    Err(_) => {
                        hub.timed_out.fetch_add(1, Ordering::Relaxed);
                        return Left::TimedOut;
                    }
                }
            },
            _ = bye.changed() => {
                let _ = tokio::time::timeout(Duration::from_millis(200), sink.send(Message::Close(None))).await;
                return Left::Shutdown;
            }
        }
    }
}

/// Acts on a viewer's text message; the status messages to answer with.
fn answer(client: &Client, cfg: &ServerConfig, text: &str) -> Vec<String> {
    match protocol::parse(text) {
        ClientRequest::Subscribe(subs) => subs
            .into_iter()
            .filter_map(|(id, channel)| {
                let advertised = protocol::topic_of(channel).is_some_and(|t| cfg.advertised[t]);
                let r = if advertised {
                    client.subscribe(id, channel)
                } else {
                    Err(format!("no channel {channel}"))
                };
                match r {
                    Ok(()) => {
                        let topic = protocol::topic_of(channel).map_or("?", |t| TOPICS[t]);
                        tracing::info!("viewer {} subscribed to {topic}", client.peer);
                        None
                    }
                    Err(e) => Some(protocol::warning(&format!("subscribe {id}: {e}"))),
                }
            })
            .collect(),
        ClientRequest::Unsubscribe(ids) => ids
            .into_iter()
            .filter(|id| !client.unsubscribe(*id))
            .map(|id| protocol::warning(&format!("unsubscribe: no subscription {id}")))
            .collect(),
        ClientRequest::Unsupported(op) => vec![protocol::warning(&format!(
            "{op} is not supported: the snapcell bridge is read-only"
        ))],
        ClientRequest::Invalid(why) => vec![protocol::error(&format!("invalid message: {why}"))],
    }
}
