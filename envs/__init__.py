"""qirl_envs: environments for qirl-torch (tabular MDPs, the 58-state chain, robot navigation)."""

from .tabular import TabularMDP, step

__all__ = ["TabularMDP", "step"]
