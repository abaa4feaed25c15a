//! Wake words: whether each end of a client-server pair sleeps, in shared memory, so that a
//! sender notifies its peer (a system call) only when the peer sleeps.
//!
//! Each client of a service keeps a small file in `/dev/shm`, named by the service and the
//! client's wake-up token, holding two words: "the client sleeps" (written by the client, read by
//! the server after it sends a response) and "the server sleeps" (written by the server, read by
//! the client after it sends a request). A side that is about to block sets its word, then looks
//! at its queue once more; a side that has just sent reads its peer's word. Both use sequentially
//! consistent fences between the store and the load, so at least one of the two sees the other:
//! either the sleeper finds the message, or the sender sees "sleeps" and notifies (the eventcount
//! pattern). No wake-up is lost; a peer that is awake is never notified.
//!
//! A word that cannot be mapped counts as "sleeps", so such a peer is notified every time, as
//! before (a Python evaluator, which knows nothing of wake words, is always notified and always
//! notifies). A new client's file starts with "the server sleeps", and a server that starts sets
//! "sleeps" in every client file of its service it finds, since a server that died may have
//! left "awake" behind.
//!
//! A server that has answered a client once also writes its pid in the client's file: from then
//! on it wakes that client by `futex(2)` on the client's word instead of its wake-up event, and
//! the client sleeps on that futex while the pid lives (on its event otherwise). The first answer
//! notifies the event too, since the client may have gone to sleep there before it read the pid.

use memmap2::{MmapOptions, MmapRaw};
use std::fs::OpenOptions;
use std::os::unix::fs::OpenOptionsExt;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering, fence};

/// Where the wake-word files live.
const DIRECTORY: &str = "/dev/shm";

/// The start of every wake-word file's name.
const PREFIX: &str = "irle_wake_";

/// The size of a wake-word file: each end's word on its own cache line.
const FILE_SIZE: u64 = 128;

/// Where the pid of a server that wakes this client by futex lives (0: none does).
const WAKER_OFFSET: usize = 96;

/// How long a waker found alive is taken to live without asking again. A waker that died
/// meanwhile costs its client at most one sleep slice (it also waits on its event after that).
const WAKER_TRUSTED: std::time::Duration = std::time::Duration::from_millis(100);

/// Microseconds since this process first asked.
fn process_clock() -> u64 {
    static START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
    START
        .get_or_init(std::time::Instant::now)
        .elapsed()
        .as_micros() as u64
}

/// Which end of the pair a word belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// The client that owns the file.
    Client,
    /// The service's server.
    Server,
}

impl End {
    /// The word's byte offset in the file.
    fn offset(self) -> usize {
        match self {
            End::Client => 0,
            End::Server => 64,
        }
    }
}

/// The two wake words of one client, mapped; the client's own copy removes the file when dropped.
pub struct WakeWords {
    map: MmapRaw,
    path: PathBuf,
    owned: bool,
    /// The waker last found alive (so that a client asleep again at once does not ask the
    /// kernel again), and until when it is trusted (µs on [`process_clock`]).
    waker_seen: AtomicU32,
    waker_trusted_until: std::sync::atomic::AtomicU64,
}

impl WakeWords {
    /// Creates the words of the client with wake-up token `token` of `service` (the client
    /// awake, the server asleep); `None` if shared memory cannot be had here.
    pub fn create(service: &str, token: u64) -> Option<Self> {
        sweep_departed();
        let path = path(service, token);
        let made = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&path)
            .and_then(|file| file.set_len(FILE_SIZE).map(|()| file));
        let file = match made {
            Ok(file) => file,
            Err(error) => {
                tracing::debug!("no wake words at {}: {error}", path.display());
                return None;
            }
        };
        let words = Self::map(file, path, true)?;
        words.set(End::Client, false);
        words.set(End::Server, true);
        Some(words)
    }

    /// Maps the words of the client with wake-up token `token` of `service`, if it has any.
    pub fn open(service: &str, token: u64) -> Option<Self> {
        let path = path(service, token);
        let file = OpenOptions::new().read(true).write(true).open(&path).ok()?;
        if file.metadata().ok()?.len() < FILE_SIZE {
            return None;
        }
        Self::map(file, path, false)
    }

    fn map(file: std::fs::File, path: PathBuf, owned: bool) -> Option<Self> {
        match MmapOptions::new().len(FILE_SIZE as usize).map_raw(&file) {
            Ok(map) => Some(Self {
                map,
                path,
                owned,
                waker_seen: AtomicU32::new(0),
                waker_trusted_until: std::sync::atomic::AtomicU64::new(0),
            }),
            Err(error) => {
                tracing::debug!("cannot map wake words {}: {error}", path.display());
                if owned {
                    let _ = std::fs::remove_file(&path);
                }
                None
            }
        }
    }

    fn word(&self, end: End) -> &AtomicU32 {
        self.at(end.offset())
    }

    fn at(&self, offset: usize) -> &AtomicU32 {
        // SAFETY: the mapping is FILE_SIZE bytes, page-aligned, and lives as long as `self`;
        // every offset used is 4-byte aligned and inside it. Other processes only ever touch
        // these bytes through atomics too, and nothing here forms a plain reference to them.
        unsafe { &*self.map.as_ptr().add(offset).cast::<AtomicU32>() }
    }

    /// Says that this process (a server) wakes the client by futex from now on, or (`false`)
    /// that nobody does.
    pub fn declare_waker(&self, wakes: bool) {
        let pid = if wakes { std::process::id() } else { 0 };
        self.at(WAKER_OFFSET).store(pid, Ordering::SeqCst);
    }

    /// Whether a live server has said it wakes this client by futex (a waker found alive is
    /// taken to live for the next 100 ms).
    pub fn has_waker(&self) -> bool {
        let pid = self.at(WAKER_OFFSET).load(Ordering::SeqCst);
        if pid == 0 {
            return false;
        }
        let now = process_clock();
        if self.waker_seen.load(Ordering::Relaxed) == pid
            && now < self.waker_trusted_until.load(Ordering::Relaxed)
        {
            return true;
        }
        // SAFETY: kill(2) with signal 0 sends nothing; it only asks whether `pid` exists.
        let alive = unsafe { libc::kill(pid as libc::pid_t, 0) } == 0;
        if alive {
            self.waker_seen.store(pid, Ordering::Relaxed);
            let until = now + WAKER_TRUSTED.as_micros() as u64;
            self.waker_trusted_until.store(until, Ordering::Relaxed);
        }
        alive
    }

    /// Blocks while `end`'s word still says "asleep", for at most `timeout` (or until a
    /// signal): the futex wait that [`WakeWords::wake`] ends.
    pub fn sleep(&self, end: End, timeout: std::time::Duration) {
        futex_wait(self.word(end), 1, timeout);
    }

    /// Sets `end` awake and, if it was asleep, wakes it from [`WakeWords::sleep`]; whether it
    /// was asleep.
    pub fn wake(&self, end: End) -> bool {
        fence(Ordering::SeqCst);
        if self.word(end).swap(0, Ordering::SeqCst) == 0 {
            return false;
        }
        futex_wake(self.word(end));
        true
    }

    /// Says whether `end` sleeps; the store is ordered before every later load of a queue.
    pub fn set(&self, end: End, asleep: bool) {
        self.word(end).store(u32::from(asleep), Ordering::SeqCst);
        fence(Ordering::SeqCst);
    }

    /// Whether `end` sleeps; ordered after every earlier store into a queue.
    pub fn asleep(&self, end: End) -> bool {
        fence(Ordering::SeqCst);
        self.word(end).load(Ordering::SeqCst) != 0
    }

    /// Whether the file these words live in is still there (its client has not left).
    pub fn exists(&self) -> bool {
        self.path.exists()
    }
}

impl Drop for WakeWords {
    fn drop(&mut self) {
        if self.owned {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Blocks while `word`, in memory shared between processes, still holds `expected`, for at
/// most `timeout` (or until a signal, or at once if it no longer does).
pub fn futex_wait(word: &AtomicU32, expected: u32, timeout: std::time::Duration) {
    let timeout = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
    };
    // SAFETY: the word is a live, aligned u32, possibly in a shared mapping (so not
    // FUTEX_PRIVATE); FUTEX_WAIT only reads it. The result (woken, EAGAIN, ETIMEDOUT, EINTR)
    // needs no handling: the caller looks again.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            expected,
            &timeout as *const libc::timespec,
        );
    }
}

/// Wakes every waiter of [`futex_wait`] on `word`.
pub fn futex_wake(word: &AtomicU32) {
    // SAFETY: as in `futex_wait`; FUTEX_WAKE only wakes waiters on this address.
    unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAKE, i32::MAX);
    }
}

/// The words of every client of `service` whose file is here, each with its token; files
/// of processes that are gone are removed on the way.
pub fn open_all(service: &str) -> Vec<(u64, WakeWords)> {
    let start = format!("{:016x}_", service_hash(service));
    living_tokens(|hash_and_token| hash_and_token.strip_prefix(&start))
        .into_iter()
        .filter_map(|token| Some((token, WakeWords::open(service, token)?)))
        .collect()
}

/// Removes the wake-word files, of any service, of processes that are gone (killed clients
/// cannot remove their own); once per process, when its first client makes its words.
fn sweep_departed() {
    static SWEPT: std::sync::Once = std::sync::Once::new();
    SWEPT.call_once(|| {
        living_tokens(|hash_and_token| Some(hash_and_token.split_once('_')?.1));
    });
}

/// The tokens of the wake-word files here whose hex token `token_of` finds in the part of
/// the name after [`PREFIX`] and whose process lives; the files of the others are removed.
fn living_tokens(token_of: impl Fn(&str) -> Option<&str>) -> Vec<u64> {
    let Ok(entries) = std::fs::read_dir(DIRECTORY) else {
        return Vec::new();
    };
    let mut living = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(token) = name
            .to_str()
            .and_then(|n| n.strip_prefix(PREFIX))
            .and_then(&token_of)
            .and_then(|hex| u64::from_str_radix(hex, 16).ok())
        else {
            continue;
        };
        if process_lives(token_pid(token)) {
            living.push(token);
        } else {
            let _ = std::fs::remove_file(entry.path());
        }
    }
    living
}

/// The process that made the wake-up token `token` (see `ipc::new_token`).
fn token_pid(token: u64) -> u32 {
    (token >> 24) as u32
}

fn process_lives(pid: u32) -> bool {
    pid != 0 && std::path::Path::new(&format!("/proc/{pid}")).exists()
}

/// The file of the client with wake-up token `token` of `service`.
fn path(service: &str, token: u64) -> PathBuf {
    PathBuf::from(DIRECTORY).join(format!(
        "{PREFIX}{:016x}_{token:016x}",
        service_hash(service)
    ))
}

/// FNV-1a of the service name: file names stay short and free of the name's slashes.
fn service_hash(service: &str) -> u64 {
    service.bytes().fold(0xcbf2_9ce4_8422_2325, |hash, byte| {
        (hash ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn token() -> u64 {
        use std::sync::atomic::AtomicU64;
        static NEXT: AtomicU64 = AtomicU64::new(1);
        (u64::from(std::process::id()) << 24) | (0x80_0000 + NEXT.fetch_add(1, Ordering::Relaxed))
    }

    #[test]
    fn a_server_sees_what_its_client_says_and_the_file_goes_with_the_client() {
        let (service, token) = ("wake-words-test/a", token());
        let client = WakeWords::create(service, token).expect("shared memory");
        let server = WakeWords::open(service, token).expect("the client's file");
        assert!(
            server.asleep(End::Server),
            "a new client assumes its server sleeps"
        );
        assert!(!server.asleep(End::Client));
        client.set(End::Client, true);
        assert!(server.asleep(End::Client));
        server.set(End::Server, false);
        assert!(!client.asleep(End::Server));
        assert!(!client.has_waker());
        server.declare_waker(true);
        assert!(client.has_waker(), "this process lives");
        assert!(server.wake(End::Client), "the client said it sleeps");
        assert!(!client.asleep(End::Client) && !server.wake(End::Client));
        server.declare_waker(false);
        assert!(!client.has_waker());
        let found = open_all(service);
        assert_eq!(found.iter().map(|(t, _)| *t).collect::<Vec<_>>(), [token]);
        drop(client);
        assert!(!server.exists());
        assert!(WakeWords::open(service, token).is_none());
        assert!(open_all(service).is_empty());
    }

    #[test]
    fn a_sleeper_is_woken_by_futex_and_not_before() {
        let (service, token) = ("wake-words-test/d", token());
        let client = std::sync::Arc::new(WakeWords::create(service, token).expect("shared memory"));
        let server = WakeWords::open(service, token).expect("the client's file");
        client.set(End::Client, true);
        let sleeper = std::sync::Arc::clone(&client);
        let woke = std::thread::spawn(move || {
            // Without a wake this sleep would last a minute: the join below bounds the test.
            while sleeper.asleep(End::Client) {
                sleeper.sleep(End::Client, std::time::Duration::from_secs(60));
            }
        });
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert!(server.wake(End::Client));
        woke.join().expect("the sleeper ends once woken");
        // A word that says "awake" is not slept on at all.
        client.sleep(End::Client, std::time::Duration::from_secs(60));
    }

    #[test]
    fn files_of_processes_that_are_gone_are_removed() {
        let service = "wake-words-test/b";
        // Linux gives pids below 2^22 (the largest pid_max), so this one is nobody's.
        let dead = (0x40_0000u64 << 24) | 7;
        let left = WakeWords::create(service, dead).expect("shared memory");
        std::mem::forget(left);
        assert!(path(service, dead).exists());
        assert!(open_all(service).is_empty());
        assert!(!path(service, dead).exists());
    }

    #[test]
    fn a_file_too_short_is_not_mapped() {
        let (service, token) = ("wake-words-test/c", token());
        let path = path(service, token);
        std::fs::write(&path, [0u8; 8]).expect("write");
        assert!(WakeWords::open(service, token).is_none());
        std::fs::remove_file(path).expect("remove");
    }
}
