//! The trainable parameters of a model: candle `Var`s kept in a name-sorted list (candle's
//! `VarMap` is a HashMap whose order changes run to run, which would break determinism).

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, Var};
use rand_pcg::Pcg64;

use crate::error::PolicyError;
use crate::init::init_values;
use crate::spec::{ModelSpec, ParamGroup, ParamSpec};

/// A model's variables, sorted by name.
pub struct Params {
    spec: ModelSpec,
    entries: Vec<(ParamSpec, Var)>,
}

impl Params {
    /// Fresh parameters for `spec`, every value drawn from `rng` in name order.
    pub fn init(spec: &ModelSpec, rng: &mut Pcg64, device: &Device) -> Result<Self, PolicyError> {
        let mut entries = Vec::new();
        for p in spec.params() {
            let values = init_values(&p.shape, p.init, rng);
            let var = Var::from_tensor(&Tensor::from_vec(values, p.shape.as_slice(), device)?)?;
            entries.push((p, var));
        }
        Ok(Self {
            spec: spec.clone(),
            entries,
        })
    }

    /// Parameters holding the given tensors (checked against `spec`: every parameter present,
    /// right shape and dtype, nothing extra).
    pub fn from_tensors(
        spec: &ModelSpec,
        tensors: &HashMap<String, Tensor>,
        device: &Device,
    ) -> Result<Self, PolicyError> {
        check_tensors(spec, tensors)?;
        let mut entries = Vec::new();
        for p in spec.params() {
            let t = tensors[&p.name].to_device(device)?;
            entries.push((p, Var::from_tensor(&t)?));
        }
        Ok(Self {
            spec: spec.clone(),
            entries,
        })
    }

    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// All (spec, var) pairs, sorted by name.
    pub fn entries(&self) -> &[(ParamSpec, Var)] {
        &self.entries
    }

    /// The vars of one optimiser group, sorted by name.
    pub fn group(&self, group: ParamGroup) -> Vec<(String, Var)> {
        self.entries
            .iter()
            .filter(|(p, _)| p.group == group)
            .map(|(p, v)| (p.name.clone(), v.clone()))
            .collect()
    }

    /// Name -> tensor map sharing storage with the vars (a network built from it trains them).
    pub fn tensor_map(&self) -> HashMap<String, Tensor> {
        self.entries
            .iter()
            .map(|(p, v)| (p.name.clone(), v.as_tensor().clone()))
            .collect()
    }

    /// Overwrites every var from `tensors` (checked like [`Params::from_tensors`]).
    pub fn assign(&self, tensors: &HashMap<String, Tensor>) -> Result<(), PolicyError> {
        check_tensors(&self.spec, tensors)?;
        for (p, v) in &self.entries {
            v.set(&tensors[&p.name].to_device(v.device())?)?;
        }
        Ok(())
    }
}

/// Every parameter of `spec` present with its shape and f32, and no tensor beyond them.
pub(crate) fn check_tensors(
    spec: &ModelSpec,
    tensors: &HashMap<String, Tensor>,
) -> Result<(), PolicyError> {
    let params = spec.params();
    for p in &params {
        let t = tensors
            .get(&p.name)
            .ok_or_else(|| PolicyError::MissingParam {
                name: p.name.clone(),
            })?;
        if t.dims() != p.shape.as_slice() {
            return Err(PolicyError::ParamShape {
                name: p.name.clone(),
                expected: p.shape.clone(),
                found: t.dims().to_vec(),
            });
        }
        if t.dtype() != DType::F32 {
            return Err(PolicyError::ParamDtype {
                name: p.name.clone(),
                found: t.dtype(),
            });
        }
    }
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    for name in names {
        if !params.iter().any(|p| &p.name == name) {
            return Err(PolicyError::UnexpectedParam { name: name.clone() });
        }
    }
    Ok(())
}
