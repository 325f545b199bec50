"""Tests of the Sec. IV-B reconstruction (envs/markov58.py + data file) and of envs/random_graphs.py.

The graph properties are checked here with plain Python over edge lists (no library graph code).
"""

from __future__ import annotations

import re
from collections import deque
from pathlib import Path

import pytest
import torch

from qirl_envs.markov58 import (
    MARKOV58_GOAL,
    MARKOV58_NUM_STATES,
    MARKOV58_STARTS,
    generate_markov58_edges,
    load_edge_list,
    load_markov58,
    markov58_path,
)
from qirl_envs.random_graphs import chain_graph_violations, random_chain_edges, random_chain_graph


# ---------------------------------------------------------------------------------------------
# plain graph helpers
# ---------------------------------------------------------------------------------------------


def read_file_plainly(path):
    """(header comment lines, rows of ints) of the CSV, without the library loader."""
    comments, rows = [], []
    for line in Path(path).read_text().splitlines():
        if line.startswith("#"):
            comments.append(line[1:].strip())
        elif line.strip() and line.strip() != "source,action,target":
            rows.append(tuple(int(x) for x in line.split(",")))
    return comments, rows


def successors(S, edges):
    succ = {s: {} for s in range(S)}
    for s, a, t in edges:
        succ[s][a] = t
    return succ


def bfs_dist(succ, start, goal):
    dist, queue = {start: 0}, deque([start])
    while queue:
        s = queue.popleft()
        if s == goal:
            return dist[s]
        for t in succ[s].values():
            if t not in dist:
                dist[t] = dist[s] + 1
                queue.append(t)
    return -1


def reach(succ, start, goal):
    seen, stack = {start}, [start]
    while stack:
        s = stack.pop()
        if s == goal:
            continue
        for t in succ[s].values():
            if t not in seen:
                seen.add(t)
                stack.append(t)
    return seen


def walk_lengths(succ, start, goal, max_len):
    """Lengths <= max_len of walks that first enter the goal at their last step."""
    frontier, found = {start}, set()
    for n in range(1, max_len + 1):
        frontier = {t for s in frontier for t in succ[s].values()}
        if goal in frontier:
            found.add(n)
            frontier.discard(goal)
    return found


def check_chain_properties(S, edges, starts, goal, lo=6, hi=15):
    """Every property promised for the Sec. IV-B graph and its generator; returns the start distances."""
    succ = successors(S, edges)
    sizes = {s: len(succ[s]) for s in range(S)}
    assert sizes[goal] == 0
    for s in range(S):
        assert sorted(succ[s]) == list(range(sizes[s])), f"actions of {s} not contiguous"
        assert s not in succ[s].values() and len(set(succ[s].values())) == sizes[s]
    others = [sizes[s] for s in range(S) if s != goal]
    assert set(others) == {1, 2, 3, 4}
    assert sum(n >= 2 for n in others) >= 0.8 * len(others)  # most states have 2-4 actions
    assert sum(n >= 3 for n in others) >= len(others) / 3  # at least a third have 3 or 4
    dists = []
    for s0 in starts:
        d = bfs_dist(succ, s0, goal)
        assert lo <= d <= hi, (s0, d)
        dists.append(d)
        seen = reach(succ, s0, goal)
        assert len(seen) < S, f"every state reachable from {s0}"
        for s in seen:  # no traps
            assert bfs_dist(succ, s, goal) >= 0, f"state {s} reachable from {s0} cannot reach the goal"
        assert sizes[s0] >= 2
        assert len(walk_lengths(succ, s0, goal, d + 4)) >= 3
        assert min(walk_lengths(succ, s0, goal, d + 4)) == d
    assert len(set(dists)) == len(dists)
    return dists


# ---------------------------------------------------------------------------------------------
# the stored reconstruction
# ---------------------------------------------------------------------------------------------


def test_markov58_file_properties_and_stored_lengths():
    comments, rows = read_file_plainly(markov58_path())
    assert any("NOT the original graph" in c for c in comments)
    assert any("seed=2012" in c for c in comments)
    assert all(1 <= s <= 58 and 1 <= t <= 58 and 0 <= a <= 3 for s, a, t in rows)
    assert len({(s, a) for s, a, _ in rows}) == len(rows)  # deterministic: one row per (s, a)
    edges = [(s - 1, a, t - 1) for s, a, t in rows]
    dists = check_chain_properties(58, edges, MARKOV58_STARTS, MARKOV58_GOAL)
    line = next(c for c in comments if c.startswith("shortest_path_lengths:"))
    stored = {int(k) - 1: int(v) for k, v in re.findall(r"S(\d+)=(\d+)", line)}
    assert stored == dict(zip(MARKOV58_STARTS, dists))


def test_load_markov58_matches_file():
    _, rows = read_file_plainly(markov58_path())
    mdp = load_markov58(dtype=torch.float64)
    assert (mdp.num_states, mdp.num_actions, mdp.num_outcomes) == (58, 4, 1)
    assert mdp.terminal.nonzero().flatten().tolist() == [MARKOV58_GOAL]
    assert int(mdp.action_mask.sum()) == len(rows)
    for s, a, t in rows:
        assert mdp.action_mask[s - 1, a] and mdp.next_state[s - 1, a, 0] == t - 1
        assert mdp.reward[s - 1, a, 0] == (100.0 if t - 1 == MARKOV58_GOAL else -1.0)
    assert load_markov58(dtype=torch.float32).reward.dtype == torch.float32
    assert MARKOV58_STARTS == (0, 14, 18, 23) and MARKOV58_GOAL == 37 and MARKOV58_NUM_STATES == 58


def test_markov58_file_is_reproducible_from_its_seed():
    # The file is the reference; if the generator changes, this test says the header's
    # provenance no longer holds (keep the file, update the header).
    _, rows = read_file_plainly(markov58_path())
    assert generate_markov58_edges() == [(s - 1, a, t - 1) for s, a, t in rows]


def test_load_edge_list_errors(tmp_path):
    missing = tmp_path / "nope.csv"
    with pytest.raises(FileNotFoundError, match=r"edge-list file not found: .*nope.csv"):
        load_edge_list(missing)
    cases = {
        "no_header.csv": ("0,0,1\n", r"no_header.csv:1: expected the header 'source,action,target'"),
        "fields.csv": ("# c\nsource,action,target\n0,0,1\n1,0\n", r"fields.csv:4: expected 3 fields"),
        "text.csv": ("source,action,target\n0,zero,1\n", r"text.csv:2: fields must be integers, got '0,zero,1'"),
        "neg.csv": ("source,action,target\n0,-1,1\n", r"neg.csv:2: actions must be >= 0"),
        "dup.csv": ("source,action,target\n0,0,1\n\n0,0,2\n", r"dup.csv:4: repeats \(source, action\) = 0,0 of line 2"),
        "base.csv": ("source,action,target\n0,0,1\n", r"base.csv:2: state numbers must be >= 1"),
        "empty.csv": ("# only a comment\n", r"empty.csv: no header"),
    }
    for name, (text, message) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(ValueError, match=message):
            load_edge_list(path, one_based=(name == "base.csv"))
    good = tmp_path / "good.csv"
    good.write_text("# a graph\nsource,action,target\n1,0,2\n1,1,3\n2,0,3\n")
    assert load_edge_list(good, one_based=True) == [(0, 0, 1), (0, 1, 2), (1, 0, 2)]
    assert load_edge_list(str(good)) == [(1, 0, 2), (1, 1, 3), (2, 0, 3)]


# ---------------------------------------------------------------------------------------------
# the generator
# ---------------------------------------------------------------------------------------------


def test_random_chain_graphs_have_the_properties_over_many_seeds():
    for seed in range(40):
        edges = random_chain_edges(seed=seed)
        check_chain_properties(58, edges, (0, 14, 18, 23), 37)


def test_random_chain_graph_other_sizes_and_distances():
    edges = random_chain_edges(30, seed=5, starts=(0, 1), goal=29, distance_range=(4, 8))
    check_chain_properties(30, edges, (0, 1), 29, lo=4, hi=8)
    edges = random_chain_edges(100, seed=6, starts=(10, 20, 30), goal=0, start_distances=(7, 12, 20))
    succ = successors(100, edges)
    assert [bfs_dist(succ, s, 0) for s in (10, 20, 30)] == [7, 12, 20]


def test_random_chain_graph_is_seeded():
    a, b, c = random_chain_graph(seed=11), random_chain_graph(seed=11), random_chain_graph(seed=12)
    for field in ("next_state", "probs", "reward", "action_mask", "terminal"):
        assert torch.equal(getattr(a, field), getattr(b, field))
    assert not torch.equal(a.next_state, c.next_state)


def test_random_chain_graph_mdp_matches_its_edges():
    edges = random_chain_edges(seed=4)
    mdp = random_chain_graph(seed=4, dtype=torch.float64)
    assert int(mdp.action_mask.sum()) == len(edges)
    for s, a, t in edges:
        assert mdp.next_state[s, a, 0] == t and mdp.reward[s, a, 0] == (100.0 if t == 37 else -1.0)


def test_violation_checker_can_fail():
    edges = random_chain_edges(seed=0)
    assert chain_graph_violations(58, edges, (0, 14, 18, 23), 37) == []
    trap = [e for e in edges if e[0] not in (1, 2)] + [(1, 0, 2), (2, 0, 1)]  # S2 <-> S3 only
    assert any("states [1, 2] cannot reach the goal" in p for p in chain_graph_violations(58, trap, (0, 14, 18, 23), 37))
    single = [e for e in edges if e[1] == 0]
    assert any("single action" in p for p in chain_graph_violations(58, single, (0, 14, 18, 23), 37))


def test_random_chain_graph_argument_errors():
    with pytest.raises(ValueError, match=r"the goal 3 must not be a start state"):
        random_chain_edges(seed=0, starts=(3, 4), goal=3)
    with pytest.raises(ValueError, match=r"state 99 \(a start or the goal\) outside \[0, 58\)"):
        random_chain_edges(seed=0, goal=99)
    with pytest.raises(ValueError, match=r"distance_range \(6, 7\) cannot hold 4 distinct lengths"):
        random_chain_edges(seed=0, distance_range=(6, 7))
    with pytest.raises(ValueError, match=r"action_size_probs must be 4 non-negative numbers"):
        random_chain_edges(seed=0, action_size_probs=(0.5, 0.5))
    with pytest.raises(RuntimeError, match=r"no graph with the required properties in 3 tries"):
        random_chain_edges(seed=0, action_size_probs=(1.0, 0.0, 0.0, 0.0), max_tries=3)


def test_docs_properties_table_matches_the_file():
    doc = (Path(__file__).parents[1] / "docs" / "markov58-graph.md").read_text()
    _, rows = read_file_plainly(markov58_path())
    succ = successors(58, [(s - 1, a, t - 1) for s, a, t in rows])
    sizes = [len(succ[s]) for s in range(58) if s != MARKOV58_GOAL]
    hist = re.search(r"\| number of states \(of 57\) \| (\d+) \| (\d+) \| (\d+) \| (\d+) \|", doc)
    assert [int(x) for x in hist.groups()] == [sizes.count(n) for n in (1, 2, 3, 4)]
    for s0 in MARKOV58_STARTS:
        row = re.search(rf"\| S{s0 + 1} +\| (\d+) +\| \*\*(\d+)\*\* +\| [\d.]+ +\| (\d+) +\| (\d+) +\|", doc)
        n, d, seen, unseen = (int(x) for x in row.groups())
        assert (n, d, seen, unseen) == (len(succ[s0]), bfs_dist(succ, s0, MARKOV58_GOAL), len(reach(succ, s0, MARKOV58_GOAL)),
                                        58 - len(reach(succ, s0, MARKOV58_GOAL)))
