//! The address space: one object for the appliance under `Objects`, laid out after the VDMA
//! 40100 machine-vision model (identification, state machine, recipe and result management)
//! with the appliance's own faults, statistics, trigger handshake and commands beside them.
//! Every variable is read from the latest result when a client reads it (or samples it, for
//! a subscription); every method queues a command for the worker.
//!
//! ```text
//! Objects/Superpose
//!   Identification/   ProductName, SoftwareRevision, ApplicationName
//!   VisionStateMachine/ CurrentState, OperationMode, PipelineState, PipelineStateCode, Heartbeat
//!   RecipeManagement/ ActiveRecipe, ActiveRecipeName, Recipes, SelectRecipe(Recipe)
//!   ResultManagement/LatestResult/ ResultId, FrameId, CaptureTimeMs, IsValid, Confidence,
//!       LatencyMs, PositionCameraMm, OrientationCamera, RotationCameraZyxDeg,
//!       PositionBaseMm, OrientationBase, ResultJson
//!   Faults/           ErrorCode, Error, CameraOk, CameraFaults
//!   Statistics/       FramesProcessed, FramesDropped, PosesPublished, PosesRefused, Losses,
//!                     Reacquisitions, RateFps
//!   Trigger/          Ready, Busy, Done, Failed, Id, Outcome, Found, Index
//!   Commands/         Enroll(X, Y), Reregister(), Forget(), SetTriggerMode(Enabled),
//!                     Trigger(Id), NextPart(), SaveSnapshot(), LastCommandId, LastCommandResult
//! ```

use std::sync::Arc;

use opcua::server::address_space::{AddressSpace, MethodBuilder, ObjectBuilder, VariableBuilder};
use opcua::server::node_manager::memory::SimpleNodeManager;
use opcua::types::{
    DataTypeId, DataValue, NodeId, ObjectId, QualifiedName, StatusCode, UAString, Variant,
    VariantScalarTypeId, VariantTypeId,
};

use super::Sources;
use crate::config::Mode;
use crate::plc::registers::{Command, Snapshot, State};

/// A variable's value from the sources.
type Getter = Box<dyn Fn(&Sources) -> DataValue + Send + Sync>;

fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn snap(s: &Sources) -> Snapshot {
    *lock(&s.snapshot)
}

/// A value read now.
fn now(v: impl Into<Variant>) -> DataValue {
    DataValue::new_now(v)
}

/// VDMA 40100's top-level state of the pipeline's.
fn vdma_state(s: &Snapshot) -> &'static str {
    match s.state {
        State::Starting | State::WaitingForEnrollment => "Preoperational",
        State::Fault => "Error",
        State::Searching
        | State::Registering
        | State::Tracking
        | State::LostShort
        | State::LostMemory
        | State::Trigger => "Operational",
    }
}

/// A pose variable: the last good pose, `Good` while the valid bit is set, `Uncertain
/// (last usable value)` once it is not (the registers keep it with the bit cleared), `Bad
/// (no data)` before the first pose or without a robot frame.
fn pose_value(s: &Snapshot, value: Option<impl Into<Variant>>) -> DataValue {
    match value {
        None => DataValue {
            status: Some(StatusCode::BadNoData),
            ..DataValue::null()
        },
        Some(v) => {
            let mut d = now(v);
            if !s.status.pose_valid {
                d.status = Some(StatusCode::UncertainLastUsableValue);
            }
            d
        }
    }
}

fn base_pose(s: &Snapshot) -> Option<crate::geometry::PoseBo> {
    let pose = s.pose?;
    s.robot?.pose_of(&pose, s.flange.as_ref())
}

/// The variables: parent object, name, initial value (its type), getter.
fn variables() -> Vec<(&'static str, &'static str, Variant, Getter)> {
    fn g(f: impl Fn(&Sources) -> DataValue + Send + Sync + 'static) -> Getter {
        Box::new(f)
    }
    fn sn<V: Into<Variant>>(f: impl Fn(&Snapshot) -> V + Send + Sync + 'static) -> Getter {
        Box::new(move |s| now(f(&snap(s))))
    }
    let counter = |f: fn(&crate::daemon::metrics::Metrics) -> u64| g(move |s| now(f(&s.metrics)));
    use std::sync::atomic::Ordering::Relaxed;
    let vec3 = || Variant::from(vec![0.0f64; 3]);
    let vec4 = || Variant::from(vec![1.0f64, 0.0, 0.0, 0.0]);
    vec![
        (
            "Identification",
            "ProductName",
            "superpose".into(),
            g(|_| now("superpose")),
        ),
        (
            "Identification",
            "SoftwareRevision",
            env!("CARGO_PKG_VERSION").into(),
            g(|_| now(env!("CARGO_PKG_VERSION"))),
        ),
        (
            "VisionStateMachine",
            "CurrentState",
            "".into(),
            sn(vdma_state),
        ),
        (
            "VisionStateMachine",
            "OperationMode",
            "".into(),
            sn(|s| {
                if s.trigger.mode {
                    "Trigger"
                } else {
                    "Continuous"
                }
            }),
        ),
        (
            "VisionStateMachine",
            "PipelineState",
            "".into(),
            sn(|s| s.state.label()),
        ),
        (
            "VisionStateMachine",
            "PipelineStateCode",
            0u16.into(),
            sn(|s| s.state as u16),
        ),
        (
            "VisionStateMachine",
            "Heartbeat",
            0u16.into(),
            sn(|s| s.heartbeat),
        ),
        (
            "RecipeManagement",
            "ActiveRecipe",
            0u16.into(),
            sn(|s| s.recipe + 1),
        ),
        (
            "RecipeManagement",
            "ActiveRecipeName",
            "".into(),
            g(|s| {
                let k = snap(s).recipe as usize;
                now(s.recipes.get(k).cloned().unwrap_or_default())
            }),
        ),
        (
            "RecipeManagement",
            "Recipes",
            Variant::from(Vec::<UAString>::new()),
            g(|s| {
                now(s
                    .recipes
                    .iter()
                    .map(|r| UAString::from(r.as_str()))
                    .collect::<Vec<_>>())
            }),
        ),
        (
            "LatestResult",
            "ResultId",
            0u32.into(),
            sn(|s| s.result_seq),
        ),
        ("LatestResult", "FrameId", 0u32.into(), sn(|s| s.frame_seq)),
        (
            "LatestResult",
            "CaptureTimeMs",
            0u32.into(),
            sn(|s| s.capture_ms),
        ),
        (
            "LatestResult",
            "IsValid",
            false.into(),
            sn(|s| s.status.pose_valid),
        ),
        (
            "LatestResult",
            "Confidence",
            0f32.into(),
            sn(|s| s.confidence),
        ),
        (
            "LatestResult",
            "LatencyMs",
            0f64.into(),
            sn(|s| s.latency_ms),
        ),
        (
            "LatestResult",
            "PositionCameraMm",
            vec3(),
            g(|s| {
                let s = snap(s);
                pose_value(&s, s.pose.map(|p| p.position_mm().to_vec()))
            }),
        ),
        (
            "LatestResult",
            "OrientationCamera",
            vec4(),
            g(|s| {
                let s = snap(s);
                pose_value(&s, s.pose.map(|p| p.quaternion_wxyz().to_vec()))
            }),
        ),
        (
            "LatestResult",
            "RotationCameraZyxDeg",
            vec3(),
            g(|s| {
                let s = snap(s);
                let zyx = s.pose.map(|p| {
                    let (_, _, r) = crate::plc::registers::pose_fields(&p);
                    r.to_vec()
                });
                pose_value(&s, zyx)
            }),
        ),
        (
            "LatestResult",
            "PositionBaseMm",
            vec3(),
            g(|s| {
                let s = snap(s);
                pose_value(&s, base_pose(&s).map(|p| p.position_mm().to_vec()))
            }),
        ),
        (
            "LatestResult",
            "OrientationBase",
            vec4(),
            g(|s| {
                let s = snap(s);
                pose_value(&s, base_pose(&s).map(|p| p.quaternion_wxyz().to_vec()))
            }),
        ),
        (
            "LatestResult",
            "ResultJson",
            "".into(),
            g(|src| {
                // The MQTT result message: every field of one result, read at once.
                let s = snap(src);
                let json = s.pose.map(|_| {
                    String::from_utf8_lossy(&crate::mqtt::schema::result(&src.cell, &s))
                        .into_owned()
                });
                pose_value(&s, json)
            }),
        ),
        (
            "Faults",
            "ErrorCode",
            0u16.into(),
            sn(|s| s.error_code as u16),
        ),
        ("Faults", "Error", "".into(), sn(|s| s.error_code.label())),
        (
            "Faults",
            "CameraOk",
            false.into(),
            sn(|s| s.status.camera_ok),
        ),
        (
            "Faults",
            "CameraFaults",
            0u64.into(),
            g(|s| now(lock(&s.health).faults.iter().sum::<u64>())),
        ),
        (
            "Statistics",
            "FramesProcessed",
            0u32.into(),
            sn(|s| s.frames_processed),
        ),
        (
            "Statistics",
            "FramesDropped",
            0u32.into(),
            sn(|s| s.frames_dropped),
        ),
        (
            "Statistics",
            "PosesPublished",
            0u64.into(),
            counter(|m| m.poses.load(Relaxed)),
        ),
        (
            "Statistics",
            "PosesRefused",
            0u64.into(),
            counter(|m| m.refused.load(Relaxed)),
        ),
        (
            "Statistics",
            "Losses",
            0u64.into(),
            counter(|m| m.losses.load(Relaxed)),
        ),
        (
            "Statistics",
            "Reacquisitions",
            0u64.into(),
            counter(|m| m.reacquisitions.load(Relaxed)),
        ),
        ("Statistics", "RateFps", 0f64.into(), sn(|s| s.rate_fps)),
        ("Trigger", "Ready", false.into(), sn(|s| s.trigger.ready)),
        ("Trigger", "Busy", false.into(), sn(|s| s.trigger.busy)),
        ("Trigger", "Done", false.into(), sn(|s| s.trigger.done)),
        ("Trigger", "Failed", false.into(), sn(|s| s.trigger.error)),
        ("Trigger", "Id", 0u16.into(), sn(|s| s.trigger.id)),
        ("Trigger", "Outcome", 0u16.into(), sn(|s| s.trigger.outcome)),
        ("Trigger", "Found", 0u16.into(), sn(|s| s.trigger.found)),
        ("Trigger", "Index", 0u16.into(), sn(|s| s.trigger.index)),
        (
            "Commands",
            "LastCommandId",
            0u32.into(),
            g(|s| now(s.commands.last().map_or(0, |l| l.id() as u32))),
        ),
        (
            "Commands",
            "LastCommandResult",
            "".into(),
            g(|s| now(s.commands.last().map_or("none", |l| l.label()))),
        ),
    ]
}

/// An argument of a method, as a command's field.
fn arg_u16(args: &[Variant], i: usize) -> Result<u16, StatusCode> {
    match args
        .get(i)
        .map(|a| a.cast(VariantTypeId::Scalar(VariantScalarTypeId::UInt16)))
    {
        Some(Variant::UInt16(v)) => Ok(v),
        _ => Err(StatusCode::BadInvalidArgument),
    }
}

fn arg_bool(args: &[Variant], i: usize) -> Result<bool, StatusCode> {
    match args.get(i) {
        Some(Variant::Boolean(v)) => Ok(*v),
        _ => Err(StatusCode::BadInvalidArgument),
    }
}

/// A method's command from its arguments (and the latest result).
type ToCommand = fn(&[Variant], &Snapshot) -> Result<Command, StatusCode>;

/// A method: parent object, name, input arguments (name, type), and its command.
struct MethodSpec(
    &'static str,
    &'static str,
    Vec<(&'static str, DataTypeId)>,
    ToCommand,
);

fn methods() -> Vec<MethodSpec> {
    vec![
        MethodSpec(
            "Commands",
            "Enroll",
            vec![("X", DataTypeId::UInt16), ("Y", DataTypeId::UInt16)],
            |a, _| {
                Ok(Command::Enroll {
                    x: arg_u16(a, 0)?,
                    y: arg_u16(a, 1)?,
                })
            },
        ),
        MethodSpec("Commands", "Reregister", vec![], |_, _| {
            Ok(Command::Reregister)
        }),
        MethodSpec("Commands", "Forget", vec![], |_, _| Ok(Command::Forget)),
        MethodSpec(
            "Commands",
            "SetTriggerMode",
            vec![("Enabled", DataTypeId::Boolean)],
            |a, _| {
                Ok(Command::Mode(if arg_bool(a, 0)? {
                    Mode::Trigger
                } else {
                    Mode::Continuous
                }))
            },
        ),
        MethodSpec(
            "Commands",
            "Trigger",
            vec![("Id", DataTypeId::UInt16)],
            |a, s| {
                // A camera on the arm needs the flange's pose with the trigger: the PLC's
                // command block carries it, a method does not.
                if s.robot
                    .is_some_and(|r| r.mount == crate::robot::Mount::EyeInHand)
                {
                    tracing::warn!(
                        "opcua: Trigger refused: a camera on the arm needs the flange pose the PLC writes with command 9"
                    );
                    return Err(StatusCode::BadNotSupported);
                }
                Ok(Command::Trigger {
                    id: arg_u16(a, 0)?,
                    flange: [0; 14],
                })
            },
        ),
        MethodSpec("Commands", "NextPart", vec![], |_, _| Ok(Command::Next)),
        MethodSpec("Commands", "SaveSnapshot", vec![], |_, _| {
            Ok(Command::Snapshot)
        }),
        MethodSpec(
            "RecipeManagement",
            "SelectRecipe",
            vec![("Recipe", DataTypeId::UInt16)],
            |a, _| Ok(Command::Recipe { n: arg_u16(a, 0)? }),
        ),
    ]
}

/// The objects under the appliance's: name and parent.
const OBJECTS: [(&str, &str); 9] = [
    ("Identification", "Superpose"),
    ("VisionStateMachine", "Superpose"),
    ("RecipeManagement", "Superpose"),
    ("ResultManagement", "Superpose"),
    ("LatestResult", "ResultManagement"),
    ("Faults", "Superpose"),
    ("Statistics", "Superpose"),
    ("Trigger", "Superpose"),
    ("Commands", "Superpose"),
];

/// A node id of the namespace: the object's path, `.`-separated (`Superpose.Faults.Error`).
fn path_of(name: &str) -> String {
    let mut path = vec![name];
    let mut at = name;
    while let Some((_, parent)) = OBJECTS.iter().find(|(n, _)| *n == at) {
        path.push(parent);
        at = parent;
    }
    path.reverse();
    path.join(".")
}

/// Builds the address space and sets the getters and the methods.
pub(super) fn build(manager: &Arc<SimpleNodeManager>, ns: u16, sources: &Sources) {
    let id = |path: &str| NodeId::new(ns, path.to_string());
    let qn = |name: &str| QualifiedName::new(ns, name);
    let address_space = manager.address_space();
    let mut sp = address_space.write();
    let root = id("Superpose");
    ObjectBuilder::new(&root, qn("Superpose"), "Superpose")
        .organized_by(ObjectId::ObjectsFolder)
        .insert(&mut *sp);
    for (name, parent) in OBJECTS {
        ObjectBuilder::new(&id(&path_of(name)), qn(name), name)
            .component_of(id(&path_of(parent)))
            .insert(&mut *sp);
    }
    let inner = manager.inner();
    for (parent, name, initial, getter) in variables() {
        let node = id(&format!("{}.{name}", path_of(parent)));
        insert_variable(
            &mut sp,
            &node,
            qn(name),
            name,
            initial,
            &id(&path_of(parent)),
        );
        let sources = sources.clone();
        inner.add_read_callback(node, move |_, _, _| Ok(getter(&sources)));
    }
    for MethodSpec(parent, name, inputs, to_command) in methods() {
        let object = path_of(parent);
        let node = id(&format!("{object}.{name}"));
        let inputs: Vec<opcua::types::Argument> = inputs.into_iter().map(Into::into).collect();
        let mut builder = MethodBuilder::new(&node, qn(name), name)
            .component_of(id(&object))
            .executable(true)
            .user_executable(true);
        if !inputs.is_empty() {
            builder = builder.input_args(&mut *sp, &id(&format!("{object}.{name}.In")), &inputs);
        }
        builder
            .output_args(
                &mut *sp,
                &id(&format!("{object}.{name}.Out")),
                &[("CommandId", DataTypeId::UInt32).into()],
            )
            .insert(&mut *sp);
        let sources = sources.clone();
        inner.add_method_callback(node, move |args| {
            let cmd = to_command(args, &snap(&sources))?;
            match sources.commands.submit(cmd) {
                Some(id) => {
                    tracing::info!("opcua command {id}: {cmd:?}");
                    Ok(vec![Variant::UInt32(id as u32)])
                }
                None => Err(StatusCode::BadInvalidState),
            }
        });
    }
}

/// A read-only variable organized by `parent`, arrays as one-dimensional.
fn insert_variable(
    sp: &mut AddressSpace,
    node: &NodeId,
    browse: QualifiedName,
    name: &str,
    initial: Variant,
    parent: &NodeId,
) {
    let rank = if matches!(initial, Variant::Array(_)) {
        1
    } else {
        -1
    };
    let data_type = initial
        .data_type()
        .map(|t| t.node_id)
        .unwrap_or_else(|| DataTypeId::BaseDataType.into());
    VariableBuilder::new(node, browse, name)
        .data_type(data_type)
        .value_rank(rank)
        .value(initial)
        .component_of(parent.clone())
        .insert(sp);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_ids_are_the_object_paths() {
        assert_eq!(path_of("Superpose"), "Superpose");
        assert_eq!(path_of("Faults"), "Superpose.Faults");
        assert_eq!(
            path_of("LatestResult"),
            "Superpose.ResultManagement.LatestResult"
        );
        assert_eq!(path_of("Commands"), "Superpose.Commands");
    }

    #[test]
    fn every_variable_and_method_has_a_known_parent() {
        let known = |p: &str| OBJECTS.iter().any(|(n, _)| *n == p);
        for (parent, name, _, _) in variables() {
            assert!(known(parent), "{name}: parent {parent}");
        }
        for MethodSpec(parent, name, _, _) in methods() {
            assert!(known(parent), "{name}: parent {parent}");
        }
    }

    #[test]
    fn the_vdma_state_follows_the_pipeline() {
        let mut s = Snapshot::default();
        assert_eq!(vdma_state(&s), "Preoperational");
        s.state = State::Tracking;
        assert_eq!(vdma_state(&s), "Operational");
        s.state = State::Fault;
        assert_eq!(vdma_state(&s), "Error");
    }
}
