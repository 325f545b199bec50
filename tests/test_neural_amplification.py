"""AmplificationLoss (on-policy neural QiRL, eq. N3) against a per-row loop of the core operators,
its fixed-target property, scale invariance, errors, and learning the 1-D corridor with train_on_policy."""

from __future__ import annotations

import warnings

import re

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn.probabilistic import InteractionType

warnings.filterwarnings("ignore", category=DeprecationWarning)
pytest.importorskip("torchrl")

from torchrl.data import Categorical  # noqa: E402
from torchrl.objectives import ClipPPOLoss  # noqa: E402

from qirl_torch import amplify_to, probabilities, shrink_to  # noqa: E402
from qirl_torch.neural import (  # noqa: E402
    AmplificationLoss,
    AmplitudeActor,
    AmplitudeNetwork,
    ValueNetwork,
    evaluate_policy,
    infidelity,
    train_on_policy,
    value_operator,
)

from test_neural import Corridor1D  # noqa: E402

torch.set_num_threads(1)


def _modules(obs_dim=3, A=4, seed=0):
    torch.manual_seed(seed)
    actor = AmplitudeActor(AmplitudeNetwork(obs_dim, A, hidden=(8,), init_scale=0.5), spec=Categorical(A))
    critic = value_operator(ValueNetwork(obs_dim, hidden=(8,)))
    return actor, critic


def _batch(actor, n=12, obs_dim=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    td = TensorDict({"observation": torch.randn(n, obs_dim, generator=g)}, batch_size=[n])
    with torch.no_grad():
        actor(td)
    td["advantage"] = torch.randn(n, 1, generator=g) * 3 + 1
    td["value_target"] = torch.randn(n, 1, generator=g)
    return td


def _loop_targets(old, action, adv, k, kappa_max, shrink):
    """Eq. (N3) one row at a time with the core's amplify_to/shrink_to (the oracle)."""
    e = (adv - adv.mean()) / (adv.std() + 1e-8)
    rows = []
    for i in range(old.shape[0]):
        row, a = old[i : i + 1], action[i : i + 1]
        g = float(probabilities(row)[0, a])
        if e[i] >= 0:
            t = g + min(max(k * float(e[i]), 0.0), kappa_max) * (1 - g)
            rows.append(amplify_to(row, a, t))
        elif shrink:
            rows.append(shrink_to(row, a, g * (1 - min(-k * float(e[i]), kappa_max))))
        else:
            rows.append(row)
    return torch.cat(rows)


@pytest.mark.parametrize("shrink", [True, False])
@pytest.mark.parametrize("k", [0.3, 2.0])
def test_loss_equals_a_per_row_loop_of_the_core_operators(k, shrink):
    actor, critic = _modules()
    td = _batch(actor)
    loss = AmplificationLoss(actor, critic, k=k, kappa_max=0.9, shrink=shrink, critic_coef=0.5)
    out = loss(td)
    old = td["amplitudes"].to(torch.complex128)
    old = old / old.abs().square().sum(-1, keepdim=True).sqrt()
    adv = td["advantage"].squeeze(-1).to(torch.float64)
    target = _loop_targets(old, td["action"], adv, k, 0.9, shrink)
    with torch.no_grad():
        amp = actor.network(td["observation"])
        v = critic(td.select("observation").copy())["state_value"]
    torch.testing.assert_close(out["loss_amplitude"], infidelity(target.to(amp.dtype), amp).mean())
    torch.testing.assert_close(out["loss_critic"], 0.5 * (v - td["value_target"]).square().mean())
    g = probabilities(old).gather(-1, td["action"][:, None]).squeeze(-1)
    torch.testing.assert_close(out["chosen_prob"], g.mean().float())
    torch.testing.assert_close(out["target_prob"], probabilities(target).gather(-1, td["action"][:, None]).mean().float())
    # On the batch it was collected from, the network's row is the old row: KL 0, fidelity < 1 where moved.
    assert abs(float(out["kl"])) < 1e-5
    assert float(out["fidelity"]) < 1


def test_target_is_fixed_so_repeated_steps_stop_at_it():
    """Minimising on one batch converges to the amplified rows, not beyond (unlike compounding
    updates): the chosen probabilities approach the targets of eq. (N3) computed once."""
    actor, critic = _modules(seed=1)
    td = _batch(actor, n=4, seed=1)
    td["observation"] = torch.eye(3)[[0, 1, 2, 0]]
    td["observation"][3] = torch.tensor([0.0, 0.0, 0.0])
    with torch.no_grad():
        actor(td)
    loss = AmplificationLoss(actor, critic, k=0.5, kappa_max=0.9)
    target_prob = float(loss(td)["target_prob"])
    opt = torch.optim.Adam(actor.network.parameters(), lr=3e-2)
    for _ in range(300):
        out = loss(td)
        opt.zero_grad()
        out["loss_amplitude"].backward()
        opt.step()
    assert float(out["loss_amplitude"].detach()) < 1e-4
    with torch.no_grad():
        p = probabilities(actor.network(td["observation"])).gather(-1, td["action"][:, None]).squeeze(-1)
    assert abs(float(p.mean()) - target_prob) < 1e-2


def test_entropy_term_is_the_mean_measurement_entropy_and_raises_it():
    """``entropy_coef``: loss_entropy = -coef * mean_s H(|alpha_theta(s)|^2) (a loop oracle), absent
    at 0, and a gradient step on it alone makes the measurement distributions more uniform."""
    actor, critic = _modules(seed=3)
    td = _batch(actor, seed=3)
    assert "loss_entropy" not in AmplificationLoss(actor, critic)(td.clone())
    loss = AmplificationLoss(actor, critic, entropy_coef=0.05)
    out = loss(td.clone())
    with torch.no_grad():
        p = probabilities(actor.network(td["observation"])).to(torch.float64)
    h = [-sum(float(q) * float(torch.log(q)) for q in row if q > 0) for row in p]
    torch.testing.assert_close(out["loss_entropy"].item(), -0.05 * sum(h) / len(h), rtol=1e-5, atol=1e-7)
    opt = torch.optim.SGD(actor.network.parameters(), lr=1.0)
    opt.zero_grad()
    out["loss_entropy"].backward()
    opt.step()
    with torch.no_grad():
        p2 = probabilities(actor.network(td["observation"])).to(torch.float64)
    assert float(-(p2 * p2.log()).sum(-1).mean()) > sum(h) / len(h)


def test_reward_scale_and_shift_do_not_change_the_update():
    """Normalised advantages: a positive affine change of the advantages gives the same loss."""
    actor, critic = _modules(seed=2)
    td = _batch(actor, seed=2)
    loss = AmplificationLoss(actor, critic, k=1.0)
    a = loss(td.clone())["loss_amplitude"]
    td2 = td.clone()
    td2["advantage"] = td["advantage"] * 250.0 - 40.0
    torch.testing.assert_close(loss(td2)["loss_amplitude"], a)


def test_real_view_amplitudes_and_one_hot_actions_read_the_same():
    actor, critic = _modules(seed=3)
    td = _batch(actor, seed=3)
    loss = AmplificationLoss(actor, critic)
    ref = loss(td.clone())
    td2 = td.clone()
    td2["amplitudes"] = torch.view_as_real(td["amplitudes"])
    td2["action"] = torch.nn.functional.one_hot(td["action"], 4)
    for key in ("loss_amplitude", "loss_critic", "target_prob"):
        torch.testing.assert_close(loss(td2)[key], ref[key])


def test_bad_inputs_raise_clear_errors():
    actor, critic = _modules()
    td = _batch(actor)
    with pytest.raises(ValueError, match="kappa_max"):
        AmplificationLoss(actor, critic, kappa_max=1.0)
    with pytest.raises(ValueError, match="k >= 0"):
        AmplificationLoss(actor, critic, k=-1.0)
    with pytest.raises(TypeError, match="AmplitudeActor"):
        AmplificationLoss(critic, critic)
    loss = AmplificationLoss(actor, critic)
    with pytest.raises(KeyError, match="value estimator"):
        loss(td.exclude("advantage"))
    bad = td.clone()
    bad["action"] = bad["action"].float()
    with pytest.raises(TypeError, match="integer"):
        loss(bad)
    bad = td.clone()
    bad["action"][3] = 4
    with pytest.raises(ValueError, match=r"action 4 lies outside \[0, 4\)"):
        loss(bad)
    bad = td.clone()
    bad["amplitudes"][5] = bad["amplitudes"][5] * 2
    with pytest.raises(ValueError, match=re.escape("not normalised: sum |alpha|^2 = 4 in row 5")):
        loss(bad)
    bad = td.clone()
    bad["amplitudes"][2, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN or inf"):
        loss(bad)
    bad = td.clone()
    bad["advantage"][1] = float("inf")
    with pytest.raises(ValueError, match="'advantage' holds NaN or inf, e.g. inf"):
        loss(bad)
    bad = td.clone()
    bad["amplitudes"] = bad["amplitudes"][:, :3]
    with pytest.raises(ValueError, match=r"must have shape \(12, 4\), got \(12, 3\)"):
        loss(bad)
    assert torch.isfinite(AmplificationLoss(actor, critic, check_inputs=False)(td)["loss_amplitude"])


def _corridor(seed, loss_kind):
    torch.manual_seed(seed)
    env = Corridor1D(8, seed)
    net = AmplitudeNetwork.from_spec(env.observation_spec["observation"], env.action_spec, hidden=(16, 16))
    actor = AmplitudeActor(net, spec=env.action_spec, seed=seed)
    critic = value_operator(ValueNetwork.from_spec(env.observation_spec["observation"], hidden=(16, 16)))
    if loss_kind == "qirl":
        loss = AmplificationLoss(actor, critic, k=1.0, kappa_max=0.9)
    else:
        loss = ClipPPOLoss(actor, critic, entropy_coeff=0.0, normalize_advantage=True)
    loss.make_value_estimator(gamma=0.95, lmbda=0.95)
    return env, actor, loss


@pytest.mark.parametrize("loss_kind", ["qirl", "ppo"])
def test_the_one_dimensional_corridor_is_learned_by_both_losses_on_one_loop(loss_kind):
    env, actor, loss = _corridor(0, loss_kind)
    before = evaluate_policy(Corridor1D(64, seed=123), actor, mode=InteractionType.RANDOM)["success"].float().mean()
    opt = torch.optim.Adam(loss.parameters(), lr=3e-3)
    hist = train_on_policy(env, actor, loss, opt, total_frames=4096, frames_per_batch=256,
                           generator=torch.Generator().manual_seed(0))
    after = evaluate_policy(Corridor1D(64, seed=123), actor)
    assert len(hist) == 16 and hist[-1]["frames"] == 4096
    assert float(before) < 0.6
    assert float(after["success"].float().mean()) >= 0.9
    assert opt.param_groups[0]["lr"] == 3e-3  # the schedule is undone after the run


def test_train_on_policy_is_deterministic_from_seeds():
    def run():
        env, actor, loss = _corridor(4, "qirl")
        opt = torch.optim.Adam(loss.parameters(), lr=3e-3)
        train_on_policy(env, actor, loss, opt, total_frames=512, frames_per_batch=256,
                        generator=torch.Generator().manual_seed(4))
        return torch.cat([p.detach().flatten() for p in loss.parameters()])

    assert torch.equal(run(), run())
