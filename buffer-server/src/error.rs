//! The buffer server's one error type. Domain code (the store, the tables, the shm ingest)
//! returns [`Error`]; the gRPC edge turns it into a status with the one mapping below, so
//! every path that refuses the same thing refuses it with the same code.

use tonic::Status;

use crate::demos::TableError;
use crate::persist::PersistError;
use crate::validate::ValidationError;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The caller's input is wrong: which field (or episode, step, env) and what
    /// (INVALID_ARGUMENT). Nothing was applied.
    #[error(transparent)]
    Invalid(#[from] ValidationError),
    /// The table's state cannot serve the call now: it is empty, or pinned demos would
    /// exceed its capacity (FAILED_PRECONDITION). Nothing was applied.
    #[error(transparent)]
    State(#[from] TableError),
    /// The write-ahead log or a snapshot could not be written or read (INTERNAL): the
    /// call was not acknowledged.
    #[error(transparent)]
    Persist(#[from] PersistError),
    /// A bug or a lost task, not the caller's doing (INTERNAL).
    #[error("{0}")]
    Internal(String),
}

impl Error {
    /// A refusal of input that is not one of the validator's checks.
    pub fn invalid(at: impl Into<String>, problem: impl Into<String>) -> Self {
        Error::Invalid(ValidationError::new(at, problem))
    }
}

impl From<Error> for Status {
    fn from(error: Error) -> Self {
        let message = error.to_string();
        match error {
            Error::Invalid(_) => Status::invalid_argument(message),
            Error::State(_) => Status::failed_precondition(message),
            Error::Persist(_) | Error::Internal(_) => Status::internal(message),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::Code;

    #[test]
    fn each_kind_has_its_code_and_keeps_its_message() {
        let invalid = Status::from(Error::invalid(
            "episode 3, step 17",
            "reward NaN is not finite",
        ));
        assert_eq!(invalid.code(), Code::InvalidArgument);
        assert_eq!(
            invalid.message(),
            "episode 3, step 17: reward NaN is not finite"
        );
        let over = Status::from(Error::State(TableError::PinnedOverCapacity {
            needed: 10,
            pinned: 5,
            capacity: 12,
        }));
        assert_eq!(over.code(), Code::FailedPrecondition);
        assert!(over.message().contains("pinned demos need 10 rows"));
        assert_eq!(
            Status::from(Error::State(TableError::Empty)).code(),
            Code::FailedPrecondition
        );
        assert_eq!(
            Status::from(Error::Internal("lost".into())).code(),
            Code::Internal
        );
    }
}
