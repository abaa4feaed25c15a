//! The floor of `irle-bench ipc`: the same verdict round trips through plain shared memory, one
//! slot per client in a `/dev/shm` file and a futex wake-up only for a side that sleeps (the
//! wake-word protocol of `irle_ipc`), with no iceoryx2 and no queue. It tells what any
//! shared-memory transport could cost on this machine, beside what iceoryx2 costs.
//!
//! The file: a header of 64 bytes (the clients' request counter, the server's "asleep" word),
//! then one slot per client of [`SLOT_BYTES`]: the request's sequence number, the answer's,
//! the client's "asleep" word, whether a client holds the slot, the request and the answer.

use super::ipc::{REQUEST_BYTES, RESPONSE_BYTES, decide};
use anyhow::{Context, Result, bail};
use irle_ipc::{futex_wait, futex_wake};
use memmap2::{MmapOptions, MmapRaw};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

const HEADER_BYTES: usize = 64;
const REQUEST_AT: usize = 64;
const RESPONSE_AT: usize = REQUEST_AT + REQUEST_BYTES.div_ceil(64) * 64;
const SLOT_BYTES: usize = RESPONSE_AT + RESPONSE_BYTES.div_ceil(64) * 64;

/// How long a side polls before it sleeps: the server after its last request, a client while
/// its recent answers came this fast (as irle's learners do).
const SPIN: Duration = Duration::from_micros(50);

/// Flags of the floor's server.
#[derive(Debug, Clone, PartialEq, clap::Args, serde::Serialize)]
pub struct ShmServerArgs {
    /// The shared file (created).
    #[arg(long)]
    pub path: String,
    /// Client slots.
    #[arg(long)]
    pub slots: usize,
}

/// The shared file, mapped.
struct Shared {
    map: MmapRaw,
    slots: usize,
}

impl Shared {
    fn create(path: &str, slots: usize) -> Result<Self> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .with_context(|| format!("creating {path}"))?;
        file.set_len((HEADER_BYTES + slots * SLOT_BYTES) as u64)?;
        Self::map(&file, slots)
    }

    fn open(path: &str) -> Result<Self> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .with_context(|| format!("opening {path}"))?;
        let size = file.metadata()?.len() as usize;
        anyhow::ensure!(size >= HEADER_BYTES, "{path} is too short");
        Self::map(&file, (size - HEADER_BYTES) / SLOT_BYTES)
    }

    fn map(file: &std::fs::File, slots: usize) -> Result<Self> {
        let map = MmapOptions::new()
            .len(HEADER_BYTES + slots * SLOT_BYTES)
            .map_raw(file)?;
        Ok(Self { map, slots })
    }

    /// The u32 at byte `offset` (a multiple of 4 inside the map).
    fn word(&self, offset: usize) -> &AtomicU32 {
        assert!(offset.is_multiple_of(4) && offset + 4 <= self.map.len());
        // SAFETY: in bounds and aligned (the map is page-aligned); every access to these
        // bytes from any process is atomic.
        unsafe { &*(self.map.as_mut_ptr().add(offset) as *const AtomicU32) }
    }

    fn work(&self) -> &AtomicU32 {
        self.word(0)
    }

    fn server_asleep(&self) -> &AtomicU32 {
        self.word(4)
    }

    /// Slot `slot`'s word at `offset` (0: request, 4: answer, 8: the client sleeps, 12: held).
    fn slot_word(&self, slot: usize, offset: usize) -> &AtomicU32 {
        self.word(HEADER_BYTES + slot * SLOT_BYTES + offset)
    }

    /// Copies `bytes` into slot `slot` at `offset`; the slot's protocol makes this side the
    /// only one touching those bytes now.
    fn write(&self, slot: usize, offset: usize, bytes: &[u8]) {
        let at = HEADER_BYTES + slot * SLOT_BYTES + offset;
        assert!(at + bytes.len() <= self.map.len());
        // SAFETY: in bounds; the other side reads these bytes only after the sequence number
        // stored after this copy (SeqCst), and writes them only after this side's next one.
        unsafe {
            std::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                self.map.as_mut_ptr().add(at),
                bytes.len(),
            )
        }
    }

    /// Copies slot `slot`'s bytes at `offset` into `out`.
    fn read(&self, slot: usize, offset: usize, out: &mut [u8]) {
        let at = HEADER_BYTES + slot * SLOT_BYTES + offset;
        assert!(at + out.len() <= self.map.len());
        // SAFETY: as in `write`, the other way round.
        unsafe {
            std::ptr::copy_nonoverlapping(self.map.as_ptr().add(at), out.as_mut_ptr(), out.len())
        }
    }
}

/// Serves every slot until killed: answers each new request as the socket server does
/// (validated, the linear verdict), wakes its client if it sleeps, and sleeps itself once no
/// request has come for [`SPIN`].
pub fn server(args: &ShmServerArgs) -> Result<()> {
    let shared = Shared::create(&args.path, args.slots)?;
    let mut seen = vec![0u32; args.slots];
    let mut request = vec![0u8; REQUEST_BYTES];
    let mut last = std::time::Instant::now();
    loop {
        let work = shared.work().load(Ordering::SeqCst);
        let mut answered = false;
        for (slot, seen) in seen.iter_mut().enumerate() {
            let sequence = shared.slot_word(slot, 0).load(Ordering::SeqCst);
            if sequence == *seen {
                continue;
            }
            (*seen, answered) = (sequence, true);
            shared.read(slot, REQUEST_AT, &mut request);
            let response = decide(&request);
            shared.write(
                slot,
                RESPONSE_AT,
                irle_common::wire::message_bytes(&response),
            );
            shared.slot_word(slot, 4).store(sequence, Ordering::SeqCst);
            if shared.slot_word(slot, 8).load(Ordering::SeqCst) != 0 {
                futex_wake(shared.slot_word(slot, 4));
            }
        }
        if answered {
            last = std::time::Instant::now();
        } else if last.elapsed() >= SPIN {
            shared.server_asleep().store(1, Ordering::SeqCst);
            if shared.work().load(Ordering::SeqCst) == work {
                futex_wait(shared.work(), work, Duration::from_millis(200));
            }
            shared.server_asleep().store(0, Ordering::SeqCst);
        }
    }
}

/// A client of the floor: takes a free slot of the file at `path`.
pub struct Client {
    shared: Shared,
    slot: usize,
    sequence: u32,
    /// The recent answers' mean wait (an exponentially weighted mean over about 8).
    typical: Duration,
}

impl Client {
    /// Opens the file at `path` and holds its first free slot (until dropped), going on from
    /// the slot's last request so that the server sees the next one as new.
    pub fn open(path: &str) -> Result<Self> {
        let shared = Shared::open(path)?;
        let free = (0..shared.slots).find(|&slot| {
            shared
                .slot_word(slot, 12)
                .compare_exchange(0, 1, Ordering::SeqCst, Ordering::SeqCst)
                .is_ok()
        });
        let Some(slot) = free else {
            bail!("the floor's file has {} slots, all held", shared.slots);
        };
        let sequence = shared.slot_word(slot, 0).load(Ordering::SeqCst);
        Ok(Self {
            shared,
            slot,
            sequence,
            typical: Duration::ZERO,
        })
    }

    /// Sends `request` (a `VerdictRequest`'s bytes) and copies its answer into `response`.
    pub fn call(&mut self, request: &[u8], response: &mut [u8]) {
        let shared = &self.shared;
        self.sequence = self.sequence.wrapping_add(1);
        shared.write(self.slot, REQUEST_AT, request);
        shared
            .slot_word(self.slot, 0)
            .store(self.sequence, Ordering::SeqCst);
        shared.work().fetch_add(1, Ordering::SeqCst);
        if shared.server_asleep().load(Ordering::SeqCst) != 0 {
            futex_wake(shared.work());
        }
        let sent = std::time::Instant::now();
        // Poll while answers come fast (few clients), else block at once.
        let poll = if self.typical > SPIN * 4 {
            Duration::ZERO
        } else {
            SPIN
        };
        let answer = shared.slot_word(self.slot, 4);
        while answer.load(Ordering::SeqCst) != self.sequence {
            if sent.elapsed() < poll {
                std::thread::yield_now();
                continue;
            }
            let asleep = shared.slot_word(self.slot, 8);
            asleep.store(1, Ordering::SeqCst);
            let now = answer.load(Ordering::SeqCst);
            if now != self.sequence {
                futex_wait(answer, now, Duration::from_millis(200));
            }
            asleep.store(0, Ordering::SeqCst);
        }
        shared.read(self.slot, RESPONSE_AT, response);
        let waited = sent.elapsed().min(SPIN * 8);
        self.typical = self.typical - self.typical / 8 + waited / 8;
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        self.shared
            .slot_word(self.slot, 12)
            .store(0, Ordering::SeqCst);
    }
}
