//! Unit tests of `headstart sweep`: durations as text, and a marker from another plan.

use super::marker::{MARKER, found};
use super::planned::Planned;
use super::progress::duration_text;

#[test]
fn durations_read_as_a_person_writes_them() {
    assert_eq!(duration_text(45.2), "45s");
    assert_eq!(duration_text(750.0), "12m 30s");
    assert_eq!(duration_text(3900.0), "1h 05m");
}

#[test]
fn a_marker_from_another_plan_is_refused() {
    let dir = std::env::temp_dir().join(format!("hs-sweep-marker-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(MARKER), r#"{"status":"done","plan_sha256":"abc"}"#).unwrap();
    let run = Planned {
        config_path: "configs/x.toml".into(),
        name: "x".into(),
        seed: 0,
        frames: 1,
        inputs: vec![],
        plan_sha256: "def".into(),
        dir: dir.clone(),
        archived: None,
    };
    let error = found(&run).err().expect("refused");
    assert!(crate::cmd::is_bad_input(&error), "{error:#}");
    std::fs::remove_dir_all(dir).unwrap();
}
