//! One libenv vector env (`libenv_env*`) with its caller-owned buffers, behind a safe API.
//!
//! Rules this type enforces (docs/PROCGEN.md section 1): buffers are allocated once and stay
//! at fixed addresses from `set_buffers` until `close`; the handle is used by one thread at a
//! time (`Send`, not `Sync`); actions are range-checked before libenv sees them (it does no
//! checking: `move = a % 9`); nothing is read between `act` and `observe`.

use std::ffi::{CStr, c_char, c_void};
use std::ptr::NonNull;

use super::ProcgenError;
use super::buffer::FixedBuffer;
use super::ffi::{self, LibenvBuffers, LibenvTensortype};
use super::library::{ProcgenLibrary, to_c_int};
use super::options::{NUM_ACTIONS, ProcgenOptions};
use super::state::parse_state_header;
use crate::EnvError;

/// Height, width and channels of one observation.
pub const OBS_SHAPE: [usize; 3] = [64, 64, 3];
/// Bytes of one observation.
pub const OBS_BYTES: usize = 64 * 64 * 3;
/// The buffer procgen's Python wrapper gives `get_state` (`MAX_STATE_SIZE`).
const MAX_STATE_BYTES: usize = 1 << 20;
/// The action libenv treats as "reset this env now".
const FORCE_RESET_ACTION: i32 = -1;

/// A live libenv handle holding `num_envs` games.
pub struct LibenvHandle {
    library: &'static ProcgenLibrary,
    raw: NonNull<c_void>,
    options: ProcgenOptions,
    timeout: u32,
    observations: FixedBuffer<u8>,
    rewards: FixedBuffer<f32>,
    first: FixedBuffer<u8>,
    actions: FixedBuffer<i32>,
    prev_level_seed: FixedBuffer<i32>,
    prev_level_complete: FixedBuffer<u8>,
    level_seed: FixedBuffer<i32>,
}

// SAFETY: libenv allows a handle to be driven from any thread as long as calls on it never
// overlap (gym3's libenv.h contract; checked with two handles on two threads in
// docs/PROCGEN.md). `&mut self` on every call that enters libenv gives exactly that, and the
// type is not `Sync`, so no two threads can reach the same handle at once.
unsafe impl Send for LibenvHandle {}

impl LibenvHandle {
    /// Creates the games, resets them and renders their first frames. Validates `options`
    /// first; the process-wide library is found and loaded on first use.
    pub fn new(options: ProcgenOptions) -> Result<LibenvHandle, ProcgenError> {
        // Validate before the (possibly slow) library discovery, so bad options fail fast.
        options.validate()?;
        LibenvHandle::with_library(ProcgenLibrary::get()?, options)
    }

    /// As [`LibenvHandle::new`] with an explicitly loaded library.
    pub fn with_library(
        library: &'static ProcgenLibrary,
        options: ProcgenOptions,
    ) -> Result<LibenvHandle, ProcgenError> {
        options.validate()?;
        let num = options.num_envs;
        let mut encoded = options.encode(&library.location.resource_root);
        let raw = {
            let _one_make_at_a_time = library.make_lock.lock().unwrap_or_else(|p| p.into_inner());
            let libenv_options = encoded.as_libenv();
            // SAFETY: every option name, dtype and value has been validated against the set
            // libenv accepts (options.rs), so libenv_make will not exit; the option array and
            // its values (owned by `encoded`) outlive the call, which copies them.
            unsafe { (library.make)(to_c_int(num), libenv_options) }
        };
        let raw = NonNull::new(raw).ok_or(ProcgenError::MakeFailed { game: options.game })?;
        // From here on, `handle`'s Drop closes `raw` on every early return.
        let mut handle = LibenvHandle {
            library,
            raw,
            timeout: 0,
            observations: FixedBuffer::filled(0, num * OBS_BYTES),
            rewards: FixedBuffer::filled(0.0, num),
            first: FixedBuffer::filled(0, num),
            actions: FixedBuffer::filled(0, num),
            prev_level_seed: FixedBuffer::filled(0, num),
            prev_level_complete: FixedBuffer::filled(0, num),
            level_seed: FixedBuffer::filled(0, num),
            options,
        };
        handle.check_spaces()?;
        handle.attach_buffers();
        handle.timeout = handle.read_state_header(0)?.timeout;
        Ok(handle)
    }

    /// Confirms libenv describes the spaces this wrapper's buffers are laid out for.
    fn check_spaces(&self) -> Result<(), ProcgenError> {
        let observation = self.tensortypes(ffi::LIBENV_SPACE_OBSERVATION);
        expect_space(
            "observation",
            &observation,
            &[("rgb", ffi::LIBENV_DTYPE_UINT8, &[64, 64, 3])],
        )?;
        let action = self.tensortypes(ffi::LIBENV_SPACE_ACTION);
        expect_space(
            "action",
            &action,
            &[("action", ffi::LIBENV_DTYPE_INT32, &[])],
        )?;
        let high = action.first().map(|t| {
            // SAFETY: libenv fills `high` of an INT32 tensor as `int32`.
            unsafe { t.high.int32 }
        });
        if high != Some(NUM_ACTIONS as i32 - 1)
            || action[0].scalar_type != ffi::LIBENV_SCALAR_TYPE_DISCRETE
        {
            return Err(ProcgenError::UnexpectedSpace {
                space: "action",
                detail: format!(
                    "expected discrete 0..={}, got high {high:?}",
                    NUM_ACTIONS - 1
                ),
            });
        }
        let info = self.tensortypes(ffi::LIBENV_SPACE_INFO);
        expect_space(
            "info",
            &info,
            &[
                ("prev_level_seed", ffi::LIBENV_DTYPE_INT32, &[]),
                ("prev_level_complete", ffi::LIBENV_DTYPE_UINT8, &[]),
                ("level_seed", ffi::LIBENV_DTYPE_INT32, &[]),
            ],
        )
    }

    fn tensortypes(&self, space: i32) -> Vec<LibenvTensortype> {
        // SAFETY: `raw` is a live handle; with a null `out` libenv only returns the count.
        let count = unsafe {
            (self.library.get_tensortypes)(self.raw.as_ptr(), space, std::ptr::null_mut())
        };
        let mut types = Vec::with_capacity(count.max(0) as usize);
        // SAFETY: `types` has room for `count` tensortypes, which libenv writes, then we
        // mark them initialised.
        unsafe {
            (self.library.get_tensortypes)(self.raw.as_ptr(), space, types.as_mut_ptr());
            types.set_len(count.max(0) as usize);
        }
        types
    }

    /// Hands libenv the buffer addresses; this resets every game and renders its first frame.
    fn attach_buffers(&mut self) {
        let num = self.options.num_envs;
        let obs_base = self.observations.as_ptr();
        // SAFETY (pointer arithmetic): slot e's frame starts e * OBS_BYTES into a buffer of
        // num * OBS_BYTES bytes.
        let mut ob: Vec<*mut c_void> = (0..num)
            .map(|e| unsafe { obs_base.add(e * OBS_BYTES) }.cast())
            .collect();
        // Info spaces in the order libenv reported them (checked in `check_spaces`), each
        // a [num] array: pointer for (space s, env e) at s * num + e.
        let mut info: Vec<*mut c_void> = Vec::with_capacity(3 * num);
        let info_arrays: [(*mut u8, usize); 3] = [
            (self.prev_level_seed.as_ptr().cast(), size_of::<i32>()),
            (self.prev_level_complete.as_ptr(), size_of::<u8>()),
            (self.level_seed.as_ptr().cast(), size_of::<i32>()),
        ];
        for (base, element_bytes) in info_arrays {
            // SAFETY: element e of a [num] array of `element_bytes`-byte scalars.
            info.extend((0..num).map(|e| unsafe { base.add(e * element_bytes) }.cast::<c_void>()));
        }
        let actions_base = self.actions.as_ptr();
        // SAFETY: element e of the [num] i32 action array.
        let mut ac: Vec<*mut c_void> = (0..num)
            .map(|e| unsafe { actions_base.add(e) }.cast())
            .collect();
        let mut buffers = LibenvBuffers {
            ob: ob.as_mut_ptr(),
            rew: self.rewards.as_ptr(),
            first: self.first.as_ptr(),
            info: info.as_mut_ptr(),
            ac: ac.as_mut_ptr(),
        };
        // SAFETY: every pointer addresses a FixedBuffer owned by `self` that stays at its
        // address until Drop closes the handle; libenv copies the pointer arrays themselves
        // during the call (vecgame.cpp convert_bufs), so `ob`/`info`/`ac` may go after it.
        // `observe` then waits for worker threads (if any) to finish the initial reset.
        unsafe {
            (self.library.set_buffers)(self.raw.as_ptr(), &mut buffers);
            (self.library.observe)(self.raw.as_ptr());
        }
    }

    fn read_state_header(
        &self,
        env_index: usize,
    ) -> Result<super::state::StateHeader, ProcgenError> {
        let mut state = vec![0u8; MAX_STATE_BYTES];
        // SAFETY: `env_index < num_envs`, the buffer has MAX_STATE_BYTES bytes (what
        // procgen's own Python wrapper allots, enough for every game), and libenv is idle.
        let written = unsafe {
            (self.library.get_state)(
                self.raw.as_ptr(),
                to_c_int(env_index),
                state.as_mut_ptr().cast::<c_char>(),
                to_c_int(MAX_STATE_BYTES),
            )
        };
        let written = usize::try_from(written).unwrap_or(0).min(MAX_STATE_BYTES);
        parse_state_header(&state[..written], self.options.game.name())
    }

    /// Steps every slot with one action each; nothing moves unless all are in `0..15`.
    pub fn step(&mut self, actions: &[u8]) -> Result<(), EnvError> {
        let num = self.options.num_envs;
        if actions.len() != num {
            return Err(EnvError::WrongActionCount {
                expected: num,
                got: actions.len(),
            });
        }
        if let Some((env_index, &action)) = actions
            .iter()
            .enumerate()
            .find(|(_, a)| usize::from(**a) >= NUM_ACTIONS)
        {
            return Err(EnvError::ActionOutOfRange {
                env_index,
                action,
                num_actions: NUM_ACTIONS,
            });
        }
        for (slot, &action) in self.actions.as_mut_slice().iter_mut().zip(actions) {
            *slot = i32::from(action);
        }
        self.act_and_observe();
        Ok(())
    }

    /// Ends every slot's episode and starts a new level in each (libenv's action -1). The
    /// games take one default-action step first, so rewards after this are not meaningful.
    pub fn force_reset(&mut self) {
        self.actions.as_mut_slice().fill(FORCE_RESET_ACTION);
        self.act_and_observe();
    }

    fn act_and_observe(&mut self) {
        // SAFETY: the handle is live, every action is in 0..15 or -1 (the two kinds libenv
        // handles correctly), and `&mut self` guarantees no Rust slice of the buffers is
        // alive while libenv (or its workers, until `observe` returns) writes them.
        unsafe {
            (self.library.act)(self.raw.as_ptr());
            (self.library.observe)(self.raw.as_ptr());
        }
    }

    pub fn options(&self) -> &ProcgenOptions {
        &self.options
    }

    pub fn num_envs(&self) -> usize {
        self.options.num_envs
    }

    /// Episode step limit of this game and mode, read from the game's own state.
    pub fn timeout(&self) -> u32 {
        self.timeout
    }

    /// `num_envs` frames of 64x64x3 u8, row-major H, W, RGB.
    pub fn observations(&self) -> &[u8] {
        self.observations.as_slice()
    }

    /// Reward of the last step per slot.
    pub fn rewards(&self) -> &[f32] {
        self.rewards.as_slice()
    }

    /// 1 where the last step ended the episode (the frame is then the next episode's first).
    pub fn first(&self) -> &[u8] {
        self.first.as_slice()
    }

    /// Seed of the level the last step was played on.
    pub fn prev_level_seeds(&self) -> &[i32] {
        self.prev_level_seed.as_slice()
    }

    /// 1 where the episode that just ended was solved.
    pub fn prev_level_complete(&self) -> &[u8] {
        self.prev_level_complete.as_slice()
    }

    /// Seed of the level each slot is playing now.
    pub fn level_seeds(&self) -> &[i32] {
        self.level_seed.as_slice()
    }
}

impl Drop for LibenvHandle {
    fn drop(&mut self) {
        // SAFETY: `raw` is live and closed exactly once; libenv_close waits for its worker
        // threads before freeing the games, and our buffers are freed only after this
        // returns (fields drop after `drop`).
        unsafe { (self.library.close)(self.raw.as_ptr()) }
    }
}

/// Checks that `types` are exactly `expected` (name, dtype, shape), in order.
fn expect_space(
    space: &'static str,
    types: &[LibenvTensortype],
    expected: &[(&str, i32, &[i32])],
) -> Result<(), ProcgenError> {
    let describe = |t: &LibenvTensortype| {
        // SAFETY: libenv NUL-terminates names within LIBENV_MAX_NAME_LEN (strcpy of short
        // literals); the array is 128 bytes, so reading stops inside it.
        let name = unsafe { CStr::from_ptr(t.name.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        let ndim = (t.ndim.max(0) as usize).min(ffi::LIBENV_MAX_NDIM);
        (name, t.dtype, t.shape[..ndim].to_vec())
    };
    let got: Vec<_> = types.iter().map(describe).collect();
    let want: Vec<_> = expected
        .iter()
        .map(|(n, d, s)| (n.to_string(), *d, s.to_vec()))
        .collect();
    if got != want {
        return Err(ProcgenError::UnexpectedSpace {
            space,
            detail: format!("expected {want:?}, got {got:?}"),
        });
    }
    Ok(())
}
