//! `headstart bench ...`: benchmarks that print one JSON line each.

use clap::Subcommand;

use super::bench_transport;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Throughput of the bulk transports (shm and gRPC) between two processes.
    Transport(bench_transport::TransportBenchArgs),
    /// PPO update, BC step and IMPALA forward/backward timings of the learner (candle, CPU).
    Learner(super::bench_learner::LearnerBenchArgs),
    /// Buffer server: demos-table ranking + BC sampling, episode ingest over gRPC / shm, a
    /// soak of actors + demo submitters + learner on a server process, weights broadcast.
    Buffer(super::bench_buffer::BufferBenchArgs),
    /// End-to-end `headstart train` frames/s (default job; PPO-only MN12S10 with 1, 2, 4
    /// actors) side by side with the paper's loop in PyTorch (benches/train_torch.py).
    Train(super::bench_train::TrainBenchArgs),
    /// One end of a transport benchmark or test (spawned by `bench transport` and the tests).
    #[command(hide = true, subcommand)]
    TransportPeer(bench_transport::PeerCommand),
}

pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Transport(args) => bench_transport::bench(args),
        BenchCommand::TransportPeer(peer) => bench_transport::peer(peer),
        BenchCommand::Learner(args) => super::bench_learner::bench(args),
        BenchCommand::Buffer(args) => super::bench_buffer::bench(args),
        BenchCommand::Train(args) => super::bench_train::bench(args),
    }
}
