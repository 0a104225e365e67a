//! Optional bearer token on write RPCs. The interceptor runs on every call and records in
//! the request's extensions whether the call carried the configured token; each write
//! handler then requires it ([`require`]). Reads (Stats, SampleDemos, WatchWeights, ...)
//! stay open.

use std::sync::Arc;

use tonic::{Request, Status};

/// Set by the interceptor: the call may write.
#[derive(Debug, Clone, Copy)]
pub struct Authorized(pub bool);

/// The interceptor for `token` (None: every call may write).
pub fn interceptor(
    token: Option<String>,
) -> impl FnMut(Request<()>) -> Result<Request<()>, Status> + Clone {
    let expected: Option<Arc<str>> = token.map(|t| format!("Bearer {t}").into());
    move |mut request: Request<()>| {
        let ok = match &expected {
            None => true,
            Some(expected) => request
                .metadata()
                .get("authorization")
                .and_then(|v| v.to_str().ok())
                .is_some_and(|v| v == &**expected),
        };
        request.extensions_mut().insert(Authorized(ok));
        Ok(request)
    }
}

/// Fails with UNAUTHENTICATED unless the interceptor approved the call.
pub fn require<T>(request: &Request<T>) -> Result<(), Status> {
    match request.extensions().get::<Authorized>() {
        Some(Authorized(true)) => Ok(()),
        _ => Err(Status::unauthenticated(
            "this write needs `authorization: Bearer <token>` with the server's token",
        )),
    }
}
