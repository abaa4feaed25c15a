//! Command lines: [`to_args`], which writes any typed `Args` back as the flags that parse into
//! it, a binary's exit ([`exit_code`], [`permanent`]), and the small parsers and words that
//! every binary shares.

use crate::Error;
use clap::ArgAction;
use serde_json::Value;

/// The directory holding this executable, where the sibling irle binaries live.
pub fn sibling_dir() -> std::path::PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(std::path::Path::to_path_buf))
        .unwrap_or_else(|| std::path::PathBuf::from("."))
}

/// `count` and `noun`, the noun in the plural unless the count is 1 ("1 answer", "3 answers").
pub fn count(count: usize, noun: &str) -> String {
    let plural = if count == 1 { "" } else { "s" };
    format!("{count} {noun}{plural}")
}

/// A whole number of at least 1 and at most `most` (a flag's count), or why not.
pub fn parse_count(text: &str, most: usize) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(n) if (1..=most).contains(&n) => Ok(n),
        Ok(n) => Err(format!("{n} is not in 1..={most}")),
        Err(e) => Err(format!("{text:?} is not a whole number: {e}")),
    }
}

/// A number of seconds from `least` to `most` (a flag's duration), or why not.
pub fn parse_seconds(text: &str, least: f64, most: f64) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if (least..=most).contains(&s) => Ok(s),
        Ok(s) => Err(format!("{s} is not from {least} to {most} seconds")),
        Err(e) => Err(format!("{text:?} is not a number of seconds: {e}")),
    }
}

/// An experiment name: 1 to 64 characters of `[A-Za-z0-9_-]`, not starting with `-`.
pub fn parse_experiment(text: &str) -> Result<String, String> {
    crate::RobotId::new(text)
        .map(|_| text.to_string())
        .map_err(|_| {
            format!("experiment name {text:?} must be 1 to 64 characters of [A-Za-z0-9_-], not starting with -")
        })
}

/// A binary's exit: success, or the error and its causes on one line after the program's name
/// (see [`chain`]) and a non-zero code.
pub fn exit_code<E>(program: &str, result: Result<(), E>) -> std::process::ExitCode
where
    E: AsRef<dyn std::error::Error + Send + Sync + 'static>,
{
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            // The last word of a binary, not a log line: it is written whatever RUST_LOG says.
            use std::io::Write;
            let _ = writeln!(std::io::stderr(), "{program}: {}", chain(error.as_ref()));
            if is_permanent(error.as_ref()) {
                std::process::ExitCode::from(EXIT_PERMANENT)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}

/// `error` and its causes on one line, "what failed: why: ...", each cause once: one whose text
/// an error before it already quotes (as "cannot read {path}: {source}" does) is not repeated.
pub fn chain(error: &(dyn std::error::Error + 'static)) -> String {
    let mut text = error.to_string();
    let mut cause = error.source();
    while let Some(e) = cause {
        let said = e.to_string();
        if !text.contains(&said) {
            text.push_str(": ");
            text.push_str(&said);
        }
        cause = e.source();
    }
    text
}

/// The exit status of a process that failed for a reason a restart cannot change (a bad flag,
/// input file or saved state), as clap's for a bad command line: the launcher does not restart
/// a child that exits with it.
pub const EXIT_PERMANENT: u8 = 2;

/// An error a restart cannot change; a binary whose error holds one exits with
/// [`EXIT_PERMANENT`]. Its text is the whole message of the error it marks.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Permanent(pub String);

impl std::fmt::Display for Permanent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Permanent {}

/// Marks `error` as one a restart cannot change.
pub fn permanent(error: impl std::fmt::Display) -> Permanent {
    Permanent(format!("{error:#}"))
}

/// Whether `error` or any error it was caused by is [`Permanent`].
fn is_permanent(error: &(dyn std::error::Error + 'static)) -> bool {
    std::iter::successors(Some(error), |e| e.source()).any(|e| e.is::<Permanent>())
}

/// A binary's typed command line (its clap `Args`): written back as flags, and read back.
pub trait CommandLine: serde::Serialize + clap::Parser {
    /// The flags (without the program name) that parse back into these arguments.
    fn to_args(&self) -> Result<Vec<String>, Error> {
        to_args(self)
    }

    /// These arguments written as flags and parsed again (equal to `self` when the flags
    /// say everything the value holds).
    fn reparse(&self) -> Result<Self, Error> {
        let words = self.to_args()?;
        let program = Self::command().get_name().to_string();
        Self::try_parse_from(std::iter::once(program).chain(words))
            .map_err(|e| Error::CommandLine(e.to_string()))
    }
}

impl<T: serde::Serialize + clap::Parser> CommandLine for T {}

/// The command line (without the program name) that `T::parse_from` reads back into `args`.
///
/// Derived from the clap definition and the value's serde form, so no flag is spelt twice: a
/// field is found by its clap id (the field name), written as `--long=value` (values that begin
/// with `-` stay values), repeated for lists, omitted when unset or at its default; flags are
/// written when set; a subcommand (an externally tagged enum field) is written by its name,
/// followed by its own arguments; positional values come last, after `--`.
pub fn to_args<T: serde::Serialize + clap::CommandFactory>(args: &T) -> Result<Vec<String>, Error> {
    let value = serde_json::to_value(args).map_err(|e| Error::CommandLine(e.to_string()))?;
    let mut out = Vec::new();
    command_args(&T::command(), &value, &mut out)?;
    Ok(out)
}

/// Appends the arguments of `command` that `value` (an object keyed by clap id) holds.
fn command_args(
    command: &clap::Command,
    value: &Value,
    out: &mut Vec<String>,
) -> Result<(), Error> {
    let Value::Object(fields) = value else {
        return Err(Error::CommandLine(format!(
            "{value} is not a struct of flags"
        )));
    };
    let mut positional = Vec::new();
    let mut used = Vec::new();
    for arg in command.get_arguments() {
        let id = arg.get_id().as_str();
        let Some(field) = fields.get(id) else {
            continue;
        };
        used.push(id);
        let words = arg_words(arg, field)?;
        if arg.is_positional() {
            positional.extend(words);
        } else {
            out.extend(words);
        }
    }
    for (id, field) in fields.iter().filter(|(id, _)| !used.contains(&id.as_str())) {
        let (name, inner) = match field {
            Value::Object(tagged) if tagged.len() == 1 => {
                let (name, inner) = tagged.iter().next().expect("one entry");
                (name.as_str(), Some(inner))
            }
            Value::String(name) => (name.as_str(), None),
            Value::Null => continue,
            other => {
                return Err(Error::CommandLine(format!(
                    "field {id} = {other} has no flag"
                )));
            }
        };
        let sub = command
            .find_subcommand(name)
            .ok_or_else(|| Error::CommandLine(format!("field {id}: no subcommand {name:?}")))?;
        out.push(name.to_string());
        if let Some(inner) = inner {
            command_args(sub, inner, out)?;
        }
    }
    if !positional.is_empty() {
        out.push("--".into());
        out.append(&mut positional);
    }
    Ok(())
}

/// The words that give `arg` the value `field`: `--long=value` per value, `--long` for a set
/// flag, a value alone for a positional; nothing for an unset value or the default.
fn arg_words(arg: &clap::Arg, field: &Value) -> Result<Vec<String>, Error> {
    let long = || {
        arg.get_long()
            .map(|long| format!("--{long}"))
            .ok_or_else(|| Error::CommandLine(format!("{} has no long flag", arg.get_id())))
    };
    match (arg.get_action(), field) {
        (ArgAction::SetTrue, Value::Bool(set)) | (ArgAction::SetFalse, Value::Bool(set)) => {
            let is_default = matches!(arg.get_action(), ArgAction::SetFalse) == *set;
            Ok(if is_default {
                Vec::new()
            } else {
                vec![long()?]
            })
        }
        (ArgAction::Count, Value::Number(n)) => {
            let times = n.as_u64().unwrap_or(0) as usize;
            Ok(vec![long()?; times])
        }
        (_, Value::Null) => Ok(Vec::new()),
        (_, Value::Array(items)) => items
            .iter()
            .map(|item| value_word(arg, item, &long))
            .collect(),
        (_, scalar) => {
            let text = scalar_text(scalar)?;
            if is_default(arg, scalar, &text) {
                return Ok(Vec::new());
            }
            Ok(vec![value_word(arg, scalar, &long)?])
        }
    }
}

/// Whether `value` (written `text`) is `arg`'s default: the same text, or the same number.
fn is_default(arg: &clap::Arg, value: &Value, text: &str) -> bool {
    let [default] = arg.get_default_values() else {
        return false;
    };
    let Some(default) = default.to_str() else {
        return false;
    };
    let same_number = match (value.as_f64(), default.parse::<f64>()) {
        (Some(a), Ok(b)) => a == b,
        _ => false,
    };
    default == text || same_number
}

/// One value of `arg` as a word: `--long=value`, or the value alone for a positional.
fn value_word(
    arg: &clap::Arg,
    item: &Value,
    long: &dyn Fn() -> Result<String, Error>,
) -> Result<String, Error> {
    let text = scalar_text(item)?;
    Ok(if arg.is_positional() {
        text
    } else {
        format!("{}={text}", long()?)
    })
}

/// A scalar's text as clap reads it back (numbers in their shortest round-trip form).
fn scalar_text(value: &Value) -> Result<String, Error> {
    match value {
        Value::String(text) => Ok(text.clone()),
        Value::Number(number) => Ok(number.to_string()),
        Value::Bool(flag) => Ok(flag.to_string()),
        other => Err(Error::CommandLine(format!("{other} is not a single value"))),
    }
}

#[cfg(test)]
mod permanent_tests {
    use super::*;

    #[derive(Debug)]
    struct Outer(Permanent);

    impl std::fmt::Display for Outer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("outer")
        }
    }

    impl std::error::Error for Outer {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn a_permanent_error_is_found_under_context() {
        assert!(is_permanent(&Outer(permanent("bad file"))));
        assert!(!is_permanent(&Error::CommandLine("x".into())));
        assert_eq!(permanent("bad file").to_string(), "bad file");
    }

    /// An error that quotes its cause, as `#[error("cannot read {path}: {source}")]` does.
    #[derive(Debug, thiserror::Error)]
    #[error("cannot read {path}: {source}")]
    struct Quoting {
        path: String,
        source: std::io::Error,
    }

    #[test]
    fn a_count_is_a_whole_number_in_range() {
        assert_eq!(parse_count("64", 64), Ok(64));
        assert_eq!(parse_count("1", 64), Ok(1));
        assert_eq!(parse_count("0", 64), Err("0 is not in 1..=64".into()));
        assert_eq!(parse_count("65", 64), Err("65 is not in 1..=64".into()));
        assert!(
            parse_count("-1", 64)
                .unwrap_err()
                .contains("not a whole number")
        );
    }

    #[test]
    fn a_chain_names_each_cause_once() {
        let missing = || std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let quoting = Quoting {
            path: "/m".into(),
            source: missing(),
        };
        assert_eq!(chain(&quoting), "cannot read /m: no such file");
        assert_eq!(chain(&Outer(permanent("bad file"))), "outer: bad file");
        assert_eq!(
            chain(&Outer(permanent(format!("x: {}", missing())))),
            "outer: x: no such file"
        );
    }
}
