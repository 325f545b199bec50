"""A plain training loop for :class:`NeuralQiRLLoss` and a first-episode evaluator for episodic envs.

Both are thin: the loop is TorchRL's ``Collector`` feeding the loss module and a standard
``torch.optim`` optimiser (on-policy by default; with a replay buffer each batch is also stored and
``updates_per_batch`` minibatches are sampled from it), and the evaluator steps a batched env until
every robot has finished its first episode.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn.probabilistic import InteractionType, set_interaction_type

from ..validation import check_count

__all__ = ["train_neural_qirl", "train_on_policy", "evaluate_policy"]


def _check_frames(total_frames, frames_per_batch, env) -> None:
    """Refuse frame counts a collector would misread (TorchRL's ``total_frames`` < 0 means "run forever")."""
    check_count(total_frames, "total_frames")
    check_count(frames_per_batch, "frames_per_batch")
    if frames_per_batch % env.batch_size.numel():
        raise ValueError(f"frames_per_batch {frames_per_batch} must be a multiple of the env batch {tuple(env.batch_size)}")


def _descend(optimizer, params, losses, max_grad_norm) -> None:
    """One optimiser step on the sum of the ``loss_*`` entries, gradient norm clipped over ``params``."""
    optimizer.zero_grad()
    sum(v for key, v in losses.items() if key.startswith("loss_")).backward()
    if max_grad_norm is not None:
        torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
    optimizer.step()


def train_neural_qirl(env, actor, loss_module, optimizer, *, total_frames: int, frames_per_batch: int,
                      replay_buffer=None, updates_per_batch: int = 1, minibatch_size: int | None = None,
                      target_updater=None, max_grad_norm: float | None = 1.0, callback=None) -> list[dict]:
    """Collect ``total_frames`` with ``actor`` on ``env`` and minimise ``loss_module.total`` after each batch.

    Args:
        env: a batched TorchRL env (batch ``[B]``; ``frames_per_batch`` a multiple of B).
        actor: the policy the collector runs (an :class:`AmplitudeActor`).
        loss_module: a :class:`NeuralQiRLLoss` whose amplitude network is the actor's.
        optimizer: e.g. ``torch.optim.Adam(loss_module.parameters(), lr)``.
        replay_buffer: optional ``torchrl.data.ReplayBuffer`` (e.g. ``TensorDictReplayBuffer`` on
            ``LazyTensorStorage``): batches are flattened into it and each update samples
            ``minibatch_size`` transitions from it; otherwise each update uses the whole batch.
        updates_per_batch: optimiser steps per collected batch.
        target_updater: ``SoftUpdate``/``HardUpdate`` of the loss (``delay_value=True``); stepped after each update.
        max_grad_norm: gradient-norm clip (None: no clipping).
        callback: ``callback(step, batch, losses)`` after each batch (e.g. logging, evaluation).

    Returns: one dict of floats per batch (the loss module's outputs, plus ``frames``).
    """
    from torchrl.collectors import Collector

    _check_frames(total_frames, frames_per_batch, env)
    check_count(updates_per_batch, "updates_per_batch")
    collector = Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=total_frames,
                          auto_register_policy_transforms=False)
    history, frames = [], 0
    params = [p for group in optimizer.param_groups for p in group["params"]]
    try:
        for step, batch in enumerate(collector):
            frames += batch.numel()
            if replay_buffer is not None:
                replay_buffer.extend(batch.reshape(-1))
            for _ in range(updates_per_batch):
                data: TensorDictBase = batch if replay_buffer is None else replay_buffer.sample(minibatch_size)
                losses = loss_module(data)
                _descend(optimizer, params, losses, max_grad_norm)
                if target_updater is not None:
                    target_updater.step()
            row = {key: float(v.detach()) for key, v in losses.items()}
            row["frames"] = frames
            history.append(row)
            if callback is not None:
                callback(step, batch, losses)
    finally:
        collector.shutdown()
    return history


def train_on_policy(env, actor, loss_module, optimizer, *, total_frames: int, frames_per_batch: int,
                    epochs: int = 4, minibatches: int = 4, anneal_lr: bool = True, max_grad_norm: float | None = 0.5,
                    generator: torch.Generator | None = None, callback=None) -> list[dict]:
    """PPO's loop for any loss with a value estimator: :class:`AmplificationLoss` or TorchRL's ``ClipPPOLoss``.

    Per collected batch (``[*B, T]``): the loss's value estimator (``GAE`` by default) writes the
    advantages and value targets, then ``epochs`` passes over ``minibatches`` random minibatches
    of the flattened batch each take one optimiser step on the sum of the ``loss_*`` entries. The
    same loop therefore trains one amplitude network by amplitude amplification or by PPO's
    clipped objective (the ablation of docs/neural.md). It runs ``max(total_frames // frames_per_batch, 1)``
    batches: a remainder below one batch is not collected, and a total below one batch still trains one
    (the returned ``frames`` say how many).

    Args:
        env, actor: a batched TorchRL env and its policy (the collector's).
        loss_module: has ``value_estimator`` and returns ``loss_*`` entries.
        optimizer: a ``torch.optim`` optimiser over ``loss_module.parameters()``.
        anneal_lr: decay every group's learning rate linearly to 0 over the batches.
        max_grad_norm: gradient-norm clip over the optimiser's parameters (None: none).
        generator: ``torch.Generator`` for the minibatch permutations (None: seeded 0).
        callback: ``callback(step, batch, losses)`` after each batch.

    Returns: one dict of floats per batch (the last minibatch's outputs, plus ``frames``).
    """
    from torchrl.collectors import Collector

    _check_frames(total_frames, frames_per_batch, env)
    if epochs < 1 or minibatches < 1:
        raise ValueError(f"epochs and minibatches must be >= 1, got {epochs}, {minibatches}")
    n_batches = max(total_frames // frames_per_batch, 1)
    generator = torch.Generator().manual_seed(0) if generator is None else generator
    base_lr = [group["lr"] for group in optimizer.param_groups]
    params = [p for group in optimizer.param_groups for p in group["params"]]
    collector = Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=n_batches * frames_per_batch,
                          auto_register_policy_transforms=False)
    history, frames = [], 0
    try:
        for step, batch in enumerate(collector):
            frames += batch.numel()
            if anneal_lr:
                for group, lr in zip(optimizer.param_groups, base_lr):
                    group["lr"] = lr * (1 - step / n_batches)
            with torch.no_grad():
                loss_module.value_estimator(batch)
            flat = batch.reshape(-1)
            for _ in range(epochs):
                for idx in torch.randperm(flat.numel(), generator=generator).chunk(minibatches):
                    losses = loss_module(flat[idx])
                    _descend(optimizer, params, losses, max_grad_norm)
            row = {key: float(v.detach()) for key, v in losses.items() if v.numel() == 1}
            row["frames"] = frames
            history.append(row)
            if callback is not None:
                callback(step, batch, losses)
    finally:
        collector.shutdown()
        for group, lr in zip(optimizer.param_groups, base_lr):
            group["lr"] = lr
    return history


@torch.no_grad()
def evaluate_policy(env, policy, *, max_steps: int | None = None, mode=InteractionType.DETERMINISTIC,
                    record=None) -> dict:
    """Run every robot of ``env`` (batch ``[B]``) to the end of its first episode.

    An episode ends ``terminated`` with a positive last reward (success: the goal), ``terminated``
    with a negative last reward (collision), or ``truncated`` (time-out). ``mode``: the exploration
    type (DETERMINISTIC: most probable action; RANDOM: measurement). ``record(env)``: called after
    the reset and after every step (e.g. to store poses for trajectory plots).

    Returns ``{"success": bool [B], "collision": bool [B], "steps": int64 [B]}`` (steps of the
    first episode).
    """
    if max_steps is not None:
        check_count(max_steps, "max_steps")   # 0 or < 0 would return an all-False result without a step
    B = env.batch_size.numel()
    td = env.reset()
    if record is not None:
        record(env)
    finished = torch.zeros(B, dtype=torch.bool)
    success = torch.zeros(B, dtype=torch.bool)
    collision = torch.zeros(B, dtype=torch.bool)
    steps = torch.zeros(B, dtype=torch.int64)
    limit = max_steps if max_steps is not None else 10**9
    t = 0
    with set_interaction_type(mode):
        while not bool(finished.all()) and t < limit:
            td = policy(td)
            td, td_next = env.step_and_maybe_reset(td)
            if record is not None:
                record(env)
            nxt = td.get("next")
            r = nxt.get("reward").reshape(B).cpu()
            term = nxt.get("terminated").reshape(B).cpu()
            done = nxt.get("done").reshape(B).cpu()
            new = done & ~finished
            steps = torch.where(~finished, steps + 1, steps)
            success |= new & term & (r > 0)
            collision |= new & term & (r < 0)
            finished |= done
            td = td_next
            t += 1
    return {"success": success, "collision": collision, "steps": steps}
