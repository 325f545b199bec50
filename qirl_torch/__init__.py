"""qirl-torch: quantum-inspired reinforcement learning (Dong, Chen, Chu, Tarn 2012) in PyTorch."""

from .amplitudes import measure, most_probable_action, probabilities, sample_categorical, uniform_amplitudes
from .operator import amplification_factors, amplification_scales, amplify

__all__ = [
    "amplification_factors",
    "amplification_scales",
    "amplify",
    "measure",
    "most_probable_action",
    "probabilities",
    "sample_categorical",
    "uniform_amplitudes",
]
