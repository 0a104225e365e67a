//! The process-wide libenv: loaded once, never unloaded. libenv keeps its decoded assets
//! (~340 MiB) in globals that live until exit and runs worker threads out of its own code,
//! so `dlclose` would leave dangling code and data; the `Library` is therefore leaked.

use std::ffi::c_int;
use std::path::Path;
use std::sync::Mutex;

use libloading::os::unix::{Library, RTLD_LOCAL, RTLD_NOW};

use super::ProcgenError;
use super::ffi;
use super::locate::LibraryLocation;

/// The loaded library's entry points. Obtain it with [`ProcgenLibrary::get`].
pub struct ProcgenLibrary {
    pub(crate) location: LibraryLocation,
    pub(crate) make: ffi::MakeFn,
    pub(crate) get_tensortypes: ffi::GetTensortypesFn,
    pub(crate) set_buffers: ffi::SetBuffersFn,
    pub(crate) observe: ffi::HandleFn,
    pub(crate) act: ffi::HandleFn,
    pub(crate) close: ffi::HandleFn,
    pub(crate) get_state: ffi::GetStateFn,
    /// Held around `libenv_make`: the first make runs libenv's one-time global init (asset
    /// decode) and we keep every make strictly one at a time rather than rely on that being
    /// the only shared state it touches.
    pub(crate) make_lock: Mutex<()>,
}

static LOADED: Mutex<Option<&'static ProcgenLibrary>> = Mutex::new(None);

impl ProcgenLibrary {
    /// The library found by [`LibraryLocation::discover`], loaded on first use.
    pub fn get() -> Result<&'static ProcgenLibrary, ProcgenError> {
        if let Some(library) = *lock_loaded() {
            return Ok(library);
        }
        ProcgenLibrary::load(LibraryLocation::discover()?)
    }

    /// Loads libenv from `location` (once per process; a second call with the same path
    /// returns the loaded library, a different path is an error).
    pub fn load(location: LibraryLocation) -> Result<&'static ProcgenLibrary, ProcgenError> {
        let mut loaded = lock_loaded();
        if let Some(library) = *loaded {
            if library.location.library == location.library {
                return Ok(library);
            }
            return Err(ProcgenError::AlreadyLoaded {
                loaded: library.location.library.clone(),
                requested: location.library,
            });
        }
        let library = Box::leak(Box::new(open(location)?));
        *loaded = Some(library);
        Ok(library)
    }

    /// Where it was loaded from.
    pub fn location(&self) -> &LibraryLocation {
        &self.location
    }
}

fn lock_loaded() -> std::sync::MutexGuard<'static, Option<&'static ProcgenLibrary>> {
    // The guarded value is a plain pointer written once; a panic elsewhere cannot leave it
    // half-written, so a poisoned lock is still usable.
    LOADED
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn open(location: LibraryLocation) -> Result<ProcgenLibrary, ProcgenError> {
    let path = location.library.clone();
    // SAFETY: loading runs the library's static initialisers. libenv.so's are the C++
    // runtime's and Qt's ordinary global constructors, which have no preconditions on us.
    // RTLD_LOCAL keeps its ~400 exported libstdc++ symbols out of the global namespace.
    let library =
        unsafe { Library::open(Some(&path), RTLD_NOW | RTLD_LOCAL) }.map_err(|source| {
            ProcgenError::Load {
                path: path.clone(),
                source,
            }
        })?;
    let version: ffi::VersionFn = symbol(&library, &path, "libenv_version")?;
    // SAFETY: `libenv_version` takes no arguments and returns an int (libenv.h).
    let found = unsafe { version() };
    if found != ffi::LIBENV_VERSION {
        return Err(ProcgenError::WrongAbiVersion {
            path,
            found,
            expected: ffi::LIBENV_VERSION,
        });
    }
    let loaded = ProcgenLibrary {
        make: symbol(&library, &path, "libenv_make")?,
        get_tensortypes: symbol(&library, &path, "libenv_get_tensortypes")?,
        set_buffers: symbol(&library, &path, "libenv_set_buffers")?,
        observe: symbol(&library, &path, "libenv_observe")?,
        act: symbol(&library, &path, "libenv_act")?,
        close: symbol(&library, &path, "libenv_close")?,
        get_state: symbol(&library, &path, "get_state")?,
        location,
        make_lock: Mutex::new(()),
    };
    // Never unloaded (see the module docs): the fn pointers above stay valid for the life
    // of the process because the mapping is never removed.
    std::mem::forget(library);
    Ok(loaded)
}

/// Looks up `name` as a function pointer of type `F`.
fn symbol<F: Copy>(library: &Library, path: &Path, name: &'static str) -> Result<F, ProcgenError> {
    let mut c_name = name.as_bytes().to_vec();
    c_name.push(0);
    // SAFETY: every `F` this is called with is the exact C signature of `name` from libenv.h
    // (see ffi.rs); the pointer is copied out and outlives the `Symbol` only because the
    // library is never unloaded.
    unsafe { library.get::<F>(&c_name) }
        .map(|symbol| *symbol)
        .map_err(|source| ProcgenError::MissingSymbol {
            path: path.to_path_buf(),
            symbol: name,
            source,
        })
}

/// `c_int` conversion for sizes already validated to fit.
pub(crate) fn to_c_int(value: usize) -> c_int {
    c_int::try_from(value).expect("sizes are validated to fit in a C int before any libenv call")
}
