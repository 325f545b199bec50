r"""Neural amplitude and value networks: |qa(s)> and V(s) for continuous observations.

The paper keeps one amplitude row per discrete state (eq. 6) and names better state-action
representations as future work (Sec. VI). Here a network maps an observation ``s`` (float
``[..., obs_dim]``) to the amplitude row

    alpha_theta(s) = z(s) / ||z(s)||,     z_x(s) = m_x(s) (1 + h_x(s)),                     (N1)

complex ``[..., A]``, with ``h_x(s)`` the complex output of the network and ``m_x(s)`` in {0, 1}
the action mask, so sum_x |alpha_x|^2 = 1 over the valid actions and a masked action has an
amplitude (hence a probability, eq. 7) of exactly zero. The output layer starts with weights of
scale ``init_scale`` (default 1e-2) and zero bias, so h ~ 0 and the first policy is the paper's
uniform superposition 1/sqrt(|A(s)|) (Sec. III-B initialisation).

Heads:

* ``"real"`` (default): a real MLP emits 2A numbers, read as ``[..., A, 2]`` and viewed as complex
  (``torch.view_as_complex``).
* ``"complex"``: the last hidden layer (width H, even) is read as H/2 complex features u and the
  head is a complex affine map h = W u + c, W complex ``[A, H/2]`` (a complex-valued layer:
  complex multiplication mixes real and imaginary parts). W and c are stored as real
  ``[..., 2]`` parameters so that ``module.to(dtype)`` and real-only optimisers keep the imaginary
  parts (TorchRL 0.14 note: ``nn.Module.to(torch.float64)`` drops the imaginary part of complex
  parameters).

Observations are standardised by fixed buffers, ``(s - loc) / scale`` (e.g. from an env spec's
bounds, :meth:`AmplitudeNetwork.from_spec`), before the first layer.

Checks (``check_inputs=True``, a host sync per call): the last observation dim must equal
``obs_dim``, observations must be finite, an action mask must be bool ``[..., A]`` broadcastable
to the batch and leave at least one valid action per row. Loading a ``state_dict`` of a different
architecture raises ``ValueError`` naming both architectures before anything is changed.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["AmplitudeNetwork", "ValueNetwork", "value_operator", "ACTIVATIONS"]

#: Activations by name (the architecture buffer stores the index).
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "gelu": nn.GELU, "silu": nn.SiLU}
_ACT_NAMES = tuple(ACTIVATIONS)
_HEADS = ("real", "complex")
_INITS = ("orthogonal", "xavier", "default")


def _check_obs(observation: torch.Tensor, obs_dim: int, who: str) -> None:
    if not isinstance(observation, torch.Tensor):
        raise TypeError(f"{who}: observation must be a torch.Tensor, got {type(observation).__name__}")
    if not observation.is_floating_point():
        raise TypeError(f"{who}: observation must be a real floating tensor, got dtype {observation.dtype}")
    if observation.ndim < 1 or observation.shape[-1] != obs_dim:
        raise ValueError(f"{who}: observation must have shape [..., {obs_dim}], got {tuple(observation.shape)}")
    bad = ~torch.isfinite(observation)
    if bool(bad.any()):
        idx = tuple(int(i) for i in bad.nonzero()[0])
        raise ValueError(f"{who}: observation contains a non-finite value {observation[idx].item()} at index {idx}")


def _check_mask(mask: torch.Tensor, batch: torch.Size, num_actions: int) -> None:
    if not isinstance(mask, torch.Tensor) or mask.dtype != torch.bool:
        got = type(mask).__name__ if not isinstance(mask, torch.Tensor) else f"dtype {mask.dtype}"
        raise TypeError(f"action_mask must be a bool tensor, got {got}")
    if mask.ndim < 1 or mask.shape[-1] != num_actions:
        raise ValueError(f"action_mask must have shape [..., {num_actions}], got {tuple(mask.shape)}")
    try:
        torch.broadcast_shapes(mask.shape[:-1], batch)
    except RuntimeError:
        raise ValueError(f"action_mask of shape {tuple(mask.shape)} does not broadcast to the batch {tuple(batch)}") from None
    empty = ~mask.any(-1)
    if bool(empty.any()):
        row = tuple(int(i) for i in empty.nonzero()[0])
        raise ValueError(f"action_mask row {row} has no valid action")


def _init_linear(layer: nn.Linear, init: str, gain: float) -> None:
    if init == "orthogonal":
        nn.init.orthogonal_(layer.weight, gain)
        nn.init.zeros_(layer.bias)
    elif init == "xavier":
        nn.init.xavier_uniform_(layer.weight, gain)
        nn.init.zeros_(layer.bias)
    # "default": PyTorch's own (Kaiming-uniform) initialisation


def _norm_buffers(module: nn.Module, obs_dim: int, loc, scale) -> None:
    loc = torch.zeros(obs_dim) if loc is None else torch.as_tensor(loc, dtype=torch.float32).reshape(-1)
    scale = torch.ones(obs_dim) if scale is None else torch.as_tensor(scale, dtype=torch.float32).reshape(-1)
    if loc.shape != (obs_dim,) or scale.shape != (obs_dim,):
        raise ValueError(f"obs_loc and obs_scale must have {obs_dim} entries, got {tuple(loc.shape)} and {tuple(scale.shape)}")
    if not bool(torch.isfinite(loc).all() & torch.isfinite(scale).all() & (scale > 0).all()):
        raise ValueError(f"obs_loc must be finite and obs_scale finite and > 0, got {loc.tolist()} and {scale.tolist()}")
    module.register_buffer("obs_loc", loc.clone())
    module.register_buffer("obs_scale", scale.clone())


def _spec_norm(spec) -> tuple[torch.Tensor, torch.Tensor]:
    """(loc, scale) ``[obs_dim]`` each from an observation spec's bounds (first batch row): the
    midpoint and half-width where both bounds are finite, and loc 0, scale 1 (no standardisation)
    in every other dimension, e.g. CartPole's velocities (bounds +-inf) or an ``Unbounded`` spec.
    For unbounded observations that are far from unit scale, pass ``obs_loc``/``obs_scale``
    yourself or standardise in the env (TorchRL's ``ObservationNorm`` or ``VecNorm`` transforms)."""
    dim = int(spec.shape[-1])
    space = getattr(spec, "space", None)
    if getattr(space, "low", None) is None or getattr(space, "high", None) is None:
        return torch.zeros(dim), torch.ones(dim)
    low = torch.as_tensor(space.low, dtype=torch.float32).reshape(-1, dim)[0]
    high = torch.as_tensor(space.high, dtype=torch.float32).reshape(-1, dim)[0]
    finite = torch.isfinite(low) & torch.isfinite(high) & torch.isfinite(high - low)
    loc = torch.where(finite, (high + low) / 2, 0.0)
    scale = torch.where(finite, ((high - low) / 2).clamp_min(1e-6), 1.0)
    return loc, scale


def _check_hidden(hidden) -> tuple[int, ...]:
    """``hidden`` as a tuple of positive int layer widths (``()``: no hidden layer). Refuses a bare int
    (write ``(64,)``), a float or bool width and widths < 1, naming the value."""
    if isinstance(hidden, (str, bytes)) or not isinstance(hidden, Sequence):
        raise TypeError(f"hidden must be a sequence of layer widths such as (64, 64), got {hidden!r}")
    if any(isinstance(h, bool) or not isinstance(h, numbers.Integral) or h < 1 for h in hidden):
        raise ValueError(f"hidden widths must be positive ints, got {tuple(hidden)!r}")
    return tuple(int(h) for h in hidden)


class _ArchitectureMixin:
    """A fixed-length int64 ``architecture`` buffer and a ``load_state_dict`` that checks it first."""

    def _describe(self, arch: Sequence[int]) -> str:  # overridden
        return str(list(arch))

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        mine = self.state_dict()
        arch = state_dict.get("architecture", None)
        if arch is None or tuple(arch.shape) != tuple(self.architecture.shape):
            raise ValueError(f"the checkpoint is not a {type(self).__name__} state_dict (no or wrong 'architecture' entry)")
        if not torch.equal(arch.cpu(), self.architecture.cpu()):
            raise ValueError(f"the checkpoint holds a different architecture: {self._describe(arch.tolist())}; "
                             f"this network is {self._describe(self.architecture.tolist())}")
        for key, value in mine.items():
            got = state_dict.get(key, None)
            if got is None:
                if strict:
                    raise ValueError(f"the checkpoint has no entry {key!r} (a different architecture?)")
                continue
            if tuple(got.shape) != tuple(value.shape):
                raise ValueError(f"checkpoint entry {key!r} has shape {tuple(got.shape)}, this network's is "
                                 f"{tuple(value.shape)}: a different architecture ({self._describe(self.architecture.tolist())})")
        return super().load_state_dict(state_dict, strict=strict, assign=assign)


class AmplitudeNetwork(_ArchitectureMixin, nn.Module):
    r"""observation ``[..., obs_dim]`` -> normalised complex amplitudes ``[..., A]`` (eq. N1).

    Args:
        obs_dim: observation size D.
        num_actions: A.
        hidden: hidden layer widths (empty: a linear model). With ``head="complex"`` the last width
            must be even.
        activation: a name in :data:`ACTIVATIONS` (default ``"tanh"``).
        head: ``"real"`` (2A real outputs viewed as complex) or ``"complex"`` (complex linear head).
        init: ``"orthogonal"`` (default, gain sqrt 2 for hidden layers), ``"xavier"`` or ``"default"``.
        init_scale: scale of the output layer's initial weights; small = near-uniform amplitudes.
        obs_loc, obs_scale: standardisation ``(s - loc) / scale``, ``[obs_dim]`` each.
        dtype: complex64 (default) or complex128 amplitudes (real parameters in float32/float64).
        check_inputs: validate shapes, finiteness and masks on every call.

    ``forward(observation, action_mask=None)``: observation float ``[..., D]``, action_mask bool
    ``[..., A]`` (True = valid) or None. Returns complex ``[..., A]`` with unit norm rows and
    exact zeros where the mask is False.
    """

    def __init__(self, obs_dim: int, num_actions: int, hidden: Sequence[int] = (64, 64), activation: str = "tanh",
                 head: str = "real", init: str = "orthogonal", init_scale: float = 0.01, obs_loc=None, obs_scale=None,
                 dtype: torch.dtype = torch.complex64, check_inputs: bool = True):
        super().__init__()
        for name, v in (("obs_dim", obs_dim), ("num_actions", num_actions)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        hidden = _check_hidden(hidden)
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {_ACT_NAMES}, got {activation!r}")
        if head not in _HEADS:
            raise ValueError(f"head must be one of {_HEADS}, got {head!r}")
        if init not in _INITS:
            raise ValueError(f"init must be one of {_INITS}, got {init!r}")
        if dtype not in (torch.complex64, torch.complex128):
            raise TypeError(f"dtype must be complex64 or complex128, got {dtype}")
        if not init_scale >= 0:
            raise ValueError(f"init_scale must be >= 0, got {init_scale}")
        if head == "complex" and (not hidden or hidden[-1] % 2):
            raise ValueError(f"head='complex' needs a last hidden width that is even, got hidden={hidden}")
        self.obs_dim, self.num_actions, self.hidden = obs_dim, num_actions, hidden
        self.activation, self.head, self.dtype = activation, head, dtype
        self.check_inputs = bool(check_inputs)
        real = torch.float32 if dtype == torch.complex64 else torch.float64
        _norm_buffers(self, obs_dim, obs_loc, obs_scale)
        layers: list[nn.Module] = []
        width = obs_dim
        for h in hidden:
            lin = nn.Linear(width, h, dtype=real)
            _init_linear(lin, init, 2 ** 0.5)
            layers += [lin, ACTIVATIONS[activation]()]
            width = h
        self.body = nn.Sequential(*layers)
        if head == "real":
            self.out = nn.Linear(width, 2 * num_actions, dtype=real)
            with torch.no_grad():
                _init_linear(self.out, "orthogonal" if init == "default" else init, 1.0)
                self.out.weight.mul_(init_scale)
                self.out.bias.zero_()
        else:
            k = width // 2
            w = torch.randn(num_actions, k, 2, dtype=real) * (init_scale / (2 * k) ** 0.5)
            self.out_weight = nn.Parameter(w)  # complex W [A, k] as real pairs
            self.out_bias = nn.Parameter(torch.zeros(num_actions, 2, dtype=real))
        self.register_buffer("architecture", torch.tensor(
            [obs_dim, num_actions, _HEADS.index(head), _ACT_NAMES.index(activation), len(hidden),
             0 if dtype == torch.complex64 else 1], dtype=torch.int64))

    @classmethod
    def from_spec(cls, observation_spec, action_spec, **kwargs) -> "AmplitudeNetwork":
        """Sizes from a TorchRL env's specs; ``obs_loc``/``obs_scale`` from the observation's bounds."""
        loc, scale = _spec_norm(observation_spec)
        kwargs.setdefault("obs_loc", loc)
        kwargs.setdefault("obs_scale", scale)
        return cls(int(observation_spec.shape[-1]), int(action_spec.space.n), **kwargs)

    def _describe(self, arch) -> str:
        d, a, h, act, n, dt = arch
        return (f"AmplitudeNetwork(obs_dim={d}, num_actions={a}, head={_HEADS[h]!r}, activation={_ACT_NAMES[act]!r}, "
                f"{n} hidden layers, {'complex64' if dt == 0 else 'complex128'})")

    def raw(self, observation: torch.Tensor) -> torch.Tensor:
        """h(s) of eq. (N1), complex ``[..., A]`` (no checks, no mask, not normalised)."""
        real = torch.float32 if self.dtype == torch.complex64 else torch.float64
        x = self.body(((observation - self.obs_loc) / self.obs_scale).to(real))
        if self.head == "real":
            return torch.view_as_complex(self.out(x).unflatten(-1, (self.num_actions, 2)).contiguous())
        u = torch.view_as_complex(x.unflatten(-1, (-1, 2)).contiguous())  # [..., H/2] complex features
        return u @ torch.view_as_complex(self.out_weight).transpose(0, 1) + torch.view_as_complex(self.out_bias)

    def forward(self, observation: torch.Tensor, action_mask: torch.Tensor | None = None) -> torch.Tensor:
        if self.check_inputs:
            _check_obs(observation, self.obs_dim, type(self).__name__)
            if action_mask is not None:
                _check_mask(action_mask, observation.shape[:-1], self.num_actions)
        z = 1 + self.raw(observation)
        if action_mask is not None:
            z = torch.where(action_mask, z, torch.zeros((), dtype=z.dtype, device=z.device))
        norm = (z.real.square() + z.imag.square()).sum(-1, keepdim=True).sqrt()
        tiny = torch.finfo(norm.dtype).tiny
        return (z / norm.clamp_min(tiny)).to(self.dtype)

    def extra_repr(self) -> str:
        return f"obs_dim={self.obs_dim}, num_actions={self.num_actions}, head={self.head!r}, dtype={self.dtype}"


class ValueNetwork(_ArchitectureMixin, nn.Module):
    """observation ``[..., obs_dim]`` -> V(s) ``[..., 1]``: an MLP on standardised observations.

    Same arguments as :class:`AmplitudeNetwork` where they apply (the output layer is initialised
    with ``init_scale`` too, so V starts near 0 as in the paper, Sec. IV). Checks the observation
    shape and finiteness when ``check_inputs`` (``TD0Estimator`` may call it under ``vmap``:
    keep ``check_inputs=False`` there; :class:`~qirl_torch.neural.NeuralQiRLLoss` checks first).
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64), activation: str = "tanh",
                 init: str = "orthogonal", init_scale: float = 0.01, obs_loc=None, obs_scale=None,
                 dtype: torch.dtype = torch.float32, check_inputs: bool = False):
        super().__init__()
        if isinstance(obs_dim, bool) or not isinstance(obs_dim, int) or obs_dim < 1:
            raise ValueError(f"obs_dim must be a positive int, got {obs_dim!r}")
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {_ACT_NAMES}, got {activation!r}")
        if init not in _INITS:
            raise ValueError(f"init must be one of {_INITS}, got {init!r}")
        hidden = _check_hidden(hidden)
        self.obs_dim, self.hidden, self.check_inputs = obs_dim, hidden, bool(check_inputs)
        _norm_buffers(self, obs_dim, obs_loc, obs_scale)
        layers: list[nn.Module] = []
        width = obs_dim
        for h in hidden:
            lin = nn.Linear(width, h, dtype=dtype)
            _init_linear(lin, init, 2 ** 0.5)
            layers += [lin, ACTIVATIONS[activation]()]
            width = h
        out = nn.Linear(width, 1, dtype=dtype)
        with torch.no_grad():
            _init_linear(out, "orthogonal" if init == "default" else init, 1.0)
            out.weight.mul_(init_scale)
            out.bias.zero_()
        self.net = nn.Sequential(*layers, out)
        self.register_buffer("architecture", torch.tensor([obs_dim, _ACT_NAMES.index(activation), len(hidden)], dtype=torch.int64))

    @classmethod
    def from_spec(cls, observation_spec, **kwargs) -> "ValueNetwork":
        loc, scale = _spec_norm(observation_spec)
        kwargs.setdefault("obs_loc", loc)
        kwargs.setdefault("obs_scale", scale)
        return cls(int(observation_spec.shape[-1]), **kwargs)

    def _describe(self, arch) -> str:
        d, act, n = arch
        return f"ValueNetwork(obs_dim={d}, activation={_ACT_NAMES[act]!r}, {n} hidden layers)"

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        if self.check_inputs:
            _check_obs(observation, self.obs_dim, type(self).__name__)
        return self.net(((observation - self.obs_loc) / self.obs_scale).to(self.obs_loc.dtype))


def value_operator(network: ValueNetwork, in_keys=("observation",), out_keys=("state_value",)):
    """``torchrl.modules.ValueOperator`` around a :class:`ValueNetwork` (the ``TD0Estimator`` value net)."""
    from torchrl.modules import ValueOperator

    if not isinstance(network, nn.Module):
        raise TypeError(f"network must be an nn.Module, got {type(network).__name__}")
    return ValueOperator(network, in_keys=list(in_keys), out_keys=list(out_keys))
