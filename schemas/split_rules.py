"""Split rules (how ``acq manifest`` assigns clips to splits) and the study's ``paper`` preset.

The rules are a contract of their own: a curator writes them as a TOML or JSON file (see
``dataset.manifest`` for the file's syntax and the assignment order), and the ``paper`` preset
below is the same data. The study's protocol lives here once: the manifest builder splits by
these rules, and the simulated rig writes exactly the clips they take
(:meth:`SplitRules.clip_counts`).

``paper`` is contract 3's preset, the split of the study: seen configurations C, L2 and R2 (and
Z2) with the default material M1 and tool T1 in train/val/test_seen; the other configurations,
the stiffer material M2 and the Maryland tool T2 only in test_unseen. Test clips drop their
first 80 and last 10 frames, as the study did.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, Any

from pydantic import AliasChoices, BaseModel, BeforeValidator, ConfigDict, Field, model_validator

from schemas.conditions import ClipName, Configuration, Material, Tool
from schemas.errors import SchemaError
from schemas.manifest import Split, Trim


def _as_list(value: Any) -> Any:
    if isinstance(value, str):
        return [value]
    return value


class ClipRule(BaseModel):
    """One rule of a split: which clips, and how many of each configuration."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    configurations: Annotated[list[Configuration] | None, BeforeValidator(_as_list)] = Field(
        default=None, validation_alias=AliasChoices("configurations", "configuration")
    )
    materials: Annotated[list[Material] | None, BeforeValidator(_as_list)] = Field(
        default=None, validation_alias=AliasChoices("materials", "material")
    )
    tools: Annotated[list[Tool] | None, BeforeValidator(_as_list)] = Field(
        default=None, validation_alias=AliasChoices("tools", "tool")
    )
    count: Annotated[int, Field(gt=0)] | None = None
    clips: Annotated[list[str] | None, BeforeValidator(_as_list)] = None

    @model_validator(mode="after")
    def _clips_alone(self) -> ClipRule:
        if self.clips is not None:
            if any(v is not None for v in (self.configurations, self.materials, self.tools)):
                raise ValueError("a rule names clips or selects by metadata, not both")
            if self.count is not None:
                raise ValueError("a rule that names clips takes no count")
            for name in self.clips:
                ClipName.parse(name)
        return self

    def matches(self, clip: ClipName) -> bool:
        """Whether ``clip``'s material and tool (and configuration) fit this rule."""
        return (
            (self.configurations is None or clip.configuration in self.configurations)
            and (self.materials is None or clip.material in self.materials)
            and (self.tools is None or clip.tool in self.tools)
        )

    def describe(self) -> str:
        """The rule in words, for error messages."""
        if self.clips is not None:
            return "clips " + ", ".join(self.clips)

        def part(label: str, values: Sequence[object] | None) -> str:
            return f"{label} {'/'.join(str(v) for v in values) if values else 'any'}"

        each = "all" if self.count is None else f"{self.count} each"
        return ", ".join(
            [
                part("configuration", self.configurations),
                part("material", self.materials),
                part("tool", self.tools),
                each,
            ]
        )


#: A condition a rule selects clips of: (configuration, material, tool).
ConditionKey = tuple[Configuration, Material, Tool]


class SplitRules(BaseModel):
    """A whole rules file: rules per split, trims per split."""

    model_config = ConfigDict(extra="forbid")

    splits: dict[Split, list[ClipRule]]
    trims: dict[Split, Trim] = Field(default_factory=dict)

    def trim(self, split: Split) -> Trim:
        """The trim of ``split`` (none if the rules give none)."""
        return self.trims.get(split, Trim())

    def clip_counts(self) -> dict[ConditionKey, int]:
        """How many clips of each condition the rules take, over all splits.

        In the order the conditions first appear (split by split, rule by rule). Only rules that
        pin their configurations, one material, one tool and a count can be counted; any other
        rule raises :class:`SchemaError` naming it, since it takes a number of clips that depends
        on the sessions found.
        """
        counts: dict[ConditionKey, int] = {}
        for split in Split:
            for k, rule in enumerate(self.splits.get(split, []), start=1):
                if (
                    rule.clips is not None
                    or rule.count is None
                    or not rule.configurations
                    or rule.materials is None
                    or len(rule.materials) != 1
                    or rule.tools is None
                    or len(rule.tools) != 1
                ):
                    raise SchemaError(
                        f"{split} rule {k} ({rule.describe()}): takes no fixed number of clips "
                        "of one material and tool"
                    )
                for configuration in rule.configurations:
                    key = (configuration, rule.materials[0], rule.tools[0])
                    counts[key] = counts.get(key, 0) + rule.count
        return counts

    def total_clips(self) -> int:
        """How many clips the rules take in all (see :meth:`clip_counts`)."""
        return sum(self.clip_counts().values())


_SEEN = {"materials": ["M1"], "tools": ["T1"]}
_TEST_TRIM = {"head_frames": 80, "tail_frames": 10}

#: The study's split (contract 3's ``paper`` preset).
PAPER_RULES = SplitRules.model_validate(
    {
        "splits": {
            "train": [
                {"configurations": ["C", "L2", "R2"], **_SEEN, "count": 4},
                {"configurations": ["Z2"], **_SEEN, "count": 2},
            ],
            "val": [
                {"configurations": ["C", "L2", "R2"], **_SEEN, "count": 2},
                {"configurations": ["Z2"], **_SEEN, "count": 1},
            ],
            "test_seen": [
                {"configurations": ["C", "L2", "R2"], **_SEEN, "count": 2},
                {"configurations": ["Z2"], **_SEEN, "count": 1},
            ],
            "test_unseen": [
                {"configurations": ["L1", "L3", "R1", "R3"], **_SEEN, "count": 2},
                {"configurations": ["C"], "materials": ["M2"], "tools": ["T1"], "count": 2},
                {"configurations": ["C"], "materials": ["M1"], "tools": ["T2"], "count": 2},
                {"configurations": ["Z1", "Z3"], **_SEEN, "count": 1},
            ],
        },
        "trims": {"test_seen": _TEST_TRIM, "test_unseen": _TEST_TRIM},
    }
)

#: Every preset by name (``acq manifest --preset NAME``, ``acq simulate --preset NAME``).
SPLIT_PRESETS: dict[str, SplitRules] = {"paper": PAPER_RULES}


def split_preset(name: str) -> SplitRules:
    """A copy of the named preset's rules (callers may edit it); unknown names raise."""
    rules = SPLIT_PRESETS.get(name)
    if rules is None:
        known = ", ".join(sorted(SPLIT_PRESETS))
        raise SchemaError(f"split preset {name!r}: unknown (known: {known})")
    return rules.model_copy(deep=True)
