//! The recorder: configuration, the caller-side handle and the writer thread.

use std::collections::BTreeMap;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};
use mcap::records::{MessageHeader, Metadata};

use crate::aligned_file::AlignedFile;
use crate::error::RecordError;
use crate::path_pattern;

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Chunks stored as they are (the default: see the crate doc).
    #[default]
    None,
    /// zstd at its default level.
    Zstd,
    /// LZ4.
    Lz4,
}

impl Compression {
    fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::None => None,
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
        }
    }
}

/// A channel registered with [`Recorder::add_channel`] or
/// [`Recording::add_channel`]; valid in every rotated file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ChannelId(u32);

#[derive(Debug, Clone)]
struct ChannelDef {
    topic: String,
    type_name: String,
    schema: String,
}

/// Counters of a recording, from [`Recording::stats`].
#[derive(Debug, Clone, Default)]
pub struct Stats {
    /// Messages handed to the MCAP writer (in a chunk; on disk once the
    /// chunk is closed).
    pub messages_written: u64,
    /// Messages not recorded: the queue was full, or the recording had
    /// stopped on an error.
    pub messages_dropped: u64,
    /// Bytes written to files (all files).
    pub bytes_written: u64,
    /// Files opened, rotations included.
    pub files_opened: u64,
    /// The files opened, in order.
    pub files: Vec<PathBuf>,
    /// The error that stopped the recording, if any.
    pub last_error: Option<RecordError>,
}

/// Opens the sink of a new file; a seam for write-error tests.
type Opener = Box<dyn FnMut(&Path) -> std::io::Result<AlignedFile> + Send>;

/// Bytes of a Message record besides its data (opcode, length, channel,
/// sequence, log and publish time): counts towards the chunk size.
const MESSAGE_RECORD_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8;

/// Configures a recording; [`Recorder::start`] starts it.
pub struct Recorder {
    pattern: String,
    rotate_bytes: Option<u64>,
    rotate_after: Option<Duration>,
    queue_capacity: usize,
    chunk_size: u64,
    compression: Compression,
    flush_interval: Option<Duration>,
    wake_interval: Duration,
    writer_nice: Option<i32>,
    channels: Vec<ChannelDef>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    opener: Opener,
}

/// How often the writer thread wakes at most, by default (see
/// [`Recorder::wake_interval`]).
pub const DEFAULT_WAKE_INTERVAL: Duration = Duration::from_millis(20);

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("pattern", &self.pattern)
            .field("rotate_bytes", &self.rotate_bytes)
            .field("rotate_after", &self.rotate_after)
            .field("queue_capacity", &self.queue_capacity)
            .field("chunk_size", &self.chunk_size)
            .field("compression", &self.compression)
            .field("flush_interval", &self.flush_interval)
            .field("wake_interval", &self.wake_interval)
            .field("writer_nice", &self.writer_nice)
            .field("channels", &self.channels.len())
            .field("metadata", &self.metadata.len())
            .finish()
    }
}

fn create_new_file(path: &Path) -> std::io::Result<AlignedFile> {
    AlignedFile::create_new(path)
}

impl Recorder {
    /// A recorder writing to files named by `path_pattern`, where `%Y %m %d
    /// %H %M %S` are replaced by the UTC time the file is opened (an
    /// existing file is never overwritten: `_1`, `_2`... go before the
    /// extension). Defaults: no rotation, queue of 1024 messages, 4 MiB
    /// chunks, [`Compression::None`], chunks closed at least every second.
    pub fn new(path_pattern: impl Into<String>) -> Self {
        Self {
            pattern: path_pattern.into(),
            rotate_bytes: None,
            rotate_after: None,
            queue_capacity: 1024,
            chunk_size: 4 << 20,
            compression: Compression::default(),
            flush_interval: Some(Duration::from_secs(1)),
            wake_interval: DEFAULT_WAKE_INTERVAL,
            writer_nice: None,
            channels: Vec::new(),
            metadata: Vec::new(),
            opener: Box::new(create_new_file),
        }
    }

    /// The writer thread sets its own nice value to `nice` when it starts
    /// (Linux `setpriority` on its thread id: that thread alone; raising it
    /// needs no privilege). A recording that must never delay the process
    /// it records gives 19: the thread then runs on the cycles nothing else
    /// wants, and its queue absorbs the wait (full, it drops and counts).
    /// Default: unchanged. A refusal is logged, not an error.
    pub fn writer_nice(mut self, nice: i32) -> Self {
        self.writer_nice = Some(nice);
        self
    }

    /// The writer thread wakes at most once per `interval` and then writes
    /// everything queued (default [`DEFAULT_WAKE_INTERVAL`]). A wake-up per
    /// message (~300 a second in the daemon) cost more CPU in the channel's
    /// spin-then-yield wait than the writing itself; the file does not need
    /// the messages sooner. The queue must hold `interval` of messages.
    /// Zero wakes per message.
    pub fn wake_interval(mut self, interval: Duration) -> Self {
        self.wake_interval = interval;
        self
    }

    /// Starts a new file once the current one holds `bytes` or more (checked
    /// when a chunk is closed, so files exceed it by up to a chunk).
    pub fn rotate_size(mut self, bytes: u64) -> Self {
        self.rotate_bytes = Some(bytes.max(1));
        self
    }

    /// Starts a new file once the current one is `after` old.
    pub fn rotate_duration(mut self, after: Duration) -> Self {
        self.rotate_after = Some(after);
        self
    }

    /// Messages the queue holds before [`Recording::try_log`] drops (at least 1).
    pub fn queue_capacity(mut self, messages: usize) -> Self {
        self.queue_capacity = messages.max(1);
        self
    }

    /// Uncompressed bytes after which a chunk is closed and written.
    pub fn chunk_size(mut self, bytes: u64) -> Self {
        self.chunk_size = bytes.max(1);
        self
    }

    /// Chunk compression.
    pub fn compression(mut self, compression: Compression) -> Self {
        self.compression = compression;
        self
    }

    /// Closes the open chunk when it has been open this long, bounding what
    /// a crash loses; `None`: only when full.
    pub fn flush_interval(mut self, interval: Option<Duration>) -> Self {
        self.flush_interval = interval;
        self
    }

    /// Registers a topic: its schema and channel are written to every file
    /// (encodings `ros2msg` and `cdr`).
    pub fn add_channel(&mut self, topic: &str, type_name: &str, schema_text: &str) -> ChannelId {
        let id = ChannelId(self.channels.len() as u32);
        self.channels.push(ChannelDef {
            topic: topic.to_owned(),
            type_name: type_name.to_owned(),
            schema: schema_text.to_owned(),
        });
        id
    }

    /// Adds a metadata record, written at the start of every file.
    pub fn add_metadata(&mut self, name: &str, entries: BTreeMap<String, String>) {
        self.metadata.push((name.to_owned(), entries));
    }

    #[cfg(test)]
    pub(crate) fn with_opener(mut self, opener: Opener) -> Self {
        self.opener = opener;
        self
    }

    /// Opens the first file (its errors are returned here) and starts the
    /// writer thread.
    pub fn start(self) -> Result<Recording, RecordError> {
        let shared = Arc::new(Shared::default());
        let (tx, rx) = crossbeam_channel::bounded(self.queue_capacity);
        let next_channel = self.channels.len() as u32;
        let mut writer = WriterState {
            config: self,
            shared: Arc::clone(&shared),
            file: None,
            last_name: None,
        };
        writer.open_file()?;
        let nice = writer.config.writer_nice;
        let thread = std::thread::Builder::new()
            .name("mcap-record".into())
            .spawn(move || {
                if let Some(nice) = nice {
                    let tid = rustix::thread::gettid();
                    if let Err(e) = rustix::process::setpriority_process(Some(tid), nice) {
                        tracing::warn!("mcap-record: could not set its nice value to {nice}: {e}");
                    }
                }
                writer.run(rx)
            })
            .map_err(|e| RecordError::Spawn(Arc::new(e)))?;
        Ok(Recording {
            tx: Some(tx),
            shared,
            thread: Some(thread),
            next_channel: Mutex::new(next_channel),
        })
    }
}

#[derive(Default)]
struct Shared {
    written: AtomicU64,
    dropped: AtomicU64,
    bytes: AtomicU64,
    files_opened: AtomicU64,
    failed: AtomicBool,
    files: Mutex<Vec<PathBuf>>,
    error: Mutex<Option<RecordError>>,
}

impl Shared {
    fn stats(&self) -> Stats {
        Stats {
            messages_written: self.written.load(Ordering::Relaxed),
            messages_dropped: self.dropped.load(Ordering::Relaxed),
            bytes_written: self.bytes.load(Ordering::Relaxed),
            files_opened: self.files_opened.load(Ordering::Relaxed),
            files: self.files.lock().map(|f| f.clone()).unwrap_or_default(),
            last_error: self.error.lock().ok().and_then(|e| e.clone()),
        }
    }
}

enum Command {
    Message {
        channel: ChannelId,
        log_time: u64,
        publish_time: u64,
        data: Vec<u8>,
    },
    AddChannel(ChannelDef),
    AddMetadata(String, BTreeMap<String, String>),
}

/// A running recording. Dropping it finishes it, like [`Recording::finish`].
pub struct Recording {
    tx: Option<Sender<Command>>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    next_channel: Mutex<u32>,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("stats", &self.stats())
            .finish()
    }
}

impl Recording {
    /// Queues a message; never blocks. Returns false when it was dropped
    /// (queue full, or the recording stopped on an error), counted in
    /// [`Stats::messages_dropped`].
    pub fn try_log(
        &self,
        channel: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: Vec<u8>,
    ) -> bool {
        let queued = !self.shared.failed.load(Ordering::Relaxed)
            && self.tx.as_ref().is_some_and(|tx| {
                match tx.try_send(Command::Message {
                    channel,
                    log_time: log_time_ns,
                    publish_time: publish_time_ns,
                    data,
                }) {
                    Ok(()) => true,
                    Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => false,
                }
            });
        if !queued {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
        }
        queued
    }

    /// Registers a topic during the recording (blocks until the queue has
    /// room for the registration).
    pub fn add_channel(&self, topic: &str, type_name: &str, schema_text: &str) -> ChannelId {
        let id = {
            let mut next = self
                .next_channel
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner());
            let id = ChannelId(*next);
            *next += 1;
            id
        };
        self.send_blocking(Command::AddChannel(ChannelDef {
            topic: topic.to_owned(),
            type_name: type_name.to_owned(),
            schema: schema_text.to_owned(),
        }));
        id
    }

    /// Adds a metadata record to the current file and every later one
    /// (blocks until the queue has room).
    pub fn add_metadata(&self, name: &str, entries: BTreeMap<String, String>) {
        self.send_blocking(Command::AddMetadata(name.to_owned(), entries));
    }

    /// [`add_metadata`](Self::add_metadata) without waiting: false (and
    /// nothing queued) when the queue is full or the writer is gone, so a
    /// caller on a real-time path can try again later.
    pub fn try_add_metadata(&self, name: &str, entries: BTreeMap<String, String>) -> bool {
        !self.shared.failed.load(Ordering::Relaxed)
            && self.tx.as_ref().is_some_and(|tx| {
                tx.try_send(Command::AddMetadata(name.to_owned(), entries))
                    .is_ok()
            })
    }

    fn send_blocking(&self, command: Command) {
        if let Some(tx) = &self.tx {
            // A disconnected queue means the writer is gone: nothing to do.
            let _ = tx.send(command);
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> Stats {
        self.shared.stats()
    }

    /// Writes what is queued, the summary and the footer, and returns the
    /// final counters; `Err` with the error that stopped the recording, if one did.
    pub fn finish(mut self) -> Result<Stats, RecordError> {
        self.stop()?;
        let stats = self.shared.stats();
        match stats.last_error {
            Some(e) => Err(e),
            None => Ok(stats),
        }
    }

    fn stop(&mut self) -> Result<(), RecordError> {
        self.tx = None;
        if let Some(thread) = self.thread.take() {
            thread.join().map_err(|_| RecordError::WriterPanicked)?;
        }
        Ok(())
    }
}

impl Drop for Recording {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

/// The file, counting the bytes that reach it (at each flush).
struct CountingSink {
    inner: AlignedFile,
    in_file: Arc<AtomicU64>,
    shared: Arc<Shared>,
}

impl Write for CountingSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf)
    }

    /// Writes the buffered bytes to the file; called by the mcap writer's
    /// `flush` right after it closed a chunk (and by [`WriterState`] after
    /// the summary), never with a chunk half built.
    fn flush(&mut self) -> std::io::Result<()> {
        let before = self.inner.file_len();
        let result = self.inner.flush();
        let n = self.inner.file_len().saturating_sub(before);
        self.in_file.fetch_add(n, Ordering::Relaxed);
        self.shared.bytes.fetch_add(n, Ordering::Relaxed);
        result
    }
}

impl Seek for CountingSink {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }

    fn stream_position(&mut self) -> std::io::Result<u64> {
        self.inner.stream_position()
    }
}

type McapWriter = mcap::Writer<CountingSink>;

struct OpenFile {
    path: PathBuf,
    writer: McapWriter,
    /// Bytes that reached this file.
    bytes: Arc<AtomicU64>,
    /// Our channel index -> this file's MCAP channel id.
    channel_ids: Vec<u16>,
    sequences: Vec<u32>,
    opened: Instant,
    /// When the open chunk got its first message.
    chunk_started: Option<Instant>,
    /// Uncompressed message bytes in the open chunk.
    chunk_bytes: u64,
}

struct WriterState {
    config: Recorder,
    shared: Arc<Shared>,
    file: Option<OpenFile>,
    last_name: Option<PathBuf>,
}

impl WriterState {
    /// A path from the pattern that names no existing file.
    fn next_path(&mut self) -> PathBuf {
        let base = PathBuf::from(path_pattern::expand(
            &self.config.pattern,
            SystemTime::now(),
        ));
        let mut path = base.clone();
        let mut n = 0;
        while path.exists() || self.last_name.as_ref() == Some(&path) {
            n += 1;
            path = path_pattern::with_counter(&base, n);
        }
        path
    }

    fn write_error(path: &Path, e: mcap::McapError) -> RecordError {
        RecordError::write(path, e)
    }

    /// Opens a file and writes the header, schemas, channels and metadata.
    fn open_file(&mut self) -> Result<(), RecordError> {
        let path = self.next_path();
        let sink = (self.config.opener)(&path).map_err(|e| RecordError::Create {
            path: path.clone(),
            source: Arc::new(e),
        })?;
        tracing::debug!(path = %path.display(), direct = sink.is_direct(), "recording file opened");
        self.last_name = Some(path.clone());
        self.shared.files_opened.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut files) = self.shared.files.lock() {
            files.push(path.clone());
        }
        let bytes = Arc::new(AtomicU64::new(0));
        let sink = CountingSink {
            inner: sink,
            in_file: Arc::clone(&bytes),
            shared: Arc::clone(&self.shared),
        };
        // The writer seeks within the AlignedFile's buffer (the chunk
        // header is rewritten in memory), and the buffer reaches the file
        // only when we flush, right after a chunk closed: a killed process
        // leaves only complete chunks (and at most one torn record at the
        // end). Chunks are closed here, by size or age (chunk_size None:
        // the crate would close them without flushing).
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("hydraview mcap-record ", env!("CARGO_PKG_VERSION")))
            .compression(self.config.compression.to_mcap())
            .chunk_size(None)
            .compression_threads(0);
        let writer =
            mcap::Writer::with_options(sink, options).map_err(|e| Self::write_error(&path, e))?;
        let mut file = OpenFile {
            path,
            writer,
            bytes,
            channel_ids: Vec::new(),
            sequences: Vec::new(),
            opened: Instant::now(),
            chunk_started: None,
            chunk_bytes: 0,
        };
        for def in &self.config.channels {
            Self::register(&mut file, def)?;
        }
        for (name, entries) in &self.config.metadata {
            Self::write_metadata(&mut file, name, entries)?;
        }
        // The header (and the schemas and channels) into the file now: a
        // full disk shows at once, and a crash leaves a readable header.
        Self::close_chunk(&mut file)?;
        self.file = Some(file);
        Ok(())
    }

    fn register(file: &mut OpenFile, def: &ChannelDef) -> Result<(), RecordError> {
        let schema_id = file
            .writer
            .add_schema(&def.type_name, "ros2msg", def.schema.as_bytes())
            .map_err(|e| Self::write_error(&file.path, e))?;
        let channel_id = file
            .writer
            .add_channel(schema_id, &def.topic, "cdr", &BTreeMap::new())
            .map_err(|e| Self::write_error(&file.path, e))?;
        file.channel_ids.push(channel_id);
        file.sequences.push(0);
        Ok(())
    }

    fn write_metadata(
        file: &mut OpenFile,
        name: &str,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        // A metadata record closes the chunk; both into the file now.
        file.writer
            .write_metadata(&Metadata {
                name: name.to_owned(),
                metadata: entries.clone(),
            })
            .map_err(|e| Self::write_error(&file.path, e))?;
        Self::close_chunk(file)
    }

    /// Closes the open chunk (if any) and writes what is buffered.
    fn close_chunk(file: &mut OpenFile) -> Result<(), RecordError> {
        file.chunk_started = None;
        file.chunk_bytes = 0;
        file.writer
            .flush()
            .map_err(|e| Self::write_error(&file.path, e))
    }

    /// Finishes the current file (summary and footer).
    fn close_file(&mut self) -> Result<(), RecordError> {
        if let Some(mut file) = self.file.take() {
            file.writer
                .finish()
                .map_err(|e| Self::write_error(&file.path, e))?;
            // finish() leaves the summary and footer in the buffer.
            file.writer
                .into_inner()
                .flush()
                .map_err(|e| Self::write_error(&file.path, e.into()))?;
        }
        Ok(())
    }

    fn handle(&mut self, command: Command) -> Result<(), RecordError> {
        match command {
            Command::Message {
                channel,
                log_time,
                publish_time,
                data,
            } => {
                let Some(file) = self.file.as_mut() else {
                    return Ok(());
                };
                let index = channel.0 as usize;
                let (Some(&channel_id), Some(sequence)) =
                    (file.channel_ids.get(index), file.sequences.get_mut(index))
                else {
                    // An id from another recorder: nothing to write it to.
                    self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                    return Ok(());
                };
                *sequence = sequence.wrapping_add(1);
                let header = MessageHeader {
                    channel_id,
                    sequence: *sequence,
                    log_time,
                    publish_time,
                };
                file.writer
                    .write_to_known_channel(&header, &data)
                    .map_err(|e| Self::write_error(&file.path, e))?;
                file.chunk_started.get_or_insert_with(Instant::now);
                file.chunk_bytes += data.len() as u64 + MESSAGE_RECORD_OVERHEAD;
                self.shared.written.fetch_add(1, Ordering::Relaxed);
                if file.chunk_bytes >= self.config.chunk_size {
                    Self::close_chunk(file)?;
                }
            }
            Command::AddChannel(def) => {
                if let Some(file) = self.file.as_mut() {
                    Self::register(file, &def)?;
                }
                self.config.channels.push(def);
            }
            Command::AddMetadata(name, entries) => {
                if let Some(file) = self.file.as_mut() {
                    Self::write_metadata(file, &name, &entries)?;
                }
                self.config.metadata.push((name, entries));
            }
        }
        self.maintain()
    }

    /// Closes an old chunk, and rotates when the file is big or old enough.
    fn maintain(&mut self) -> Result<(), RecordError> {
        let Some(file) = self.file.as_mut() else {
            return Ok(());
        };
        if let (Some(started), Some(interval)) = (file.chunk_started, self.config.flush_interval) {
            if started.elapsed() >= interval {
                Self::close_chunk(file)?;
            }
        }
        let too_big = self
            .config
            .rotate_bytes
            .is_some_and(|limit| file.bytes.load(Ordering::Relaxed) >= limit);
        let too_old = self
            .config
            .rotate_after
            .is_some_and(|after| file.opened.elapsed() >= after);
        if too_big || too_old {
            self.close_file()?;
            self.open_file()?;
        }
        Ok(())
    }

    fn fail(&mut self, error: RecordError) {
        tracing::error!(%error, "recording stopped");
        self.shared.failed.store(true, Ordering::Relaxed);
        if let Ok(mut slot) = self.shared.error.lock() {
            *slot = Some(error);
        }
        // Dropping the writer finishes the file into the buffer only (no
        // flush after a failure): the file keeps its complete chunks.
        self.file = None;
    }

    /// Handles one command, or counts it dropped once the recording failed.
    fn take(&mut self, command: Command) -> Result<(), RecordError> {
        if self.shared.failed.load(Ordering::Relaxed) {
            if matches!(command, Command::Message { .. }) {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            }
            return Ok(());
        }
        self.handle(command)
    }

    fn run(mut self, rx: Receiver<Command>) {
        let tick = self
            .config
            .flush_interval
            .unwrap_or(Duration::from_secs(1))
            .min(Duration::from_secs(1));
        loop {
            let result = match rx.recv_timeout(tick) {
                // Everything queued since, then a nap: one wake-up per
                // interval, not per message.
                Ok(command) => std::iter::once(command)
                    .chain(rx.try_iter())
                    .try_for_each(|c| self.take(c)),
                Err(RecvTimeoutError::Timeout) => {
                    if self.shared.failed.load(Ordering::Relaxed) {
                        continue;
                    }
                    self.maintain()
                }
                Err(RecvTimeoutError::Disconnected) => break,
            };
            if let Err(error) = result {
                self.fail(error);
            }
            if !self.config.wake_interval.is_zero() {
                std::thread::sleep(self.config.wake_interval);
            }
        }
        if !self.shared.failed.load(Ordering::Relaxed) {
            if let Err(error) = self.close_file() {
                self.fail(error);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wait_for(mut done: impl FnMut() -> bool) {
        let deadline = Instant::now() + Duration::from_secs(10);
        while !done() {
            assert!(Instant::now() < deadline, "timed out");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The whole recorder over O_DIRECT files and over page-cache files:
    /// with chunks closed by size only (no clock), the same messages give
    /// byte-identical files, rotations included, each at its exact length
    /// and complete (summary and footer).
    #[test]
    fn direct_and_page_cache_recordings_are_byte_identical_across_rotations() {
        let dir = std::env::temp_dir().join(format!("mcap-record-same-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let record = |tag: &str, direct: bool| -> Vec<PathBuf> {
            let opener: Opener = Box::new(move |path: &Path| {
                let file = if direct {
                    AlignedFile::create_new(path)?
                } else {
                    let plain = std::fs::OpenOptions::new()
                        .write(true)
                        .create_new(true)
                        .open(path)?;
                    AlignedFile::buffered(plain, path)
                };
                if direct {
                    println!("{}: direct {}", path.display(), file.is_direct());
                }
                Ok(file)
            });
            let mut rec = Recorder::new(dir.join(format!("{tag}.mcap")).to_string_lossy())
                .rotate_size(300_000)
                .chunk_size(50_000)
                .flush_interval(None)
                .queue_capacity(1000)
                .with_opener(opener);
            let ch = rec.add_channel("/t", "std_msgs/msg/String", "string data\n");
            rec.add_metadata("m", BTreeMap::from([("k".into(), "v".into())]));
            let recording = rec.start().expect("start");
            for i in 0..400u64 {
                let len = (i as usize * 7919) % 9000 + 1;
                let data: Vec<u8> = (0..len).map(|k| (k as u64 ^ i) as u8).collect();
                assert!(recording.try_log(ch, i, i, data));
            }
            let stats = recording.finish().expect("finish");
            assert_eq!(stats.messages_written, 400);
            let on_disk: u64 = stats
                .files
                .iter()
                .map(|f| std::fs::metadata(f).expect("file").len())
                .sum();
            assert_eq!(stats.bytes_written, on_disk);
            stats.files
        };
        let direct = record("direct", true);
        let plain = record("plain", false);
        assert!(direct.len() > 2, "{} files: no rotation", direct.len());
        assert_eq!(direct.len(), plain.len());
        let mut messages = 0;
        let mut unaligned = 0;
        for (d, p) in direct.iter().zip(&plain) {
            let a = std::fs::read(d).expect("read");
            let b = std::fs::read(p).expect("read");
            assert!(a == b, "{} differs from {}", d.display(), p.display());
            unaligned += usize::from(a.len() % crate::aligned_file::BLOCK != 0);
            assert!(mcap::Summary::read(&a).expect("summary").is_some());
            messages += mcap::MessageStream::new(&a).expect("stream").count();
        }
        assert_eq!(messages, 400);
        assert!(unaligned > 0, "every file a whole number of blocks");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A full disk at rotation: the second file's sink is /dev/full, whose
    /// writes fail with ENOSPC. The recording stops with a typed error;
    /// try_log keeps returning (false) and counts drops.
    #[test]
    fn disk_full_stops_the_recording_with_a_typed_error() {
        let dir = std::env::temp_dir().join(format!("mcap-record-full-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let mut opened = 0;
        let opener: Opener = Box::new(move |path: &Path| {
            opened += 1;
            if opened == 1 {
                create_new_file(path)
            } else {
                let full = std::fs::OpenOptions::new().write(true).open("/dev/full")?;
                Ok(AlignedFile::buffered(full, path))
            }
        });
        let mut rec = Recorder::new(dir.join("full.mcap").to_string_lossy())
            .rotate_size(10_000)
            .chunk_size(2_000)
            .compression(Compression::None)
            .with_opener(opener);
        let ch = rec.add_channel("/t", "std_msgs/msg/String", "string data\n");
        let recording = rec.start().expect("first file opens");
        for i in 0..20 {
            recording.try_log(ch, i, i, vec![7u8; 1000]);
        }
        wait_for(|| recording.stats().last_error.is_some());
        // After the failure every message is dropped, nothing panics.
        for i in 0..100 {
            assert!(!recording.try_log(ch, i, i, vec![1u8; 10]));
        }
        let stats = recording.stats();
        assert_eq!(stats.files_opened, 2);
        assert!(stats.messages_dropped >= 100, "{stats:?}");
        match recording.finish() {
            Err(e @ RecordError::Write { .. }) => {
                let RecordError::Write { path, .. } = &e else {
                    unreachable!()
                };
                assert_eq!(path, &dir.join("full_1.mcap"));
                let text = e.to_string();
                assert!(text.contains("No space left on device"), "{text}");
            }
            other => panic!("expected a Write error, got {other:?}"),
        }
        // The first file was finished before the rotation: complete.
        let bytes = std::fs::read(dir.join("full.mcap")).expect("first file");
        assert!(mcap::Summary::read(&bytes).expect("summary").is_some());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
