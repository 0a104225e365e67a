//! Compiles `headstart.proto` with protox (pure Rust: no system protoc anywhere) and
//! generates the prost messages and tonic services, plus the encoded descriptor set that
//! gRPC reflection serves.

use prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let descriptors = protox::compile(["headstart.proto"], ["."])?;
    let out_dir = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out_dir.join("headstart_descriptor.bin"),
        descriptors.encode_to_vec(),
    )?;
    tonic_prost_build::configure()
        // Observation, action and weight blobs become `bytes::Bytes`: no copy when framing.
        .bytes(".headstart.v1")
        // A rollout chunk is far larger than the other `BulkMessage` variant: box it.
        .boxed(".headstart.v1.BulkMessage.kind.rollout")
        .compile_fds(descriptors)?;
    // protox does not tell cargo what it read; say it ourselves.
    println!("cargo:rerun-if-changed=headstart.proto");
    Ok(())
}
