//! The demos table: RAPID-ranked (s,a) rows grouped by episode, the global visit counts,
//! and uniform row sampling for BC batches.

pub mod counts;
pub mod dataset;
pub mod order;
pub mod rank;
pub mod score;
mod table;

pub use order::canonical_order;
pub use table::{DemoStats, DemoTable, InsertOutcome, Origin, StoredEpisode, TableError};
