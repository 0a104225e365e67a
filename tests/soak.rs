//! The load benchmarks against a real `headstart buffer-server` process (issue 18 item 5,
//! issue 17 item 4), short: `bench buffer --phase soak` for 30 s with the full cast (64
//! actors, 16 demo submitters, one learner) must account for every acknowledgement (each
//! acked online episode counted by the server, each acked demo inserted, each acked rollout
//! chunk taken, queued or dropped) and print the report's fields; `--phase broadcast` must
//! bring every version to every subscriber. Nothing here asserts a rate or a latency.
//! Cost in the test command: ~35 s for the soak (30 s of load, a 40-episode dataset made
//! first, the server's start and stop), a few seconds for the rest.

mod common;

use std::process::Command;

use common::{EXE, scratch};
use serde_json::Value;

fn headstart(args: &[&str]) -> Value {
    let out = Command::new(EXE).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "headstart {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    serde_json::from_str(stdout.lines().last().expect("a JSON line")).unwrap()
}

#[test]
fn thirty_second_soak_loses_no_acknowledgement() {
    let dir = scratch("soak");
    let file = dir.join("mn12.safetensors");
    let file = file.to_str().unwrap();
    headstart(&[
        "demos",
        "generate",
        "--task",
        "MN12S10",
        "--episodes",
        "40",
        "--epsilon",
        "0.1",
        "--seed",
        "1",
        "--out",
        file,
    ]);
    let report = headstart(&[
        "bench",
        "buffer",
        "--phase",
        "soak",
        "--episodes",
        file,
        "--duration-s",
        "30",
        "--actors",
        "64",
        "--demo-submitters",
        "16",
        "--rss-interval-s",
        "2",
    ]);
    assert_eq!(report["bench"], "buffer-soak");
    assert_eq!(report["server"], "spawned");
    let acks = &report["acks"];
    for part in ["online_episodes", "demo_episodes", "rollout_chunks"] {
        assert!(
            acks[part]["acked"].as_u64().unwrap() > 0,
            "{part}: nothing acknowledged in 30 s: {report}"
        );
        assert_eq!(acks[part]["lost"], 0, "{part}: {report}");
    }
    assert_eq!(
        acks["online_episodes"]["acked"], acks["online_episodes"]["server"],
        "{report}"
    );
    assert_eq!(acks["lost_total"], 0, "{report}");
    assert_eq!(acks["ack_mismatches"], 0, "{report}");
    assert_eq!(report["errors"], serde_json::json!({}), "{report}");
    for field in [
        "episodes_per_s",
        "rows_per_s",
        "rows_per_server_cpu_s",
        "elapsed_s",
    ] {
        assert!(report[field].as_f64().unwrap() > 0.0, "{field}: {report}");
    }
    for rpc in ["submit_demos", "sample_demos"] {
        let latency = &report["latency_ms"][rpc];
        assert!(latency["calls"].as_u64().unwrap() > 0, "{rpc}: {report}");
        assert!(latency["p99"].as_f64().unwrap() >= latency["p50"].as_f64().unwrap());
    }
    let rss = &report["rss"];
    assert!(rss["series"].as_array().unwrap().len() >= 2, "{report}");
    assert!(["bounded", "growing"].contains(&rss["verdict"].as_str().unwrap()));
    assert!(
        report["learner"]["updates"].as_u64().unwrap() > 0,
        "{report}"
    );
    assert!(
        report["weights"]["deliveries"].as_u64().unwrap() > 0,
        "{report}"
    );
}

#[test]
fn broadcast_reaches_every_subscriber_with_every_version() {
    let report = headstart(&[
        "bench",
        "buffer",
        "--phase",
        "broadcast",
        "--actors",
        "8",
        "--versions",
        "3",
    ]);
    assert_eq!(report["bench"], "buffer-broadcast");
    assert_eq!(report["subscribers"], 8);
    // Every subscriber's arrival of every version was timed.
    assert_eq!(report["delivery_ms"]["calls"], 8 * 3);
    assert_eq!(report["fan_out_ms"]["calls"], 3);
    assert!(
        report["wire_bytes_per_delivery"].as_u64().unwrap()
            > report["weights_bytes"].as_u64().unwrap()
    );
}

#[test]
fn soak_refuses_bad_arguments_naming_them() {
    let out = Command::new(EXE)
        .args([
            "bench",
            "buffer",
            "--phase",
            "soak",
            "--episodes",
            "/nonexistent.safetensors",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent.safetensors"));
    let out = Command::new(EXE)
        .args(["bench", "buffer", "--phase", "soak"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--episodes"));
}
