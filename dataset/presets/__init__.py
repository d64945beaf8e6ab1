"""Split presets, as data in the same shape as a curator's rules file (see ``dataset.manifest``).

``paper`` is contract 3's preset, the split of the study: seen configurations C, L2 and R2 (and
Z2) with the default material M1 and tool T1 in train/val/test_seen; the other configurations,
the stiffer material M2 and the Maryland tool T2 only in test_unseen. Test clips drop their
first 80 and last 10 frames, as the study did.
"""

from __future__ import annotations

from typing import Any

_SEEN = {"materials": ["M1"], "tools": ["T1"]}

PAPER: dict[str, Any] = {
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
    "trims": {
        "test_seen": {"head_frames": 80, "tail_frames": 10},
        "test_unseen": {"head_frames": 80, "tail_frames": 10},
    },
}

#: Every preset by name (``acq manifest --preset NAME``).
PRESETS: dict[str, dict[str, Any]] = {"paper": PAPER}
