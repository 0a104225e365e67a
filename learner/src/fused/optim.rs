//! Gradient-norm clipping and the Adam step on host buffers, as [`crate::grad::clip_grad_norm`]
//! and [`crate::adam::Adam::step`] compute them, and the copies of an optimiser group's
//! parameters and moments in and out of candle: the fused MLPs and the fused IMPALA network
//! both keep their parameters, gradients and moments as [`Dense`] layers.

use candle_core::Tensor;
use headstart_policy::dense::Dense;

use crate::adam::{Adam, BETA1, BETA2};
use crate::error::LearnerError;

/// The L2 norm of all gradients (squares summed in f64, a little more exact than candle's
/// f32 sums); scaled down to `max_norm` when above. Returns the norm before clipping.
pub(crate) fn clip_grad_norm(grads: &mut [Dense], max_norm: f64) -> f64 {
    let total: f64 = grads
        .iter()
        .flat_map(|d| [&d.weight, &d.bias])
        .flat_map(|g| g.iter())
        .map(|&x| f64::from(x) * f64::from(x))
        .sum();
    let norm = total.sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        let coef = coef as f32;
        for g in grads.iter_mut().flat_map(|d| [&mut d.weight, &mut d.bias]) {
            g.iter_mut().for_each(|x| *x *= coef);
        }
    }
    norm
}

/// Where a parameter of a group lives among its dense layers: (layer index, weight or bias).
pub(crate) type Slot = (usize, bool);

/// One tensor per parameter name, placed into `count` dense layers by `slot`.
fn fill_layers<'a>(
    tensors: impl Iterator<Item = (&'a str, &'a Tensor)>,
    count: usize,
    slot: &impl Fn(&str) -> Option<Slot>,
    model: &str,
) -> Result<Vec<Dense>, LearnerError> {
    let mut layers: Vec<Dense> = (0..count).map(|_| Dense::empty()).collect();
    for (name, tensor) in tensors {
        let (index, is_weight) =
            slot(name)
                .filter(|&(index, _)| index < count)
                .ok_or_else(|| {
                    LearnerError::config("model", format!("`{name}` is not {model} parameter"))
                })?;
        let values = tensor.flatten_all()?.to_vec1::<f32>()?;
        let layer = &mut layers[index];
        *(if is_weight {
            &mut layer.weight
        } else {
            &mut layer.bias
        }) = values;
    }
    Ok(layers)
}

/// The parameters of one optimiser group as `count` dense layers (`slot` places each var);
/// `model` names the network in errors ("a MiniGrid MLP").
pub(crate) fn load_params(
    adam: &Adam,
    count: usize,
    slot: &impl Fn(&str) -> Option<Slot>,
    model: &str,
) -> Result<Vec<Dense>, LearnerError> {
    let vars = adam.vars().iter().map(|(n, v)| (n.as_str(), v.as_tensor()));
    fill_layers(vars, count, slot, model)
}

/// Adam's state for a group held as dense layers, the same f32 arithmetic as
/// [`crate::adam::Adam::step`]: moments shaped as the parameters, lr, eps, the step count.
pub(crate) struct HostAdam {
    first: Vec<Dense>,
    second: Vec<Dense>,
    lr: f64,
    eps: f64,
    /// Steps taken before the next one (the `t` of its bias corrections is one more).
    step: u64,
}

impl HostAdam {
    /// The moments, lr, eps and step count of `adam`, laid out as [`load_params`] lays out
    /// the parameters.
    pub(crate) fn load(
        adam: &Adam,
        count: usize,
        slot: &impl Fn(&str) -> Option<Slot>,
        model: &str,
    ) -> Result<Self, LearnerError> {
        let first = adam.moments().map(|(n, m, _)| (n, m));
        let second = adam.moments().map(|(n, _, v)| (n, v));
        Ok(Self {
            first: fill_layers(first, count, slot, model)?,
            second: fill_layers(second, count, slot, model)?,
            lr: adam.lr,
            eps: adam.eps,
            step: adam.step,
        })
    }

    /// Writes `params`, the moments and the step count back into `adam`'s vars and state.
    pub(crate) fn store(
        &self,
        params: &[Dense],
        adam: &mut Adam,
        slot: &impl Fn(&str) -> Option<Slot>,
    ) -> Result<(), LearnerError> {
        let pick = |layers: &[Dense], name: &str| -> Result<Vec<f32>, LearnerError> {
            let (index, is_weight) = slot(name).ok_or_else(|| {
                LearnerError::config("model", format!("`{name}` has no layer to store from"))
            })?;
            let layer = &layers[index];
            Ok(if is_weight {
                layer.weight.clone()
            } else {
                layer.bias.clone()
            })
        };
        let (mut first, mut second) = (Vec::new(), Vec::new());
        for (name, var) in adam.vars() {
            let (shape, device) = (var.shape().clone(), var.device());
            var.set(&Tensor::from_vec(
                pick(params, name)?,
                shape.clone(),
                device,
            )?)?;
            first.push(Tensor::from_vec(
                pick(&self.first, name)?,
                shape.clone(),
                device,
            )?);
            second.push(Tensor::from_vec(pick(&self.second, name)?, shape, device)?);
        }
        adam.restore(self.step, first, second)
    }

    /// One Adam step on every parameter (candle's scalar ops cast their f64 constants to f32
    /// first, as here).
    pub(crate) fn step(&mut self, params: &mut [Dense], grads: &[Dense]) {
        self.step += 1;
        let t = self.step as i32;
        let step_size = (self.lr / (1.0 - BETA1.powi(t))) as f32;
        let inv_bias2_sqrt = (1.0 / (1.0 - BETA2.powi(t)).sqrt()) as f32;
        let (b1, one_minus_b1) = (BETA1 as f32, (1.0 - BETA1) as f32);
        let (b2, one_minus_b2) = (BETA2 as f32, (1.0 - BETA2) as f32);
        let eps = self.eps as f32;
        let layers = params
            .iter_mut()
            .zip(grads)
            .zip(self.first.iter_mut())
            .zip(self.second.iter_mut());
        for (((p, g), m), v) in layers {
            for (p, g, m, v) in [
                (&mut p.weight, &g.weight, &mut m.weight, &mut v.weight),
                (&mut p.bias, &g.bias, &mut m.bias, &mut v.bias),
            ] {
                for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                    *m = *m * b1 + g * one_minus_b1;
                    *v = *v * b2 + (g * g) * one_minus_b2;
                    let denom = v.sqrt() * inv_bias2_sqrt + eps;
                    *p -= (*m / denom) * step_size;
                }
            }
        }
    }
}
