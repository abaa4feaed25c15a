//! Why iceoryx2 failed, where it says only `InternalError` or `InternalFailure`: what irle
//! looks at after a transport failure, so the message says what the user can change.

use std::path::Path;

/// Less room than this on the file system of iceoryx2's directory means it is full.
const FULL_BELOW: u64 = 64 * 1024;

/// What to add to a transport error's message: the first cause found, in parentheses after a
/// space, or nothing.
pub(crate) fn of_failure() -> String {
    crate::descriptors::exhaustion_note()
        .or_else(|| full_directory(&crate::node::iceoryx2_root()))
        .unwrap_or_default()
}

/// The note for a full file system under `root` (no room, or no inodes, left to this user).
fn full_directory(root: &Path) -> Option<String> {
    let path = std::ffi::CString::new(root.as_os_str().as_encoded_bytes()).ok()?;
    // SAFETY: statvfs(3) on a NUL-terminated path into a zeroed struct it fills; geteuid(2)
    // cannot fail.
    let (fs, uid) = unsafe {
        let mut fs: libc::statvfs = std::mem::zeroed();
        if libc::statvfs(path.as_ptr(), &mut fs) != 0 {
            return None;
        }
        (fs, libc::geteuid())
    };
    // Root may also fill the blocks kept back from other users.
    let blocks = if uid == 0 { fs.f_bfree } else { fs.f_bavail };
    let free = blocks.saturating_mul(fs.f_frsize);
    let inodes = fs.f_favail;
    is_full(free, inodes).then(|| {
        format!(
            " (the file system of {} is full: {} KiB and {inodes} inodes free; make room there)",
            root.display(),
            free / 1024
        )
    })
}

/// Whether `free` bytes and `inodes` leave too little to make a node's or a service's files.
fn is_full(free: u64, inodes: u64) -> bool {
    free < FULL_BELOW || inodes == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_system_without_room_or_inodes_is_full() {
        assert!(is_full(0, 1000));
        assert!(is_full(10 << 20, 0));
        assert!(!is_full(10 << 20, 1000));
        assert!(
            full_directory(&std::env::temp_dir()).is_none(),
            "this test's /tmp has room"
        );
        assert!(full_directory(Path::new("/no/such/directory")).is_none());
    }
}
