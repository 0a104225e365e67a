//! Finds the installed `libenv.so` and its asset folder. It must be opened at its installed
//! path: its RPATH (`$ORIGIN/../../../procgen_mirror.libs`) finds the bundled Qt relative to
//! the path that was opened, so a copy or a symlink elsewhere fails to load.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::ProcgenError;

/// Names the library file directly (`.../procgen/data/prebuilt/libenv.so`).
pub const LIB_ENV_VAR: &str = "HEADSTART_PROCGEN_LIB";
/// The Python interpreter whose procgen package is used when `HEADSTART_PROCGEN_LIB` is unset.
pub const PYTHON_ENV_VAR: &str = "HEADSTART_PYTHON";

/// Where libenv and the assets it reads live.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LibraryLocation {
    /// `.../procgen/data/prebuilt/libenv.so`.
    pub library: PathBuf,
    /// `.../procgen/data/assets/`; passed as libenv's `resource_root`, a plain string prefix,
    /// so it must end in `/`.
    pub resource_root: String,
}

impl LibraryLocation {
    /// The layout of an installed procgen package: `<package>/data/{prebuilt/libenv.so,assets/}`.
    pub fn from_package_dir(package_dir: &Path) -> Result<LibraryLocation, ProcgenError> {
        LibraryLocation::from_library_path(
            &package_dir.join("data").join("prebuilt").join("libenv.so"),
        )
    }

    /// From a path to `libenv.so` inside an installed procgen package; the assets are
    /// its sibling folder `../assets/`.
    pub fn from_library_path(library: &Path) -> Result<LibraryLocation, ProcgenError> {
        if !library.is_file() {
            return Err(ProcgenError::NotInstalled {
                detail: format!("{} does not exist", library.display()),
            });
        }
        // Resolve symlinks: the RPATH's $ORIGIN is taken from the path that is opened.
        let library =
            &std::fs::canonicalize(library).map_err(|error| ProcgenError::NotInstalled {
                detail: format!("cannot resolve {}: {error}", library.display()),
            })?;
        let assets = library
            .parent()
            .and_then(Path::parent)
            .map(|data_dir| data_dir.join("assets"))
            .filter(|assets| assets.is_dir())
            .ok_or_else(|| ProcgenError::NotInstalled {
                detail: format!(
                    "{} is not inside an installed procgen package (no ../assets/ folder beside \
                     its directory; expected .../procgen/data/prebuilt/libenv.so)",
                    library.display()
                ),
            })?;
        let mut resource_root =
            assets
                .to_str()
                .map(str::to_owned)
                .ok_or_else(|| ProcgenError::NotInstalled {
                    detail: format!("asset path {} is not UTF-8", assets.display()),
                })?;
        resource_root.push('/');
        Ok(LibraryLocation {
            library: library.to_path_buf(),
            resource_root,
        })
    }

    /// `HEADSTART_PROCGEN_LIB` if set, otherwise the procgen package of the Python named by
    /// `HEADSTART_PYTHON` (default: the workspace's `.venv/bin/python`).
    pub fn discover() -> Result<LibraryLocation, ProcgenError> {
        if let Some(library) = std::env::var_os(LIB_ENV_VAR).filter(|value| !value.is_empty()) {
            return LibraryLocation::from_library_path(Path::new(&library));
        }
        let package_dir = procgen_package_dir(&python_interpreter())?;
        LibraryLocation::from_package_dir(&package_dir)
    }
}

/// The interpreter named by `HEADSTART_PYTHON`, else `<workspace root>/.venv/bin/python`.
pub fn python_interpreter() -> PathBuf {
    match std::env::var_os(PYTHON_ENV_VAR).filter(|value| !value.is_empty()) {
        Some(python) => PathBuf::from(python),
        None => Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(".venv")
            .join("bin")
            .join("python"),
    }
}

/// Asks `python` where the procgen package is, without importing it (importing pulls in
/// gym and prints deprecation noise; `find_spec` only locates it).
pub fn procgen_package_dir(python: &Path) -> Result<PathBuf, ProcgenError> {
    let script = "import importlib.util, os\n\
                  spec = importlib.util.find_spec('procgen')\n\
                  print(os.path.dirname(spec.origin) if spec and spec.origin else '')";
    let output = Command::new(python)
        .args(["-c", script])
        .output()
        .map_err(|error| ProcgenError::NotInstalled {
            detail: format!(
                "cannot run the Python interpreter {} ({error}; set {PYTHON_ENV_VAR} to choose another)",
                python.display()
            ),
        })?;
    if !output.status.success() {
        return Err(ProcgenError::NotInstalled {
            detail: format!(
                "{} failed to look up procgen: {}",
                python.display(),
                String::from_utf8_lossy(&output.stderr).trim()
            ),
        });
    }
    let dir = String::from_utf8_lossy(&output.stdout).trim().to_owned();
    if dir.is_empty() {
        return Err(ProcgenError::NotInstalled {
            detail: format!(
                "the procgen package is not installed for {}",
                python.display()
            ),
        });
    }
    Ok(PathBuf::from(dir))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_library_path_outside_a_procgen_package_is_a_clear_error() {
        let error = LibraryLocation::from_library_path(Path::new("/nonexistent/libenv.so"))
            .unwrap_err()
            .to_string();
        assert!(error.contains("scripts/setup.sh"), "{error}");
        // A real file that is not inside a procgen package.
        let error = LibraryLocation::from_library_path(Path::new("/etc/hostname"))
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("/etc/hostname") && error.contains("procgen/data/prebuilt/libenv.so"),
            "{error}"
        );
    }

    #[test]
    fn a_missing_interpreter_is_a_clear_error() {
        let error = procgen_package_dir(Path::new("/nonexistent/python"))
            .unwrap_err()
            .to_string();
        assert!(error.contains("/nonexistent/python"), "{error}");
        assert!(error.contains("scripts/setup.sh"), "{error}");
    }
}
