//! A judge on a stream (`irle-evaluator --stdin`): each question one JSON line on standard
//! output, the verdict one line on standard input. Standard input is read only while a
//! question is open and only when a line is there to read, a byte at a time, so a
//! termination signal ends the evaluator at once, even mid-wait, and consumes nothing: the
//! lines that follow are left to whoever reads the stream next.

use crate::Error;
use crate::judge::Judge;
use irle_common::Verdict;
use irle_common::wire::VerdictQuestion;
use std::io::{BufRead, Write};
use std::time::Duration;

/// How often a wait for input checks whether to stop.
const POLL: Duration = Duration::from_millis(200);

/// The next line of the input (without its newline), `None` when the input has ended.
type Lines<'a> = Box<dyn FnMut() -> Result<Option<String>, Error> + 'a>;

/// A judge that shows each question on a writer (one JSON line) and reads the verdict from a
/// reader: `1` (prefer the first), `-1` or `2` (prefer the second), `0` or `=` (indifferent).
pub struct StreamJudge<'a, W: Write> {
    lines: Lines<'a>,
    output: W,
    n_features: Option<usize>,
}

impl<'a, W: Write> StreamJudge<'a, W> {
    /// A judge over the lines of `input` and `output`; `n_features` is checked when given.
    pub fn new(mut input: impl BufRead + 'a, output: W, n_features: Option<usize>) -> Self {
        let lines = move || {
            let mut line = String::new();
            match input.read_line(&mut line) {
                Ok(0) => Ok(None),
                Ok(_) => Ok(Some(line)),
                Err(e) => Err(Error::Judge(format!("input: {e}"))),
            }
        };
        Self {
            lines: Box::new(lines),
            output,
            n_features,
        }
    }

    /// A judge over this process's standard input and `output`; `stop` is asked while it
    /// waits for a line whether to give up (the question then stays open, nothing read).
    pub fn on_stdin(
        output: W,
        n_features: Option<usize>,
        mut stop: impl FnMut() -> bool + 'a,
    ) -> Self {
        let lines = move || read_line_of(libc::STDIN_FILENO, &mut stop);
        Self {
            lines: Box::new(lines),
            output,
            n_features,
        }
    }

    fn say(&mut self, value: serde_json::Value) -> Result<(), Error> {
        let io = |e: std::io::Error| Error::Judge(format!("output: {e}"));
        writeln!(self.output, "{value}").map_err(io)?;
        self.output.flush().map_err(io)
    }
}

/// Whether `fd` has input to read (or has ended), waiting up to [`POLL`].
fn readable(fd: libc::c_int) -> Result<bool, Error> {
    let mut poll = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd, for the duration of the call.
    let ready = unsafe { libc::poll(&mut poll, 1, POLL.as_millis() as libc::c_int) };
    match ready {
        n if n > 0 => Ok(true),
        0 => Ok(false),
        _ => match std::io::Error::last_os_error() {
            e if e.kind() == std::io::ErrorKind::Interrupted => Ok(false),
            e => Err(Error::Judge(format!("standard input: {e}"))),
        },
    }
}

/// One line of `fd`, read a byte at a time once input is there; `Err(Stopped)` as soon as
/// `stop` says so while waiting (the bytes of a line begun are read, nothing after them).
fn read_line_of(fd: libc::c_int, stop: &mut dyn FnMut() -> bool) -> Result<Option<String>, Error> {
    let mut line = Vec::new();
    loop {
        while !readable(fd)? {
            if line.is_empty() && stop() {
                return Err(Error::Stopped);
            }
        }
        let mut byte = 0u8;
        // SAFETY: reads at most one byte into a live local.
        let read = unsafe { libc::read(fd, (&mut byte as *mut u8).cast(), 1) };
        match read {
            1 if byte == b'\n' => break,
            1 => line.push(byte),
            0 if line.is_empty() => return Ok(None),
            0 => break,
            _ => match std::io::Error::last_os_error() {
                e if e.kind() == std::io::ErrorKind::Interrupted => {}
                e => return Err(Error::Judge(format!("standard input: {e}"))),
            },
        }
    }
    Ok(Some(String::from_utf8_lossy(&line).into_owned()))
}

impl<W: Write> Judge for StreamJudge<'_, W> {
    fn n_features(&self) -> Option<usize> {
        self.n_features
    }

    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
        self.say(serde_json::json!({
            "learner": question.learner,
            "robot": question.robot,
            "query_id": question.query_id,
            "first": question.first.as_slice(),
            "second": question.second.as_slice(),
            "answer": "1 = first, -1 or 2 = second, 0 or = indifferent",
        }))?;
        loop {
            let Some(line) = (self.lines)()? else {
                tracing::warn!(
                    "standard input closed: this evaluator stops, the question unanswered; \
                     its learner asks again when one serves this name"
                );
                return Err(Error::Stopped);
            };
            match line.trim() {
                "1" => return Ok(Verdict::PreferFirst),
                "-1" | "2" => return Ok(Verdict::PreferSecond),
                "0" | "=" => return Ok(Verdict::Indifferent),
                other => self.say(serde_json::json!({
                    "error": format!("{other:?} is not 1, -1, 2, 0 or =; answer again")
                }))?,
            }
        }
    }

    fn not_saved(&mut self, message: &str) {
        let notice = serde_json::json!({"not_saved": message});
        if let Err(error) = self.say(notice) {
            tracing::warn!("cannot tell the person an answer was not saved: {error}");
        }
    }
}
