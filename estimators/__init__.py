"""Force estimators trained on curated shards (contract 4): data loading, the study's networks
(S, V, V+S, RNN) on a ResNet written here with torchvision's state-dict layout, training runs,
the physics-based baseline, scoring and the loop-rate benchmark.

Imports stay light here: ``import estimators`` does not import torch. Use the submodules:
``estimators.data``, ``estimators.backbone``, ``estimators.models``, ``estimators.train``,
``estimators.runs``.
"""

from estimators.errors import EstimatorError

__all__ = ["EstimatorError"]
