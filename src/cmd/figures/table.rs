//! The paper's figures: for each, the configs it compares with their legend labels, what
//! its y axis shows, the threshold its text quotes and the top of its axis.

/// What a figure's y axis shows, per seed and frame count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// `return_mean100`: the full-window training return (rows before the window is full
    /// have none).
    Return,
    /// `levels_solved`: distinct training levels with a positive-return episode so far (the
    /// paper's "levels solved at least once"; every row has one).
    LevelsSolved,
}

impl Metric {
    /// The `metrics.jsonl` column it reads.
    pub fn column(self) -> &'static str {
        match self {
            Metric::Return => "return_mean100",
            Metric::LevelsSolved => "levels_solved",
        }
    }

    pub fn axis_label(self) -> &'static str {
        match self {
            Metric::Return => "return, last 100 episodes (mean +- std over seeds)",
            Metric::LevelsSolved => "training levels solved at least once (mean +- std over seeds)",
        }
    }
}

/// One of the paper's figures: which configs it compares, the threshold its text quotes.
pub struct Figure {
    pub name: &'static str,
    pub title: &'static str,
    /// (config name, legend label).
    pub lines: &'static [(&'static str, &'static str)],
    /// The return the paper's text times ("return 0.8 after ~0.6M frames").
    pub threshold: f64,
    /// Top of the y axis: a MiniGrid return is at most 1, a Procgen Ninja return 10.
    pub y_max: f64,
    pub metric: Metric,
}

/// The paper's figures, in its order (MiniGrid, then Procgen).
pub const FIGURES: &[Figure] = &[
    Figure {
        name: "ppo-only",
        title: "PPO without demonstrations",
        lines: &[
            ("ppo-o1dlhb", "O1Dlhb"),
            ("ppo-o2dlh", "O2Dlh"),
            ("ppo-mn7s8", "MN7S8"),
            ("ppo-mn12s10", "MN12S10"),
        ],
        threshold: 0.5,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "pretrain3k-o1dlhb",
        title: "O1Dlhb: 3k BC steps, then PPO",
        lines: &[
            ("pretrain3k-o1dlhb-90", "90% buffer"),
            ("pretrain3k-o1dlhb-60", "60% buffer"),
            ("pretrain3k-o1dlhb-10", "10% buffer"),
            ("ppo-o1dlhb", "PPO only"),
        ],
        threshold: 0.8,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "pretrain3k-mn12s10",
        title: "MN12S10: 3k BC steps, then PPO",
        lines: &[
            ("pretrain3k-mn12s10-90", "90% buffer"),
            ("pretrain3k-mn12s10-60", "60% buffer"),
            ("pretrain3k-mn12s10-10", "10% buffer"),
            ("ppo-mn12s10", "PPO only"),
        ],
        threshold: 0.5,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "pretrain10k-o1dlhb",
        title: "O1Dlhb: 10k BC steps, then PPO",
        lines: &[
            ("pretrain10k-o1dlhb-90", "90% buffer"),
            ("pretrain10k-o1dlhb-60", "60% buffer"),
            ("pretrain10k-o1dlhb-10", "10% buffer"),
            ("ppo-o1dlhb", "PPO only"),
        ],
        threshold: 0.8,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "pretrain10k-mn12s10",
        title: "MN12S10: 10k BC steps, then PPO",
        lines: &[
            ("pretrain10k-mn12s10-90", "90% buffer"),
            ("pretrain10k-mn12s10-60", "60% buffer"),
            ("pretrain10k-mn12s10-10", "10% buffer"),
            ("ppo-mn12s10", "PPO only"),
        ],
        threshold: 0.5,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "pretrain-mn12s10-tmax480",
        title: "MN12S10 10% buffer: 10k BC steps, t_max 480 vs default",
        lines: &[
            ("pretrain10k-mn12s10-10-tmax480", "t_max 480"),
            ("pretrain10k-mn12s10-10", "default t_max"),
        ],
        threshold: 0.5,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "concurrent-o1dlhb",
        title: "O1Dlhb: concurrent IL (BC beside PPO)",
        lines: &[
            ("concurrent-o1dlhb-90", "90% buffer"),
            ("concurrent-o1dlhb-60", "60% buffer"),
            ("concurrent-o1dlhb-10", "10% buffer"),
            ("ppo-o1dlhb", "PPO only"),
        ],
        threshold: 0.8,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "concurrent-mn12s10",
        title: "MN12S10: concurrent IL (BC beside PPO)",
        lines: &[
            ("concurrent-mn12s10-90", "90% buffer"),
            ("concurrent-mn12s10-60", "60% buffer"),
            ("concurrent-mn12s10-10", "10% buffer"),
            ("ppo-mn12s10", "PPO only"),
        ],
        threshold: 0.5,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "both-o1dlhb",
        title: "O1Dlhb: 3k BC steps, then PPO with concurrent IL",
        lines: &[
            ("both-o1dlhb-90", "90% buffer"),
            ("both-o1dlhb-60", "60% buffer"),
            ("both-o1dlhb-10", "10% buffer"),
            ("ppo-o1dlhb", "PPO only"),
        ],
        threshold: 0.8,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "both-mn12s10",
        title: "MN12S10: 3k BC steps, then PPO with concurrent IL",
        lines: &[
            ("both-mn12s10-90", "90% buffer"),
            ("both-mn12s10-60", "60% buffer"),
            ("both-mn12s10-10", "10% buffer"),
            ("ppo-mn12s10", "PPO only"),
        ],
        threshold: 0.5,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "lowdata-pretrain-o1dlhb",
        title: "O1Dlhb: pre-training on 1-20 trajectories",
        lines: &[
            ("lowdata-pretrain-o1dlhb-90-1traj", "90%, 1 level"),
            ("lowdata-pretrain-o1dlhb-90-2traj", "90%, 2 levels"),
            ("lowdata-pretrain-o1dlhb-90-5traj", "90%, 5 levels"),
            ("lowdata-pretrain-o1dlhb-90-10traj", "90%, 10 levels"),
            ("lowdata-pretrain-o1dlhb-90-20traj", "90%, 20 levels"),
            ("lowdata-pretrain-o1dlhb-10-5traj", "10%, 5 levels"),
            ("lowdata-pretrain-o1dlhb-10-20traj", "10%, 20 levels"),
            (
                "lowdata-pretrain-o1dlhb-90-5traj-doorrow4",
                "90%, 5 levels, one with a bottom-row door",
            ),
        ],
        threshold: 0.8,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "lowdata-pretrain-mn12s10",
        title: "MN12S10: pre-training on 2-20 trajectories",
        lines: &[
            ("lowdata-pretrain-mn12s10-90-2traj", "90%, 2 levels"),
            ("lowdata-pretrain-mn12s10-90-5traj", "90%, 5 levels"),
            ("lowdata-pretrain-mn12s10-90-10traj", "90%, 10 levels"),
            ("lowdata-pretrain-mn12s10-90-20traj", "90%, 20 levels"),
            ("lowdata-pretrain-mn12s10-60-5traj", "60%, 5 levels"),
            ("lowdata-pretrain-mn12s10-10-5traj", "10%, 5 levels"),
            ("lowdata-pretrain-mn12s10-10-20traj", "10%, 20 levels"),
        ],
        threshold: 0.5,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "lowdata-pretrain-mn7s8",
        title: "MN7S8 90%: pre-training on 2-20 trajectories",
        lines: &[
            ("lowdata-pretrain-mn7s8-90-2traj", "2 levels"),
            ("lowdata-pretrain-mn7s8-90-5traj", "5 levels"),
            ("lowdata-pretrain-mn7s8-90-10traj", "10 levels"),
            ("lowdata-pretrain-mn7s8-90-20traj", "20 levels"),
            ("ppo-mn7s8", "PPO only"),
        ],
        threshold: 0.5,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "lowdata-pretrain-o2dlh",
        title: "O2Dlh 90%: pre-training on 2-20 trajectories",
        lines: &[
            ("lowdata-pretrain-o2dlh-90-2traj", "2 levels"),
            ("lowdata-pretrain-o2dlh-90-5traj", "5 levels"),
            ("lowdata-pretrain-o2dlh-90-10traj", "10 levels"),
            ("lowdata-pretrain-o2dlh-90-20traj", "20 levels"),
            ("ppo-o2dlh", "PPO only"),
        ],
        threshold: 0.8,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "lowdata-concurrent-filled",
        title: "Concurrent IL on 1-2 trajectories: table filled vs almost empty",
        lines: &[
            (
                "lowdata-concurrent-o1dlhb-10-1traj-filled",
                "O1Dlhb 10% 1 traj, filled",
            ),
            (
                "lowdata-concurrent-o1dlhb-10-1traj-almostempty",
                "O1Dlhb 10% 1 traj, almost empty",
            ),
            (
                "lowdata-concurrent-mn12s10-10-2traj-filled",
                "MN12S10 10% 2 traj, filled",
            ),
            (
                "lowdata-concurrent-mn12s10-10-2traj-almostempty",
                "MN12S10 10% 2 traj, almost empty",
            ),
            (
                "lowdata-concurrent-mn12s10-90-2traj-filled",
                "MN12S10 90% 2 traj, filled",
            ),
            (
                "lowdata-concurrent-mn12s10-90-2traj-almostempty",
                "MN12S10 90% 2 traj, almost empty",
            ),
        ],
        threshold: 0.5,
        y_max: 1.0,
        metric: Metric::Return,
    },
    Figure {
        name: "buffer1ep-ninja",
        title: "Ninja, 200 levels: concurrent IL with Buffer_1ep_random vs PPO",
        lines: &[
            ("buffer1ep-random-ninja", "PPO + IL, Buffer_1ep_random"),
            ("ppo-ninja", "PPO only"),
        ],
        threshold: 5.0,
        y_max: 10.0,
        metric: Metric::Return,
    },
    Figure {
        name: "buffer1ep-ninja-levels",
        title: "Ninja, 200 levels: levels solved at least once",
        lines: &[
            ("buffer1ep-random-ninja", "PPO + IL, Buffer_1ep_random"),
            ("ppo-ninja", "PPO only"),
        ],
        // The paper's PPO at 25M frames (Buffer_1ep: 192).
        threshold: 150.0,
        y_max: 200.0,
        metric: Metric::LevelsSolved,
    },
];
