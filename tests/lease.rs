//! Actor ids leased by a real buffer-server process (LeaseActorId, issue 17), asked for with
//! `headstart lease-id` as deploy/entrypoint.sh asks: distinct holders get 0, 1, 2; a holder
//! asking again gets its own id; once a holder and its actor are silent past the server's
//! lease timeout (1 s here) its id goes to the next holder, while heartbeats keep the
//! others' ids; every id held means no lease; without the token the call is UNAUTHENTICATED.

mod common;

use std::path::Path;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::roles::{bad_arguments_exit_with_code_2, server_with};
use common::{EXE, scratch};
use headstart_buffer_server::client;
use headstart_proto::v1::{Heartbeat, LeaseActorIdRequest};
use tonic::Code;

fn lease_id(grpc: &str, token: &Path, holder: &str, max: u32) -> Output {
    Command::new(EXE)
        .args(["lease-id", "--server", grpc, "--holder", holder])
        .args(["--max", &max.to_string(), "--wait-s", "0", "--token-file"])
        .arg(token)
        .env_remove("HEADSTART_TOKEN")
        .output()
        .unwrap()
}

/// The id `holder` was leased (the command's one line of stdout).
fn leased(grpc: &str, token: &Path, holder: &str, max: u32) -> u32 {
    let out = lease_id(grpc, token, holder, max);
    assert!(out.status.success(), "lease-id {holder}: {out:?}");
    let text = String::from_utf8(out.stdout).unwrap();
    text.trim()
        .parse()
        .unwrap_or_else(|_| panic!("lease-id {holder} printed {text:?}"))
}

#[test]
fn holders_get_dense_ids_keep_them_and_a_silent_ones_id_moves_on() {
    let dir = scratch("lease");
    let config = dir.join("server.toml");
    std::fs::write(&config, "lease_timeout_s = 1\n").unwrap();
    let token = dir.join("token");
    std::fs::write(&token, "s3cret\n").unwrap();
    let (_server, grpc) = server_with(
        &dir,
        "127.0.0.1:0",
        &[
            "--config",
            config.to_str().unwrap(),
            "--token-file",
            token.to_str().unwrap(),
        ],
    );

    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    // Without the token: UNAUTHENTICATED, and the command gives up at once.
    let refused = runtime.block_on(async {
        let mut anonymous = client::connect(&grpc, &Default::default()).await.unwrap();
        let request = LeaseActorIdRequest {
            holder: "a".into(),
            max: 8,
        };
        anonymous.lease_actor_id(request).await.unwrap_err()
    });
    assert_eq!(refused.code(), Code::Unauthenticated, "{refused:?}");
    let other = dir.join("other-token");
    std::fs::write(&other, "s3cre\n").unwrap();
    let out = lease_id(&grpc, &other, "a", 8);
    assert!(!out.status.success(), "{out:?}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("token"),
        "{out:?}"
    );

    let ids: Vec<u32> = ["a", "b", "c"]
        .iter()
        .map(|holder| leased(&grpc, &token, holder, 8))
        .collect();
    assert_eq!(ids, [0, 1, 2]);
    assert_eq!(
        leased(&grpc, &token, "a", 8),
        0,
        "the same holder, the same id"
    );

    // The actors of "b" and "c" heartbeat as ids 1 and 2; "a" and its actor say nothing
    // for longer than the lease timeout.
    let actors = Heartbeats::start(&grpc, &[1, 2]);
    std::thread::sleep(Duration::from_millis(2500));
    assert_eq!(
        leased(&grpc, &token, "d", 8),
        0,
        "a's id goes to the new holder"
    );
    actors.beat(&[0, 1, 2]);
    assert_eq!(
        leased(&grpc, &token, "b", 8),
        1,
        "b's heartbeats kept its id"
    );
    assert_eq!(
        leased(&grpc, &token, "a", 8),
        3,
        "a lost its id: the next free one"
    );
    actors.beat(&[0, 1, 2, 3]);
    // Ids 0..4 are all live: no lease, and the command says why.
    let full = lease_id(&grpc, &token, "e", 4);
    let stderr = String::from_utf8_lossy(&full.stderr);
    assert!(!full.status.success(), "{full:?}");
    assert!(stderr.contains("every actor id 0..4 is held"), "{stderr}");
    assert_eq!(leased(&grpc, &token, "e", 5), 4);
}

/// Heartbeats of the actors with the given ids, every 100 ms on a thread of their own,
/// until dropped.
struct Heartbeats {
    ids: Arc<Mutex<Vec<u32>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Heartbeats {
    fn start(grpc: &str, ids: &[u32]) -> Heartbeats {
        let ids = Arc::new(Mutex::new(ids.to_vec()));
        let stop = Arc::new(AtomicBool::new(false));
        let (grpc, beating, stopped) = (grpc.to_owned(), Arc::clone(&ids), Arc::clone(&stop));
        let thread = std::thread::spawn(move || {
            let runtime = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            runtime.block_on(async {
                let mut client = client::connect(
                    &grpc,
                    &client::ClientOptions {
                        token: Some("s3cret".to_owned()),
                        tls: None,
                    },
                )
                .await
                .unwrap();
                while !stopped.load(Ordering::Relaxed) {
                    let now: Vec<u32> = beating.lock().unwrap().clone();
                    for actor_id in now {
                        let beat = Heartbeat {
                            actor_id,
                            ..Heartbeat::default()
                        };
                        client.heartbeat(beat).await.unwrap();
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            });
        });
        Heartbeats {
            ids,
            stop,
            thread: Some(thread),
        }
    }

    fn beat(&self, ids: &[u32]) {
        *self.ids.lock().unwrap() = ids.to_vec();
    }
}

impl Drop for Heartbeats {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[test]
fn lease_id_bad_input_exits_with_code_2() {
    bad_arguments_exit_with_code_2(
        "lease-id",
        &[
            &["--holder", "", "--max", "4"],
            &["--holder", "a", "--max", "0"],
        ],
    );
}
