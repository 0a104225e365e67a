//! Minari datasets in and out (docs/datasets.md, "Minari"): `demos import-minari` and
//! `demos export --format minari`. Minari's files are HDF5; rather than link libhdf5 into
//! the binary, a Python peer reads and writes them with the real `minari` package
//! ([`bridge`]), while the task mapping, level seeds, replay and the safetensors reader and
//! writer stay here.

mod bridge;
pub mod export;
pub mod import;
mod spec;
