"""Topic names, their schemas and nominal rates (contract 1), in one place."""

from __future__ import annotations

from dataclasses import dataclass

from schemas.messages import (
    COMPRESSED_IMAGE_SCHEMA,
    ForceEstimate,
    FrameInfo,
    Jacobian,
    JointState,
    PoseSample,
    RecorderStatus,
    TwistSample,
    WrenchSample,
)

FORCE = "/force_sensor/wrench"
PSM_MEASURED_JS = "/PSM/measured_js"
PSM_SETPOINT_JS = "/PSM/setpoint_js"
JAW_MEASURED_JS = "/PSM/jaw/measured_js"
JAW_SETPOINT_JS = "/PSM/jaw/setpoint_js"
PSM_MEASURED_CP = "/PSM/measured_cp"
PSM_MEASURED_CV = "/PSM/local/measured_cv"
PSM_MEASURED_CF = "/PSM/body/measured_cf"
PSM_JACOBIAN = "/PSM/body/jacobian"
CAMERA_IMAGE = "/camera/left/image"
CAMERA_FRAME_INFO = "/camera/left/frame_info"
#: The right camera of a stereo pair, where a recording has one (imported bags): kept as is.
CAMERA_RIGHT_IMAGE = "/camera/right/image"
CAMERA_RIGHT_FRAME_INFO = "/camera/right/frame_info"
DIAGNOSTICS = "/diagnostics"
SIM_CONTACT = "/simulation/contact_wrench"
ESTIMATE = "/estimate/wrench"

#: Metadata record names.
SESSION_METADATA = "session"
SIMULATION_METADATA = "simulation"
#: Where an imported session came from (source bag, sha256, profile, topic mapping).
IMPORT_METADATA = "import"

#: Attachment names.
RIG_CONFIG_ATTACHMENT = "rig.toml"


@dataclass(frozen=True)
class TopicSpec:
    """A topic's schema and the rate (Hz) its device delivers at."""

    topic: str
    schema_name: str
    rate_hz: float
    device: str
    required: bool = True


TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(FORCE, WrenchSample.schema_name, 1000.0, "force_sensor"),
    TopicSpec(PSM_MEASURED_JS, JointState.schema_name, 200.0, "psm"),
    TopicSpec(PSM_SETPOINT_JS, JointState.schema_name, 200.0, "psm"),
    TopicSpec(JAW_MEASURED_JS, JointState.schema_name, 200.0, "psm"),
    TopicSpec(JAW_SETPOINT_JS, JointState.schema_name, 200.0, "psm"),
    TopicSpec(PSM_MEASURED_CP, PoseSample.schema_name, 200.0, "psm"),
    TopicSpec(PSM_MEASURED_CV, TwistSample.schema_name, 200.0, "psm"),
    TopicSpec(PSM_MEASURED_CF, WrenchSample.schema_name, 200.0, "psm"),
    TopicSpec(PSM_JACOBIAN, Jacobian.schema_name, 200.0, "psm"),
    TopicSpec(CAMERA_IMAGE, COMPRESSED_IMAGE_SCHEMA, 30.0, "camera"),
    TopicSpec(CAMERA_FRAME_INFO, FrameInfo.schema_name, 30.0, "camera"),
    TopicSpec(DIAGNOSTICS, RecorderStatus.schema_name, 1.0, "recorder", required=False),
    TopicSpec(SIM_CONTACT, WrenchSample.schema_name, 1000.0, "simulation", required=False),
    TopicSpec(ESTIMATE, ForceEstimate.schema_name, 30.0, "estimator", required=False),
)

#: Topics only some recordings have (imported stereo bags); not written by the simulator.
EXTRA_TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(CAMERA_RIGHT_IMAGE, COMPRESSED_IMAGE_SCHEMA, 30.0, "camera_right", required=False),
    TopicSpec(CAMERA_RIGHT_FRAME_INFO, FrameInfo.schema_name, 30.0, "camera_right", required=False),
)

TOPIC_SPECS: dict[str, TopicSpec] = {spec.topic: spec for spec in (*TOPICS, *EXTRA_TOPICS)}

#: Topics every session must have for curation.
REQUIRED_TOPICS: tuple[str, ...] = tuple(spec.topic for spec in TOPICS if spec.required)

#: Joint names as the dVRK streams them, in order (six arm joints, then the jaw).
PSM_JOINT_NAMES: tuple[str, ...] = (
    "outer_yaw",
    "outer_pitch",
    "insertion",
    "outer_roll",
    "wrist_pitch",
    "wrist_yaw",
)
JAW_JOINT_NAMES: tuple[str, ...] = ("jaw",)
