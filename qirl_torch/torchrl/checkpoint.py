"""Atomic checkpoints of the TorchRL modules, generator states and extra tensors.

A checkpoint is a dict of tensors and plain containers, so it loads with
``torch.load(weights_only=True)``::

    {"format": "qirl_torch.torchrl", "version": 1,
     "modules": {name: module.state_dict()},         # tables, policy (seed, counter), update, ...
     "generators": {name: generator.get_state()},    # e.g. a TabularEnv's transition generator
     "extra": {name: tensor}}                         # e.g. the env's current states

The policy's counter-based streams (:mod:`qirl_torch.rng`) *are* its RNG state (seed and counter
buffers), so restoring the modules restores the action draws; generators cover what draws from
a ``torch.Generator`` (the env). Writing goes to a temporary file in the same folder, flushed
and fsynced, then ``os.replace``-d over the target: an interrupted save leaves the previous
checkpoint untouched. With ``keep_previous`` the replaced checkpoint is kept as ``PATH.prev``.
Loading checks every shape and dtype before it changes anything: a checkpoint of a different
table shape raises ``ValueError`` and leaves the modules as they were; an unreadable file
(truncated, corrupted, not a checkpoint) raises :class:`CheckpointError`.
"""

from __future__ import annotations

import os
import tempfile

import torch
from torch import nn

FORMAT = "qirl_torch.torchrl"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file could not be read (truncated, corrupted, or not a qirl_torch.torchrl checkpoint)."""


def save_checkpoint(path: str, modules: dict[str, nn.Module], generators: dict[str, torch.Generator] | None = None,
                    extra: dict[str, torch.Tensor] | None = None, keep_previous: bool = True) -> None:
    """Write the modules' ``state_dict``s, generator states and extra tensors to ``path`` atomically."""
    for name, module in modules.items():
        if not isinstance(module, nn.Module):
            raise TypeError(f"modules[{name!r}] must be an nn.Module, got {type(module).__name__}")
    state = {
        "format": FORMAT,
        "version": VERSION,
        "modules": {name: {k: v.detach().clone() for k, v in m.state_dict().items()} for name, m in modules.items()},
        "generators": {name: g.get_state() for name, g in (generators or {}).items()},
        "extra": {name: torch.as_tensor(v).detach().clone() for name, v in (extra or {}).items()},
    }
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".ckpt-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(state, fh)
            fh.flush()
            os.fsync(fh.fileno())
        if keep_previous and os.path.exists(path):
            os.replace(path, path + ".prev")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_checkpoint(path: str, map_location=None) -> dict:
    """Load and validate the container of a checkpoint (``weights_only=True``); raise :class:`CheckpointError`."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"no checkpoint at {path!r}")
    try:
        state = torch.load(path, weights_only=True, map_location=map_location)
    except Exception as exc:
        hint = f"; the previous checkpoint is at {path + '.prev'!r}" if os.path.exists(path + ".prev") else ""
        raise CheckpointError(f"checkpoint {path!r} could not be read ({type(exc).__name__}: {exc}){hint}") from exc
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path!r} is not a {FORMAT} checkpoint")
    if state.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path!r} has version {state.get('version')!r}, expected {VERSION}")
    return state


def load_checkpoint(path: str, modules: dict[str, nn.Module], generators: dict[str, torch.Generator] | None = None,
                    map_location=None) -> dict:
    """Restore what :func:`save_checkpoint` wrote into ``modules`` and ``generators``; return the extras.

    Every module and generator named must be in the file, with the same keys, shapes and dtypes;
    nothing is changed unless all of them match.
    """
    state = read_checkpoint(path, map_location)
    saved = state["modules"]
    for name, module in modules.items():
        if name not in saved:
            raise ValueError(f"checkpoint {path!r} has no module {name!r} (has {sorted(saved)})")
        mine, theirs = module.state_dict(), saved[name]
        if set(mine) != set(theirs):
            raise ValueError(f"checkpoint module {name!r} has entries {sorted(theirs)}, this module {sorted(mine)}")
        for key, value in mine.items():
            got = theirs[key]
            if tuple(got.shape) != tuple(value.shape) or got.dtype != value.dtype:
                raise ValueError(f"checkpoint {name}.{key} is {got.dtype} {tuple(got.shape)}, this module's is "
                                 f"{value.dtype} {tuple(value.shape)} (a different table shape?)")
    for name in (generators or {}):
        if name not in state["generators"]:
            raise ValueError(f"checkpoint {path!r} has no generator {name!r} (has {sorted(state['generators'])})")
    for name, module in modules.items():
        module.load_state_dict(saved[name])
    for name, g in (generators or {}).items():
        g.set_state(state["generators"][name])
    return state["extra"]


def tabular_env_state(env) -> tuple[dict, dict]:
    """(extra tensors, generators) that resume a ``qirl_envs.TabularEnv`` mid-episode."""
    return {"env_state": env.state.clone(), "env_step_count": env.step_count.clone()}, {"env": env._rng}


def restore_tabular_env_state(env, extra: dict) -> None:
    """Put a ``TabularEnv`` back into the states saved by :func:`tabular_env_state` (generator separately)."""
    env.state = extra["env_state"].to(env.device).clone()
    env.step_count = extra["env_step_count"].to(env.device).clone()
    env._update_action_mask()
