"""The fixtures' sizes and names (no heavy imports: the plugin loads in every pytest run of a
project that installs forcekit, and builds its files only when a test asks for them)."""

from __future__ import annotations

#: Length of each fixture clip, s (the recorder and curation need at least about 1 s).
SECONDS = 2.0
#: Camera image size of the fixture clips (width, height), px.
SIZE = (160, 90)
#: Seed of every fixture clip (clips differ by name).
SEED = 7
#: The clip of ``forcekit_session`` when a test does not name one.
DEFAULT_CLIP = "C_M1_T1_01"
#: Length of the damaged session's clip, s: four 1 s chunks, so one can be cut, one flipped
#: and one kept whole.
DAMAGED_SECONDS = 4.0
