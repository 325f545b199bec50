"""qirl_envs: environments for qirl-torch (tabular MDPs, the 58-state chain, robot navigation)."""

from .markov58 import MARKOV58_GOAL, MARKOV58_STARTS, load_edge_list, load_markov58
from .random_graphs import random_chain_graph
from .tabular import (
    TabularMDP,
    deterministic_successors,
    deterministic_terminated,
    evaluate_policy,
    greedy_path,
    greedy_policy,
    mdp_from_edges,
    mdp_from_gymnasium,
    reachable_states,
    shortest_path_lengths,
    step,
    validate_mdp,
    value_iteration,
)

# Robot navigation (Sec. V): grid world, corridor robot, sensors, rendering.
from . import gym_registration as _gym_registration  # registers the qirl/... gymnasium ids (entry-point strings)
from .corridor import Corridor, CorridorParams, CorridorState, FloorPlan, diff_drive_step, exploring_starts, office_floor_plan
from .grid_world import GridParams, GridState, GridWorld
from .maps import builtin_map, generate_map, load_map, save_map_png
from .render import render, save_trajectories_png
from .sensors import INFRARED, ULTRASONIC, RangeSensorModel, fuse_pair, range_tables

# The TorchRL envs and transforms import torchrl (about a second): loaded on first use, so that
# ``import qirl_torch`` (which needs only the MDP code above) does not import TorchRL.
_LAZY = {
    "MaskedRandomPolicy": "torchrl_env", "TabularEnv": "torchrl_env",
    "DiscretizeObservation": "discretize", "RangeDiscretizer": "discretize",
    "CorridorEnv": "nav_envs", "CorridorGymEnv": "nav_envs", "GridNavEnv": "nav_envs", "GridNavGymEnv": "nav_envs",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

__all__ = [
    "MARKOV58_GOAL",
    "MARKOV58_STARTS",
    "MaskedRandomPolicy",
    "TabularEnv",
    "TabularMDP",
    "deterministic_successors",
    "deterministic_terminated",
    "evaluate_policy",
    "greedy_path",
    "greedy_policy",
    "load_edge_list",
    "load_markov58",
    "mdp_from_edges",
    "mdp_from_gymnasium",
    "random_chain_graph",
    "reachable_states",
    "shortest_path_lengths",
    "step",
    "validate_mdp",
    "value_iteration",
    # robot navigation (Sec. V)
    "INFRARED",
    "ULTRASONIC",
    "Corridor",
    "CorridorEnv",
    "CorridorGymEnv",
    "CorridorParams",
    "CorridorState",
    "DiscretizeObservation",
    "FloorPlan",
    "GridNavEnv",
    "GridNavGymEnv",
    "GridParams",
    "GridState",
    "GridWorld",
    "RangeDiscretizer",
    "RangeSensorModel",
    "builtin_map",
    "diff_drive_step",
    "exploring_starts",
    "fuse_pair",
    "generate_map",
    "load_map",
    "office_floor_plan",
    "range_tables",
    "render",
    "save_map_png",
    "save_trajectories_png",
]
