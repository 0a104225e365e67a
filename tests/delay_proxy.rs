//! `headstart delay-proxy` carries gRPC (HTTP/2) unchanged: a real buffer server, the proxy
//! with 25 ms each way in front of it, and an actor and the test's learner stand-in talking
//! to the server only through the proxy. Weights published in several chunks (a client
//! stream) reach the actor, its rollout chunks come back in the learner's batch, and
//! `headstart status` answers through it. The byte-level checks (intact, in order, not
//! before the delay) are the proxy's unit tests.

mod common;

use common::roles::{self, ENVS, Learner, Proc, STEPS};
use common::scratch;

#[test]
fn grpc_roles_work_through_the_delay_proxy() {
    let dir = scratch("grpc");
    let (_server, direct) = roles::server(&dir, "127.0.0.1:0");
    let mut proxy = Proc::spawn(&[
        "delay-proxy",
        "--listen",
        "127.0.0.1:0",
        "--to",
        &roles::listen_address(&direct),
        "--delay-ms",
        "25",
    ]);
    let ready = proxy.event("ready");
    assert_eq!(ready["delay_ms"], 25);
    let via_proxy = format!("grpc://{}", ready["address"].as_str().unwrap());

    let mut learner = Learner::connect(&via_proxy);
    learner.publish(1);
    let _actor = roles::actor(&via_proxy, 0, &[]);
    let batch = learner.next_rollout(1, ENVS * STEPS);
    let layout = roles::layout(&batch);
    assert_eq!(
        layout,
        vec![(0, vec![0, 1], STEPS as u32, 1, 0)],
        "the actor's first chunk, of version 1, came through"
    );
    let through = common::status(&via_proxy);
    assert_eq!(through["version"], 1, "{through}");
    assert_eq!(through["version"], common::status(&direct)["version"]);
}
