"""The study's experimental conditions: configurations, materials, tools and clip names.

A clip is named ``{configuration}_{material}_{tool}_{index:02d}`` (``C_M1_T1_03``), the naming
of the study's public dataset. The condition used for scoring is the configuration, except
``unseen_material`` for M2 and ``unseen_tool`` for T2.
"""

from __future__ import annotations

import re
from enum import StrEnum
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainSerializer


class Configuration(StrEnum):
    """Where camera and robot base stand relative to the tissue stage."""

    L3 = "L3"
    L2 = "L2"
    L1 = "L1"
    C = "C"
    R1 = "R1"
    R2 = "R2"
    R3 = "R3"
    Z1 = "Z1"
    Z2 = "Z2"
    Z3 = "Z3"


class Material(StrEnum):
    """M1: the default silicone; M2: DragonSkin 10, stiffer and dyed red."""

    M1 = "M1"
    M2 = "M2"


class Tool(StrEnum):
    """T1: Cadiere forceps (default); T2: Maryland bipolar forceps."""

    T1 = "T1"
    T2 = "T2"


class Condition(StrEnum):
    """A scoring condition: a configuration, or one of the two unseen conditions."""

    L3 = "L3"
    L2 = "L2"
    L1 = "L1"
    C = "C"
    R1 = "R1"
    R2 = "R2"
    R3 = "R3"
    Z1 = "Z1"
    Z2 = "Z2"
    Z3 = "Z3"
    UNSEEN_MATERIAL = "unseen_material"
    UNSEEN_TOOL = "unseen_tool"


#: Base-frame X shift (m) of the robot base and camera relative to the stage, per configuration.
BASE_SHIFT_X_M: dict[Configuration, float] = {
    Configuration.L3: 0.04,
    Configuration.L2: 0.03,
    Configuration.L1: 0.015,
    Configuration.C: 0.0,
    Configuration.R1: -0.015,
    Configuration.R2: -0.03,
    Configuration.R3: -0.04,
    Configuration.Z1: 0.0,
    Configuration.Z2: 0.0,
    Configuration.Z3: 0.0,
}

#: How far (m) the tissue stage is lowered, per configuration (0.25, 0.5, 0.75 inch for Z1-Z3).
STAGE_DROP_M: dict[Configuration, float] = {
    **{c: 0.0 for c in Configuration},
    Configuration.Z1: 0.00635,
    Configuration.Z2: 0.0127,
    Configuration.Z3: 0.01905,
}

#: Table I's column order of the study.
TABLE_CONDITIONS: tuple[Condition, ...] = tuple(Condition)

_CLIP_RE = re.compile(r"^(L[123]|R[123]|Z[123]|C)_(M[12])_(T[12])_(\d{2,})$")


class ClipName(BaseModel):
    """A parsed, validated clip name such as ``C_M1_T1_03``."""

    model_config = ConfigDict(frozen=True)

    configuration: Configuration
    material: Material
    tool: Tool
    index: Annotated[int, Field(ge=0, description="Clip index within its condition.")]

    @classmethod
    def parse(cls, name: str) -> ClipName:
        """Parse ``{configuration}_{material}_{tool}_{index:02d}``; raise ``SchemaError`` if not."""
        from schemas.errors import SchemaError

        match = _CLIP_RE.match(name)
        if match is None:
            raise SchemaError(
                f"clip name {name!r}: expected CONFIG_MATERIAL_TOOL_NN "
                "(e.g. C_M1_T1_03; CONFIG one of L1-L3 R1-R3 Z1-Z3 C, M1|M2, T1|T2)"
            )
        config, material, tool, index = match.groups()
        return cls(
            configuration=Configuration(config),
            material=Material(material),
            tool=Tool(tool),
            index=int(index),
        )

    @property
    def name(self) -> str:
        """The canonical string form, e.g. ``C_M1_T1_03``."""
        return f"{self.configuration}_{self.material}_{self.tool}_{self.index:02d}"

    @property
    def condition(self) -> Condition:
        """The scoring condition: unseen material or tool override the configuration."""
        return condition_of(self.configuration, self.material, self.tool)

    def __str__(self) -> str:
        return self.name


def condition_of(configuration: Configuration, material: Material, tool: Tool) -> Condition:
    """The scoring condition of a clip's metadata."""
    if material is Material.M2:
        return Condition.UNSEEN_MATERIAL
    if tool is Tool.T2:
        return Condition.UNSEEN_TOOL
    return Condition(configuration.value)


def _parse_clip(value: Any) -> Any:
    if isinstance(value, str):
        return ClipName.parse(value)
    return value


#: A field type that accepts a ``ClipName`` or its string form and serialises as the string.
ClipField = Annotated[
    ClipName,
    BeforeValidator(_parse_clip),
    PlainSerializer(lambda c: c.name, return_type=str, when_used="always"),
]
