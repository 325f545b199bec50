r"""Neural QiRL as a TorchRL ``LossModule``: TD(0) for V and amplitude amplification as a fidelity target.

For a transition (s, a, r, s', terminated) the tabular QiRL update (Sec. III-B) is

    V(s) <- V(s) + eta (r + gamma V(s') - V(s))                                         (eq. 13)
    |qa(s)> <- Q^L |qa(s)>,   L = F(r, V(s'))                                     (eqs. 8-12)

With a network, neither can be assigned; each becomes a regression target.

* Value: ``loss_value = mean( (V_w(s) - y)^2 ) / 2``, y = r + gamma (1 - terminated) V_w'(s')
  computed by TorchRL's ``TD0Estimator`` (w' = w, or a target network's parameters with
  ``delay_value=True``, updated by the user with ``torchrl.objectives.SoftUpdate``/``HardUpdate``).
  The gradient step on this loss is eq. (13) with the optimiser's learning rate as eta.
* Amplitudes: the target row is the amplification of the network's own *detached* amplitudes
  for the chosen action,

      |t(s)> = amplify( sg[alpha_theta(s)], a, e ),                                          (N2)

  and ``loss_amplitude = mean( 1 - |<t(s)|alpha_theta(s)>|^2 )`` (infidelity). The infidelity is
  invariant under a global phase of either vector (which no measurement sees, eq. 7) and is 0 iff
  alpha_theta(s) = t(s) up to that phase, so its gradient moves the network's row toward the
  amplified row exactly as far as a table update would move it, and no further (as the
  quantum-inspired update, not a softmax score-function step).

  The evidence e is ``r + (1 - terminated) V(s')`` (``evidence="paper"``: the paper's
  F(r, V(s')), Sec. III-B) or the TD error ``r + gamma (1 - terminated) V(s') - V(s)``
  (``evidence="advantage"``, a baseline-corrected variant). Two amplification rules:

  - ``rule="grover"``: L = ceil(k e) (:class:`qirl_torch.PaperSchedule`), optionally capped at the
    Grover optimum (``grover_cap``), and t = Q(phi1, phi2)^L applied about the pre-update row
    (``qirl_torch.operator._amplify``, eq. 12);
  - ``rule="target_prob"`` (default): the chosen action's probability g goes to
    g + kappa (1 - g), kappa = clip(k e, 0, kappa_max) by phase matching
    (:func:`qirl_torch.amplify_to`); with ``shrink=True`` negative evidence shrinks it to
    g (1 - kappa'), kappa' = clip(-k e, 0, kappa_max) (:class:`qirl_torch.SignedTargetSchedule`).

  Rows with nothing to amplify have t = sg[alpha] and contribute zero gradient.

Keys (``set_keys``): ``observation``, ``action``, ``action_mask`` (None: no mask), and under
``"next"``: ``reward``, ``done``, ``terminated``; written by the estimator: ``value``
(``"state_value"``), ``advantage``, ``value_target``; ``mask`` (``("collector", "mask")``,
padding, optional). Batches are ``[*B, T]`` (collector layout) or flat ``[N]`` (replay-buffer
samples: TD(0) needs no time order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.objectives import LossModule
from torchrl.objectives.utils import ValueEstimators

from ..operator import _amplify
from ..phase_matching import DEFAULT_MAX_ITERATIONS, _amplify_set_to, _match_to
from ..schedules import GroverCap, MaxClamp, PaperSchedule
from .actor import AmplitudeActor

__all__ = ["AmplificationLoss", "NeuralQiRLLoss", "amplification_target", "infidelity"]

_RULES = ("target_prob", "grover")
_EVIDENCE = ("paper", "advantage")


def amplification_target(amplitudes: torch.Tensor, action: torch.Tensor, evidence: torch.Tensor, *,
                         rule: str = "target_prob", k: float = 0.01, kappa_max: float = 0.9, shrink: bool = False,
                         phi1: float = math.pi, phi2: float = math.pi, grover_cap: bool = True,
                         max_iterations: int | None = None) -> torch.Tensor:
    r"""The amplified row |t> of eq. (N2), complex ``[..., A]`` of the input dtype. No input checks.

    ``amplitudes`` complex ``[..., A]`` normalised; ``action`` int64 ``[...]``; ``evidence`` real
    ``[...]`` (r + V(s') or the TD error). ``rule="grover"``: Q(phi1, phi2)^L, L = ceil(k e)
    clamped at 0 (and at the Grover optimum int(pi/(4 theta) - 1/2) if ``grover_cap``, and at
    ``max_iterations``). ``rule="target_prob"``: phase-matched amplification to
    g + clip(k e, 0, kappa_max) (1 - g), or with ``shrink`` for e < 0 to g (1 - clip(-k e, 0, kappa_max)).
    Differentiable in ``amplitudes`` (the loss detaches them; gradcheck-tested).
    """
    probs = amplitudes.real.square() + amplitudes.imag.square()
    g = (probs.gather(-1, action.unsqueeze(-1)).squeeze(-1) / probs.sum(-1)).to(torch.float64)
    e = evidence.to(torch.float64)
    if rule == "grover":
        sched = PaperSchedule()
        if grover_cap:
            sched = GroverCap(sched)
        if max_iterations is not None:
            sched = MaxClamp(sched, max_iterations)
        L = sched(e, torch.zeros_like(e), g.detach(), torch.as_tensor(k, dtype=torch.float64))
        return _amplify(amplitudes, action, L, phi1, phi2)
    if rule != "target_prob":
        raise ValueError(f"rule must be one of {_RULES}, got {rule!r}")
    cap = DEFAULT_MAX_ITERATIONS if max_iterations is None else max_iterations
    kappa = (k * e).clamp(0, kappa_max)
    chosen = torch.nn.functional.one_hot(action, amplitudes.shape[-1]).bool()
    if not shrink:
        return _amplify_set_to(amplitudes, chosen, g + kappa * (1 - g), cap)
    down = (-k * e).clamp(0, kappa_max)
    t = torch.where(e >= 0, g + kappa * (1 - g), g * (1 - down)).clamp(0, 1)
    return _match_to(amplitudes, chosen, t, cap)


def _read_action(td: TensorDictBase, key) -> torch.Tensor:
    """The batch's actions as int64 indices ``[*batch]`` (one-hot ``[*batch, A]`` is read by argmax);
    TypeError for a non-integer dtype, ValueError for a wrong shape."""
    action = td.get(key)
    if action.is_floating_point() or action.is_complex() or action.dtype == torch.bool:
        raise TypeError(f"action must be an integer tensor, got dtype {action.dtype}")
    if action.ndim == td.ndim + 1:
        action = action.argmax(-1)
    if tuple(action.shape) != tuple(td.batch_size):
        raise ValueError(f"action must have shape {tuple(td.batch_size)}, got {tuple(action.shape)}")
    return action.to(torch.int64)


def infidelity(target: torch.Tensor, amplitudes: torch.Tensor) -> torch.Tensor:
    """1 - |<target|amplitudes>|^2 per row: real ``[...]`` from two complex ``[..., A]`` unit rows."""
    overlap = (target.conj() * amplitudes).sum(-1)
    return 1 - (overlap.real.square() + overlap.imag.square())


class NeuralQiRLLoss(LossModule):
    """``loss_value`` (TD(0) via ``TD0Estimator``) and ``loss_amplitude`` (infidelity to eq. N2).

    Args:
        actor_network: the :class:`AmplitudeActor` (its network is trained; its keys are reused).
        value_network: a TorchRL ``ValueOperator`` (e.g. :func:`qirl_torch.neural.value_operator`).
        gamma: discount (paper: 0.99).
        rule: ``"target_prob"`` (default) or ``"grover"`` (see the module docstring).
        evidence: ``"advantage"`` (default) or ``"paper"``.
        k: evidence scale (paper: 0.01). kappa_max: largest fraction of the remaining probability
            one target moves (< 1 keeps every action alive). shrink: use negative evidence too.
        phi1, phi2, grover_cap, max_iterations: for ``rule="grover"`` (and the cap for both).
        delay_value: keep target parameters for V(s') (update them with ``SoftUpdate``/``HardUpdate``).
        value_coef: weight of ``loss_value`` in :meth:`total` (the sum the optimiser minimises).
        check_inputs: validate observations and actions of every batch (a host sync).

    ``forward(batch)`` returns a TensorDict with ``loss_value``, ``loss_amplitude`` and, detached,
    ``td_error`` (mean), ``chosen_prob`` (mean g before the step), ``target_prob`` (mean |t_a|^2),
    ``fidelity`` (mean |<t|alpha>|^2). Minimise ``loss_value + loss_amplitude`` (or :meth:`total`).
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the batch; reward/done/terminated are read under ``"next"``."""

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        action_mask: NestedKey | None = None
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        value: NestedKey = "state_value"
        advantage: NestedKey = "advantage"
        value_target: NestedKey = "value_target"
        mask: NestedKey = ("collector", "mask")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0

    def __init__(self, actor_network: AmplitudeActor, value_network, *, gamma: float = 0.99, rule: str = "target_prob",
                 evidence: str = "advantage", k: float = 0.01, kappa_max: float = 0.9, shrink: bool = False,
                 phi1: float = math.pi, phi2: float = math.pi, grover_cap: bool = True, max_iterations: int | None = None,
                 delay_value: bool = False, value_coef: float = 1.0, check_inputs: bool = True):
        super().__init__()
        if not isinstance(actor_network, AmplitudeActor):
            raise TypeError(f"actor_network must be an AmplitudeActor, got {type(actor_network).__name__}")
        if rule not in _RULES:
            raise ValueError(f"rule must be one of {_RULES}, got {rule!r}")
        if evidence not in _EVIDENCE:
            raise ValueError(f"evidence must be one of {_EVIDENCE}, got {evidence!r}")
        if not 0 <= gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        if not k >= 0 or not 0 <= kappa_max <= 1:
            raise ValueError(f"need k >= 0 and kappa_max in [0, 1], got k={k}, kappa_max={kappa_max}")
        if not (0 <= phi1 <= math.pi and 0 <= phi2 <= math.pi):
            raise ValueError(f"phi1, phi2 must be in [0, pi], got {phi1}, {phi2}")
        self.actor_network = actor_network
        self.amplitude_network = actor_network.network
        self.delay_value = bool(delay_value)
        self.convert_to_functional(value_network, "value_network", create_target_params=self.delay_value)
        self.gamma, self.rule, self.evidence, self.k, self.kappa_max = float(gamma), rule, evidence, float(k), float(kappa_max)
        self.shrink, self.phi1, self.phi2 = bool(shrink), float(phi1), float(phi2)
        self.grover_cap, self.max_iterations = bool(grover_cap), max_iterations
        self.value_coef, self.check_inputs = float(value_coef), bool(check_inputs)
        self.set_keys(observation=actor_network.in_keys[0], action=actor_network._out[0],
                      action_mask=actor_network.mask_key, value=value_network.out_keys[0])

    # -- value estimator ---------------------------------------------------------------------------
    def make_value_estimator(self, value_type: ValueEstimators = None, **hyperparams):
        """TD(0) only (eq. 13), through TorchRL's ``TD0Estimator``."""
        from torchrl.objectives.value import TD0Estimator

        value_type = self.default_value_estimator if value_type is None else value_type
        if value_type != ValueEstimators.TD0:
            raise NotImplementedError(f"{type(self).__name__} supports the TD0 value estimator only, got {value_type}")
        self.value_type = value_type
        hyperparams.setdefault("gamma", self.gamma)
        est = TD0Estimator(value_network=self.value_network, **hyperparams)
        k = self.tensor_keys
        est.set_keys(advantage=k.advantage, value_target=k.value_target, value=k.value, reward=k.reward,
                     done=k.done, terminated=k.terminated)
        self._value_estimator = est
        return self

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        if getattr(self, "_value_estimator", None) is not None:
            k = self.tensor_keys
            self._value_estimator.set_keys(advantage=k.advantage, value_target=k.value_target, value=k.value,
                                           reward=k.reward, done=k.done, terminated=k.terminated)

    @property
    def in_keys(self):
        k = self.tensor_keys
        keys = [k.observation, k.action, ("next", k.observation), ("next", k.reward), ("next", k.done),
                ("next", k.terminated)]
        return keys + ([k.action_mask] if k.action_mask is not None else [])

    # -- checks ------------------------------------------------------------------------------------
    def _read(self, td: TensorDictBase):
        k = self.tensor_keys
        for key in (k.observation, k.action, ("next", k.observation), ("next", k.reward), ("next", k.terminated)):
            if td.get(key, None) is None:
                raise KeyError(f"the batch has no entry {key!r}; keys present: {sorted(map(str, td.keys(True, True)))}")
        if td.ndim < 1:
            raise ValueError("the batch must have at least one dimension ([*B, T] or [N]), got batch_size []")
        action = _read_action(td, k.action)
        A = self.amplitude_network.num_actions
        if self.check_inputs:
            from .networks import _check_obs

            _check_obs(td.get(k.observation), self.amplitude_network.obs_dim, "NeuralQiRLLoss")
            _check_obs(td.get(("next", k.observation)), self.amplitude_network.obs_dim, "NeuralQiRLLoss (next)")
            if action.numel() and (int(action.min()) < 0 or int(action.max()) >= A):
                bad = int(action.min()) if int(action.min()) < 0 else int(action.max())
                raise ValueError(f"action {bad} lies outside [0, {A})")
        return action

    # -- the loss ----------------------------------------------------------------------------------
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        action = self._read(tensordict)
        td = tensordict.select(*self.in_keys, strict=False)
        target_params = self.target_value_network_params if self.delay_value else self.value_network_params.detach()
        with torch.no_grad():
            self.value_estimator(td, params=self.value_network_params.detach(), target_params=target_params)
        value_target = td.get(k.value_target).detach()
        advantage = td.get(k.advantage).detach()
        with self.value_network_params.to_module(self.value_network):
            v = self.value_network(td.select(*self.value_network.in_keys).copy()).get(k.value)
        pad = tensordict.get(k.mask, None)
        weight = torch.ones(td.batch_size, device=v.device) if pad is None else pad.reshape(td.batch_size).to(v.dtype)
        count = weight.sum().clamp_min(1)
        loss_value = (0.5 * (v - value_target).square().reshape(td.batch_size) * weight).sum() / count

        mask = None if k.action_mask is None else tensordict.get(k.action_mask)
        amp = self.amplitude_network(tensordict.get(k.observation), mask)
        reward = tensordict.get(("next", k.reward)).reshape(td.batch_size)
        term = tensordict.get(("next", k.terminated)).reshape(td.batch_size).to(reward.dtype)
        if self.evidence == "paper":
            next_v = td.get(("next", k.value)).reshape(td.batch_size)
            e = reward + (1 - term) * next_v
        else:
            e = advantage.reshape(td.batch_size)
        with torch.no_grad():
            base = amp.detach().to(torch.complex128)
            target = amplification_target(base, action, e, rule=self.rule, k=self.k, kappa_max=self.kappa_max,
                                          shrink=self.shrink, phi1=self.phi1, phi2=self.phi2,
                                          grover_cap=self.grover_cap, max_iterations=self.max_iterations)
        inf = infidelity(target.to(amp.dtype), amp)
        loss_amplitude = (inf * weight).sum() / count
        with torch.no_grad():
            p = base.real.square() + base.imag.square()
            pt = target.real.square() + target.imag.square()
            g = p.gather(-1, action.unsqueeze(-1)).squeeze(-1)
            gt = pt.gather(-1, action.unsqueeze(-1)).squeeze(-1)

            def wmean(x):
                return ((x.to(torch.float64) * weight).sum() / count).to(torch.float32)

            info = {"td_error": wmean(advantage.reshape(td.batch_size)), "chosen_prob": wmean(g),
                    "target_prob": wmean(gt), "fidelity": wmean(1 - inf.detach())}
        return TensorDict({"loss_value": self.value_coef * loss_value, "loss_amplitude": loss_amplitude, **info},
                          batch_size=[])

    @staticmethod
    def total(losses: TensorDictBase) -> torch.Tensor:
        """The scalar to back-propagate: the sum of the entries whose names start with ``loss_``."""
        return sum(v for key, v in losses.items() if key.startswith("loss_"))


class AmplificationLoss(LossModule):
    r"""Neural QiRL in the on-policy form: regression onto the collecting policy's amplified rows.

    A batch collected by an :class:`AmplitudeActor` holds, per transition, the row the actor
    measured, ``alpha_old(s)`` (its ``"amplitudes"`` output), the action a and an advantage
    estimate A (e.g. TorchRL's ``GAE``, as for ``ClipPPOLoss``). The target row is that row with a
    amplified (A > 0) or shrunk (A < 0) by phase matching (Sec. III-A, Lemma 1):

        e = (A - mean A) / (std A + 1e-8)          (per (mini)batch, ``normalize_advantage``)
        t(s) = amplify_to(alpha_old(s), a, g + clip(k e, 0, kappa_max) (1 - g))      e >= 0
        t(s) = shrink_to(alpha_old(s), a, g (1 - clip(-k e, 0, kappa_max)))           e <  0   (N3)

    with g = |alpha_old,a(s)|^2, and

        loss_amplitude = mean( 1 - |<t(s)|alpha_theta(s)>|^2 )        (infidelity, as eq. N2)
        loss_critic    = critic_coef * mean( (V_w(s) - value_target)^2 )

    Unlike :class:`NeuralQiRLLoss` (the target is the amplification of the network's *current*
    row, so each optimiser step moves it by one small QiRL update and further steps compound), the
    target here is fixed for the whole batch: several epochs of minibatch steps move the network
    towards it and no further. So k and kappa_max bound how far one batch moves each row,
    as PPO's clip bounds its ratio, and the advantage normalisation makes k independent of the
    reward scale. The other actions keep their relative amplitudes (phase matching rescales the
    complement as a whole), so the update is the multiplicative one of the tabular rule.

    Args:
        actor_network: the :class:`AmplitudeActor` being trained.
        critic_network: a TorchRL ``ValueOperator`` (writes ``"state_value"``).
        k: scale of the normalised advantage (the fraction of the remaining probability one
            standard deviation of advantage moves). kappa_max: the largest such fraction.
        shrink: shrink the chosen action on negative advantage (else only amplify).
        normalize_advantage: standardise the advantages of each batch passed to ``forward``.
        critic_coef: weight of ``loss_critic``. entropy_coef: weight of ``loss_entropy`` =
            -entropy_coef * mean entropy of |alpha_theta|^2 (0: no such entry).
        check_inputs: validate every batch (a host sync): actions in ``[0, A)``, the collected
            rows ``[*B, A]``, finite and normalised (``|sum |alpha|^2 - 1| <= 1e-3``), advantages and
            value targets finite; a ``ValueError`` names the first bad value.

    Keys (``set_keys``): ``observation``, ``action``, ``amplitudes`` (the collected rows, complex
    ``[*B, A]`` or their real view ``[*B, A, 2]``), ``advantage``, ``value_target``, ``value``,
    ``action_mask`` (None: no mask). ``forward`` returns ``loss_amplitude``, ``loss_critic``
    (and ``loss_entropy``), and detached ``chosen_prob``, ``target_prob``, ``fidelity``, ``kl``
    (KL(old || new) of the measurement distributions, mean).
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the batch."""

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        amplitudes: NestedKey = "amplitudes"
        action_mask: NestedKey | None = None
        advantage: NestedKey = "advantage"
        value_target: NestedKey = "value_target"
        value: NestedKey = "state_value"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    default_value_estimator = ValueEstimators.GAE

    def __init__(self, actor_network: AmplitudeActor, critic_network, *, k: float = 0.5, kappa_max: float = 0.9,
                 shrink: bool = True, normalize_advantage: bool = True, critic_coef: float = 0.5,
                 entropy_coef: float = 0.0, max_iterations: int | None = None, check_inputs: bool = True):
        super().__init__()
        if not isinstance(actor_network, AmplitudeActor):
            raise TypeError(f"actor_network must be an AmplitudeActor, got {type(actor_network).__name__}")
        if not k >= 0 or not 0 <= kappa_max < 1:
            raise ValueError(f"need k >= 0 and kappa_max in [0, 1), got k={k}, kappa_max={kappa_max}")
        if not critic_coef >= 0 or not entropy_coef >= 0:
            raise ValueError(f"critic_coef and entropy_coef must be >= 0, got {critic_coef}, {entropy_coef}")
        self.actor_network = actor_network
        self.amplitude_network = actor_network.network
        self.critic_network = critic_network
        self.k, self.kappa_max, self.shrink = float(k), float(kappa_max), bool(shrink)
        self.normalize_advantage = bool(normalize_advantage)
        self.critic_coef, self.entropy_coef = float(critic_coef), float(entropy_coef)
        self.max_iterations = max_iterations
        self.check_inputs = bool(check_inputs)
        self.set_keys(observation=actor_network.in_keys[0], action=actor_network._out[0],
                      amplitudes=actor_network._out[2], action_mask=actor_network.mask_key,
                      value=critic_network.out_keys[0])

    def make_value_estimator(self, value_type: ValueEstimators = None, **hyperparams):
        """TorchRL's estimators on the critic (``GAE`` by default, as ``ClipPPOLoss``)."""
        from torchrl.objectives.value import GAE, TD0Estimator

        value_type = self.default_value_estimator if value_type is None else value_type
        cls = {ValueEstimators.GAE: GAE, ValueEstimators.TD0: TD0Estimator}.get(value_type)
        if cls is None:
            raise NotImplementedError(f"{type(self).__name__} supports GAE and TD0, got {value_type}")
        if cls is GAE:
            hyperparams.setdefault("lmbda", 0.95)
        hyperparams.setdefault("gamma", 0.99)
        self.value_type = value_type
        est = cls(value_network=self.critic_network, **hyperparams)
        k = self.tensor_keys
        est.set_keys(advantage=k.advantage, value_target=k.value_target, value=k.value, reward=k.reward,
                     done=k.done, terminated=k.terminated)
        self._value_estimator = est
        return self

    @property
    def in_keys(self):
        k = self.tensor_keys
        keys = [k.observation, k.action, k.amplitudes, k.advantage, k.value_target]
        return keys + ([k.action_mask] if k.action_mask is not None else [])

    def _check(self, td: TensorDictBase, action: torch.Tensor, old: torch.Tensor) -> None:
        k, A = self.tensor_keys, self.amplitude_network.num_actions
        if tuple(old.shape) != (*td.batch_size, A):
            raise ValueError(f"the collected amplitudes {k.amplitudes!r} must have shape {(*td.batch_size, A)}, "
                             f"got {tuple(old.shape)}")
        if action.numel() and (int(action.min()) < 0 or int(action.max()) >= A):
            bad = int(action.min()) if int(action.min()) < 0 else int(action.max())
            raise ValueError(f"action {bad} lies outside [0, {A})")
        if not bool(torch.isfinite(torch.view_as_real(old)).all()):
            raise ValueError(f"the collected amplitudes {k.amplitudes!r} hold NaN or inf")
        norm = old.abs().square().sum(-1)
        if norm.numel() and float((norm - 1).abs().max()) > 1e-3:
            i = int((norm - 1).abs().argmax())
            raise ValueError(f"the collected amplitudes {k.amplitudes!r} are not normalised: sum |alpha|^2 = "
                             f"{float(norm.reshape(-1)[i]):.6g} in row {i}")
        for key in (k.advantage, k.value_target):
            v = td.get(key)
            if not bool(torch.isfinite(v).all()):
                raise ValueError(f"{key!r} holds NaN or inf, e.g. {float(v[~torch.isfinite(v)][0])}")

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        for key in (k.observation, k.action, k.amplitudes, k.advantage, k.value_target):
            if tensordict.get(key, None) is None:
                hint = " (run the value estimator first: loss.value_estimator(batch))" if key in (k.advantage, k.value_target) else ""
                raise KeyError(f"the batch has no entry {key!r}{hint}; keys present: "
                               f"{sorted(map(str, tensordict.keys(True, True)))}")
        action = _read_action(tensordict, k.action)
        old = tensordict.get(k.amplitudes)
        if not old.is_complex():
            old = torch.view_as_complex(old.contiguous())
        old = old.detach().to(torch.complex128)
        if self.check_inputs:
            self._check(tensordict, action, old)
        old = old / old.abs().square().sum(-1, keepdim=True).sqrt()  # float32 rounding of the stored row
        adv = tensordict.get(k.advantage).detach().reshape(tensordict.batch_size).to(torch.float64)
        if self.normalize_advantage and adv.numel() > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        with torch.no_grad():
            target = amplification_target(old, action, adv, rule="target_prob", k=self.k, kappa_max=self.kappa_max,
                                          shrink=self.shrink, max_iterations=self.max_iterations)
        mask = None if k.action_mask is None else tensordict.get(k.action_mask)
        amp = self.amplitude_network(tensordict.get(k.observation), mask)
        inf = infidelity(target.to(amp.dtype), amp)
        out = {"loss_amplitude": inf.mean()}
        v = self.critic_network(tensordict.select(*self.critic_network.in_keys).copy()).get(k.value)
        vt = tensordict.get(k.value_target).detach()
        out["loss_critic"] = self.critic_coef * (v.reshape(vt.shape) - vt).square().mean()
        probs = amp.real.square() + amp.imag.square()
        if self.entropy_coef > 0:
            ent = -(probs * probs.clamp_min(1e-30).log()).sum(-1)
            out["loss_entropy"] = -self.entropy_coef * ent.mean()
        with torch.no_grad():
            p_old = old.real.square() + old.imag.square()
            p_t = target.real.square() + target.imag.square()
            p_new = probs.detach().to(torch.float64)
            pick = action.unsqueeze(-1)
            kl = (p_old * (p_old.clamp_min(1e-30).log() - p_new.clamp_min(1e-30).log())).sum(-1)
            out.update(chosen_prob=p_old.gather(-1, pick).mean().float(), target_prob=p_t.gather(-1, pick).mean().float(),
                       fidelity=(1 - inf.detach()).mean().float(), kl=kl.mean().float())
        return TensorDict(out, batch_size=[])
