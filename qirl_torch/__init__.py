"""qirl-torch: quantum-inspired reinforcement learning (Dong, Chen, Chu, Tarn 2012) in PyTorch."""

from .amplitudes import measure, most_probable_action, probabilities, sample_categorical, uniform_amplitudes
from .operator import amplification_factors, amplification_scales, amplify
from .phase_matching import (
    ShrinkProbabilitySchedule,
    SignedTargetSchedule,
    TargetProbabilitySchedule,
    amplify_set,
    amplify_set_to,
    amplify_to,
    iterations_needed,
    matched_phase,
    shrink_to,
)

__all__ = [
    "amplification_factors",
    "amplification_scales",
    "amplify",
    "amplify_set",
    "amplify_set_to",
    "amplify_to",
    "iterations_needed",
    "matched_phase",
    "shrink_to",
    "ShrinkProbabilitySchedule",
    "SignedTargetSchedule",
    "TargetProbabilitySchedule",
    "measure",
    "most_probable_action",
    "probabilities",
    "sample_categorical",
    "uniform_amplitudes",
]
