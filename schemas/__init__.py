"""Every file contract of forcekit as pydantic models: messages, session info, rig config,
split manifest, dataset info, the 54-feature state order and the topic names."""

from schemas.conditions import ClipName, Condition, Configuration, Material, Tool
from schemas.dataset import DatasetInfo
from schemas.errors import SchemaError
from schemas.features import STATE_FEATURES
from schemas.manifest import Split, SplitManifest
from schemas.messages import (
    FrameInfo,
    Jacobian,
    JointState,
    PoseSample,
    RecorderStatus,
    TwistSample,
    WrenchSample,
)
from schemas.rig import RigConfig, load_rig_config
from schemas.session import RigGeometry, SessionInfo, SimulationTruth

__all__ = [
    "STATE_FEATURES",
    "ClipName",
    "Condition",
    "Configuration",
    "DatasetInfo",
    "FrameInfo",
    "Jacobian",
    "JointState",
    "Material",
    "PoseSample",
    "RecorderStatus",
    "RigConfig",
    "RigGeometry",
    "SchemaError",
    "SessionInfo",
    "SimulationTruth",
    "Split",
    "SplitManifest",
    "Tool",
    "TwistSample",
    "WrenchSample",
    "load_rig_config",
]
