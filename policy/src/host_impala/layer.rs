//! Where each of the network's layers sits in [`super::HostImpala::layers`], and its name:
//! per ConvSequence `s` five convs (`trunk.seq{s}.conv`, then `res{b}.conv{j}`), then
//! `trunk.fc`, `actor_head`, `critic_head`, the names of [`crate::impala::Impala`]'s
//! parameters (`{name}.weight`, `{name}.bias`).

use std::collections::HashMap;

use crate::dense::Dense;

/// Convs per ConvSequence: the first, then two per residual block.
const PER_STAGE: usize = 5;

pub(super) fn conv_index(stage: usize) -> usize {
    stage * PER_STAGE
}

/// Residual block `block` (0, 1), conv `j` (0: after the first ReLU, 1: after the second).
pub(super) fn res_index(stage: usize, block: usize, j: usize) -> usize {
    stage * PER_STAGE + 1 + 2 * block + j
}

/// The layer names in order, for `stages` ConvSequences.
pub fn names(stages: usize) -> Vec<String> {
    let mut out = Vec::with_capacity(stages * PER_STAGE + 3);
    for s in 0..stages {
        out.push(format!("trunk.seq{s}.conv"));
        for b in 0..2 {
            for j in 0..2 {
                out.push(format!("trunk.seq{s}.res{b}.conv{j}"));
            }
        }
    }
    out.extend(["trunk.fc", "actor_head", "critic_head"].map(String::from));
    out
}

/// Every parameter name (`{layer}.weight`, `{layer}.bias`) with its layer's index and
/// whether it is the weight.
pub fn param_slots(stages: usize) -> HashMap<String, (usize, bool)> {
    names(stages)
        .into_iter()
        .enumerate()
        .flat_map(|(i, l)| {
            [
                (format!("{l}.weight"), (i, true)),
                (format!("{l}.bias"), (i, false)),
            ]
        })
        .collect()
}

/// The fully connected layer and the two heads (the last three layers).
pub(super) fn head(layers: &[Dense]) -> [&Dense; 3] {
    let [.., fc, actor, critic] = layers else {
        panic!("an IMPALA network has at least its three dense layers")
    };
    [fc, actor, critic]
}

pub(super) fn head_mut(layers: &mut [Dense]) -> [&mut Dense; 3] {
    let [.., fc, actor, critic] = layers else {
        panic!("an IMPALA network has at least its three dense layers")
    };
    [fc, actor, critic]
}
