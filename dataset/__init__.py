"""The dataset stage: split manifests, clock alignment and resampling, shard writing and
reading, and verification of a curated dataset. Session files are read through ``sessions``.

Import the submodules you need (``dataset.manifest``, ``dataset.curate``, ``dataset.verify``);
this package imports nothing heavy by itself.
"""

from dataset.errors import DatasetError

__all__ = ["DatasetError"]
