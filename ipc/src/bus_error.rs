//! What a process says as it dies of a bus error (SIGBUS), which is how a full `/dev/shm` shows.
//!
//! iceoryx2 maps its segments from files in `/dev/shm` that hold no memory until a page is
//! first written. When the file system is full (Docker gives a container 64 MiB), the process
//! that first writes a new page is killed by SIGBUS, at start or mid-run, with no error to
//! return. Without a word, all a user saw was `signal: 7 (SIGBUS)` or `Bus error`. So each
//! process says, in one line on its standard error, that shared memory ran out, how full
//! `/dev/shm` is and how to give it room; then it dies of the signal as before.

use std::ffi::c_int;
use std::sync::{Once, OnceLock};

/// Where iceoryx2's segments live on Linux (POSIX shared memory).
const SHARED_MEMORY: &core::ffi::CStr = c"/dev/shm";

/// Less free room than this, when a bus error strikes, means `/dev/shm` is full.
const FULL_BELOW: u64 = 1 << 20;

/// The start of the line: this program's name and a colon.
static PROGRAM: OnceLock<Box<[u8]>> = OnceLock::new();

/// Free and total bytes of a file system.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Room {
    /// Bytes that an unprivileged process may still fill.
    free: u64,
    /// The file system's size in bytes.
    total: u64,
}

/// How much room `/dev/shm` has now, if it can be read.
fn shared_memory_room() -> Option<Room> {
    // SAFETY: statfs(2) on a constant path into a zeroed struct it fills; a plain system
    // call, so it is also safe in a signal handler (unlike statvfs, which may allocate).
    unsafe {
        let mut fs: libc::statfs = std::mem::zeroed();
        if libc::statfs(SHARED_MEMORY.as_ptr(), &mut fs) != 0 {
            return None;
        }
        let block = fs.f_bsize as u64;
        Some(Room {
            free: (fs.f_bavail as u64).saturating_mul(block),
            total: (fs.f_blocks as u64).saturating_mul(block),
        })
    }
}

/// Puts the handler of SIGBUS in place, once per process.
pub(crate) fn install() {
    static INSTALLED: Once = Once::new();
    INSTALLED.call_once(|| {
        let name = std::env::args_os()
            .next()
            .and_then(|arg0| {
                let path = std::path::PathBuf::from(arg0);
                path.file_name().map(|n| n.to_string_lossy().into_owned())
            })
            .unwrap_or_else(|| "irle".to_owned());
        let _ = PROGRAM.set(format!("{name}: ").into_bytes().into_boxed_slice());
        // SAFETY: sigaction(2) with a zeroed struct naming an async-signal-safe handler (it
        // formats into a stack buffer, calls statfs, write and raise, and allocates nothing).
        // SA_RESETHAND gives the signal its default action back before the handler runs.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_bus_error as *const () as libc::sighandler_t;
            action.sa_flags = libc::SA_RESETHAND;
            if libc::sigaction(libc::SIGBUS, &action, std::ptr::null_mut()) != 0 {
                tracing::debug!("cannot handle SIGBUS");
            }
        }
    });
}

/// The handler: says what happened, then raises the signal again, which its default action
/// (back in place by SA_RESETHAND) turns into the death it would have been.
extern "C" fn on_bus_error(signal: c_int) {
    let mut line = Line::default();
    line.push(PROGRAM.get().map_or(b"irle: ", |p| p));
    describe(&mut line, shared_memory_room());
    // SAFETY: write(2) of a buffer we own, then raise(3): both async-signal-safe.
    unsafe {
        libc::write(2, line.bytes.as_ptr().cast(), line.len);
        libc::raise(signal);
    }
}

/// Writes the rest of the line for a bus error with `/dev/shm` at `room`.
fn describe(line: &mut Line, room: Option<Room>) {
    let Some(room) = room else {
        line.push(b"bus error (SIGBUS); /dev/shm, where shared memory lives, cannot be read\n");
        return;
    };
    if room.free < FULL_BELOW {
        line.push(b"shared memory ran out (SIGBUS): /dev/shm has ");
    } else {
        line.push(b"bus error (SIGBUS), perhaps shared memory running out: /dev/shm has ");
    }
    line.push_kib(room.free);
    line.push(b" free of ");
    line.push_kib(room.total);
    line.push(
        b". Give it more room (Docker: run with --shm-size=1g; or mount -o remount,size=2g \
          /dev/shm), or run fewer processes, or lower --max-clients and --max-nodes\n",
    );
}

/// A line built without allocating, cut short if it would not fit.
struct Line {
    bytes: [u8; 512],
    len: usize,
}

impl Default for Line {
    fn default() -> Self {
        Line {
            bytes: [0; 512],
            len: 0,
        }
    }
}

impl Line {
    fn push(&mut self, text: &[u8]) {
        let n = text.len().min(self.bytes.len() - self.len);
        self.bytes[self.len..self.len + n].copy_from_slice(&text[..n]);
        self.len += n;
    }

    /// Appends `bytes` in KiB, e.g. `65536 KiB`.
    fn push_kib(&mut self, bytes: u64) {
        let mut digits = [0u8; 20];
        let mut at = digits.len();
        let mut n = bytes / 1024;
        loop {
            at -= 1;
            digits[at] = b'0' + (n % 10) as u8;
            n /= 10;
            if n == 0 {
                break;
            }
        }
        self.push(&digits[at..]);
        self.push(b" KiB");
    }

    #[cfg(test)]
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.bytes[..self.len]).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    /// Set in the child process of the test below, which makes a real bus error.
    const CHILD: &str = "IRLE_BUS_ERROR_TEST_CHILD";

    #[test]
    fn a_full_shared_memory_is_named_with_its_room_and_the_way_to_give_it_more() {
        let mut full = Line::default();
        let room = Room {
            free: 8 * 1024,
            total: 64 << 20,
        };
        describe(&mut full, Some(room));
        let text = full.text();
        assert!(
            text.starts_with(
                "shared memory ran out (SIGBUS): /dev/shm has 8 KiB free of 65536 KiB."
            ),
            "{text}"
        );
        assert!(
            text.contains("--shm-size") && text.ends_with("--max-nodes\n"),
            "{text}"
        );

        let mut roomy = Line::default();
        let room = Room {
            free: 10 << 30,
            total: 12 << 30,
        };
        describe(&mut roomy, Some(room));
        assert!(
            roomy.text().starts_with("bus error (SIGBUS), perhaps"),
            "{}",
            roomy.text()
        );
    }

    /// Writes past the end of a mapped file, which the kernel answers with SIGBUS, as it
    /// does a write to a new page of a segment on a full `/dev/shm`. Run only as the child of
    /// the test below.
    #[test]
    #[ignore = "run as a child process by a_bus_error_is_explained_and_still_ends_the_process"]
    fn write_past_the_end_of_a_mapped_file() {
        let Some(dir) = std::env::var_os(CHILD) else {
            return;
        };
        install();
        let path = std::path::Path::new(&dir).join("cut");
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&path)
            .unwrap();
        file.set_len(2 * 4096).unwrap();
        // SAFETY: the mapping is of a file only this process uses.
        let mut map = unsafe { memmap2::MmapMut::map_mut(&file) }.unwrap();
        file.set_len(0).unwrap();
        map[4096] = 1;
        std::process::exit(0);
    }

    #[test]
    fn a_bus_error_is_explained_and_still_ends_the_process() {
        let dir = std::env::temp_dir().join(format!("irle-bus-error-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let output = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "--ignored",
                "--exact",
                "bus_error::tests::write_past_the_end_of_a_mapped_file",
            ])
            .env(CHILD, &dir)
            .output()
            .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let said = String::from_utf8_lossy(&output.stderr);
        assert_eq!(
            output.status.signal(),
            Some(libc::SIGBUS),
            "{:?}: {said}",
            output.status
        );
        assert!(
            said.contains("(SIGBUS)") && said.contains("/dev/shm has "),
            "{said}"
        );
    }
}
