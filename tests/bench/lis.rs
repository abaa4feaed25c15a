//! Placeholder, filled below.
use anyhow::Result;
#[derive(clap::Args)]
pub struct LisArgs {}
pub fn run(_: &LisArgs) -> Result<()> {
    Ok(())
}
