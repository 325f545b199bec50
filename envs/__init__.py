"""qirl_envs: environments for qirl-torch (tabular MDPs, the 58-state chain, robot navigation)."""

from .markov58 import MARKOV58_GOAL, MARKOV58_STARTS, load_edge_list, load_markov58
from .random_graphs import random_chain_graph
from .tabular import (
    TabularMDP,
    deterministic_successors,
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
from .torchrl_env import TabularEnv

__all__ = [
    "MARKOV58_GOAL",
    "MARKOV58_STARTS",
    "TabularEnv",
    "TabularMDP",
    "deterministic_successors",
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
]
