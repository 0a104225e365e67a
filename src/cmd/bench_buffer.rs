//! `headstart bench buffer`: see bench_buffer/ (filled in below).
use clap::Args;

#[derive(Args)]
pub struct BufferBenchArgs {}

pub fn bench(_args: BufferBenchArgs) -> anyhow::Result<()> {
    anyhow::bail!("not yet")
}
