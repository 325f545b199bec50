"""Tests of qirl_torch.neural: amplitude network, actor, NeuralQiRLLoss, a learned 1-D corridor."""

from __future__ import annotations

import math
import warnings

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn.probabilistic import InteractionType, set_interaction_type

warnings.filterwarnings("ignore", category=DeprecationWarning)
torchrl = pytest.importorskip("torchrl")

from torchrl.data import Bounded, Categorical, Composite, Unbounded  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

from qirl_torch import amplify, amplify_to, probabilities  # noqa: E402
from qirl_torch.neural import (  # noqa: E402
    AmplitudeActor,
    AmplitudeNetwork,
    NeuralQiRLLoss,
    ValueNetwork,
    amplification_target,
    amplitude_actor,
    evaluate_policy,
    infidelity,
    train_neural_qirl,
    value_operator,
)

torch.set_num_threads(1)


class Corridor1D(EnvBase):
    """A 1-D corridor: position x in [0, 1], start uniform in [0.3, 0.5], actions left/stay/right
    (dx = -0.1, 0, +0.1, plus N(0, 0.01) noise). Goal x >= 0.95: +10, terminated; wall x <= 0.05:
    -10, terminated; -0.1 per step; truncated after 20 steps. Observation [x, x^2] + sensor noise."""

    def __init__(self, batch: int = 8, seed: int = 0):
        super().__init__(batch_size=torch.Size([batch]))
        B = batch
        self.observation_spec = Composite(observation=Bounded(low=0.0, high=1.0, shape=(B, 2)), shape=(B,))
        self.action_spec = Categorical(3, shape=(B,), dtype=torch.int64)
        self.reward_spec = Unbounded(shape=(B, 1))
        self.done_spec = Composite(done=Categorical(2, shape=(B, 1), dtype=torch.bool),
                                   terminated=Categorical(2, shape=(B, 1), dtype=torch.bool),
                                   truncated=Categorical(2, shape=(B, 1), dtype=torch.bool), shape=(B,))
        self.gen = torch.Generator()
        self._set_seed(seed)
        self.x = torch.zeros(B)
        self.t = torch.zeros(B, dtype=torch.int64)

    def _set_seed(self, seed):
        self.gen.manual_seed(int(seed))

    def _obs(self):
        x = (self.x + 0.01 * torch.randn(self.x.shape, generator=self.gen)).clamp(0, 1)
        return torch.stack([x, x * x], -1)

    def _reset(self, td=None, **kw):
        B = self.batch_size[0]
        new = 0.3 + 0.2 * torch.rand(B, generator=self.gen)
        if td is not None and "_reset" in td.keys():
            m = td.get("_reset").reshape(B)
            self.x = torch.where(m, new, self.x)
            self.t = torch.where(m, 0, self.t)
        else:
            self.x, self.t = new, torch.zeros(B, dtype=torch.int64)
        z = torch.zeros(B, 1, dtype=torch.bool)
        return TensorDict({"observation": self._obs(), "done": z, "terminated": z.clone(), "truncated": z.clone()},
                          batch_size=self.batch_size)

    def _step(self, td):
        a = td.get("action").reshape(-1)
        self.x = (self.x + 0.1 * (a - 1) + 0.01 * torch.randn(self.x.shape, generator=self.gen)).clamp(0, 1)
        self.t = self.t + 1
        goal, wall = self.x >= 0.95, self.x <= 0.05
        term = goal | wall
        trunc = (self.t >= 20) & ~term
        r = torch.where(goal, 10.0, torch.where(wall, -10.0, -0.1))
        return TensorDict({"observation": self._obs(), "reward": r[:, None], "done": (term | trunc)[:, None],
                           "terminated": term[:, None], "truncated": trunc[:, None]}, batch_size=self.batch_size)


def make(seed=0, hidden=(16, 16), head="real", **loss_kw):
    torch.manual_seed(seed)
    env = Corridor1D(8, seed)
    net = AmplitudeNetwork.from_spec(env.observation_spec["observation"], env.action_spec, hidden=hidden, head=head)
    actor = AmplitudeActor(net, spec=env.action_spec, seed=seed)
    value = value_operator(ValueNetwork.from_spec(env.observation_spec["observation"], hidden=hidden))
    return env, actor, NeuralQiRLLoss(actor, value, gamma=0.95, **loss_kw)


# ---------------------------------------------------------------------------------------- network
@pytest.mark.parametrize("head", ["real", "complex"])
def test_outputs_normalised_near_uniform_and_masked_exactly_zero(head):
    torch.manual_seed(0)
    net = AmplitudeNetwork(5, 4, hidden=(8, 6), head=head)
    obs = torch.randn(3, 7, 5)
    amp = net(obs)
    assert amp.shape == (3, 7, 4) and amp.dtype == torch.complex64
    p = amp.abs().square()
    torch.testing.assert_close(p.sum(-1), torch.ones(3, 7), atol=1e-6, rtol=0)
    assert (p - 0.25).abs().max() < 0.05  # near the uniform superposition at initialisation
    mask = torch.rand(3, 7, 4) < 0.5
    mask[..., 2] = True
    pm = net(obs, mask).abs().square()
    assert bool((pm[~mask] == 0).all())
    torch.testing.assert_close(pm.sum(-1), torch.ones(3, 7), atol=1e-6, rtol=0)


def test_masked_actions_never_sampled_and_gradients_finite():
    env, actor, loss = make(0)
    td = env.reset()
    mask = torch.tensor([[True, False, True]]).expand(8, 3).clone()
    td.set("action_mask", mask)
    actor_m = AmplitudeActor(actor.network, spec=env.action_spec, seed=1, mask_key="action_mask")
    for _ in range(50):
        out = actor_m(td.clone())
        assert bool((out["action"] != 1).all())
        assert bool((out["probs"][:, 1] == 0).all())
    amp = actor.network(td["observation"], mask)
    (amp.abs().square()[:, 0].sum() + amp.real.sum()).backward()
    for p in actor.network.parameters():
        assert p.grad is not None and bool(torch.isfinite(p.grad).all())


def test_bad_inputs_raise_clear_errors():
    net = AmplitudeNetwork(3, 4, hidden=(8,))
    with pytest.raises(ValueError, match=r"shape \[\.\.\., 3\], got \(2, 5\)"):
        net(torch.zeros(2, 5))
    with pytest.raises(ValueError, match="non-finite value nan at index"):
        net(torch.tensor([[0.0, float("nan"), 1.0]]))
    with pytest.raises(ValueError, match="non-finite value inf"):
        net(torch.tensor([[0.0, float("inf"), 1.0]]))
    with pytest.raises(ValueError, match=r"action_mask row \(1,\) has no valid action"):
        net(torch.zeros(2, 3), torch.tensor([[True, False, False, False], [False] * 4]))
    with pytest.raises(TypeError, match="action_mask must be a bool tensor"):
        net(torch.zeros(2, 3), torch.ones(2, 4))
    with pytest.raises(ValueError, match="head must be one of"):
        AmplitudeNetwork(3, 4, head="polar")
    with pytest.raises(ValueError, match="even"):
        AmplitudeNetwork(3, 4, hidden=(7,), head="complex")


@pytest.mark.parametrize("hidden, error, message", [
    (64, TypeError, "hidden must be a sequence of layer widths such as \\(64, 64\\), got 64"),   # used to be "'int' object is not iterable"
    ("64", TypeError, "got '64'"),
    ((0,), ValueError, r"hidden widths must be positive ints, got \(0,\)"),
    ((8, -3), ValueError, r"got \(8, -3\)"),
    ((64.5,), ValueError, r"got \(64.5,\)"),   # used to be truncated to 64
    ((True,), ValueError, r"got \(True,\)"),
])
@pytest.mark.parametrize("make", [lambda h: AmplitudeNetwork(3, 4, hidden=h), lambda h: ValueNetwork(3, hidden=h)],
                         ids=["amplitude", "value"])
def test_bad_hidden_widths_are_refused_by_value(make, hidden, error, message):
    with pytest.raises(error, match=message):   # ValueNetwork accepted (0,) and (-3,) without a word
        make(hidden)


def test_checkpoint_of_a_different_architecture_is_rejected_unchanged(tmp_path):
    torch.manual_seed(0)
    a = AmplitudeNetwork(3, 4, hidden=(8, 8))
    before = {k: v.clone() for k, v in a.state_dict().items()}
    for other in (AmplitudeNetwork(3, 4, hidden=(8, 16)), AmplitudeNetwork(3, 4, hidden=(8, 8), activation="relu"),
                  AmplitudeNetwork(3, 4, hidden=(8, 8), head="complex"), AmplitudeNetwork(3, 5, hidden=(8, 8))):
        path = tmp_path / "ckpt.pt"
        torch.save(other.state_dict(), path)
        with pytest.raises(ValueError, match="different architecture"):
            a.load_state_dict(torch.load(path, weights_only=True))
        for k, v in a.state_dict().items():
            assert torch.equal(v, before[k])
    with pytest.raises(ValueError, match="not a AmplitudeNetwork"):
        a.load_state_dict(ValueNetwork(3).state_dict())
    b = AmplitudeNetwork(3, 4, hidden=(8, 8))
    b.load_state_dict(a.state_dict())
    x = torch.randn(5, 3)
    assert torch.equal(a(x), b(x))


# ---------------------------------------------------------------------------------------- actor
def test_actor_keys_modes_and_determinism():
    env, actor, _ = make(0)
    td = env.reset()
    out = actor(td.clone())
    assert set(out.keys()) >= {"action", "probs", "amplitudes", "action_log_prob"}
    assert out["amplitudes"].dtype == torch.complex64 and out["probs"].shape == (8, 3)
    torch.testing.assert_close(out["action_log_prob"], out["probs"].gather(-1, out["action"][:, None]).squeeze(-1).log())
    real = AmplitudeActor(actor.network, spec=env.action_spec, amplitude_format="real")(td.clone())
    assert real["amplitudes"].shape == (8, 3, 2) and real["amplitudes"].dtype == torch.float32
    with set_interaction_type(InteractionType.DETERMINISTIC):
        det = actor(td.clone())
    assert torch.equal(det["action"], det["probs"].argmax(-1))
    # outside a collector and any exploration context the actor is greedy, as TorchRL's actors
    assert torch.equal(actor(td.clone())["action"], det["action"])
    # same seed -> same draws; different seed -> different draws (measurement, RANDOM)
    a1 = AmplitudeActor(actor.network, spec=env.action_spec, seed=5)
    a2 = AmplitudeActor(actor.network, spec=env.action_spec, seed=5)
    a3 = AmplitudeActor(actor.network, spec=env.action_spec, seed=6)
    big = TensorDict({"observation": torch.rand(256, 2)}, batch_size=[256])
    with set_interaction_type(InteractionType.RANDOM):
        s1, s2, s3 = (a(big.clone())["action"] for a in (a1, a2, a3))
    assert torch.equal(s1, s2) and not torch.equal(s1, s3)
    # measurement frequencies match |alpha|^2 (eq. 7): 4000 draws of one state
    one = TensorDict({"observation": torch.full((4000, 2), 0.4)}, batch_size=[4000])
    with set_interaction_type(InteractionType.RANDOM):
        o = a1(one)
    freq = torch.bincount(o["action"], minlength=3).double() / 4000
    assert (freq - o["probs"][0].double()).abs().max() < 0.04


def test_training_is_deterministic_from_a_seed():
    def run():
        env, actor, loss = make(3)
        opt = torch.optim.Adam(loss.parameters(), lr=3e-3)
        train_neural_qirl(env, actor, loss, opt, total_frames=256, frames_per_batch=64)
        return torch.cat([p.detach().flatten() for p in loss.parameters()])

    assert torch.equal(run(), run())


BAD_FRAMES = [
    ({"total_frames": -1}, r"total_frames must lie in \[1, 2\*\*62\], got -1"),   # a collector would run forever
    ({"total_frames": 0}, r"total_frames must lie in \[1, 2\*\*62\], got 0"),
    ({"total_frames": 256.0}, "total_frames must be an int, got float 256.0"),
    ({"frames_per_batch": 0}, r"frames_per_batch must lie in \[1, 2\*\*62\], got 0"),
    ({"frames_per_batch": 100}, "frames_per_batch 100 must be a multiple of the env batch"),
]


def _refused_unchanged(fn, setup, kwargs, message):
    before = [p.detach().clone() for p in setup.module.parameters()]
    opt = torch.optim.Adam(setup.module.parameters(), lr=3e-3)
    with pytest.raises((ValueError, TypeError), match=message):
        fn(setup.env, setup.actor, setup.module, opt, **{"total_frames": 256, "frames_per_batch": 64, **kwargs})
    assert all(torch.equal(a, b) for a, b in zip(before, setup.module.parameters()))


class _Setup:
    def __init__(self, on_policy: bool):
        from qirl_torch.neural import AmplificationLoss

        self.env, self.actor, self.module = make(0)
        if on_policy:
            critic = value_operator(ValueNetwork.from_spec(self.env.observation_spec["observation"], hidden=(8,)))
            self.module = AmplificationLoss(self.actor, critic, k=1.0)
            self.module.make_value_estimator(gamma=0.99, lmbda=0.95)


@pytest.mark.parametrize("kwargs, message", BAD_FRAMES + [
    ({"updates_per_batch": 0}, r"updates_per_batch must lie in \[1, 2\*\*62\], got 0")])
def test_train_neural_qirl_refuses_bad_counts_before_collecting(kwargs, message):
    _refused_unchanged(train_neural_qirl, _Setup(on_policy=False), kwargs, message)


@pytest.mark.parametrize("kwargs, message", BAD_FRAMES)
def test_train_on_policy_refuses_bad_counts_before_collecting(kwargs, message):
    from qirl_torch.neural import train_on_policy

    _refused_unchanged(train_on_policy, _Setup(on_policy=True), kwargs, message)


@pytest.mark.parametrize("max_steps, error, message", [
    (0, ValueError, r"max_steps must lie in \[1, 2\*\*62\], got 0"),    # used to return all False without a step
    (-1, ValueError, "got -1"),
    (2.5, TypeError, "max_steps must be an int, got float 2.5"),
])
def test_evaluate_policy_refuses_bad_max_steps(max_steps, error, message):
    env, actor, _ = make(0)
    with pytest.raises(error, match=message):
        evaluate_policy(env, actor, max_steps=max_steps)
    assert evaluate_policy(env, actor, max_steps=1)["steps"].max() <= 1   # a good one still runs


# ---------------------------------------------------------------------------------------- loss
def test_amplification_target_matches_core_operators():
    torch.manual_seed(1)
    z = torch.randn(6, 4, dtype=torch.complex128)
    amp = z / z.abs().square().sum(-1, keepdim=True).sqrt()
    a = torch.randint(0, 4, (6,))
    e = torch.tensor([150.0, 20.0, -5.0, 0.0, 350.0, 99.0], dtype=torch.float64)
    L = torch.ceil(0.01 * e - 1e-6).clamp_min(0).to(torch.int64)
    from qirl_torch.schedules import optimal_grover_iterations

    L = torch.minimum(L, optimal_grover_iterations(amp.abs().square().gather(-1, a[:, None]).squeeze(-1)))
    torch.testing.assert_close(amplification_target(amp, a, e, rule="grover", k=0.01), amplify(amp, a, L))
    g = amp.abs().square().gather(-1, a[:, None]).squeeze(-1)
    t = g + (0.01 * e).clamp(0, 0.9) * (1 - g)
    torch.testing.assert_close(amplification_target(amp, a, e, rule="target_prob", k=0.01, kappa_max=0.9),
                               amplify_to(amp, a, t))
    # shrink: negative evidence lowers the chosen probability to g (1 - kappa)
    out = amplification_target(amp, a, e, k=0.01, shrink=True)
    pa = out.abs().square().gather(-1, a[:, None]).squeeze(-1)
    torch.testing.assert_close(pa[2], g[2] * (1 - 0.05))


def test_gradcheck_amplification_in_the_loss_complex128():
    torch.manual_seed(2)
    z = torch.randn(3, 4, dtype=torch.complex128)
    amp = (z / z.abs().square().sum(-1, keepdim=True).sqrt()).requires_grad_()
    a = torch.tensor([0, 2, 3])
    e = torch.tensor([30.0, 12.0, -40.0], dtype=torch.float64)
    for kw in (dict(rule="target_prob", k=0.01), dict(rule="target_prob", k=0.01, shrink=True),
               dict(rule="grover", k=0.01, grover_cap=False)):
        assert torch.autograd.gradcheck(lambda x: amplification_target(x, a, e, **kw), (amp,))
    tgt = amplification_target(amp.detach(), a, e).detach()
    assert torch.autograd.gradcheck(lambda x: infidelity(tgt, x / x.abs().square().sum(-1, keepdim=True).sqrt()), (amp,))


def test_infidelity_is_zero_up_to_global_phase():
    z = torch.randn(5, 3, dtype=torch.complex128)
    u = z / z.abs().square().sum(-1, keepdim=True).sqrt()
    torch.testing.assert_close(infidelity(u, u * torch.exp(1j * torch.tensor(0.7))), torch.zeros(5, dtype=torch.float64))
    assert bool((infidelity(u, torch.roll(u, 1, -1)) > 0).all())


def test_loss_decreases_on_a_fixed_batch_and_moves_toward_the_target():
    env, actor, loss = make(0, k=0.1, evidence="paper", shrink=True)
    with set_interaction_type(InteractionType.RANDOM):  # collected data: measurements, as a collector
        batch = env.rollout(10, actor, break_when_any_done=False)
    obs, a = batch["observation"], batch["action"]
    with torch.no_grad():
        first = loss(batch.clone())
        next_v = loss.value_network(batch["next"].select("observation").copy())["state_value"].squeeze(-1)
        term = batch["next", "terminated"].squeeze(-1).float()
        e = batch["next", "reward"].squeeze(-1) + (1 - term) * next_v
        target = amplification_target(actor.network(obs).to(torch.complex128), a, e, k=0.1, shrink=True)
    before = infidelity(target, actor.network(obs).to(torch.complex128)).mean()
    sgd = torch.optim.SGD(actor.network.parameters(), lr=0.05)
    out = loss(batch.clone())
    sgd.zero_grad()
    out["loss_amplitude"].backward()
    sgd.step()
    with torch.no_grad():
        one_step = infidelity(target, actor.network(obs).to(torch.complex128)).mean()
    g0 = first["chosen_prob"]
    opt = torch.optim.Adam(loss.parameters(), lr=1e-2)
    for _ in range(60):
        out = loss(batch.clone())
        opt.zero_grad()
        loss.total(out).backward()
        opt.step()
    with torch.no_grad():
        last = loss(batch.clone())
    assert float(last["loss_value"]) < 0.8 * float(first["loss_value"])  # TD(0) regression (moving targets)
    assert float(before) > 1e-4
    assert float(one_step) < float(before)  # a gradient step on loss_amplitude moves toward its target
    # repeated updates keep amplifying: the chosen actions of positive evidence gain probability
    pos = e > 0
    assert bool(pos.any())
    with torch.no_grad():
        p_after = actor.network(obs).abs().square().gather(-1, a[..., None]).squeeze(-1)
    assert float(p_after[pos].mean()) > float(g0) + 0.05  # g0: mean chosen probability before training
    for p in loss.parameters():
        assert p.grad is not None and bool(torch.isfinite(p.grad).all())


def test_loss_set_keys_target_network_and_bad_batches():
    env, actor, loss = make(0, delay_value=True)
    with set_interaction_type(InteractionType.RANDOM):
        batch = env.rollout(5, actor, break_when_any_done=False)
    batch.rename_key_("observation", "obs")
    batch.get("next").rename_key_("observation", "obs")
    with pytest.raises(KeyError, match="the batch has no entry"):
        loss(batch.clone())
    # set_keys: a renamed reward entry is read (by the loss and by TorchRL's TD0Estimator)
    env1, actor1, loss1 = make(0)
    b1 = env1.rollout(5, actor1, break_when_any_done=False)
    ref = loss1(b1.clone())
    b1.get("next").rename_key_("reward", "r")
    with pytest.raises(KeyError):
        loss1(b1.clone())
    loss1.set_keys(reward="r")
    torch.testing.assert_close(loss1(b1.clone())["loss_value"], ref["loss_value"])
    from torchrl.objectives import SoftUpdate

    env2, actor2, loss2 = make(0, delay_value=True)
    updater = SoftUpdate(loss2, eps=0.9)
    good = env2.rollout(5, actor2, break_when_any_done=False)
    loss2(good)  # with a target network
    updater.step()
    bad = good.clone()
    bad.set(("next", "observation"), torch.full_like(bad["next", "observation"], float("nan")))
    with pytest.raises(ValueError, match="non-finite"):
        loss2(bad)
    bad = good.clone()
    bad.set("action", torch.full_like(bad["action"], 7))
    with pytest.raises(ValueError, match="action 7 lies outside"):
        loss2(bad)


def test_replay_buffer_training_runs():
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    env, actor, loss = make(1)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=32)
    opt = torch.optim.Adam(loss.parameters(), lr=3e-3)
    hist = train_neural_qirl(env, actor, loss, opt, total_frames=256, frames_per_batch=64, replay_buffer=rb,
                             updates_per_batch=2, minibatch_size=32)
    assert len(rb) == 256 and len(hist) == 4 and all(math.isfinite(h["loss_value"]) for h in hist)


# ---------------------------------------------------------------------------------------- learning
def test_one_dimensional_corridor_is_learned():
    env, actor, loss = make(0, hidden=(16, 16), k=0.05, kappa_max=0.5, shrink=True)
    eval_env = Corridor1D(64, seed=123)
    before = evaluate_policy(eval_env, actor, mode=InteractionType.RANDOM)["success"].float().mean()
    opt = torch.optim.Adam(loss.parameters(), lr=3e-3)
    train_neural_qirl(env, actor, loss, opt, total_frames=4096, frames_per_batch=64, updates_per_batch=2)
    after = evaluate_policy(Corridor1D(64, seed=123), actor)
    assert float(before) < 0.6
    assert float(after["success"].float().mean()) >= 0.9
    assert float(after["steps"][after["success"]].float().mean()) <= 8


def test_unbounded_observation_dimensions_are_left_unstandardised():
    """Spec bounds standardise only where both are finite (CartPole's velocities are +-inf)."""
    inf = float("inf")
    spec = Bounded(low=torch.tensor([-4.8, -inf, -0.42, -3.0]), high=torch.tensor([4.8, inf, 0.42, 1.0]), shape=(4,))
    net = AmplitudeNetwork.from_spec(spec, Categorical(2))
    torch.testing.assert_close(net.obs_loc, torch.tensor([0.0, 0.0, 0.0, -1.0]))
    torch.testing.assert_close(net.obs_scale, torch.tensor([4.8, 1.0, 0.42, 2.0]))
    net = AmplitudeNetwork.from_spec(Unbounded(shape=(3,)), Categorical(2))
    assert net.obs_loc.tolist() == [0.0] * 3 and net.obs_scale.tolist() == [1.0] * 3
    obs = torch.tensor([[0.1, 25.0, -0.2]])  # a large unbounded value stays finite and normalised
    p = probabilities(net(obs))
    assert bool(torch.isfinite(p).all()) and abs(float(p.sum()) - 1) < 1e-5


def test_amplitude_actor_runs_cartpole_through_torchrl_gymenv():
    from torchrl.envs import GymEnv

    env = GymEnv("CartPole-v1")
    env.set_seed(0)
    rollout = env.rollout(20, amplitude_actor(env))
    assert rollout["action"].shape[0] >= 1 and bool(torch.isfinite(rollout["probs"]).all())


@pytest.mark.parametrize("loss_cls", ["ClipPPOLoss", "A2CLoss"])
def test_torchrl_policy_gradient_losses_train_the_amplitude_actor_unchanged(loss_cls):
    """ClipPPOLoss/A2CLoss call actor.get_dist(td): its log_prob of the collected actions equals the
    log |alpha_a|^2 the actor wrote (PPO's ratio is 1 on fresh data, so its objective is -mean(A)),
    and the loss back-propagates into the network. One-hot actions (CartPole) and index actions."""
    import torchrl.objectives as objectives
    from torchrl.envs import GymEnv
    from torchrl.objectives.value import GAE

    env = GymEnv("CartPole-v1")
    env.set_seed(0)
    torch.manual_seed(0)
    actor = amplitude_actor(env)
    critic = value_operator(ValueNetwork.from_spec(env.observation_spec["observation"]))
    with torch.no_grad():
        with set_interaction_type(InteractionType.RANDOM):
            td = env.rollout(40, actor)
        GAE(gamma=0.99, lmbda=0.95, value_network=critic)(td)
    dist = actor.get_dist(td)
    torch.testing.assert_close(dist.log_prob(td["action"]), td["action_log_prob"])
    out = getattr(objectives, loss_cls)(actor, critic)(td.clone())
    if loss_cls == "ClipPPOLoss":
        torch.testing.assert_close(out["loss_objective"], -td["advantage"].mean(), rtol=1e-5, atol=1e-6)
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    assert all(p.grad is not None and bool(torch.isfinite(p.grad).all()) for p in actor.network.parameters())
    assert sum(float(p.grad.abs().sum()) for p in actor.network.parameters()) > 0

    index_actor = AmplitudeActor(AmplitudeNetwork(3, 4, hidden=(8,)), spec=Categorical(4), in_keys=("observation",))
    batch = TensorDict({"observation": torch.randn(6, 3)}, batch_size=[6])
    with torch.no_grad():
        index_actor(batch)
    assert batch["action"].shape == (6,)
    torch.testing.assert_close(index_actor.get_dist(batch).log_prob(batch["action"]), batch["action_log_prob"])
    assert index_actor.log_prob_keys == ["action_log_prob"] and index_actor.dist_sample_keys == ["action"]
