"""Atomic checkpoints of the TorchRL modules, generator states and extra tensors.

A checkpoint is a dict of tensors and plain containers, so it loads with
``torch.load(weights_only=True)``::

    {"format": "qirl_torch.torchrl", "version": 1,
     "modules": {name: module.state_dict()},         # tables, policy (seed, counter), update, ...
     "generators": {name: generator.get_state()},    # e.g. a TabularEnv's transition generator
     "extra": {name: tensor}}                         # e.g. the env's current states

The policy's counter-based streams (:mod:`qirl_torch.rng`) *are* its RNG state (seed and counter
buffers), so restoring the modules restores the action draws; generators cover what draws from
a ``torch.Generator`` (the env). Writing is the library's one checkpoint writer
(:func:`qirl_torch.checkpoint_io.write_checkpoint`: temporary file, fsync, ``os.replace``, fsync
of the folder): an interrupted save leaves the previous checkpoint untouched. With
``keep_previous`` the replaced checkpoint is kept as ``PATH.prev`` (hard-linked first, so PATH
never goes missing). Loading is all or nothing: shapes, dtypes, the modules' own value checks
and the generator states are tried before anything changes (a refusal puts back the
modules already loaded); a checkpoint of a
different table shape raises ``ValueError``; an unreadable or malformed file (truncated,
corrupted, not a checkpoint, a missing ``"modules"``) raises :class:`CheckpointError`.
"""

from __future__ import annotations

import torch
from torch import nn

from ..checkpoint_io import CheckpointError, read_checkpoint as _read_file, require, write_checkpoint

FORMAT = "qirl_torch.torchrl"
VERSION = 1


def save_checkpoint(path: str, modules: dict[str, nn.Module], generators: dict[str, torch.Generator] | None = None,
                    extra: dict[str, torch.Tensor] | None = None, keep_previous: bool = True) -> None:
    """Write the modules' ``state_dict``s, generator states and extra tensors to ``path`` atomically
    (:func:`qirl_torch.checkpoint_io.write_checkpoint`)."""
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
    write_checkpoint(state, path, keep_previous=keep_previous)


def read_checkpoint(path: str, map_location=None) -> dict:
    """Load and validate the container of a checkpoint (``weights_only=True``); raise :class:`CheckpointError`."""
    state = _read_file(path, map_location, kind=FORMAT)
    if state.get("format") != FORMAT:
        raise CheckpointError(f"{path!r} is not a {FORMAT} checkpoint (format {state.get('format')!r})")
    if state.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path!r} has version {state.get('version')!r}, expected {VERSION}")
    where = f"checkpoint {path!r}"
    for group in ("modules", "generators", "extra"):
        require(state, group, dict, where)
    for name, sd in state["modules"].items():
        if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
            raise CheckpointError(f"{where}: modules[{name!r}] must be a dict of tensors")
    for group in ("generators", "extra"):
        for name, t in state[group].items():
            if not isinstance(t, torch.Tensor):
                raise CheckpointError(f"{where}: {group}[{name!r}] must be a tensor, got {type(t).__name__}")
    return state


def load_checkpoint(path: str, modules: dict[str, nn.Module], generators: dict[str, torch.Generator] | None = None,
                    map_location=None) -> dict:
    """Restore what :func:`save_checkpoint` wrote into ``modules`` and ``generators``; return the extras.

    Every module and generator named must be in the file, with the same keys, shapes and dtypes.
    All or nothing: the generator states are tried on scratch generators first, then the modules
    are loaded (each runs its own value checks); if one refuses, the modules loaded before it are
    put back from copies taken first, and the generators are untouched."""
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
    for name, g in (generators or {}).items():
        if name not in state["generators"]:
            raise ValueError(f"checkpoint {path!r} has no generator {name!r} (has {sorted(state['generators'])})")
        scratch = torch.Generator(device=g.device)
        try:
            scratch.set_state(state["generators"][name])
        except (RuntimeError, TypeError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {path!r}: generator {name!r} has an invalid state ({exc})") from exc
    backups = {name: {k: v.detach().clone() for k, v in m.state_dict().items()} for name, m in modules.items()}
    loaded = []
    try:  # the modules' own value checks run in load_state_dict; a failure puts back what was loaded
        for name, module in modules.items():
            loaded.append(name)
            module.load_state_dict(saved[name])
    except BaseException:
        for name in loaded:
            modules[name].load_state_dict(backups[name])
        raise
    for name, g in (generators or {}).items():
        g.set_state(state["generators"][name])
    return state["extra"]


def tabular_env_state(env) -> tuple[dict, dict]:
    """(extra tensors, generators) that resume a ``qirl_envs.TabularEnv`` mid-episode."""
    return ({"env_state": env.state.clone(), "env_step_count": env.step_count.clone(),
             "env_episode_terminated": env.episode_terminated.clone()}, {"env": env._rng})


def restore_tabular_env_state(env, extra: dict) -> None:
    """Put a ``TabularEnv`` back into the states saved by :func:`tabular_env_state` (generator separately)."""
    env.state = extra["env_state"].to(env.device).clone()
    env.step_count = extra["env_step_count"].to(env.device).clone()
    done = extra.get("env_episode_terminated")  # absent in files written before per-transition termination
    env.episode_terminated = (torch.zeros_like(env.state, dtype=torch.bool) if done is None
                              else done.to(device=env.device, dtype=torch.bool).clone())
    env._update_action_mask()
