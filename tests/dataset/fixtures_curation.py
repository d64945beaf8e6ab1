"""Short simulated sessions and manifests for the curation tests: the builders of the pytest
plugin's fixtures (``forcekit_pytest.files``), so the suite and the plugin share one copy."""

from __future__ import annotations

from forcekit_pytest.files import sha256_of, simulated, write_clip, write_manifest
from forcekit_pytest.params import SECONDS, SEED, SIZE

__all__ = ["SECONDS", "SEED", "SIZE", "sha256_of", "simulated", "write_clip", "write_manifest"]
