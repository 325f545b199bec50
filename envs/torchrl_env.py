"""A batched TorchRL environment over a :class:`~qirl_envs.tabular.TabularMDP`.

B independent learners, each in its own episode of the same MDP (e.g. the Sec. IV-B graph of
:mod:`qirl_envs.markov58`), stepped together by :func:`qirl_envs.tabular.step`.

Keys (batch size ``[B]``):

- ``"observation"``: the state, int64 ``[B]`` (``obs_encoding="index"``) or one-hot int64
  ``[B, S]`` (``"one_hot"``);
- ``"action_mask"``: bool ``[B, A]``, the valid actions A(s) of the current state;
- ``"step_count"``: int64 ``[B, 1]``, transitions since the learner's last reset;
- ``"action"``: int64 ``[B]`` (``action_encoding="index"``) or one-hot ``[B, A]`` (``"one_hot"``);
- ``("next", "reward")`` float ``[B, 1]``; ``"terminated"`` (the transition terminated:
  :func:`qirl_envs.tabular.step`'s per-transition flag, i.e. it entered a terminal state in the
  MDP's state form, or the outcome's own ``terminated`` in its transition form), ``"truncated"``
  (``max_episode_steps`` reached without terminating) and ``"done"`` (either), bool ``[B, 1]``.
  Truncation never sets ``terminated``, so TD targets bootstrap through it.

The action spec's mask follows the current state, so ``env.rand_action``, ``env.rollout(n)``
without a policy and ``torchrl.envs.utils.RandomPolicy(env.action_spec)`` sample valid actions
only, also through a ``TransformedEnv`` (``StepCounter``, ``RewardSum``, ``ActionMask``, ...): the
spec is a :class:`StateMaskCategorical` (:class:`StateMaskOneHot` for one-hot actions), whose
clones share one mask tensor and whose ``update_mask`` writes into it in place. TorchRL's
transformed envs, policies and collectors hold clones of the base env's action spec; with a stock
``Categorical`` they would keep the mask of the moment they were built (docs/torchrl.md,
"Transforms and the action mask"). A learner whose episode terminated waits for a reset: stepping
it raises (``episode_terminated``). In a terminal state it has no valid action (its row of the
*spec* mask then allows every action so that sampling the whole batch still works, while its
``"action_mask"`` observation is all False); after a terminating transition into a non-terminal
state (transition form) ``"action_mask"`` shows that state's actions. Learned policies should read
``"action_mask"``; :class:`MaskedRandomPolicy` draws uniform valid actions from it with its own
generator. Stochastic transitions draw their uniforms from an env-local ``torch.Generator``
(seeded by ``seed`` / ``set_seed``).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from .tabular import TabularMDP, step, validate_mdp

_ENCODINGS = ("index", "one_hot")


def _no_empty_rows(mask: torch.Tensor) -> torch.Tensor:
    """Rows without a valid action (terminal states) allow every action, so a batch can be sampled."""
    return torch.where(mask.any(-1, keepdim=True), mask, True)


class _SharedMask:
    """Mixin for TorchRL's discrete specs: clones share the mask; ``update_mask`` writes in place.

    ``TransformedEnv``, ``RandomPolicy`` and the collectors work on *clones* of the env's action
    spec. Sharing the mask tensor between the clones keeps every one of them at the current
    state's valid actions, whichever object (the env, or TorchRL's ``ActionMask`` transform on a
    clone) calls ``update_mask``. A spec rebuilt with another shape or device (``expand``,
    ``to("cuda")``, a ``ParallelEnv``) gets its own copy of the mask and no longer follows.
    """

    def clone(self):
        out = super().clone()
        if getattr(self, "mask", None) is not None:
            out.mask = self.mask
        return out

    def update_mask(self, mask):
        if mask is not None:
            mask = _no_empty_rows(torch.as_tensor(mask, dtype=torch.bool, device=self.device))
            if getattr(self, "mask", None) is not None:
                try:
                    self.mask.copy_(mask.expand_as(self.mask))
                    return
                except RuntimeError:  # another shape, or a mask that is an expanded view
                    pass
        super().update_mask(mask)


class StateMaskCategorical(_SharedMask, Categorical):
    """``Categorical`` action spec of :class:`TabularEnv`: its mask (A(s) of the current states) is
    shared with its clones and updated in place (see :class:`_SharedMask`)."""


class StateMaskOneHot(_SharedMask, OneHot):
    """``OneHot`` action spec of :class:`TabularEnv`, mask shared as in :class:`StateMaskCategorical`."""


class TabularEnv(EnvBase):
    """Batched episodes of a tabular MDP (one learner per batch entry).

    Args:
        mdp: the MDP (validated, moved to ``device``).
        batch_size: B, the number of learners.
        start_states: the start state of every learner (int) or of each one (int64 ``[B]``), e.g.
            ``torch.tensor(MARKOV58_STARTS).repeat_interleave(B // 4)``; must not be terminal.
        max_episode_steps: truncate an episode after this many transitions (None: never).
        obs_encoding: ``"index"`` (int64 ``[B]``) or ``"one_hot"`` (int64 ``[B, S]``).
        action_encoding: ``"index"`` (int64 ``[B]``) or ``"one_hot"`` (int64 ``[B, A]``).
        device: torch device of the env and of its MDP copy (default: the MDP's).
        seed: seeds the transition generator (None: a fixed default seed of 0).

    Attributes:
        mdp: the MDP on ``device`` (successor table ``mdp.next_state [S, A, K]``, ``mdp.reward``,
            ``mdp.probs``, ``mdp.action_mask``, ``mdp.terminal``): what a TD baseline needs.
        start_states: int64 ``[B]``.
        state: int64 ``[B]``, the current state of each learner.
        episode_terminated: bool ``[B]``, whether each learner's last transition terminated (it
            must be reset before it steps again).
    """

    def __init__(
        self,
        mdp: TabularMDP,
        batch_size: int = 1,
        start_states: int | torch.Tensor = 0,
        max_episode_steps: int | None = None,
        obs_encoding: str = "index",
        action_encoding: str = "index",
        device=None,
        seed: int | None = None,
    ):
        validate_mdp(mdp)
        device = torch.device(device) if device is not None else mdp.device
        B = int(batch_size)
        if B < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        for name, enc in (("obs_encoding", obs_encoding), ("action_encoding", action_encoding)):
            if enc not in _ENCODINGS:
                raise ValueError(f"{name} must be one of {_ENCODINGS}, got {enc!r}")
        if max_episode_steps is not None and int(max_episode_steps) < 1:
            raise ValueError(f"max_episode_steps must be >= 1 or None, got {max_episode_steps}")
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.mdp = mdp.to(device)
        self.obs_encoding = obs_encoding
        self.action_encoding = action_encoding
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.start_states = self._check_starts(start_states, B)
        self.state = self.start_states.clone()
        self.step_count = torch.zeros(B, dtype=torch.int64, device=device)
        self.episode_terminated = torch.zeros(B, dtype=torch.bool, device=device)
        self._rng = torch.Generator(device=device)
        self._rng.manual_seed(0 if seed is None else int(seed))
        self._make_specs()
        self._update_action_mask()

    # -- specs ------------------------------------------------------------------------------------

    def _make_specs(self) -> None:
        B, S, A, dev = self.batch_size[0], self.mdp.num_states, self.mdp.num_actions, self.device
        if self.obs_encoding == "index":
            obs = Categorical(S, shape=(B,), dtype=torch.int64, device=dev)
        else:
            obs = OneHot(S, shape=(B, S), dtype=torch.int64, device=dev)
        horizon = self.max_episode_steps if self.max_episode_steps is not None else torch.iinfo(torch.int64).max
        self.observation_spec = Composite(
            observation=obs,
            action_mask=Binary(n=A, shape=(B, A), dtype=torch.bool, device=dev),
            step_count=Bounded(0, horizon, shape=(B, 1), dtype=torch.int64, device=dev),
            shape=(B,),
            device=dev,
        )
        mask = torch.ones(B, A, dtype=torch.bool, device=dev)  # a full tensor: updated in place
        if self.action_encoding == "index":
            self.action_spec = StateMaskCategorical(A, shape=(B,), dtype=torch.int64, device=dev, mask=mask)
        else:
            self.action_spec = StateMaskOneHot(A, shape=(B, A), dtype=torch.int64, device=dev, mask=mask)
        self.reward_spec = Unbounded(shape=(B, 1), dtype=self.mdp.reward.dtype, device=dev)
        flag = dict(shape=(B, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(
            done=Categorical(2, **flag), terminated=Categorical(2, **flag), truncated=Categorical(2, **flag),
            shape=(B,), device=dev,
        )

    def _update_action_mask(self) -> None:
        """Point the action spec's mask at A(state) (all actions for learners in terminal states)."""
        self.input_spec["full_action_spec", "action"].update_mask(self.mdp.action_mask[self.state])

    # -- EnvBase API ------------------------------------------------------------------------------

    def _observation(self) -> dict:
        obs = self.state
        if self.obs_encoding == "one_hot":
            obs = torch.nn.functional.one_hot(obs, self.mdp.num_states).to(torch.int64)
        return {
            "observation": obs,
            "action_mask": self.mdp.action_mask[self.state],
            "step_count": self.step_count.unsqueeze(-1).clone(),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            which = torch.ones(B, dtype=torch.bool, device=self.device)
        else:
            which = reset.reshape(B, -1).any(-1).to(self.device)
        self.state = torch.where(which, self.start_states, self.state)
        self.step_count = torch.where(which, 0, self.step_count)
        self.episode_terminated = self.episode_terminated & ~which
        self._update_action_mask()
        false = torch.zeros(B, 1, dtype=torch.bool, device=self.device)
        out = self._observation()
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._action_index(tensordict.get("action"))
        terminal_now = self.mdp.terminal[self.state]
        if terminal_now.any():
            b = int(terminal_now.nonzero()[0])
            raise ValueError(f"learner {b} is in terminal state {int(self.state[b])}: reset it before stepping")
        if self.episode_terminated.any():
            b = int(self.episode_terminated.nonzero()[0])
            raise ValueError(f"the episode of learner {b} terminated (in state {int(self.state[b])}): reset it before stepping")
        valid = self.mdp.action_mask[self.state, action]
        if not valid.all():
            b = int((~valid).nonzero()[0])
            allowed = self.mdp.action_mask[self.state[b]].nonzero().flatten().tolist()
            raise ValueError(
                f"invalid action {int(action[b])} for learner {b} in state {int(self.state[b])} "
                f"(valid actions: {allowed})"
            )
        u = None
        if not self.mdp.deterministic:
            u = torch.rand(self.batch_size, generator=self._rng, device=self.device, dtype=torch.float64)
        next_state, reward, terminated = step(self.mdp, self.state, action, u)
        self.state = next_state
        self.step_count = self.step_count + 1
        self.episode_terminated = terminated
        if self.max_episode_steps is None:
            truncated = torch.zeros_like(terminated)
        else:
            truncated = ~terminated & (self.step_count >= self.max_episode_steps)
        self._update_action_mask()
        out = self._observation()
        out.update(
            reward=reward.unsqueeze(-1),
            done=(terminated | truncated).unsqueeze(-1),
            terminated=terminated.unsqueeze(-1),
            truncated=truncated.unsqueeze(-1),
        )
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self._rng = torch.Generator(device=self.device)
        if seed is None:
            self._rng.seed()
        else:
            self._rng.manual_seed(int(seed))

    # -- helpers ----------------------------------------------------------------------------------

    def _action_index(self, action: torch.Tensor) -> torch.Tensor:
        B, A = self.batch_size[0], self.mdp.num_actions
        if action is None:
            raise ValueError("the input tensordict has no 'action' entry")
        if action.is_floating_point() or action.is_complex():
            raise ValueError(f"action must be an integer tensor, got dtype {action.dtype}")
        if self.action_encoding == "one_hot":
            if tuple(action.shape) != (B, A):
                raise ValueError(f"one-hot action must have shape {(B, A)}, got {tuple(action.shape)}")
            hot = action.to(torch.int64)
            if ((hot != 0) & (hot != 1)).any() or not (hot.sum(-1) == 1).all():
                b = int(((hot.sum(-1) != 1) | ((hot != 0) & (hot != 1)).any(-1)).nonzero()[0])
                raise ValueError(f"one-hot action of learner {b} is not one-hot: {hot[b].tolist()}")
            return hot.argmax(-1)
        if tuple(action.shape) != (B,):
            raise ValueError(f"action must have shape {(B,)}, got {tuple(action.shape)}")
        action = action.to(torch.int64)
        bad = (action < 0) | (action >= A)
        if bad.any():
            b = int(bad.nonzero()[0])
            raise ValueError(f"invalid action {int(action[b])} for learner {b}: actions lie in [0, {A})")
        return action

    def _check_starts(self, start_states, B: int) -> torch.Tensor:
        S = self.mdp.num_states
        if isinstance(start_states, torch.Tensor):
            if start_states.is_floating_point() or start_states.is_complex() or start_states.dtype == torch.bool:
                raise TypeError(f"start_states must be an int or an int64 tensor [B], got dtype {start_states.dtype}")
            starts = start_states.to(device=self.device, dtype=torch.int64).reshape(-1)
            if starts.numel() == 1:
                starts = starts.expand(B)
            if tuple(starts.shape) != (B,):
                raise ValueError(f"start_states must have shape ({B},), got {tuple(start_states.shape)}")
        else:
            starts = torch.full((B,), int(start_states), dtype=torch.int64, device=self.device)
        if int(starts.min()) < 0 or int(starts.max()) >= S:
            bad = int(starts.min()) if int(starts.min()) < 0 else int(starts.max())
            raise ValueError(f"start_states must lie in [0, {S}), got {bad}")
        if self.mdp.terminal[starts].any():
            bad = int(starts[self.mdp.terminal[starts]][0])
            raise ValueError(f"start state {bad} is terminal")
        return starts.clone()


class MaskedRandomPolicy:
    """Uniform random valid actions: reads ``"action_mask"`` (bool ``[B, A]``), writes ``"action"``.

    Args:
        action_encoding: ``"index"`` (int64 ``[B]``) or ``"one_hot"`` (int64 ``[B, A]``), as the env's.
        generator: a ``torch.Generator`` on the data's device (None: torch's global generator).

    Rows without a valid action (learners in a terminal state) get action 0.
    """

    def __init__(self, action_encoding: str = "index", generator: torch.Generator | None = None):
        if action_encoding not in _ENCODINGS:
            raise ValueError(f"action_encoding must be one of {_ENCODINGS}, got {action_encoding!r}")
        self.action_encoding = action_encoding
        self.generator = generator

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        mask = tensordict.get("action_mask")
        weights = torch.where(mask.any(-1, keepdim=True), mask, torch.arange(mask.shape[-1], device=mask.device) == 0)
        action = torch.multinomial(weights.reshape(-1, mask.shape[-1]).to(torch.float32), 1, generator=self.generator)
        action = action.reshape(mask.shape[:-1])
        if self.action_encoding == "one_hot":
            action = torch.nn.functional.one_hot(action, mask.shape[-1]).to(torch.int64)
        tensordict.set("action", action)
        return tensordict
