"""TorchRL integration of qirl-torch: tables as buffers, a policy module, a value operator, an update module.

Import explicitly (``import qirl_torch.torchrl``); ``import qirl_torch`` does not import TorchRL.
See docs/torchrl.md. Typical use::

    tables = LearnerTables(QiRL(), mdp.action_mask, num_learners=B)
    policy = qirl_policy(tables, hp, env=env)
    update = TabularUpdate(tables, hp)
    for batch in Collector(env, policy, frames_per_batch=B, total_frames=...):
        metrics = update(batch)
"""

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .logging import log_metrics, make_logger
from .policy import TabularPolicy, make_collector, qirl_policy
from .tables import ActionValueTable, AmplitudeTable, LearnerTables, ValueTable, decode_observation, encoding_from_spec
from .update import TabularUpdate
from .value import TableValueNetwork, td0_estimator, value_operator

__all__ = [
    "ActionValueTable",
    "AmplitudeTable",
    "CheckpointError",
    "LearnerTables",
    "TableValueNetwork",
    "TabularPolicy",
    "TabularUpdate",
    "ValueTable",
    "decode_observation",
    "encoding_from_spec",
    "load_checkpoint",
    "log_metrics",
    "make_collector",
    "make_logger",
    "qirl_policy",
    "save_checkpoint",
    "td0_estimator",
    "value_operator",
]
