//! Which device tensors live on: a name from the command line (`cpu`, `cuda`, `cuda:N`)
//! turned into a candle [`Device`], with an error that says why a GPU cannot be had.

use candle_core::Device;

use crate::PolicyError;

/// The device a `--device` name asks for: `cpu`, `cuda` (GPU 0) or `cuda:N`. A CUDA name
/// fails with [`PolicyError::CudaNotBuilt`] in a build without the `cuda` feature, and with
/// [`PolicyError::CudaUnavailable`] when the driver or the GPU cannot be opened.
pub fn device_from_name(name: &str) -> Result<Device, PolicyError> {
    let ordinal = match name {
        "cpu" => return Ok(Device::Cpu),
        "cuda" => 0,
        other => other
            .strip_prefix("cuda:")
            .and_then(|n| n.parse::<usize>().ok())
            .ok_or_else(|| PolicyError::DeviceName(other.to_string()))?,
    };
    open_cuda(ordinal)
}

/// The device training runs on when none is named: CPU in a default build; GPU 0 in a build
/// with the `cuda` feature, failing (not falling back to CPU) when it cannot be opened.
pub fn default_device() -> Result<Device, PolicyError> {
    if cfg!(feature = "cuda") {
        open_cuda(0)
    } else {
        Ok(Device::Cpu)
    }
}

/// A short name of `device` for logs and benchmark JSON: `cpu` or `cuda:N`.
pub fn device_name(device: &Device) -> String {
    match device.location() {
        candle_core::DeviceLocation::Cpu => "cpu".to_string(),
        candle_core::DeviceLocation::Cuda { gpu_id } => format!("cuda:{gpu_id}"),
        candle_core::DeviceLocation::Metal { gpu_id } => format!("metal:{gpu_id}"),
    }
}

#[cfg(feature = "cuda")]
fn open_cuda(ordinal: usize) -> Result<Device, PolicyError> {
    Device::new_cuda(ordinal).map_err(|e| PolicyError::CudaUnavailable {
        ordinal,
        reason: e.to_string(),
    })
}

#[cfg(not(feature = "cuda"))]
fn open_cuda(ordinal: usize) -> Result<Device, PolicyError> {
    Err(PolicyError::CudaNotBuilt { ordinal })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_is_always_there() {
        assert!(device_from_name("cpu").unwrap().is_cpu());
        assert_eq!(device_name(&Device::Cpu), "cpu");
    }

    #[test]
    fn unknown_names_are_refused() {
        for name in ["gpu", "cuda:", "cuda:x", "cuda:-1", "CPU", ""] {
            match device_from_name(name) {
                Err(PolicyError::DeviceName(n)) => assert_eq!(n, name),
                other => panic!("{name:?}: {other:?}"),
            }
        }
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn cuda_without_the_feature_says_so() {
        for (name, want) in [("cuda", 0), ("cuda:3", 3)] {
            match device_from_name(name) {
                Err(e @ PolicyError::CudaNotBuilt { ordinal }) => {
                    assert_eq!(ordinal, want);
                    assert!(e.to_string().contains("--features cuda"), "{e}");
                }
                other => panic!("{name}: {other:?}"),
            }
        }
        assert!(default_device().unwrap().is_cpu());
    }
}
