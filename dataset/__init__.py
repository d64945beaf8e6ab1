"""The dataset stage: reading session files (including damaged ones), split manifests, clock
alignment and resampling, shard writing and reading, and verification of a curated dataset.

Import the submodules you need (``dataset.reader``, ``dataset.manifest``, ``dataset.verify``);
this package imports nothing heavy by itself.
"""

from dataset.errors import DatasetError

__all__ = ["DatasetError"]
