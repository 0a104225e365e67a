//! The demos table: RAPID-ranked (s,a) rows grouped by episode, the global visit counts,
//! and uniform row sampling for BC batches.

pub mod counts;
pub mod rank;
pub mod score;
mod table;

pub use table::{DemoStats, DemoTable, InsertOutcome, Origin, StoredEpisode, TableError};
