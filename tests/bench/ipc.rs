//! Placeholder, filled below.
use anyhow::Result;
#[derive(clap::Args)]
pub struct IpcArgs {}
#[derive(clap::Args)]
pub struct ClientArgs {}
#[derive(clap::Args)]
pub struct UdsServerArgs {}
pub fn run(_: &IpcArgs) -> Result<()> { Ok(()) }
pub fn iceoryx2_client(_: &ClientArgs) -> Result<()> { Ok(()) }
pub fn uds_server(_: &UdsServerArgs) -> Result<()> { Ok(()) }
pub fn uds_client(_: &ClientArgs) -> Result<()> { Ok(()) }
