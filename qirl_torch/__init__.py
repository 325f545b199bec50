"""qirl-torch: quantum-inspired reinforcement learning (Dong, Chen, Chu, Tarn 2012) in PyTorch.

``make_qirl()`` is the library's default configuration ("judged-action"); ``QiRL()`` is the paper's
exact rule, kept as the reference (it does not learn from all-negative rewards:
docs/results-standard-tasks.md)."""

from .amplitudes import measure, most_probable_action, probabilities, sample_categorical, uniform_amplitudes
from .baselines import QLearning, TDControl
from .checkpoint_io import CheckpointError
from .configs import CONFIGURATIONS, DEFAULT_CONFIGURATION, MatchedQiRL, config_hyperparameters, make_qirl
from .hyperparameters import Hyperparameters
from .learner import LearnerResult, TabularLearner, train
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
from .judged import JudgedQiRL
from .qirl import QiRL
from .schedules import GroverCap, MaxClamp, PaperSchedule, TruncatedSchedule, optimal_grover_iterations


def _version() -> str:
    """The installed distribution's version; in a source tree that is not installed, pyproject.toml's."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("qirl-torch")
    except PackageNotFoundError:
        import os
        import tomllib

        pyproject = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "pyproject.toml")
        try:
            with open(pyproject, "rb") as fh:
                return tomllib.load(fh)["project"]["version"] + "+source"
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            return "0+unknown"


__version__ = _version()

__all__ = [
    "__version__",
    "CONFIGURATIONS",
    "CheckpointError",
    "DEFAULT_CONFIGURATION",
    "JudgedQiRL",
    "MatchedQiRL",
    "config_hyperparameters",
    "make_qirl",
    "GroverCap",
    "Hyperparameters",
    "LearnerResult",
    "MaxClamp",
    "PaperSchedule",
    "QLearning",
    "QiRL",
    "ShrinkProbabilitySchedule",
    "SignedTargetSchedule",
    "TDControl",
    "TabularLearner",
    "TargetProbabilitySchedule",
    "TruncatedSchedule",
    "amplification_factors",
    "amplification_scales",
    "amplify",
    "amplify_set",
    "amplify_set_to",
    "amplify_to",
    "iterations_needed",
    "matched_phase",
    "shrink_to",
    "measure",
    "most_probable_action",
    "optimal_grover_iterations",
    "probabilities",
    "sample_categorical",
    "train",
    "uniform_amplitudes",
]
