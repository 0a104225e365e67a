//! Optional bearer token. With a token configured, every RPC but `Stats` needs it (health
//! and reflection are separate services and stay open): the writes, and also the reads that
//! change state or hand out the run's data: `NextRollout` drains the rollout queue and
//! commits staged episodes, `Heartbeat` changes the roster, `LeaseActorId` the leases,
//! `SampleDemos`, `ExportDemos` and `WatchWeights` give away the demos and the policy. The interceptor runs on every
//! call and records in the request's extensions whether it carried the token; each handler
//! but `Stats` then requires it ([`require`]).

use std::sync::Arc;

use tonic::{Request, Status};

/// Set by the interceptor: the call carried the configured token (or none is configured).
#[derive(Debug, Clone, Copy)]
pub struct Authorized(pub bool);

/// The interceptor for `token` (None: every call is allowed).
pub fn interceptor(
    token: Option<String>,
) -> impl FnMut(Request<()>) -> Result<Request<()>, Status> + Clone {
    let expected: Option<Arc<[u8]>> = token.map(|t| format!("Bearer {t}").into_bytes().into());
    move |mut request: Request<()>| {
        let ok = match &expected {
            None => true,
            Some(expected) => request
                .metadata()
                .get("authorization")
                .is_some_and(|given| constant_time_eq(given.as_bytes(), expected)),
        };
        request.extensions_mut().insert(Authorized(ok));
        Ok(request)
    }
}

/// Whether `a == b`, in a time that depends on their lengths only, not on where they first
/// differ (so a caller cannot find the token byte by byte from response times).
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let difference = a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y));
    // black_box: the optimiser must not turn the fold into an early exit.
    std::hint::black_box(difference) == 0
}

/// Fails with UNAUTHENTICATED unless the interceptor approved the call.
pub fn require<T>(request: &Request<T>) -> Result<(), Status> {
    match request.extensions().get::<Authorized>() {
        Some(Authorized(true)) => Ok(()),
        _ => Err(Status::unauthenticated(
            "this call needs `authorization: Bearer <token>` with the server's token \
             (only Stats is open)",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_bytes_only() {
        assert!(constant_time_eq(b"Bearer s3cret", b"Bearer s3cret"));
        assert!(!constant_time_eq(b"Bearer s3cret", b"Bearer s3creT"));
        assert!(!constant_time_eq(b"Bearer s3cret", b"Bearer s3cre"));
        assert!(constant_time_eq(b"", b""));
    }
}
