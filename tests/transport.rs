//! The transport contract, checked with real processes over both transports: the same
//! suite runs against `grpc://` and `shm://` (spec: issue "Foundation", item 6).
//!
//! Every peer is a separate `headstart bench transport-peer ...` process; publishers send
//! deterministic payloads (1 B to 4 MiB) that the subscriber checks byte for byte.

use std::path::Path;
use std::time::{Duration, Instant};

use headstart_transport::probe::PeerProcess;
use serde_json::Value;

const EXE: &str = env!("CARGO_BIN_EXE_headstart");

#[derive(Clone, Copy, Debug)]
enum Kind {
    Grpc,
    Shm,
}

/// A fresh address per test: any loopback port (the subscriber reports the one it bound),
/// or a unique shm channel name.
fn address(kind: Kind, test: &str) -> String {
    match kind {
        Kind::Grpc => "grpc://127.0.0.1:0".to_owned(),
        Kind::Shm => format!("shm://t-{test}-{}", std::process::id()),
    }
}

fn subscriber(address: &str, extra: &[&str]) -> (PeerProcess, String) {
    let (peer, ready) = subscriber_ready(address, extra);
    (peer, ready["address"].as_str().unwrap().to_string())
}

/// Starts a subscriber and returns its ready line.
fn subscriber_ready(address: &str, extra: &[&str]) -> (PeerProcess, Value) {
    let mut args = vec!["bench", "transport-peer", "subscribe", "--address", address];
    args.extend_from_slice(extra);
    let mut peer = PeerProcess::spawn(Path::new(EXE), &args).unwrap();
    let ready = peer.next_event("ready").unwrap();
    (peer, ready)
}

fn publisher(address: &str, name: &str, extra: &[&str]) -> PeerProcess {
    let mut args = vec![
        "bench",
        "transport-peer",
        "publish",
        "--address",
        address,
        "--name",
        name,
    ];
    args.extend_from_slice(extra);
    PeerProcess::spawn(Path::new(EXE), &args).unwrap()
}

fn finish(mut peer: PeerProcess) -> Value {
    let done = peer.next_event("done").unwrap();
    peer.child.wait().unwrap();
    done
}

/// Messages per (publisher, session) as the subscriber saw them.
fn sessions_of(done: &Value, publisher: &str) -> Vec<u64> {
    done["sessions"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["publisher"] == publisher)
        .map(|s| s["messages"].as_u64().unwrap())
        .collect()
}

fn assert_clean(done: &Value) {
    assert_eq!(done["gaps"], 0, "{done}");
    assert_eq!(done["errors"].as_array().unwrap().len(), 0, "{done}");
}

/// `publishers` processes each send `per` messages (drawn from `sizes`) to one subscriber
/// that checks every byte; nothing may be lost, reordered or left unconfirmed.
fn fan_in(
    kind: Kind,
    test: &str,
    publishers: u64,
    per: u64,
    sizes: &str,
    subscriber_extra: &[&str],
) {
    let (total, per_text) = ((publishers * per).to_string(), per.to_string());
    let mut args = vec![
        "--verify", "--seed", "11", "--sizes", sizes, "--total", &total,
    ];
    args.extend_from_slice(subscriber_extra);
    let (sub, bound) = subscriber(&address(kind, test), &args);
    let pubs: Vec<_> = (0..publishers)
        .map(|i| {
            publisher(
                &bound,
                &format!("p{i}"),
                &["--seed", "11", "--sizes", sizes, "--messages", &per_text],
            )
        })
        .collect();
    let done = finish(sub);
    assert_clean(&done);
    assert_eq!(done["received"], publishers * per, "{done}");
    for (i, p) in pubs.into_iter().enumerate() {
        let report = finish(p);
        assert_eq!(report["confirmed"], per, "{report}");
        assert_eq!(sessions_of(&done, &format!("p{i}")), vec![per], "{done}");
    }
}

fn many_publishers_lose_nothing(kind: Kind) {
    // 8 publishers x 12,500 = 100,000 messages of 1 B .. 4 MiB.
    fan_in(kind, "many", 8, 12_500, "mixed", &[]);
}

fn sixty_four_publishers(kind: Kind) {
    fan_in(kind, "sixtyfour", 64, 100, "fixed:1024", &[]);
}

fn slow_consumer_gets_backpressure_not_loss(kind: Kind) {
    // The consumer takes 2 ms per message; the publishers could send 100x faster. Lossy
    // delivery (iceoryx2's default) would drop most of these.
    let started = Instant::now();
    fan_in(kind, "slow", 2, 300, "fixed:65536", &["--delay-us", "2000"]);
    // Sleeping 2 ms per message bounds the run from below whatever the machine's speed.
    assert!(started.elapsed() >= Duration::from_millis(2 * 2 * 300));
}

fn killed_publisher_and_its_restart(kind: Kind) {
    let (sub, bound) = subscriber(
        &address(kind, "killpub"),
        &["--verify", "--idle-exit-ms", "4000"],
    );
    let steady: Vec<_> = (0..2)
        .map(|i| {
            publisher(
                &bound,
                &format!("k{i}"),
                &["--messages", "3000", "--interval-us", "300"],
            )
        })
        .collect();
    let mut victim = publisher(
        &bound,
        "victim",
        &["--messages", "1000000", "--interval-us", "300"],
    );
    std::thread::sleep(Duration::from_millis(700));
    victim.child.kill().unwrap(); // SIGKILL
    victim.child.wait().unwrap();
    // The same publisher restarted: accepted again under a new session.
    let reborn = publisher(&bound, "victim", &["--messages", "500"]);
    assert_eq!(finish(reborn)["confirmed"], 500);
    for p in steady {
        assert_eq!(finish(p)["confirmed"], 3000);
    }
    let done = finish(sub);
    assert_clean(&done);
    let victim_sessions = sessions_of(&done, "victim");
    assert_eq!(victim_sessions.len(), 2, "{done}");
    assert!(victim_sessions.contains(&500), "{done}");
    assert!(victim_sessions.iter().all(|&n| n > 0), "{done}");
    assert_eq!(sessions_of(&done, "k0"), vec![3000]);
    assert_eq!(sessions_of(&done, "k1"), vec![3000]);
}

fn restarted_subscriber(kind: Kind) {
    let address = address(kind, "restartsub");
    let (mut first, bound) = subscriber(&address, &["--verify"]);
    let pubs: Vec<_> = (0..2)
        .map(|i| {
            publisher(
                &bound,
                &format!("r{i}"),
                &[
                    "--messages",
                    "4000",
                    "--interval-us",
                    "500",
                    "--reconnect",
                    "--sizes",
                    "fixed:2048",
                ],
            )
        })
        .collect();
    std::thread::sleep(Duration::from_millis(800));
    first.child.kill().unwrap(); // SIGKILL: leaves its shared memory behind
    first.child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    // A new subscriber on the same address cleans up and takes over.
    let (second, _) = subscriber(
        &bound,
        &[
            "--verify",
            "--sizes",
            "fixed:2048",
            "--idle-exit-ms",
            "4000",
        ],
    );
    let mut reports = Vec::new();
    for mut p in pubs {
        // Each publisher noticed the death with an error instead of hanging...
        let error = p.next_event("error").unwrap();
        assert!(
            error["message"].as_str().unwrap().contains("went away")
                || error["message"].as_str().unwrap().contains("no subscriber"),
            "{error}"
        );
        reports.push(finish(p));
    }
    let done = finish(second);
    assert_clean(&done);
    for (i, report) in reports.iter().enumerate() {
        // ...then reconnected and finished its last session with everything confirmed.
        assert_eq!(report["sent"], 4000, "{report}");
        assert!(report["sessions"].as_u64().unwrap() >= 2, "{report}");
        let seen = sessions_of(&done, &format!("r{i}"));
        assert!(!seen.is_empty(), "{done}");
        assert_eq!(
            report["confirmed"].as_u64().unwrap(),
            seen.iter().sum::<u64>(),
            "{report} vs {done}"
        );
    }
}

macro_rules! both_transports {
    ($($name:ident),* $(,)?) => {
        mod grpc { $( #[test] fn $name() { super::$name(super::Kind::Grpc) } )* }
        mod shm { $( #[test] fn $name() { super::$name(super::Kind::Shm) } )* }
    };
}

both_transports!(
    many_publishers_lose_nothing,
    sixty_four_publishers,
    slow_consumer_gets_backpressure_not_loss,
    killed_publisher_and_its_restart,
    restarted_subscriber,
);
