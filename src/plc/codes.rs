//! The codes of the register map a PLC program switches on: the state (register 2), the
//! error codes (register 3), the status bits (register 1) and the Modbus exceptions the map
//! answers with. Stable numbers: `docs/registers.md` lists them for people.

/// Modbus exceptions the map produces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapException {
    /// 01: function not allowed here (a write from a client outside the allow-list).
    IllegalFunction,
    /// 02: an address outside the map, or a write to a read-only register.
    IllegalDataAddress,
    /// 03: quantity 0 or above the Modbus limit.
    IllegalDataValue,
}

/// Pipeline state (register 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[repr(u16)]
pub enum State {
    /// Starting up.
    #[default]
    Starting = 0,
    /// No reference: waiting for the click (enroll command or config point).
    WaitingForEnrollment = 1,
    /// Looking for the part.
    Searching = 2,
    /// Registering the pose.
    Registering = 3,
    /// Tracking: the pose is valid.
    Tracking = 4,
    /// Lost for a short while; re-registration under way.
    LostShort = 5,
    /// Lost for longer than the memory time; searching with the stored reference.
    LostMemory = 6,
    /// A fault (see the error code).
    Fault = 7,
    /// Trigger mode: waiting for the PLC's trigger, or showing its result (registers 180–186).
    Trigger = 8,
}

impl State {
    /// Lower-case name for the web page, the metrics and logs.
    pub fn label(self) -> &'static str {
        match self {
            State::Starting => "starting",
            State::WaitingForEnrollment => "waiting_for_enrollment",
            State::Searching => "searching",
            State::Registering => "registering",
            State::Tracking => "tracking",
            State::LostShort => "lost_short",
            State::LostMemory => "lost_memory",
            State::Fault => "fault",
            State::Trigger => "trigger",
        }
    }

    /// Every state, in register order.
    pub const ALL: [State; 9] = [
        State::Starting,
        State::WaitingForEnrollment,
        State::Searching,
        State::Registering,
        State::Tracking,
        State::LostShort,
        State::LostMemory,
        State::Fault,
        State::Trigger,
    ];
}

/// Error codes (register 3). Stable numbers: PLC programs switch on them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[repr(u16)]
pub enum ErrorCode {
    /// No error.
    #[default]
    None = 0,
    /// The camera cannot be opened, or was lost and has just been reopened.
    CameraOpen = 1,
    /// No frame for longer than the stale timeout.
    CameraStale = 2,
    /// A frame could not be decoded (corrupt, wrong size).
    CameraCorruptFrame = 3,
    /// The camera changed resolution; reopened with the new intrinsics.
    CameraResolutionChanged = 4,
    /// The part's mesh could not be loaded.
    MeshLoad = 10,
    /// A configured model file (ONNX) is missing or does not match its interface.
    ModelLoad = 11,
    /// No reference is enrolled.
    NotEnrolled = 20,
    /// Enrollment failed (the click is not on a part, no pose).
    EnrollmentFailed = 21,
    /// The stored reference is unreadable or foreign; ignored.
    ReferenceCorrupt = 22,
    /// A snapshot (command 14) could not be written to the state folder; see the log.
    SnapshotFailed = 23,
    /// Registration found no pose that explains the observation.
    RegistrationFailed = 30,
    /// An internal error; see the log.
    Internal = 40,
}

impl ErrorCode {
    /// Lower-case name (OPC UA's `Faults/Error`, logs).
    pub fn label(self) -> &'static str {
        match self {
            ErrorCode::None => "none",
            ErrorCode::CameraOpen => "camera_open",
            ErrorCode::CameraStale => "camera_stale",
            ErrorCode::CameraCorruptFrame => "camera_corrupt_frame",
            ErrorCode::CameraResolutionChanged => "camera_resolution_changed",
            ErrorCode::MeshLoad => "mesh_load",
            ErrorCode::ModelLoad => "model_load",
            ErrorCode::NotEnrolled => "not_enrolled",
            ErrorCode::EnrollmentFailed => "enrollment_failed",
            ErrorCode::ReferenceCorrupt => "reference_corrupt",
            ErrorCode::SnapshotFailed => "snapshot_failed",
            ErrorCode::RegistrationFailed => "registration_failed",
            ErrorCode::Internal => "internal",
        }
    }
}

/// Status bits (register 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Status {
    /// Bit 0: frames arrive.
    pub camera_ok: bool,
    /// Bit 1: the mesh (and models) are loaded.
    pub models_loaded: bool,
    /// Bit 2: a reference is enrolled.
    pub enrolled: bool,
    /// Bit 3: the pose registers hold the pose of the current frame.
    pub pose_valid: bool,
    /// Bit 4: tracking.
    pub tracking: bool,
    /// Bit 5: lost.
    pub lost: bool,
    /// Bit 6: re-acquiring.
    pub reacquiring: bool,
    /// Bit 7: fault.
    pub fault: bool,
    /// Bit 8: a command is executing.
    pub command_busy: bool,
}

impl Status {
    /// The register value.
    pub fn bits(&self) -> u16 {
        [
            self.camera_ok,
            self.models_loaded,
            self.enrolled,
            self.pose_valid,
            self.tracking,
            self.lost,
            self.reacquiring,
            self.fault,
            self.command_busy,
        ]
        .iter()
        .enumerate()
        .fold(0, |acc, (i, &b)| acc | (u16::from(b) << i))
    }
}
