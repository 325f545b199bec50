"""The neural amplitude policy as a TensorDict module, with the tabular policy's interface.

:class:`AmplitudeActor` is :class:`qirl_torch.torchrl.TabularPolicy` with the table replaced by an
:class:`~qirl_torch.neural.AmplitudeNetwork`: same keys, same exploration semantics, so a user swaps
one for the other without touching the collector loop. Per call, for the observation s of every
batch entry (batch ``[*batch]``):

* ``"probs"`` = |alpha_theta(s)|^2 (eq. 7), float32 ``[*batch, A]``;
* ``"amplitudes"`` = alpha_theta(s): complex ``[*batch, A]`` (``amplitude_format="complex"``,
  the default, as the tabular policy; never put into an env spec: TorchRL specs cannot hold
  complex values) or its real view float ``[*batch, A, 2]`` (``amplitude_format="real"``,
  ``torch.view_as_real``: safe under ``td.float()`` and ``torch.compile``);
* ``"action"``: under ``ExplorationType.RANDOM`` (what collectors set) a
  measurement (eq. 7), i.e. inverse-CDF sampling from a counter-based uniform
  ``rng.uniform(stream_key(seed + n, STREAM_ACTION), counter)`` for flat entry n; under any other
  exploration type (DETERMINISTIC, MODE, MEAN) the most probable action (ties to the lowest
  index). Outside a collector and any ``set_exploration_type`` the actor is greedy
  (``default_interaction_type=DETERMINISTIC``, as TorchRL's ``ProbabilisticActor``). int64 index
  or one-hot as the action spec says;
* ``"action_log_prob"`` = log |alpha_a(s)|^2 when ``return_log_prob``.

An optional ``mask_key`` (e.g. ``"action_mask"``) is read and passed to the network: masked actions
have probability exactly 0 and are never sampled. The ``counter`` buffer counts sampling calls and
is part of the ``state_dict``, so a restored actor continues the same random stream.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.nn.probabilistic import InteractionType, interaction_type

from .. import rng
from ..amplitudes import sample_categorical
from .networks import AmplitudeNetwork

__all__ = ["AmplitudeActor", "amplitude_actor"]


def _action_encoding(spec, num_actions: int) -> str:
    from ..torchrl.policy import _action_encoding as encoding

    return encoding(spec, num_actions, policy="an amplitude policy", owner="the network", hint="")


class AmplitudeActor(TensorDictModuleBase):
    """Measurement of a neural amplitude row as a TensorDict policy.

    Args:
        network: the :class:`AmplitudeNetwork` (trained by :class:`~qirl_torch.neural.NeuralQiRLLoss`).
        spec: the env's action spec (index vs one-hot actions); ``None``: index actions.
        seed: int, the base of the counter-based action streams (entry n uses ``seed + n``).
        in_keys: ``[observation_key]``; out_keys: ``[action, probs, amplitudes]``.
        mask_key: key of a bool ``[*batch, A]`` action mask in the input, or None.
        amplitude_format: ``"complex"`` or ``"real"`` (see the module docstring).
        return_log_prob, log_prob_key, default_interaction_type: as TorchRL's ``ProbabilisticActor``.
    """

    def __init__(self, network: AmplitudeNetwork, *, spec=None, seed: int = 0, in_keys=("observation",),
                 out_keys=("action", "probs", "amplitudes"), mask_key=None, amplitude_format: str = "complex",
                 return_log_prob: bool = True, log_prob_key="action_log_prob",
                 default_interaction_type=InteractionType.DETERMINISTIC):
        super().__init__()
        if not isinstance(network, AmplitudeNetwork):
            raise TypeError(f"network must be an AmplitudeNetwork, got {type(network).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**62:
            raise ValueError(f"seed must be an int in [0, 2^62), got {seed!r}")
        if amplitude_format not in ("complex", "real"):
            raise ValueError(f"amplitude_format must be 'complex' or 'real', got {amplitude_format!r}")
        self.network = network
        if spec is not None and hasattr(spec, "values") and not hasattr(spec, "space"):  # a Composite
            spec = spec[list(out_keys)[0]]
        self.action_spec = spec
        self.action_encoding = _action_encoding(spec, network.num_actions)
        self.in_keys = list(in_keys)
        if len(self.in_keys) != 1:
            raise ValueError(f"in_keys must name one observation key, got {self.in_keys}")
        self.mask_key = mask_key
        if mask_key is not None:
            self.in_keys.append(mask_key)
        out_keys = list(out_keys)
        if len(out_keys) != 3:
            raise ValueError(f"out_keys must name [action, probs, amplitudes], got {out_keys}")
        self._out = out_keys
        if spec is not None:  # as ProbabilisticActor: the collector reads a Composite keyed by the action
            from torchrl.data import Composite

            self.spec = Composite({out_keys[0]: spec}, shape=spec.shape[:-1] if self.action_encoding == "one_hot" else spec.shape)
        else:
            self.spec = None
        self.return_log_prob = bool(return_log_prob)
        self.log_prob_key = log_prob_key
        self.out_keys = out_keys + ([log_prob_key] if self.return_log_prob else [])
        self.amplitude_format = amplitude_format
        self.default_interaction_type = InteractionType(default_interaction_type)
        self.register_buffer("seed", torch.tensor(seed, dtype=torch.int64))
        self.register_buffer("counter", torch.zeros((), dtype=torch.int64))

    # -- reading -----------------------------------------------------------------------------------
    def _inputs(self, td: TensorDictBase):
        obs = td.get(self.in_keys[0], None)
        if obs is None:
            raise KeyError(f"the tensordict has no observation entry {self.in_keys[0]!r} "
                           f"(keys: {sorted(map(str, td.keys(True, True)))})")
        mask = None
        if self.mask_key is not None:
            mask = td.get(self.mask_key, None)
            if mask is None:
                raise KeyError(f"the tensordict has no action-mask entry {self.mask_key!r}")
        return obs, mask

    def amplitudes(self, td: TensorDictBase) -> torch.Tensor:
        """alpha_theta(s), complex ``[*batch, A]`` (differentiable)."""
        obs, mask = self._inputs(td)
        return self.network(obs, mask)

    def get_dist(self, td: TensorDictBase) -> torch.distributions.Distribution:
        """The measurement's distribution, probs |alpha_theta(s)|^2 (eq. 7), differentiable:
        ``Categorical`` over action indices, or ``OneHotCategorical`` where the action spec is
        one-hot (as ``GymEnv("CartPole-v1")``'s), so that ``dist.log_prob(td["action"])`` reads the
        actions this actor wrote. This is the interface TorchRL's ``ClipPPOLoss``/``PPOLoss``/
        ``A2CLoss`` call (``actor.get_dist(td)``), which therefore train an amplitude network
        unchanged."""
        a = self.amplitudes(td)
        probs = (a.real.square() + a.imag.square()).to(torch.float32)
        if self.action_encoding == "one_hot":
            return torch.distributions.OneHotCategorical(probs=probs)
        return torch.distributions.Categorical(probs=probs)

    @property
    def log_prob_keys(self) -> list:
        """As ``ProbabilisticTensorDictModule.log_prob_keys`` (the PPO and A2C losses read it)."""
        return [self.log_prob_key]

    @property
    def dist_sample_keys(self) -> list:
        """As ``ProbabilisticTensorDictModule.dist_sample_keys``: the action key."""
        return [self._out[0]]

    def _uniforms(self, n: int, device) -> torch.Tensor:
        c = int(self.counter)
        self.counter.add_(1)
        seeds = self.seed.to(device) + torch.arange(n, device=device)
        return rng.uniform(rng.stream_key(seeds, rng.STREAM_ACTION), c)

    # -- forward -----------------------------------------------------------------------------------
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        amp = self.amplitudes(tensordict)
        probs = amp.real.square() + amp.imag.square()
        batch = probs.shape[:-1]
        mode = interaction_type() or self.default_interaction_type
        flat = probs.detach().reshape(-1, probs.shape[-1])
        if mode == InteractionType.RANDOM:
            action = sample_categorical(flat, self._uniforms(flat.shape[0], flat.device))
        else:
            action = flat.argmax(-1)
        action = action.reshape(batch)
        out = action
        if self.action_encoding == "one_hot":
            out = torch.nn.functional.one_hot(action, probs.shape[-1]).to(torch.int64)
        tensordict.set(self._out[0], out)
        tensordict.set(self._out[1], probs.to(torch.float32))
        tensordict.set(self._out[2], amp if self.amplitude_format == "complex" else torch.view_as_real(amp))
        if self.return_log_prob:
            chosen = probs.gather(-1, action.unsqueeze(-1)).squeeze(-1)
            tensordict.set(self.log_prob_key, chosen.log().to(torch.float32))
        return tensordict

    def extra_repr(self) -> str:
        return (f"in_keys={self.in_keys}, out_keys={self.out_keys}, amplitude_format={self.amplitude_format!r}, "
                f"action_encoding={self.action_encoding!r}")


def amplitude_actor(env, *, hidden=(64, 64), activation: str = "tanh", head: str = "real", seed: int = 0,
                    observation_key="observation", network_kwargs=None, **actor_kwargs) -> AmplitudeActor:
    """An :class:`AmplitudeActor` sized from ``env``'s specs (observation standardised by its bounds).

    ``torch.manual_seed`` decides the network's initial weights; ``seed`` the action streams.
    """
    net = AmplitudeNetwork.from_spec(env.observation_spec[observation_key], env.action_spec, hidden=hidden,
                                     activation=activation, head=head, **(network_kwargs or {}))
    return AmplitudeActor(net, spec=env.action_spec, seed=seed, in_keys=(observation_key,), **actor_kwargs)
