"""Neural QiRL: amplitude networks for continuous observations, trained by amplitude amplification.

Beyond the paper (Sec. VI names better state-action representations as future work); see
docs/neural.md. Import explicitly: ``import qirl_torch.neural`` (needs TorchRL)::

    actor = amplitude_actor(env, hidden=(64, 64), seed=0)
    value = value_operator(ValueNetwork.from_spec(env.observation_spec["observation"]))
    loss = NeuralQiRLLoss(actor, value, gamma=0.99)
    opt = torch.optim.Adam(loss.parameters(), lr=1e-3)
    for batch in Collector(env, actor, frames_per_batch=256, total_frames=20_000):
        losses = loss(batch); opt.zero_grad(); loss.total(losses).backward(); opt.step()
"""

from .actor import AmplitudeActor, amplitude_actor
from .loss import AmplificationLoss, NeuralQiRLLoss, amplification_target, infidelity
from .networks import ACTIVATIONS, AmplitudeNetwork, ValueNetwork, value_operator
from .training import evaluate_policy, train_neural_qirl, train_on_policy

__all__ = [
    "ACTIVATIONS",
    "AmplificationLoss",
    "AmplitudeActor",
    "AmplitudeNetwork",
    "NeuralQiRLLoss",
    "ValueNetwork",
    "amplification_target",
    "amplitude_actor",
    "evaluate_policy",
    "infidelity",
    "train_neural_qirl",
    "train_on_policy",
    "value_operator",
]
