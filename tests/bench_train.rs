//! `headstart bench train` on a tiny budget, our side only (the PyTorch loop needs the
//! 5 GB `.venv-bench`): real `headstart train` process trees for the default job and a
//! PPO-only MN12S10 run, one JSON object on stdout with well-formed rows, ratios and
//! curves on disk. No timing thresholds.

mod common;

use common::scratch;

use std::path::Path;
use std::process::Command;

use serde_json::Value;

const EXE: &str = env!("CARGO_BIN_EXE_headstart");

#[test]
fn bench_train_prints_rows_ratios_and_curves() {
    let out = scratch("tiny");
    let output = Command::new(EXE)
        // The default job's demos path is relative to the repository root.
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "bench",
            "train",
            "--json",
            "--skip-torch",
            "--frames",
            "4096",
            "--pretrain-steps",
            "20",
            "--actors",
            "1,2",
            "--envs",
            "4",
            "--rounds",
            "2",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "bench train failed: {stderr}");
    let stdout = String::from_utf8(output.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one JSON object expected, got {stdout}");
    let report: Value = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(report["bench"], "train");
    assert_eq!(
        report["load_average_before"].as_array().map(Vec::len),
        Some(3)
    );

    let rows = report["rows"].as_array().unwrap();
    let kinds: Vec<(String, String, u64)> = rows
        .iter()
        .map(|r| {
            (
                r["task"].as_str().unwrap().to_owned(),
                r["mode"].as_str().unwrap().to_owned(),
                r["actors"].as_u64().unwrap(),
            )
        })
        .collect();
    let round: [(String, String, u64); 3] = [
        ("O1Dlhb".into(), "default".into(), 2),
        ("MN12S10".into(), "ppo".into(), 1),
        ("MN12S10".into(), "ppo".into(), 2),
    ];
    assert_eq!(
        kinds,
        [round.clone(), round].concat(),
        "two rounds of the same runs"
    );
    let rounds: Vec<u64> = rows.iter().map(|r| r["round"].as_u64().unwrap()).collect();
    assert_eq!(rounds, [0, 0, 0, 1, 1, 1]);
    for row in rows {
        assert_eq!(row["impl"], "headstart", "{row}");
        assert_eq!(row["stopped"], "total_frames", "{row}");
        assert_eq!(row["frames"].as_f64(), Some(4096.0), "{row}");
        assert_eq!(row["updates"].as_u64(), Some(2), "{row}");
        // Two updates give one online interval, so fps is defined and positive.
        assert!(row["fps"].as_f64().is_some_and(|f| f > 0.0), "{row}");
        assert!(row["e2e_fps"].as_f64().is_some_and(|f| f > 0.0), "{row}");
        let run_dir = Path::new(row["run_dir"].as_str().unwrap());
        assert!(run_dir.join("metrics.jsonl").is_file(), "{row}");
    }

    let ratios = report["ratios"].as_array().unwrap();
    assert_eq!(ratios.len(), 6);
    for ratio in ratios {
        assert!(ratio["fps"].as_f64().is_some(), "{ratio}");
        // --skip-torch: nothing to divide by.
        assert!(
            ratio["torch_fps"].is_null() && ratio["fps_ratio"].is_null(),
            "{ratio}"
        );
    }

    // Medians over the rounds, one entry per pair.
    let summary = report["summary"].as_array().unwrap();
    assert_eq!(summary.len(), 3, "{summary:?}");
    for (entry, ratio) in summary.iter().zip(ratios) {
        assert_eq!(entry["name"], ratio["name"]);
        let fps: Vec<f64> = entry["fps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_f64().unwrap())
            .collect();
        assert_eq!(fps.len(), 2, "{entry}");
        let median = entry["fps_median"].as_f64().unwrap();
        assert!((median - (fps[0] + fps[1]) / 2.0).abs() < 1e-6, "{entry}");
        assert!(entry["fps_ratio_of_medians"].is_null(), "{entry}");
    }

    let curves = report["curves"].as_array().unwrap();
    assert_eq!(
        curves.len(),
        12,
        "frames and wall charts per pair: {curves:?}"
    );
    for curve in curves {
        let bytes = std::fs::read(curve.as_str().unwrap()).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{curve} is not a PNG");
    }

    // `headstart plot --x wall --out`: the runs drawn into one chart.
    let combined = out.join("combined-wall.png");
    let run_dirs: Vec<&str> = rows
        .iter()
        .map(|r| r["run_dir"].as_str().unwrap())
        .collect();
    let plotted = Command::new(EXE)
        .arg("plot")
        .args(&run_dirs)
        .args(["--x", "wall", "--out"])
        .arg(&combined)
        .output()
        .unwrap();
    assert!(
        plotted.status.success(),
        "{}",
        String::from_utf8_lossy(&plotted.stderr)
    );
    let printed: Value = serde_json::from_slice(&plotted.stdout).unwrap();
    assert_eq!(printed["runs"], 6);
    assert!(std::fs::read(&combined).unwrap().starts_with(b"\x89PNG"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bench_train_refuses_an_actor_split_that_does_not_divide_an_update() {
    let output = Command::new(EXE)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "bench",
            "train",
            "--skip-torch",
            "--actors",
            "3",
            "--envs",
            "8",
        ])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("--actors 3"), "{stderr}");
}
