//! The server handle, its builder and the state shared between the
//! publishing threads and the connection tasks.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, RwLock, RwLockReadGuard, RwLockWriteGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use bytes::Bytes;
use tokio::sync::{oneshot, Notify};
use tracing::{debug, info, warn};

use crate::protocol::{self, StatusLevel};
use crate::Error;

/// Locks a mutex, ignoring poisoning: every critical section here leaves
/// the data consistent, and a panicking publisher must not take the server
/// down with it.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn read<T>(l: &RwLock<T>) -> RwLockReadGuard<'_, T> {
    l.read().unwrap_or_else(|e| e.into_inner())
}

fn write<T>(l: &RwLock<T>) -> RwLockWriteGuard<'_, T> {
    l.write().unwrap_or_else(|e| e.into_inner())
}

/// A channel (topic) the server advertises to its clients.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel {
    /// Topic name, e.g. `/velodyne_points`.
    pub topic: String,
    /// Message encoding, e.g. `cdr` for ROS 2 messages.
    pub encoding: String,
    /// Schema (type) name, e.g. `sensor_msgs/msg/PointCloud2`.
    pub schema_name: String,
    /// Schema text, e.g. the `ros2msg` definition with its dependencies.
    pub schema: String,
    /// Schema encoding, e.g. `ros2msg`; `None` leaves it out of the
    /// advertisement (the client then deduces it from `encoding`).
    pub schema_encoding: Option<String>,
}

impl Channel {
    /// A ROS 2 channel: `cdr` messages with a `ros2msg` schema.
    pub fn ros2(
        topic: impl Into<String>,
        schema_name: impl Into<String>,
        schema: impl Into<String>,
    ) -> Self {
        Channel {
            topic: topic.into(),
            encoding: "cdr".into(),
            schema_name: schema_name.into(),
            schema: schema.into(),
            schema_encoding: Some("ros2msg".into()),
        }
    }
}

/// Identifies a channel of a [`Server`]; it is the channel id advertised to
/// clients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ChannelId(u64);

impl ChannelId {
    /// The id as advertised in the protocol.
    pub fn get(self) -> u64 {
        self.0
    }
}

/// Counters of a running [`Server`], see [`Server::stats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Clients connected now (handshake done).
    pub clients: usize,
    /// `messageData` messages written to client sockets.
    pub messages_sent: u64,
    /// Messages replaced in a subscription queue before they were sent (a
    /// slow client got a newer one instead).
    pub messages_dropped: u64,
    /// Bytes of WebSocket message payloads (JSON and binary) written to
    /// client sockets, WebSocket framing not included.
    pub bytes_sent: u64,
}

/// Builder of a [`Server`]; see [`Server::builder`].
#[derive(Debug, Clone)]
pub struct ServerBuilder {
    addr: SocketAddr,
    name: String,
    metadata: BTreeMap<String, String>,
    queue_per_subscription: usize,
    max_clients: usize,
    max_control_queue: usize,
}

impl Default for ServerBuilder {
    fn default() -> Self {
        ServerBuilder {
            addr: SocketAddr::from(([127, 0, 0, 1], 8765)),
            name: "foxglove-live".into(),
            metadata: BTreeMap::new(),
            queue_per_subscription: 1,
            max_clients: 16,
            max_control_queue: 256,
        }
    }
}

impl ServerBuilder {
    /// Address to listen on; default `127.0.0.1:8765`. Port 0 picks a free
    /// port, see [`Server::local_addr`].
    pub fn bind(mut self, addr: SocketAddr) -> Self {
        self.addr = addr;
        self
    }

    /// Server name sent in `serverInfo`; default `foxglove-live`.
    pub fn name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }

    /// Adds a key/value pair to the `metadata` of `serverInfo`.
    pub fn metadata(mut self, key: impl Into<String>, value: impl Into<String>) -> Self {
        self.metadata.insert(key.into(), value.into());
        self
    }

    /// Messages kept per (client, subscription) waiting for the socket;
    /// default 1 (latest only). When full, the oldest is replaced and
    /// counted in [`Stats::messages_dropped`]. Values below 1 count as 1.
    pub fn queue_per_subscription(mut self, n: usize) -> Self {
        self.queue_per_subscription = n.max(1);
        self
    }

    /// Clients served at once; default 16. Further handshakes are refused
    /// with HTTP 503.
    pub fn max_clients(mut self, n: usize) -> Self {
        self.max_clients = n;
        self
    }

    /// JSON messages (advertise, status) that may wait for one client's
    /// socket; default 256. A client that lets more pile up is disconnected.
    pub fn max_control_queue(mut self, n: usize) -> Self {
        self.max_control_queue = n.max(8);
        self
    }

    /// Binds the listening socket and starts serving on a small tokio
    /// runtime of its own (one thread, `foxglove-live`), so the server runs
    /// the same whether the caller has a runtime or not.
    ///
    /// # Errors
    /// [`Error::Bind`] naming the address when it cannot be bound (e.g. port
    /// in use), [`Error::Runtime`] when the runtime or thread cannot start.
    pub fn start(self) -> Result<Server, Error> {
        let addr = self.addr;
        let std_listener =
            std::net::TcpListener::bind(addr).map_err(|source| Error::Bind { addr, source })?;
        std_listener
            .set_nonblocking(true)
            .map_err(|source| Error::Bind { addr, source })?;
        let local_addr = std_listener
            .local_addr()
            .map_err(|source| Error::Bind { addr, source })?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(Error::Runtime)?;
        let listener = {
            let _guard = rt.enter();
            tokio::net::TcpListener::from_std(std_listener)
                .map_err(|source| Error::Bind { addr, source })?
        };
        let session_id = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_millis().to_string())
            .unwrap_or_default();
        let shared = Arc::new(Shared {
            name: self.name,
            metadata: self.metadata,
            session_id,
            queue_per_subscription: self.queue_per_subscription,
            max_clients: self.max_clients,
            max_control_queue: self.max_control_queue,
            channels: RwLock::new(BTreeMap::new()),
            clients: Mutex::new(HashMap::new()),
            next_channel: AtomicU64::new(1),
            next_client: AtomicU64::new(1),
            clients_connected: AtomicUsize::new(0),
            messages_sent: AtomicU64::new(0),
            messages_dropped: AtomicU64::new(0),
            bytes_sent: AtomicU64::new(0),
        });
        let (stop_tx, stop_rx) = oneshot::channel::<()>();
        let task_shared = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("foxglove-live".into())
            .spawn(move || {
                rt.block_on(async move {
                    tokio::select! {
                        _ = crate::connection::accept_loop(task_shared, listener) => {}
                        _ = stop_rx => {}
                    }
                });
                // Cancels every connection task and closes their sockets.
                rt.shutdown_timeout(Duration::from_secs(1));
            })
            .map_err(Error::Runtime)?;
        info!(%local_addr, "Foxglove WebSocket server listening");
        Ok(Server {
            shared,
            local_addr,
            stop: Some(stop_tx),
            thread: Some(thread),
        })
    }
}

/// A running Foxglove WebSocket server; see the [crate docs](crate).
///
/// Dropping it (or [`Server::shutdown`]) stops the runtime, which closes
/// the listening socket and every client connection.
#[derive(Debug)]
pub struct Server {
    shared: Arc<Shared>,
    local_addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

impl Server {
    /// A builder with the defaults (`127.0.0.1:8765`, latest-only queues).
    pub fn builder() -> ServerBuilder {
        ServerBuilder::default()
    }

    /// The address the server listens on (the real port when bound to 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Adds a channel and advertises it to every connected client (and to
    /// each client that connects later).
    pub fn add_channel(&self, channel: Channel) -> ChannelId {
        let id = self.shared.next_channel.fetch_add(1, Ordering::Relaxed);
        let state = Arc::new(ChannelState {
            id,
            info: channel,
            subscriber_count: AtomicUsize::new(0),
            subscribers: Mutex::new(Vec::new()),
        });
        let mut channels = write(&self.shared.channels);
        let json = advertise_json(std::iter::once(&*state));
        channels.insert(id, state);
        // Still holding the channel map: a client registering now either
        // sees this channel in its snapshot or gets this advertise, not both.
        for client in lock(&self.shared.clients).values() {
            self.shared.push_control(client, json.clone());
        }
        ChannelId(id)
    }

    /// Removes a channel: clients get `unadvertise` and lose their
    /// subscriptions to it. Returns whether the channel existed.
    pub fn remove_channel(&self, channel: ChannelId) -> bool {
        let mut channels = write(&self.shared.channels);
        let Some(state) = channels.remove(&channel.0) else {
            return false;
        };
        let json = serde_json::to_string(&protocol::Unadvertise {
            op: "unadvertise",
            channel_ids: vec![channel.0],
        })
        .expect("unadvertise serializes");
        for client in lock(&self.shared.clients).values() {
            self.shared.push_control(client, json.clone());
        }
        drop(channels);
        let subscribers = std::mem::take(&mut *lock(&state.subscribers));
        state.subscriber_count.store(0, Ordering::Relaxed);
        for s in subscribers {
            s.client.remove_subscription(s.subscription_id);
        }
        true
    }

    /// Whether any client subscribes to `channel` now: lets a caller skip
    /// encoding a message nobody would receive.
    pub fn has_subscribers(&self, channel: ChannelId) -> bool {
        read(&self.shared.channels)
            .get(&channel.0)
            .is_some_and(|c| c.subscriber_count.load(Ordering::Relaxed) > 0)
    }

    /// Publishes one message (e.g. CDR bytes) on `channel` with its log
    /// time in nanoseconds. Returns the number of subscriptions it was
    /// queued for.
    ///
    /// Never blocks on a socket and never awaits: it only takes short,
    /// uncontended locks (no lock is held across I/O). With no subscriber
    /// it returns after one atomic load, without copying `payload`;
    /// otherwise `payload` is copied once and shared by every subscriber.
    /// Unknown channels are ignored.
    pub fn publish(&self, channel: ChannelId, log_time_ns: u64, payload: &[u8]) -> usize {
        let Some(state) = self.subscribed_channel(channel) else {
            return 0;
        };
        self.shared
            .deliver(&state, log_time_ns, Bytes::copy_from_slice(payload))
    }

    /// Like [`Server::publish`], but takes the payload as [`Bytes`], so a
    /// caller that already has it in a `Bytes` (or a `Vec<u8>` to give
    /// away) avoids the copy.
    pub fn publish_bytes(&self, channel: ChannelId, log_time_ns: u64, payload: Bytes) -> usize {
        let Some(state) = self.subscribed_channel(channel) else {
            return 0;
        };
        self.shared.deliver(&state, log_time_ns, payload)
    }

    fn subscribed_channel(&self, channel: ChannelId) -> Option<Arc<ChannelState>> {
        let channels = read(&self.shared.channels);
        let state = channels.get(&channel.0)?;
        if state.subscriber_count.load(Ordering::Relaxed) == 0 {
            return None;
        }
        Some(Arc::clone(state))
    }

    /// The server's counters.
    pub fn stats(&self) -> Stats {
        let s = &self.shared;
        Stats {
            clients: s.clients_connected.load(Ordering::Relaxed),
            messages_sent: s.messages_sent.load(Ordering::Relaxed),
            messages_dropped: s.messages_dropped.load(Ordering::Relaxed),
            bytes_sent: s.bytes_sent.load(Ordering::Relaxed),
        }
    }

    /// Stops the server: closes the listening socket and every connection
    /// and joins the server thread (at most about a second). Dropping the
    /// server does the same.
    pub fn shutdown(mut self) {
        self.stop_and_join();
    }

    fn stop_and_join(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                warn!("foxglove-live server thread panicked");
            }
        }
        // The connection tasks were cancelled without unregistering.
        for state in read(&self.shared.channels).values() {
            lock(&state.subscribers).clear();
            state.subscriber_count.store(0, Ordering::Relaxed);
        }
        lock(&self.shared.clients).clear();
        self.shared.clients_connected.store(0, Ordering::Relaxed);
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop_and_join();
    }
}

fn advertise_json<'a>(channels: impl Iterator<Item = &'a ChannelState>) -> String {
    let channels = channels
        .map(|c| protocol::AdvertisedChannel {
            id: c.id,
            topic: &c.info.topic,
            encoding: &c.info.encoding,
            schema_name: &c.info.schema_name,
            schema: &c.info.schema,
            schema_encoding: c.info.schema_encoding.as_deref(),
        })
        .collect();
    serde_json::to_string(&protocol::Advertise {
        op: "advertise",
        channels,
    })
    .expect("advertise serializes")
}

pub(crate) struct ChannelState {
    id: u64,
    info: Channel,
    subscriber_count: AtomicUsize,
    subscribers: Mutex<Vec<Subscriber>>,
}

struct Subscriber {
    client: Arc<Client>,
    subscription_id: u32,
}

/// State shared by the [`Server`] handle and the connection tasks.
pub(crate) struct Shared {
    name: String,
    metadata: BTreeMap<String, String>,
    session_id: String,
    queue_per_subscription: usize,
    pub(crate) max_clients: usize,
    max_control_queue: usize,
    channels: RwLock<BTreeMap<u64, Arc<ChannelState>>>,
    clients: Mutex<HashMap<u64, Arc<Client>>>,
    next_channel: AtomicU64,
    next_client: AtomicU64,
    pub(crate) clients_connected: AtomicUsize,
    pub(crate) messages_sent: AtomicU64,
    messages_dropped: AtomicU64,
    pub(crate) bytes_sent: AtomicU64,
}

impl std::fmt::Debug for Shared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shared")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl Shared {
    fn deliver(&self, state: &ChannelState, log_time_ns: u64, payload: Bytes) -> usize {
        let subscribers = lock(&state.subscribers);
        for s in subscribers.iter() {
            if s.client.push_data(
                s.subscription_id,
                log_time_ns,
                payload.clone(),
                self.queue_per_subscription,
            ) {
                self.messages_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
        subscribers.len()
    }

    fn push_control(&self, client: &Client, json: String) {
        if !client.push_control(json, self.max_control_queue) {
            warn!(
                client = client.id,
                "client does not read its socket: control queue full, disconnecting it"
            );
        }
    }

    /// Registers a client whose handshake is done, queueing `serverInfo`
    /// and the advertisement of every channel.
    pub(crate) fn register_client(&self) -> Arc<Client> {
        let id = self.next_client.fetch_add(1, Ordering::Relaxed);
        let client = Arc::new(Client::new(id));
        let channels = read(&self.channels);
        let server_info = serde_json::to_string(&protocol::ServerInfo {
            op: "serverInfo",
            name: &self.name,
            capabilities: [],
            supported_encodings: [],
            metadata: &self.metadata,
            session_id: &self.session_id,
        })
        .expect("serverInfo serializes");
        self.push_control(&client, server_info);
        self.push_control(&client, advertise_json(channels.values().map(|c| &**c)));
        lock(&self.clients).insert(id, Arc::clone(&client));
        drop(channels);
        self.clients_connected.fetch_add(1, Ordering::Relaxed);
        client
    }

    /// Drops a client and all its subscriptions.
    pub(crate) fn unregister_client(&self, client: &Arc<Client>) {
        if lock(&self.clients).remove(&client.id).is_some() {
            self.clients_connected.fetch_sub(1, Ordering::Relaxed);
        }
        let subs = client.take_subscriptions();
        let channels = read(&self.channels);
        for (_, channel_id) in subs {
            if let Some(state) = channels.get(&channel_id) {
                state.remove_subscriber(client);
            }
        }
    }

    /// Handles one text message from a client.
    pub(crate) fn handle_text(&self, client: &Arc<Client>, text: &str) {
        match serde_json::from_str::<protocol::ClientOp>(text) {
            Ok(protocol::ClientOp::Subscribe { subscriptions }) => {
                for s in subscriptions {
                    self.subscribe(client, s.id, s.channel_id);
                }
            }
            Ok(protocol::ClientOp::Unsubscribe { subscription_ids }) => {
                for id in subscription_ids {
                    self.unsubscribe(client, id);
                }
            }
            Err(e) => match serde_json::from_str::<protocol::OpOnly>(text) {
                Ok(op) if op.op != "subscribe" && op.op != "unsubscribe" => {
                    debug!(client = client.id, op = %op.op, "ignoring unsupported op");
                }
                Ok(op) => self.status(
                    client,
                    StatusLevel::Error,
                    &format!("invalid {}: {e}", op.op),
                ),
                Err(_) => self.status(
                    client,
                    StatusLevel::Error,
                    &format!("invalid JSON message: {e}"),
                ),
            },
        }
    }

    pub(crate) fn status(&self, client: &Client, level: StatusLevel, message: &str) {
        debug!(client = client.id, message, "status to client");
        self.push_control(client, protocol::status_json(level, message));
    }

    fn subscribe(&self, client: &Arc<Client>, subscription_id: u32, channel_id: u64) {
        let Some(state) = read(&self.channels).get(&channel_id).cloned() else {
            self.status(
                client,
                StatusLevel::Error,
                &format!("subscription {subscription_id}: unknown channel id {channel_id}"),
            );
            return;
        };
        if let Err(why) = client.add_subscription(subscription_id, channel_id) {
            self.status(
                client,
                StatusLevel::Error,
                &format!("subscription {subscription_id} to channel {channel_id}: {why}"),
            );
            return;
        }
        lock(&state.subscribers).push(Subscriber {
            client: Arc::clone(client),
            subscription_id,
        });
        state.subscriber_count.fetch_add(1, Ordering::Relaxed);
        debug!(client = client.id, subscription_id, channel_id, topic = %state.info.topic, "subscribed");
    }

    fn unsubscribe(&self, client: &Arc<Client>, subscription_id: u32) {
        let Some(channel_id) = client.remove_subscription(subscription_id) else {
            self.status(
                client,
                StatusLevel::Warning,
                &format!("unsubscribe: no subscription with id {subscription_id}"),
            );
            return;
        };
        if let Some(state) = read(&self.channels).get(&channel_id) {
            state.remove_subscriber(client);
        }
        debug!(
            client = client.id,
            subscription_id, channel_id, "unsubscribed"
        );
    }
}

impl ChannelState {
    fn remove_subscriber(&self, client: &Arc<Client>) {
        let mut subs = lock(&self.subscribers);
        let before = subs.len();
        subs.retain(|s| !Arc::ptr_eq(&s.client, client));
        let removed = before - subs.len();
        self.subscriber_count.fetch_sub(removed, Ordering::Relaxed);
    }
}

/// What a connection's writer sends next.
pub(crate) enum Next {
    Control(String),
    Data {
        subscription_id: u32,
        log_time_ns: u64,
        payload: Bytes,
    },
    Idle,
    Closed,
}

/// One connected client: its bounded outbox and the writer's wake-up.
pub(crate) struct Client {
    pub(crate) id: u64,
    outbox: Mutex<Outbox>,
    pub(crate) notify: Notify,
}

#[derive(Default)]
struct Outbox {
    control: VecDeque<String>,
    subs: HashMap<u32, SubQueue>,
    /// Subscriptions with queued data, served round-robin.
    ready: VecDeque<u32>,
    closed: bool,
}

struct SubQueue {
    channel_id: u64,
    queue: VecDeque<(u64, Bytes)>,
    ready: bool,
}

impl Client {
    fn new(id: u64) -> Self {
        Client {
            id,
            outbox: Mutex::new(Outbox::default()),
            notify: Notify::new(),
        }
    }

    /// Queues data for a subscription; returns whether an older message
    /// was replaced.
    fn push_data(
        &self,
        subscription_id: u32,
        log_time_ns: u64,
        payload: Bytes,
        cap: usize,
    ) -> bool {
        let mut outbox = lock(&self.outbox);
        let o = &mut *outbox;
        let Some(q) = o.subs.get_mut(&subscription_id) else {
            return false;
        };
        let dropped = if q.queue.len() >= cap {
            q.queue.pop_front();
            true
        } else {
            false
        };
        q.queue.push_back((log_time_ns, payload));
        if !q.ready {
            q.ready = true;
            o.ready.push_back(subscription_id);
        }
        drop(outbox);
        self.notify.notify_one();
        dropped
    }

    /// Queues a JSON message; false (and the client is closed) when the
    /// queue is full.
    fn push_control(&self, json: String, max: usize) -> bool {
        let mut o = lock(&self.outbox);
        let ok = if o.control.len() >= max {
            o.closed = true;
            false
        } else {
            o.control.push_back(json);
            true
        };
        drop(o);
        self.notify.notify_one();
        ok
    }

    fn add_subscription(&self, subscription_id: u32, channel_id: u64) -> Result<(), &'static str> {
        let mut o = lock(&self.outbox);
        if o.subs.contains_key(&subscription_id) {
            return Err("subscription id already in use");
        }
        if o.subs.values().any(|q| q.channel_id == channel_id) {
            return Err("already subscribed to this channel");
        }
        o.subs.insert(
            subscription_id,
            SubQueue {
                channel_id,
                queue: VecDeque::new(),
                ready: false,
            },
        );
        Ok(())
    }

    /// Removes a subscription and its queued data; returns its channel.
    fn remove_subscription(&self, subscription_id: u32) -> Option<u64> {
        let mut o = lock(&self.outbox);
        let q = o.subs.remove(&subscription_id)?;
        if q.ready {
            o.ready.retain(|&s| s != subscription_id);
        }
        Some(q.channel_id)
    }

    fn take_subscriptions(&self) -> Vec<(u32, u64)> {
        let mut o = lock(&self.outbox);
        o.closed = true;
        o.ready.clear();
        o.subs.drain().map(|(id, q)| (id, q.channel_id)).collect()
    }

    /// The next message to write: JSON first, then data round-robin.
    pub(crate) fn next(&self) -> Next {
        let mut outbox = lock(&self.outbox);
        let o = &mut *outbox;
        if o.closed {
            return Next::Closed;
        }
        if let Some(json) = o.control.pop_front() {
            return Next::Control(json);
        }
        while let Some(sid) = o.ready.pop_front() {
            let Some(q) = o.subs.get_mut(&sid) else {
                continue;
            };
            match q.queue.pop_front() {
                Some((log_time_ns, payload)) => {
                    if q.queue.is_empty() {
                        q.ready = false;
                    } else {
                        o.ready.push_back(sid);
                    }
                    return Next::Data {
                        subscription_id: sid,
                        log_time_ns,
                        payload,
                    };
                }
                None => q.ready = false,
            }
        }
        Next::Idle
    }
}
