//! Unit tests of `headstart eval`: published weights load, other files are bad input, and
//! the report groups episodes by level.

use candle_core::Device;
use headstart_actor::EpisodeResult;
use headstart_policy::ModelSpec;
use rand::SeedableRng;

use super::report::Report;
use super::source::load_policy;

#[test]
fn published_weights_load_and_the_report_groups_by_level() {
    let spec = ModelSpec::minigrid();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
    let params = headstart_policy::Params::init(&spec, &mut rng, &Device::Cpu).unwrap();
    let bytes = headstart_policy::encode_weights(&spec, 7, &params.tensor_map()).unwrap();
    let dir = std::env::temp_dir().join(format!("eval-weights-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("weights.safetensors");
    std::fs::write(&path, &bytes).unwrap();
    let policy = load_policy(&path).unwrap();
    assert_eq!(policy.version(), 7);
    std::fs::write(&path, b"not safetensors").unwrap();
    let error = load_policy(&path).err().expect("not a policy file");
    assert!(crate::cmd::is_bad_input(&error), "{error:#}");
    let _ = std::fs::remove_dir_all(&dir);

    let episode = |level, episode_return, success| EpisodeResult {
        level,
        episode_return,
        success,
        length: 10,
    };
    let report = Report::of(
        7,
        &[
            episode(4, 1.0, true),
            episode(3, 0.0, false),
            episode(4, 0.5, true),
            episode(3, 0.5, false),
        ],
    );
    assert_eq!(report.summary.mean_return, 0.5);
    assert!((report.std_return - 0.125f64.sqrt()).abs() < 1e-12);
    assert_eq!(report.per_level, [(3, 2, 0.25, 0.0), (4, 2, 0.75, 1.0)]);
}
