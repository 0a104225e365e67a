//! [`Core`]: a batch of MiniGrid envs behind both Python classes (`MiniGridEnv` is a batch of
//! one without auto-reset; `VectorEnv` auto-resets in gymnasium's `NEXT_STEP` mode).

use headstart_envs::EnvError;
use headstart_envs::minigrid::{Action, ActionOrder, MiniGridEnv, RngKind, Task};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::actions::{decode_batch, decode_one};
use crate::buffers::{OutputPtrs, Outputs};
use crate::to_py_err;

#[pyclass(module = "headstart_envs._native")]
pub struct Core {
    envs: Vec<MiniGridEnv>,
    action_order: ActionOrder,
    /// `NEXT_STEP` auto-reset: a slot whose last step ended resets on its next `step`
    /// (ignoring that step's action) and reports reward 0, not terminated, not truncated.
    autoreset: bool,
    pending_reset: Vec<bool>,
    missions: Vec<String>,
    /// Scratch reused every step: the decoded actions, and which slots reset during it.
    actions: Vec<Action>,
    reset_slots: Vec<usize>,
    outputs: Outputs,
}

#[pymethods]
impl Core {
    /// `task`: any id `Task::from_id` takes; `rng`: "numpy" | "gym021"; `action_order`:
    /// "upstream" | "paper"; the five arrays: image uint8 (n,7,7,3), direction int64 (n,),
    /// reward float64 (n,), terminated and truncated bool (n,).
    #[new]
    #[pyo3(signature = (task, num_envs, rng, action_order, max_steps, autoreset, image, direction, reward, terminated, truncated))]
    #[allow(clippy::too_many_arguments)] // mirrors the Python constructor's keyword arguments
    fn new(
        task: &str,
        num_envs: usize,
        rng: &str,
        action_order: &str,
        max_steps: Option<u32>,
        autoreset: bool,
        image: &Bound<'_, PyAny>,
        direction: &Bound<'_, PyAny>,
        reward: &Bound<'_, PyAny>,
        terminated: &Bound<'_, PyAny>,
        truncated: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let mut task = Task::from_id(task).map_err(to_py_err)?;
        if let Some(max_steps) = max_steps {
            task = task.with_max_steps(max_steps).map_err(to_py_err)?;
        }
        let rng_kind: RngKind = rng.parse().map_err(to_py_err)?;
        let action_order: ActionOrder = action_order.parse().map_err(to_py_err)?;
        let outputs = Outputs::new([image, direction, reward, terminated, truncated], num_envs)?;
        let envs: Vec<MiniGridEnv> = (0..num_envs)
            .map(|_| MiniGridEnv::new(task, rng_kind, action_order))
            .collect();
        let missions = envs.iter().map(MiniGridEnv::mission).collect();
        Ok(Self {
            envs,
            action_order,
            autoreset,
            pending_reset: vec![false; num_envs],
            missions,
            actions: Vec::with_capacity(num_envs),
            reset_slots: Vec::with_capacity(num_envs),
            outputs,
        })
    }

    #[getter]
    fn max_steps(&self) -> u32 {
        self.envs[0].max_steps()
    }

    #[getter]
    fn gym_id(&self) -> &'static str {
        self.envs[0].task().info.gym_id
    }

    /// The missions of the current levels, one per env.
    fn missions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        PyTuple::new(py, self.missions.iter().map(String::as_str))
    }

    /// Resets every env: `Some(seed)` reseeds (`reset(seed=s)`, or gym 0.21's
    /// `seed(s); reset()`), `None` draws the next level of the env's stream.
    fn reset(&mut self, py: Python<'_>, seeds: Vec<Option<u64>>) -> PyResult<()> {
        if seeds.len() != self.envs.len() {
            return Err(PyValueError::new_err(format!(
                "expected {} seeds (one per env), got {}",
                self.envs.len(),
                seeds.len()
            )));
        }
        let out = self.outputs.pointers(self.envs.len());
        let envs = &mut self.envs;
        py.detach(move || reset_all(envs, &seeds, &out))
            .map_err(to_py_err)?;
        self.pending_reset.fill(false);
        for (mission, env) in self.missions.iter_mut().zip(&self.envs) {
            *mission = env.mission();
        }
        Ok(())
    }

    /// Steps every env with `actions` (integer array, shape (n,)); returns whether a
    /// mission changed (an auto-reset onto a level with another mission).
    fn step(&mut self, py: Python<'_>, actions: &Bound<'_, PyAny>) -> PyResult<bool> {
        decode_batch(
            actions,
            self.envs.len(),
            self.action_order,
            &mut self.actions,
        )?;
        self.step_decoded(py)
    }

    /// `step` for a batch of one, from a Python or numpy integer.
    fn step_one(&mut self, py: Python<'_>, action: &Bound<'_, PyAny>) -> PyResult<bool> {
        let action = decode_one(action, self.action_order)?;
        self.actions.clear();
        self.actions.push(action);
        self.step_decoded(py)
    }
}

impl Core {
    fn step_decoded(&mut self, py: Python<'_>) -> PyResult<bool> {
        let out = self.outputs.pointers(self.envs.len());
        let (envs, pending, actions, reset_slots) = (
            &mut self.envs,
            &mut self.pending_reset,
            &self.actions,
            &mut self.reset_slots,
        );
        let autoreset = self.autoreset;
        py.detach(move || step_all(envs, pending, actions, autoreset, &out, reset_slots))
            .map_err(to_py_err)?;
        let mut changed = false;
        for &slot in &self.reset_slots {
            let mission = self.envs[slot].mission();
            if mission != self.missions[slot] {
                self.missions[slot] = mission;
                changed = true;
            }
        }
        Ok(changed)
    }
}

fn reset_all(
    envs: &mut [MiniGridEnv],
    seeds: &[Option<u64>],
    out: &OutputPtrs,
) -> Result<(), EnvError> {
    for (index, (env, seed)) in envs.iter_mut().zip(seeds).enumerate() {
        match *seed {
            Some(seed) => env.reset(seed)?,
            None => env.reset_unseeded()?,
        }
        // SAFETY: one row per index, dropped before the next.
        let row = unsafe { out.row(index) };
        env.write_image(row.image);
        *row.direction = i64::from(env.agent_dir());
        *row.reward = 0.0;
        *row.terminated = false;
        *row.truncated = false;
    }
    Ok(())
}

fn step_all(
    envs: &mut [MiniGridEnv],
    pending_reset: &mut [bool],
    actions: &[Action],
    autoreset: bool,
    out: &OutputPtrs,
    reset_slots: &mut Vec<usize>,
) -> Result<(), EnvError> {
    reset_slots.clear();
    for (index, ((env, pending), &action)) in
        envs.iter_mut().zip(pending_reset).zip(actions).enumerate()
    {
        // SAFETY: one row per index, dropped before the next.
        let row = unsafe { out.row(index) };
        if *pending {
            env.reset_unseeded()?;
            *pending = false;
            reset_slots.push(index);
            *row.reward = 0.0;
            *row.terminated = false;
            *row.truncated = false;
        } else {
            let outcome = env.step_action(action);
            *row.reward = outcome.reward;
            *row.terminated = outcome.terminated;
            *row.truncated = outcome.truncated;
            *pending = autoreset && (outcome.terminated || outcome.truncated);
        }
        env.write_image(row.image);
        *row.direction = i64::from(env.agent_dir());
    }
    Ok(())
}
