//! ONNX Runtime through `ort` (DESIGN.md sections 10 and 11): the runtime library loaded at run
//! time (`load-dynamic`, API 31 = ONNX Runtime 1.31 or newer) from the config's
//! `[pipeline] onnxruntime` or `ORT_DYLIB_PATH` (`scripts/fetch_onnxruntime.sh` takes it from
//! the `onnxruntime` PyPI wheel), sessions with the configured execution provider, and the
//! check of a model's interface at load: every input and output the code uses, by name, element
//! type and shape, with an error that names the file, the tensor and what was expected and
//! found.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::Session;
use ort::value::{TensorElementType, ValueType};
use thiserror::Error;

/// Why an ONNX model cannot be used.
#[derive(Debug, Error, Clone)]
pub enum OnnxError {
    /// The ONNX Runtime library is missing, unreadable or too old.
    #[error("ONNX Runtime: {0}")]
    Library(String),
    /// The model file is missing or not a model ONNX Runtime can load.
    #[error("{file}: {reason}")]
    Model {
        /// The model file.
        file: String,
        /// What failed.
        reason: String,
    },
    /// The model does not have the interface of the export it stands for.
    #[error("{file}: {kind} `{tensor}`: expected {expected}, found {found}")]
    Interface {
        /// The model file.
        file: String,
        /// `input` or `output`.
        kind: &'static str,
        /// The tensor's name.
        tensor: String,
        /// What the code needs.
        expected: String,
        /// What the file declares.
        found: String,
    },
    /// Running the model failed.
    #[error("{file}: run failed: {reason}")]
    Run {
        /// The model file.
        file: String,
        /// What failed.
        reason: String,
    },
}

impl OnnxError {
    /// A failed run (or tensor creation or extraction) of the model in `file`.
    pub fn run(file: impl std::fmt::Display, e: impl std::fmt::Display) -> Self {
        OnnxError::Run {
            file: file.to_string(),
            reason: e.to_string(),
        }
    }
}

/// Execution provider (`[pipeline] execution_provider`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Provider {
    /// The CPU.
    #[default]
    Cpu,
    /// NVIDIA CUDA.
    Cuda,
    /// NVIDIA TensorRT.
    TensorRt,
}

impl std::str::FromStr for Provider {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cpu" => Ok(Provider::Cpu),
            "cuda" => Ok(Provider::Cuda),
            "tensorrt" => Ok(Provider::TensorRt),
            _ => Err(format!("{s:?} is not cpu, cuda or tensorrt")),
        }
    }
}

/// How sessions are made (`[pipeline]` keys).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RuntimeOptions {
    /// The library file; `None`: `ORT_DYLIB_PATH`.
    pub library: Option<PathBuf>,
    /// The provider to register.
    pub provider: Provider,
    /// When the provider cannot be registered: warn and run on the CPU (`true`) or fail.
    pub fallback_to_cpu: bool,
    /// Threads per session (0: ONNX Runtime's default).
    pub threads: usize,
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, OnnxError>> = OnceLock::new();

/// The process's ONNX Runtime environment (the library is loaded once; later calls reuse it).
pub fn environment(
    library: Option<&Path>,
) -> Result<&'static ort::environment::Environment, OnnxError> {
    ENVIRONMENT
        .get_or_init(|| {
            let path = library
                .map(Path::to_path_buf)
                .or_else(|| std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from))
                .ok_or_else(|| {
                    OnnxError::Library(
                        "no library: set [pipeline] onnxruntime or ORT_DYLIB_PATH (scripts/fetch_onnxruntime.sh fetches libonnxruntime from the onnxruntime PyPI wheel)".into(),
                    )
                })?;
            if !path.is_file() {
                return Err(OnnxError::Library(format!(
                    "{}: no such file (scripts/fetch_onnxruntime.sh fetches it)",
                    path.display()
                )));
            }
            let builder = ort::init_from(&path).map_err(|e| {
                OnnxError::Library(format!(
                    "{}: {e} (this build needs ONNX Runtime 1.31 or newer)",
                    path.display()
                ))
            })?;
            builder
                .with_name("superpose")
                .build()
                .map_err(|e| OnnxError::Library(format!("{}: {e}", path.display())))
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// One tensor of a model's interface: name, element type, dimensions (`-1`: any).
#[derive(Clone, Copy, Debug)]
pub struct TensorSpec {
    /// Name.
    pub name: &'static str,
    /// Element type.
    pub ty: TensorElementType,
    /// Dimensions; `-1` matches any (and a symbolic dimension in the file).
    pub dims: &'static [i64],
}

fn describe(ty: &TensorElementType, dims: &[i64]) -> String {
    let d: Vec<String> = dims
        .iter()
        .map(|&v| if v < 0 { "?".into() } else { v.to_string() })
        .collect();
    format!("{ty:?} [{}]", d.join(","))
}

/// Registers a GPU execution provider: an error line when the loaded library lacks it (the
/// CPU wheel) or it cannot start (no CUDA driver, missing CUDA/cuDNN libraries).
fn register<E: ort::ep::ExecutionProvider>(
    ep: E,
    builder: &mut ort::session::builder::SessionBuilder,
) -> Result<(), String> {
    match E::is_available() {
        Ok(true) => ep
            .register(builder)
            .map_err(|e| format!("execution provider {} failed to start: {e}", E::NAME)),
        Ok(false) => Err(format!(
            "execution provider {} is not in this ONNX Runtime library (the CPU build; fetch the onnxruntime-gpu one with scripts/fetch_onnxruntime.sh gpu)",
            E::NAME
        )),
        Err(e) => Err(format!("execution provider {}: {e}", E::NAME)),
    }
}

/// Loads `path` and checks its interface: every tensor in `inputs` must be an input and
/// every tensor in `outputs` an output, with that element type, rank and fixed dimensions.
/// `optional` inputs may be absent (their presence is returned in order).
pub fn open(
    options: &RuntimeOptions,
    path: &Path,
    inputs: &[TensorSpec],
    optional: &[TensorSpec],
    outputs: &[TensorSpec],
) -> Result<(Session, Vec<bool>), OnnxError> {
    let env = environment(options.library.as_deref())?;
    let file = path.display().to_string();
    let model_err = |reason: String| OnnxError::Model {
        file: file.clone(),
        reason,
    };
    if !path.is_file() {
        return Err(model_err("no such model file".into()));
    }
    let mut builder = Session::builder(env).map_err(|e| model_err(e.to_string()))?;
    if options.threads > 0 {
        builder = builder
            .with_intra_threads(options.threads)
            .map_err(|e| model_err(e.to_string()))?;
    }
    let registered = match options.provider {
        Provider::Cpu => Ok(()),
        Provider::Cuda => register(ort::ep::CUDA::default(), &mut builder),
        Provider::TensorRt => register(ort::ep::TensorRT::default(), &mut builder),
    };
    match registered {
        Ok(()) if options.provider != Provider::Cpu => {
            tracing::info!("{file}: running on {:?}", options.provider)
        }
        Ok(()) => {}
        Err(msg) if options.fallback_to_cpu => {
            tracing::warn!("{file}: {msg}; running on the CPU (provider_fallback = \"warn\")")
        }
        Err(msg) => return Err(model_err(msg)),
    }
    let session = builder
        .commit_from_file(path)
        .map_err(|e| model_err(e.to_string()))?;
    let check = |kind: &'static str, spec: &TensorSpec, have: &[ort::value::Outlet]| {
        let found = have.iter().find(|o| o.name() == spec.name);
        let expected = describe(&spec.ty, spec.dims);
        let Some(o) = found else {
            return Err(OnnxError::Interface {
                file: file.clone(),
                kind,
                tensor: spec.name.into(),
                expected,
                found: format!(
                    "no such {kind} (the model has {})",
                    have.iter().map(|o| o.name()).collect::<Vec<_>>().join(", ")
                ),
            });
        };
        match o.dtype() {
            ValueType::Tensor { ty, shape, .. } => {
                let ok = *ty == spec.ty
                    && shape.len() == spec.dims.len()
                    && shape
                        .iter()
                        .zip(spec.dims)
                        .all(|(&f, &e)| e < 0 || f < 0 || f == e);
                if ok {
                    Ok(())
                } else {
                    Err(OnnxError::Interface {
                        file: file.clone(),
                        kind,
                        tensor: spec.name.into(),
                        expected,
                        found: describe(ty, shape),
                    })
                }
            }
            other => Err(OnnxError::Interface {
                file: file.clone(),
                kind,
                tensor: spec.name.into(),
                expected,
                found: other.to_string(),
            }),
        }
    };
    for s in inputs {
        check("input", s, session.inputs())?;
    }
    let mut present = Vec::new();
    for s in optional {
        let there = session.inputs().iter().any(|o| o.name() == s.name);
        if there {
            check("input", s, session.inputs())?;
        }
        present.push(there);
    }
    for s in outputs {
        check("output", s, session.outputs())?;
    }
    Ok((session, present))
}
