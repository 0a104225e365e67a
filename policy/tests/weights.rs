//! Weights bytes: round trip bit-exact, deterministic bytes, typed errors on bad input.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use headstart_policy::{ModelSpec, Network, Params, PolicyError, decode_weights, encode_weights};
use rand::SeedableRng;
use rand_pcg::Pcg64;

fn params() -> Params {
    Params::init(
        &ModelSpec::minigrid(),
        &mut Pcg64::seed_from_u64(9),
        &Device::Cpu,
    )
    .unwrap()
}

#[test]
fn round_trip_is_bit_exact_and_bytes_are_reproducible() {
    let spec = ModelSpec::minigrid();
    let p = params();
    let bytes = encode_weights(&spec, 42, &p.tensor_map()).unwrap();
    assert_eq!(
        bytes,
        encode_weights(&spec, 42, &params().tensor_map()).unwrap(),
        "same weights, same bytes"
    );
    let loaded = decode_weights(&bytes, &Device::Cpu).unwrap();
    assert_eq!(loaded.spec, spec);
    assert_eq!(loaded.policy_version, 42);
    for (ps, var) in p.entries() {
        let a: Vec<f32> = var.flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f32> = loaded.tensors[&ps.name]
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(a, b, "{}", ps.name);
    }
    // The decoded network computes the same logits as the trained one.
    let obs: Vec<u8> = (0..147).map(|i| (i % 6) as u8).collect();
    let a = Network::new(&spec, &p.tensor_map(), &Device::Cpu).unwrap();
    let b = Network::new(&loaded.spec, &loaded.tensors, &Device::Cpu).unwrap();
    let la: Vec<f32> = a
        .forward(&a.obs_tensor(&obs).unwrap())
        .unwrap()
        .logits
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let lb: Vec<f32> = b
        .forward(&b.obs_tensor(&obs).unwrap())
        .unwrap()
        .logits
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(la, lb);
}

#[test]
fn garbage_missing_and_misshaped_are_typed_errors() {
    let spec = ModelSpec::minigrid();
    assert!(matches!(
        decode_weights(b"not safetensors", &Device::Cpu),
        Err(PolicyError::Safetensors(_))
    ));

    let mut map = params().tensor_map();
    map.remove("critic.head.bias");
    match encode_weights(&spec, 0, &map) {
        Err(PolicyError::MissingParam { name }) => assert_eq!(name, "critic.head.bias"),
        other => panic!("expected MissingParam, got {:?}", other.err()),
    }

    let mut map = params().tensor_map();
    map.insert(
        "actor.fc1.bias".into(),
        Tensor::zeros(65, candle_core::DType::F32, &Device::Cpu).unwrap(),
    );
    assert!(matches!(
        encode_weights(&spec, 0, &map),
        Err(PolicyError::ParamShape { .. })
    ));

    let mut map = params().tensor_map();
    map.insert(
        "extra".into(),
        Tensor::zeros(1, candle_core::DType::F32, &Device::Cpu).unwrap(),
    );
    assert!(matches!(
        encode_weights(&spec, 0, &map),
        Err(PolicyError::UnexpectedParam { .. })
    ));

    // Safetensors without our header.
    let plain: HashMap<String, Tensor> = params().tensor_map();
    let mut named: Vec<(String, Tensor)> = plain.into_iter().collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    let bytes = safetensors::serialize(named, None).unwrap();
    assert!(matches!(
        decode_weights(&bytes, &Device::Cpu),
        Err(PolicyError::Metadata(_))
    ));
}

#[test]
fn a_future_format_version_is_refused_by_number() {
    let named = vec![(
        "x".to_string(),
        Tensor::zeros(1, candle_core::DType::F32, &Device::Cpu).unwrap(),
    )];
    let meta = HashMap::from([(
        "headstart".to_string(),
        r#"{"format_version": 99}"#.to_string(),
    )]);
    let bytes = safetensors::serialize(named, Some(meta)).unwrap();
    match decode_weights(&bytes, &Device::Cpu) {
        Err(PolicyError::FormatVersion {
            found: 99,
            supported: 1,
        }) => {}
        other => panic!("expected FormatVersion, got {:?}", other.err()),
    }
}
