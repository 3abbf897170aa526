//! A recording file written a chunk at a time from a 4096-byte aligned
//! buffer, with `O_DIRECT` where the filesystem allows it.
//!
//! ## Why
//!
//! `perf` of a recording bench (BENCHMARKS.md, session 9) put 57 % of the
//! writer thread in the kernel copying the written bytes into the page
//! cache (`copy_folio_from_iter_atomic`), after the mcap crate had already
//! copied every message into its chunk buffer. Here the mcap writer runs
//! in its seeking mode over this file: every message is copied once, into
//! this buffer (the chunk header is rewritten in it when the chunk closes),
//! and [`Write::flush`] — which the recorder calls only when a chunk has
//! closed — hands the buffer to the disk with `O_DIRECT`, without the
//! page-cache copy. Nothing reaches the file between flushes, so the file
//! only ever grows by whole chunks, as with the crate's own buffered mode.
//!
//! ## Alignment and crash safety
//!
//! `O_DIRECT` wants the buffer, the file offset and the length aligned to
//! the device's logical block (4096 covers every common one). The buffer
//! always starts at a block boundary of the file; a flush writes the held
//! bytes rounded up to the block (the padding zeroed), then `set_len`s the
//! file back to its true length, and keeps the last partial block in
//! memory to write again, completed, at the next flush. A SIGKILL thus
//! leaves the file at its true length (between the two calls of one flush
//! at most, the padding: zero bytes after the last complete chunk, which a
//! scanning reader sees as the end of the data, as it would a torn record).
//!
//! ## Fallback
//!
//! Where `O_DIRECT` is refused (`EINVAL`: tmpfs, some FUSE and network
//! filesystems; at open or at the first write), the same file is written
//! through the page cache at the same offsets, and a log line says so once
//! per process. Errors of the writes (a full disk, a read-only remount)
//! come back from [`Write::flush`] as before.

use std::fs::{File, OpenOptions};
use std::io::{Seek, SeekFrom, Write};
use std::os::unix::fs::{FileExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// The alignment of buffer, offsets and lengths of direct writes.
pub(crate) const BLOCK: usize = 4096;

/// One block of the buffer; a `Vec` of them is 4096-aligned.
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C, align(4096))]
struct Block([u8; BLOCK]);

/// Whether the buffered fallback was logged already (once per process).
static FALLBACK_LOGGED: AtomicBool = AtomicBool::new(false);

/// A file written from memory at each [`Write::flush`]; [`Seek`] moves
/// within the bytes written since the last flush (the open chunk).
pub struct AlignedFile {
    /// Written through the page cache (the fallback, and the file's
    /// creation: `create_new` is done on this one).
    buffered: File,
    /// The same file opened with `O_DIRECT`, when the filesystem takes it.
    direct: Option<File>,
    path: PathBuf,
    blocks: Vec<Block>,
    /// File offset of the buffer's first byte (a multiple of [`BLOCK`]
    /// while writing direct).
    base: u64,
    /// Bytes held, from `base`.
    len: usize,
    /// Of those, the ones already in the file (the kept partial block).
    synced: usize,
    /// The write position (absolute).
    pos: u64,
}

impl std::fmt::Debug for AlignedFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AlignedFile")
            .field("path", &self.path)
            .field("direct", &self.direct.is_some())
            .field("base", &self.base)
            .field("len", &self.len)
            .finish()
    }
}

fn invalid_input(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(libc::EINVAL)
}

impl AlignedFile {
    /// Creates `path` (never an existing file) and opens it a second time
    /// with `O_DIRECT`; where that is refused, writes go through the page
    /// cache.
    pub fn create_new(path: &Path) -> std::io::Result<AlignedFile> {
        let buffered = OpenOptions::new().write(true).create_new(true).open(path)?;
        let direct = match OpenOptions::new()
            .write(true)
            .custom_flags(libc::O_DIRECT)
            .open(path)
        {
            Ok(file) => Some(file),
            Err(e) => {
                if invalid_input(&e) {
                    log_fallback(path, &e);
                } else {
                    tracing::warn!(path = %path.display(), error = %e, "recording without O_DIRECT");
                }
                None
            }
        };
        let mut file = AlignedFile::buffered(buffered, path);
        file.direct = direct;
        Ok(file)
    }

    /// Writes to `file` through the page cache only (the fallback; also any
    /// file an opener hands over, e.g. `/dev/full` in tests).
    pub fn buffered(file: File, path: &Path) -> AlignedFile {
        AlignedFile {
            buffered: file,
            direct: None,
            path: path.to_owned(),
            blocks: Vec::new(),
            base: 0,
            len: 0,
            synced: 0,
            pos: 0,
        }
    }

    /// Whether writes bypass the page cache.
    pub fn is_direct(&self) -> bool {
        self.direct.is_some()
    }

    /// Bytes in the file (what flushes have written).
    pub fn file_len(&self) -> u64 {
        self.base + self.synced as u64
    }

    fn bytes(&self) -> &[u8] {
        bytemuck::cast_slice(&self.blocks)
    }

    fn bytes_mut(&mut self) -> &mut [u8] {
        bytemuck::cast_slice_mut(&mut self.blocks)
    }

    /// Makes room for `bytes` held bytes (and the block padding).
    fn reserve(&mut self, bytes: usize) {
        let blocks = bytes.div_ceil(BLOCK);
        if blocks > self.blocks.len() {
            // Only what is needed is zeroed (and so resident); the Vec's
            // capacity grows by doubling, so a chunk's buffer is
            // reallocated a few times, then stays.
            self.blocks.resize(blocks, Block([0; BLOCK]));
        }
    }

    /// The held bytes into the file: direct, in whole blocks from `base`.
    fn write_direct(&mut self) -> std::io::Result<()> {
        let padded = self.len.div_ceil(BLOCK) * BLOCK;
        let len = self.len;
        self.bytes_mut()[len..padded].fill(0);
        let Some(direct) = &self.direct else {
            return Ok(());
        };
        direct.write_all_at(&self.bytes()[..padded], self.base)?;
        if padded != len {
            // The padding must not stay: a scanning reader would read it
            // as records.
            direct.set_len(self.base + len as u64)?;
        }
        // Keep the partial last block, to be written again completed.
        let full = len / BLOCK * BLOCK;
        self.bytes_mut().copy_within(full..len, 0);
        self.base += full as u64;
        self.len -= full;
        self.synced = self.len;
        Ok(())
    }

    /// The held bytes not yet in the file, through the page cache.
    fn write_buffered(&mut self) -> std::io::Result<()> {
        let (synced, len) = (self.synced, self.len);
        self.buffered
            .write_all_at(&self.bytes()[synced..len], self.base + synced as u64)?;
        self.base += len as u64;
        self.len = 0;
        self.synced = 0;
        Ok(())
    }
}

fn log_fallback(path: &Path, e: &std::io::Error) {
    if !FALLBACK_LOGGED.swap(true, Ordering::Relaxed) {
        tracing::info!(
            path = %path.display(),
            error = %e,
            "the filesystem refuses O_DIRECT: recording through the page cache"
        );
    }
}

impl Write for AlignedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let start = usize::try_from(self.pos - self.base)
            .map_err(|_| std::io::Error::other("write position beyond memory"))?;
        let end = start + buf.len();
        self.reserve(end);
        self.bytes_mut()[start..end].copy_from_slice(buf);
        self.len = self.len.max(end);
        self.pos += buf.len() as u64;
        Ok(buf.len())
    }

    /// Writes everything held to the file. The recorder calls it only at
    /// chunk boundaries.
    fn flush(&mut self) -> std::io::Result<()> {
        if self.len == self.synced {
            return Ok(());
        }
        if self.direct.is_some() {
            match self.write_direct() {
                Ok(()) => return Ok(()),
                Err(e) if invalid_input(&e) => {
                    // Accepted at open, refused at write: the page cache
                    // from here on, starting with what the direct write
                    // may have left (the same bytes again).
                    log_fallback(&self.path, &e);
                    self.direct = None;
                    self.synced = 0;
                    self.write_buffered()?;
                    // Drop the padding a partial direct write may have left.
                    return self.buffered.set_len(self.base);
                }
                Err(e) => return Err(e),
            }
        }
        self.write_buffered()
    }
}

impl Seek for AlignedFile {
    /// Only within the bytes since the last flush (the mcap writer seeks
    /// back to the open chunk's header, then to the end).
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let end = self.base + self.len as u64;
        let target = match pos {
            SeekFrom::Start(n) => Some(n),
            SeekFrom::End(d) => end.checked_add_signed(d),
            SeekFrom::Current(d) => self.pos.checked_add_signed(d),
        };
        match target {
            Some(t) if t >= self.base + self.synced as u64 && t <= end => {
                self.pos = t;
                Ok(t)
            }
            _ => Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "seek outside the bytes not yet written to the file",
            )),
        }
    }

    fn stream_position(&mut self) -> std::io::Result<u64> {
        Ok(self.pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(dir: &Path, name: &str) -> PathBuf {
        std::fs::create_dir_all(dir).expect("dir");
        let path = dir.join(name);
        let _ = std::fs::remove_file(&path);
        path
    }

    /// A deterministic byte stream of `n` bytes, message `seed`.
    fn stream(seed: u64, n: usize) -> Vec<u8> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                s as u8
            })
            .collect()
    }

    /// Writes `pieces` with a flush after each group of `per_flush`, checks
    /// after every flush that the file is exactly the bytes so far, and
    /// returns everything written.
    fn write_and_check(
        file: &mut AlignedFile,
        path: &Path,
        pieces: &[usize],
        per_flush: usize,
    ) -> Vec<u8> {
        let mut expected = Vec::new();
        for (i, &n) in pieces.iter().enumerate() {
            let piece = stream(i as u64, n);
            file.write_all(&piece).expect("write");
            expected.extend_from_slice(&piece);
            if (i + 1) % per_flush == 0 {
                file.flush().expect("flush");
                assert_eq!(file.file_len(), expected.len() as u64);
                let on_disk = std::fs::read(path).expect("read back");
                assert_eq!(on_disk.len(), expected.len(), "length after flush {i}");
                assert!(on_disk == expected, "content after flush {i}");
            }
        }
        file.flush().expect("last flush");
        expected
    }

    fn tmp_dir(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("aligned-file-{name}-{}", std::process::id()))
    }

    #[test]
    fn odd_lengths_and_many_small_writes_give_the_exact_stream() {
        let dir = tmp_dir("odd");
        let path = scratch(&dir, "odd.bin");
        let mut file = AlignedFile::create_new(&path).expect("create");
        // /tmp of this project's machines is ext4: O_DIRECT must be taken.
        let direct = file.is_direct();
        let mut pieces = vec![1, 4095, 4096, 4097, 3, 8191, 12_289, 7];
        pieces.extend(std::iter::repeat_n(13, 700)); // many small writes
        pieces.extend([100_000, 5, 4096 * 3 + 1]);
        let expected = write_and_check(&mut file, &path, &pieces, 3);
        assert_eq!(std::fs::read(&path).expect("read"), expected);
        println!("direct: {direct}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_same_bytes_as_a_buffered_write_of_the_same_stream() {
        let dir = tmp_dir("same");
        let direct_path = scratch(&dir, "direct.bin");
        let plain_path = scratch(&dir, "plain.bin");
        let mut direct = AlignedFile::create_new(&direct_path).expect("create");
        let mut plain = std::io::BufWriter::new(File::create(&plain_path).expect("create"));
        for i in 0..200u64 {
            let piece = stream(i, (i as usize * 977) % 20_000 + 1);
            direct.write_all(&piece).expect("write");
            plain.write_all(&piece).expect("write");
            if i % 7 == 0 {
                direct.flush().expect("flush");
            }
        }
        direct.flush().expect("flush");
        plain.flush().expect("flush");
        drop(plain);
        let a = std::fs::read(&direct_path).expect("read");
        let b = std::fs::read(&plain_path).expect("read");
        assert_eq!(a.len(), b.len());
        assert!(a == b);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The mcap writer's pattern: a placeholder header, data, a seek back to
    /// overwrite the header, a seek to the end; seeks into what is already
    /// in the file are refused.
    #[test]
    fn seeks_rewrite_the_open_part_and_refuse_the_written_part() {
        let dir = tmp_dir("seek");
        let path = scratch(&dir, "seek.bin");
        let mut file = AlignedFile::create_new(&path).expect("create");
        file.write_all(b"MAGIC").expect("write");
        file.flush().expect("flush");
        let header_at = file.stream_position().expect("pos");
        assert_eq!(header_at, 5);
        file.write_all(&[0xFF; 8]).expect("placeholder");
        file.write_all(&stream(1, 5000)).expect("data");
        file.seek(SeekFrom::Start(header_at)).expect("seek back");
        file.write_all(&5000u64.to_le_bytes()).expect("header");
        assert_eq!(file.seek(SeekFrom::End(0)).expect("end"), 5 + 8 + 5000);
        file.write_all(b"END").expect("write");
        assert!(
            file.seek(SeekFrom::Start(2)).is_err(),
            "into the flushed part"
        );
        assert!(file.seek(SeekFrom::End(1)).is_err(), "past the end");
        file.flush().expect("flush");
        let mut expected = b"MAGIC".to_vec();
        expected.extend_from_slice(&5000u64.to_le_bytes());
        expected.extend_from_slice(&stream(1, 5000));
        expected.extend_from_slice(b"END");
        assert_eq!(std::fs::read(&path).expect("read"), expected);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The page-cache path (the fallback where O_DIRECT is refused, and any
    /// file an opener hands over) gives the same bytes.
    #[test]
    fn the_page_cache_path_gives_the_exact_stream() {
        let dir = tmp_dir("buffered");
        let path = scratch(&dir, "buffered.bin");
        let plain = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .expect("create");
        let mut file = AlignedFile::buffered(plain, &path);
        assert!(!file.is_direct());
        let expected = write_and_check(&mut file, &path, &[1, 4095, 4097, 9000, 3, 70_001], 2);
        assert_eq!(std::fs::read(&path).expect("read"), expected);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// tmpfs (which takes O_DIRECT since Linux 6.6, and refused it before):
    /// the exact stream either way.
    #[test]
    fn tmpfs_gives_the_exact_stream() {
        let shm = Path::new("/dev/shm");
        if !shm.is_dir() {
            println!("no /dev/shm: skipped");
            return;
        }
        let dir = shm.join(format!("aligned-file-tmpfs-{}", std::process::id()));
        let path = scratch(&dir, "tmpfs.bin");
        let mut file = AlignedFile::create_new(&path).expect("create");
        println!("tmpfs direct: {}", file.is_direct());
        let expected = write_and_check(&mut file, &path, &[1, 4095, 4097, 9000, 3], 2);
        assert_eq!(std::fs::read(&path).expect("read"), expected);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn create_new_never_overwrites() {
        let dir = tmp_dir("exists");
        let path = scratch(&dir, "x.bin");
        std::fs::write(&path, b"keep").expect("write");
        let err = AlignedFile::create_new(&path).expect_err("exists");
        assert_eq!(err.kind(), std::io::ErrorKind::AlreadyExists);
        assert_eq!(std::fs::read(&path).expect("read"), b"keep");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_full_disk_is_an_error_of_the_flush() {
        let full = OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .expect("/dev/full");
        let mut file = AlignedFile::buffered(full, Path::new("/dev/full"));
        file.write_all(&[1; 10_000]).expect("into memory");
        let err = file.flush().expect_err("ENOSPC");
        assert_eq!(err.raw_os_error(), Some(libc::ENOSPC));
    }
}
