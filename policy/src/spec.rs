//! Model specifications: which architecture, its sizes, and every parameter with its shape,
//! initialiser and optimiser group. The spec travels inside the weights bytes (as JSON), so an
//! actor can rebuild exactly the network the learner trains.

use serde::{Deserialize, Serialize};

/// An architecture and its sizes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ModelSpec {
    /// MiniGrid (the paper's `--separated_networks 1`, `ActorModel_RAPID`/`CriticModel_RAPID`):
    /// a separate actor `obs_len -> hidden -> hidden -> num_actions` and critic
    /// `obs_len -> hidden -> hidden -> 1`, tanh activations, input the raw integer codes as f32.
    MinigridMlp {
        obs_len: usize,
        hidden: usize,
        num_actions: usize,
    },
    /// Procgen (`ACModel_PROCGEN`): IMPALA ResNet trunk shared by an actor and a critic head.
    /// Input `height x width x channels` u8 (NHWC), scaled by 1/255 inside the model.
    Impala {
        height: usize,
        width: usize,
        channels: usize,
        /// Output channels of the three ConvSequences (16, 32, 32).
        depths: Vec<usize>,
        /// Width of the fully connected layer after the trunk (256).
        hidden: usize,
        num_actions: usize,
    },
}

/// Which optimiser (and which grad-norm clipping group) a parameter belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParamGroup {
    /// MiniGrid policy network; PPO and BC both move it.
    Actor,
    /// MiniGrid value network; only PPO moves it.
    Critic,
    /// Procgen shared trunk and both heads; PPO and BC move all of it.
    Shared,
}

/// How a parameter is initialised (all draws come from the caller's seeded RNG).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// Orthogonal matrix (like `torch.nn.init.orthogonal_`) times `gain`.
    Orthogonal { gain: f64 },
    /// All zeros (the paper's biases of orthogonally initialised layers).
    Zeros,
    /// PyTorch's default for conv/linear layers: `kaiming_uniform_(a=sqrt(5))`, which is
    /// uniform in `+-1/sqrt(fan_in)`; biases use the same bound.
    TorchDefault { fan_in: usize },
}

/// One parameter of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSpec {
    pub name: String,
    pub shape: Vec<usize>,
    pub init: Init,
    pub group: ParamGroup,
}

impl ModelSpec {
    /// The paper's MiniGrid networks: 147 -> 64 -> 64 -> 7 actor, 147 -> 64 -> 64 -> 1 critic.
    pub fn minigrid() -> Self {
        ModelSpec::MinigridMlp {
            obs_len: 7 * 7 * 3,
            hidden: 64,
            num_actions: 7,
        }
    }

    /// The paper's Procgen network: 64x64x3 input, IMPALA (16, 32, 32), fc 256, 15 actions.
    pub fn procgen() -> Self {
        ModelSpec::Impala {
            height: 64,
            width: 64,
            channels: 3,
            depths: vec![16, 32, 32],
            hidden: 256,
            num_actions: 15,
        }
    }

    /// Bytes of one observation.
    pub fn obs_len(&self) -> usize {
        match self {
            ModelSpec::MinigridMlp { obs_len, .. } => *obs_len,
            ModelSpec::Impala {
                height,
                width,
                channels,
                ..
            } => height * width * channels,
        }
    }

    /// Number of discrete actions.
    pub fn num_actions(&self) -> usize {
        match self {
            ModelSpec::MinigridMlp { num_actions, .. } | ModelSpec::Impala { num_actions, .. } => {
                *num_actions
            }
        }
    }

    /// The optimiser groups this model has, in a fixed order.
    pub fn groups(&self) -> Vec<ParamGroup> {
        match self {
            ModelSpec::MinigridMlp { .. } => vec![ParamGroup::Actor, ParamGroup::Critic],
            ModelSpec::Impala { .. } => vec![ParamGroup::Shared],
        }
    }

    /// The groups behaviour cloning moves: MiniGrid only the actor (the critic does not see the
    /// BC loss); Procgen the shared network.
    pub fn bc_groups(&self) -> Vec<ParamGroup> {
        match self {
            ModelSpec::MinigridMlp { .. } => vec![ParamGroup::Actor],
            ModelSpec::Impala { .. } => vec![ParamGroup::Shared],
        }
    }

    /// Every parameter, sorted by name (the order all RNG draws follow).
    pub fn params(&self) -> Vec<ParamSpec> {
        let mut out = Vec::new();
        match self {
            ModelSpec::MinigridMlp {
                obs_len,
                hidden,
                num_actions,
            } => {
                // Init as the paper's `init_params`: orthogonal, hidden layers gain sqrt(2)
                // (`calculate_gain('relu')`), heads gain 1, biases 0.
                let hidden_gain = 2f64.sqrt();
                for (net, group, out_dim) in [
                    ("actor", ParamGroup::Actor, *num_actions),
                    ("critic", ParamGroup::Critic, 1),
                ] {
                    linear(
                        &mut out,
                        &format!("{net}.fc1"),
                        *obs_len,
                        *hidden,
                        hidden_gain,
                        group,
                    );
                    linear(
                        &mut out,
                        &format!("{net}.fc2"),
                        *hidden,
                        *hidden,
                        hidden_gain,
                        group,
                    );
                    linear(
                        &mut out,
                        &format!("{net}.head"),
                        *hidden,
                        out_dim,
                        1.0,
                        group,
                    );
                }
            }
            ModelSpec::Impala {
                height,
                width,
                channels,
                depths,
                hidden,
                num_actions,
            } => {
                let group = ParamGroup::Shared;
                let mut cin = *channels;
                for (s, &c) in depths.iter().enumerate() {
                    // Convs keep PyTorch's default init (the paper does not re-init them).
                    conv(&mut out, &format!("trunk.seq{s}.conv"), cin, c);
                    for b in 0..2 {
                        conv(&mut out, &format!("trunk.seq{s}.res{b}.conv0"), c, c);
                        conv(&mut out, &format!("trunk.seq{s}.res{b}.conv1"), c, c);
                    }
                    cin = c;
                }
                let (h, w) = crate::impala::trunk_out_hw(*height, *width, depths.len());
                let flat = cin * h * w;
                // Linear layers: orthogonal with gain sqrt(2), biases 0 (the paper's heads).
                let gain = 2f64.sqrt();
                linear(&mut out, "trunk.fc", flat, *hidden, gain, group);
                linear(&mut out, "actor_head", *hidden, *num_actions, gain, group);
                linear(&mut out, "critic_head", *hidden, 1, gain, group);
            }
        }
        out.sort_by(|a, b| a.name.cmp(&b.name));
        out
    }

    /// Total number of scalar parameters.
    pub fn num_params(&self) -> usize {
        self.params()
            .iter()
            .map(|p| p.shape.iter().product::<usize>())
            .sum()
    }
}

fn linear(
    out: &mut Vec<ParamSpec>,
    name: &str,
    din: usize,
    dout: usize,
    gain: f64,
    group: ParamGroup,
) {
    out.push(ParamSpec {
        name: format!("{name}.weight"),
        shape: vec![dout, din],
        init: Init::Orthogonal { gain },
        group,
    });
    out.push(ParamSpec {
        name: format!("{name}.bias"),
        shape: vec![dout],
        init: Init::Zeros,
        group,
    });
}

fn conv(out: &mut Vec<ParamSpec>, name: &str, cin: usize, cout: usize) {
    let fan_in = cin * 3 * 3;
    let group = ParamGroup::Shared;
    out.push(ParamSpec {
        name: format!("{name}.weight"),
        shape: vec![cout, cin, 3, 3],
        init: Init::TorchDefault { fan_in },
        group,
    });
    out.push(ParamSpec {
        name: format!("{name}.bias"),
        shape: vec![cout],
        init: Init::TorchDefault { fan_in },
        group,
    });
}
