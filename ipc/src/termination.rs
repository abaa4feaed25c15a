//! Whether this process has been asked to stop (SIGINT, SIGTERM, or SIGHUP as its terminal
//! closes), remembered for good, and
//! how often it has been continued after a pause (SIGCONT), so a wait does not count the time
//! it spent stopped against its peer.
//!
//! iceoryx2 records only the *last* signal a process received, and hands it to the first call
//! that asks. A SIGTERM followed at once by a SIGCONT (what `irle` and the benchmarks send to a
//! child that may be paused) therefore reads as a mere interrupt, and the stop is lost. So each
//! process also puts its own handler in front of iceoryx2's for SIGINT and SIGTERM: it sets
//! [`TERMINATING`] and then calls iceoryx2's handler, which goes on working as before.

use std::sync::Once;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Set once SIGINT, SIGTERM or SIGHUP has arrived, or once any wait has been told of one.
static TERMINATING: AtomicBool = AtomicBool::new(false);

/// Set once [`install`] has put [`on_signal`] in place: from then on [`TERMINATING`]
/// hears of every termination, and iceoryx2's record need not be asked.
static IN_PLACE: AtomicBool = AtomicBool::new(false);

/// How many times this process has been continued (SIGCONT, after Ctrl-Z and `fg`).
static CONTINUED: AtomicUsize = AtomicUsize::new(0);

/// The handlers that were in place for SIGINT, SIGTERM, SIGCONT (iceoryx2's) and SIGHUP
/// (none), called after ours.
static PREVIOUS: [AtomicUsize; 4] = [
    AtomicUsize::new(0),
    AtomicUsize::new(0),
    AtomicUsize::new(0),
    AtomicUsize::new(0),
];

/// The signals handled here, in the order of [`PREVIOUS`]. A hang-up (the terminal closed)
/// stops a process as SIGTERM does, so it removes what it holds rather than die with it.
const SIGNALS: [libc::c_int; 4] = [libc::SIGINT, libc::SIGTERM, libc::SIGCONT, libc::SIGHUP];

/// Remembers that a termination was asked for (a wait that saw one reports it here).
pub(super) fn remember() {
    TERMINATING.store(true, Ordering::SeqCst);
}

/// Whether SIGINT, SIGTERM or SIGHUP has arrived. iceoryx2 reports any signal that cuts a wait short
/// as an interrupt (SIGCONT after a Ctrl-Z too, which is no reason to stop); its own record is
/// asked too while [`install`] has not run, for a signal that came before it. (Asking it
/// takes iceoryx2's global lock, which every wait of every client would otherwise pay.)
pub(super) fn requested() -> bool {
    if TERMINATING.load(Ordering::SeqCst) {
        return true;
    }
    if IN_PLACE.load(Ordering::SeqCst) {
        return false;
    }
    let requested = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
    if requested {
        remember();
    }
    requested
}

/// How many times this process has been continued after a pause so far.
pub(super) fn continued() -> usize {
    CONTINUED.load(Ordering::SeqCst)
}

/// Puts the remembering handler in front of iceoryx2's, once per process.
pub(super) fn install() {
    static INSTALLED: Once = Once::new();
    INSTALLED.call_once(|| {
        // iceoryx2 installs its handlers when first asked; ask now, so ours go in front
        // (a termination that came before is remembered on the way).
        requested();
        let mut all = true;
        for (index, signal) in SIGNALS.into_iter().enumerate() {
            all &= chain(index, signal);
        }
        IN_PLACE.store(all, Ordering::SeqCst);
        pause_on_job_control();
    });
}

/// Gives Ctrl-Z (SIGTSTP), and reading or writing the terminal from the background (SIGTTIN,
/// SIGTTOU), their default action back: the process stops until `fg`. iceoryx2 catches them
/// only to record them, which made Ctrl-Z do nothing at all.
fn pause_on_job_control() {
    for signal in [libc::SIGTSTP, libc::SIGTTIN, libc::SIGTTOU] {
        // SAFETY: signal(2) setting the default action, which runs no code of ours.
        if unsafe { libc::signal(signal, libc::SIG_DFL) } == libc::SIG_ERR {
            tracing::debug!("cannot give signal {signal} its default action");
        }
    }
}

/// Installs [`on_signal`] for `signal`, keeping the handler it replaces (its flags too:
/// iceoryx2's leave out SA_RESTART, so that a blocking wait ends on the signal); whether it is
/// in place. A signal ignored (`nohup` ignores SIGHUP) stays ignored.
fn chain(index: usize, signal: libc::c_int) -> bool {
    // SAFETY: sigaction(2) with a zeroed struct to read the current action, then the same
    // action with our handler; `on_signal` is async-signal-safe (atomics and a call of
    // the previous handler only).
    unsafe {
        let mut current: libc::sigaction = std::mem::zeroed();
        if libc::sigaction(signal, std::ptr::null(), &mut current) != 0 {
            tracing::debug!("cannot read the action of signal {signal}");
            return false;
        }
        let previous = current.sa_sigaction;
        if previous == libc::SIG_IGN {
            return true;
        }
        let plain = current.sa_flags & libc::SA_SIGINFO == 0;
        if plain && previous != libc::SIG_DFL && previous != libc::SIG_IGN {
            PREVIOUS[index].store(previous, Ordering::SeqCst);
        }
        let mut ours = current;
        ours.sa_sigaction = on_signal as *const () as libc::sighandler_t;
        ours.sa_flags &= !libc::SA_SIGINFO;
        if libc::sigaction(signal, &ours, std::ptr::null_mut()) != 0 {
            tracing::debug!("cannot handle signal {signal}");
            return false;
        }
    }
    true
}

/// The signal handler: remembers the termination or counts the continue, then runs the
/// handler it replaced.
extern "C" fn on_signal(signal: libc::c_int) {
    if signal == libc::SIGCONT {
        CONTINUED.fetch_add(1, Ordering::SeqCst);
    } else {
        TERMINATING.store(true, Ordering::SeqCst);
    }
    let Some(index) = SIGNALS.iter().position(|s| *s == signal) else {
        return;
    };
    let previous = PREVIOUS[index].load(Ordering::SeqCst);
    if previous != 0 {
        // SAFETY: `previous` is a plain (non-SA_SIGINFO) handler that was installed for this
        // signal, so it takes the signal number.
        let handler: extern "C" fn(libc::c_int) = unsafe { std::mem::transmute(previous) };
        handler(signal);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Set in the child process of the test below, which raises the signals.
    const CHILD: &str = "IRLE_TERMINATION_TEST_CHILD";

    /// Raises SIGTERM then SIGCONT (their handlers run before `raise` returns, so nothing looks
    /// in between) and exits 0 only if the termination is remembered while iceoryx2's own
    /// record shows only the SIGCONT. Run only as the child of the test below, since a
    /// termination stays for the life of the process.
    #[test]
    #[ignore = "run as a child process by a_termination_followed_by_a_continue_is_not_forgotten"]
    fn raise_a_termination_then_a_continue() {
        if std::env::var_os(CHILD).is_none() {
            return;
        }
        install();
        // SAFETY: raise(3) runs the handler of each signal on this thread.
        unsafe {
            libc::raise(libc::SIGTERM);
            libc::raise(libc::SIGCONT);
        }
        let iceoryx2_saw = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
        let code = if requested() && !iceoryx2_saw { 0 } else { 1 };
        std::process::exit(code);
    }

    /// Raises SIGHUP, as a terminal that closes does, and exits 0 only if the process lives on
    /// to see it as a stop. Run only as the child of the test below.
    #[test]
    #[ignore = "run as a child process by a_hang_up_is_a_stop_not_a_death"]
    fn raise_a_hang_up() {
        if std::env::var_os(CHILD).is_none() {
            return;
        }
        // SAFETY: signal(2): SIGHUP's default action, as a terminal's job has it (the suite
        // itself may run under nohup, whose ignoring its children inherit).
        unsafe { libc::signal(libc::SIGHUP, libc::SIG_DFL) };
        install();
        // SAFETY: raise(3) runs the handler on this thread.
        unsafe {
            libc::raise(libc::SIGHUP);
        }
        std::process::exit(if requested() { 0 } else { 1 });
    }

    /// The same under `nohup`, which ignores SIGHUP before the program starts: the hang-up
    /// stays ignored. Run only as the child of the test below.
    #[test]
    #[ignore = "run as a child process by a_hang_up_is_a_stop_not_a_death"]
    fn raise_a_hang_up_under_nohup() {
        if std::env::var_os(CHILD).is_none() {
            return;
        }
        // SAFETY: signal(2) ignoring SIGHUP, as nohup does, then raise(3).
        unsafe {
            libc::signal(libc::SIGHUP, libc::SIG_IGN);
            install();
            libc::raise(libc::SIGHUP);
        }
        std::process::exit(if requested() { 1 } else { 0 });
    }

    /// Runs the child test `name` of this module; its exit status. Fails if the child ran no
    /// test (a name that matches none would pass).
    fn child(name: &str) -> std::process::ExitStatus {
        let output = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "--ignored",
                "--exact",
                &format!("termination::tests::{name}"),
            ])
            .env(CHILD, "1")
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&output.stdout);
        assert!(said.contains("running 1 test"), "{name}: {said}");
        output.status
    }

    #[test]
    fn a_termination_followed_by_a_continue_is_not_forgotten() {
        let status = child("raise_a_termination_then_a_continue");
        assert!(status.success(), "{status}");
    }

    #[test]
    fn a_hang_up_is_a_stop_not_a_death() {
        let status = child("raise_a_hang_up");
        assert!(status.success(), "{status}");
        let status = child("raise_a_hang_up_under_nohup");
        assert!(status.success(), "under nohup: {status}");
    }
}
