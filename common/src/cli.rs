//! Command-line flags every irle process shares: the experiment namespace and service limits.

use crate::ipc::WaitSettings;
use crate::services::Limits;
use std::time::Duration;

/// Flags that say which services a process joins and how long it waits for peers.
#[derive(Debug, Clone, clap::Args)]
pub struct ServiceArgs {
    /// The experiment: every service name is namespaced by it, so experiments never cross.
    #[arg(long, default_value = "default", value_parser = parse_experiment)]
    pub experiment: String,
    /// Clients per service (learners sharing one evaluator); must be equal in every process.
    #[arg(long, default_value_t = Limits::default().max_clients)]
    pub max_clients: usize,
    /// Processes per service; must be equal in every process.
    #[arg(long, default_value_t = Limits::default().max_nodes)]
    pub max_nodes: usize,
    /// Seconds to wait for a peer (a server to appear, an answer) before giving up.
    #[arg(long, default_value_t = 600)]
    pub wait_timeout: u64,
    /// Write a Chrome/Perfetto trace of this process's spans to FILE (open it in ui.perfetto.dev).
    #[arg(long, value_name = "FILE")]
    pub trace: Option<std::path::PathBuf>,
}

impl ServiceArgs {
    /// The service limits these flags give.
    pub fn limits(&self) -> Limits {
        Limits {
            max_clients: self.max_clients,
            max_nodes: self.max_nodes,
        }
    }

    /// The wait settings these flags give.
    pub fn wait(&self) -> WaitSettings {
        WaitSettings {
            timeout: Duration::from_secs(self.wait_timeout),
            ..WaitSettings::default()
        }
    }

    /// The flags to pass on to a child process so it joins the same services (not `--trace`).
    pub fn to_args(&self) -> Vec<String> {
        vec![
            "--experiment".into(),
            self.experiment.clone(),
            "--max-clients".into(),
            self.max_clients.to_string(),
            "--max-nodes".into(),
            self.max_nodes.to_string(),
            "--wait-timeout".into(),
            self.wait_timeout.to_string(),
        ]
    }
}

/// An experiment name: 1 to 64 characters of `[A-Za-z0-9_-]`.
pub fn parse_experiment(text: &str) -> Result<String, String> {
    crate::RobotId::new(text)
        .map(|_| text.to_string())
        .map_err(|_| {
            format!("experiment name {text:?} must be 1 to 64 characters of [A-Za-z0-9_-]")
        })
}

/// A binary's exit: success, or the error and its causes on one line after the program's name
/// (with `{:#}`, so an `anyhow` chain reads "what failed: why") and a non-zero code.
pub fn exit_code<E: std::fmt::Display>(
    program: &str,
    result: Result<(), E>,
) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("{program}: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
