"""Split a batched study into chunks of learners and run them as Ray tasks (optional extra ``ray``).

Learners of a :class:`~qirl_torch.learner.TabularLearner` are independent and draw their random
numbers from per-learner counter-based streams (:mod:`qirl_torch.rng`), so a study of B learners
cut into chunks gives, learner for learner, the same result as one run: :func:`run_study` merges
the chunks' records and tables along the batch dimension (``torch.cat``, in order), and the merged
``total_steps`` is the largest chunk's, which is also the one-run value (the finished-check runs at
the same step counts in every run). Exactness holds for the ``"readable"``, ``"fused"`` and
``"native"`` backends (``backend=`` in ``learner_kwargs``; native learners do not depend on their
batch at all); the ``"compiled"`` backend agrees with them to 1e-6
per step (docs/benchmarks.md), so compiled chunks match a compiled single run to that tolerance,
not bit for bit (Inductor's code for a chunk size is not the code for the full batch). Use it when one machine's cores or memory are not enough (many
thousands of learners x long runs); on one machine a single batched run is faster.

    import ray; ray.init(address="auto")          # an existing cluster (or ray.init() locally)
    result = run_study(mdp, QiRL(), hp, 3000, chunk_size=16384)
"""

from __future__ import annotations

import torch

from .hyperparameters import Hyperparameters
from .learner import LearnerResult, train


#: Chunk boundaries fall on multiples of this many learners: ATen's vectorised kernels round a
#: row's float32 arithmetic the same way only at the same position modulo the vector width (their
#: scalar tails use FMAs), and QiRL's amplitudes amplify last-bit differences over a run.
CHUNK_ALIGN = 64


def split(hparams: Hyperparameters, chunk_size: int) -> list[Hyperparameters]:
    """Consecutive chunks of ``chunk_size`` learners (rounded up to a multiple of :data:`CHUNK_ALIGN`)."""
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    chunk_size = -(-chunk_size // CHUNK_ALIGN) * CHUNK_ALIGN
    B = hparams.batch_size
    return [hparams.select(slice(i, min(i + chunk_size, B))) for i in range(0, B, chunk_size)]


def merge(results: list[LearnerResult]) -> LearnerResult:
    """Concatenate chunk results (in chunk order) into the result of one run over all learners."""
    cat = lambda key: torch.cat([getattr(r, key) for r in results])  # noqa: E731
    tables = {k: torch.cat([r.tables[k] for r in results]) for k in results[0].tables}
    return LearnerResult(steps=cat("steps"), returns=cat("returns"), success=cat("success"), tables=tables,
                         episodes_done=cat("episodes_done"), converged_episode=cat("converged_episode"),
                         total_steps=max(r.total_steps for r in results))


def _run_chunk(mdp, algorithm, hp, num_episodes, kwargs) -> LearnerResult:
    return train(mdp, algorithm, hp, num_episodes, **kwargs)


def run_study(mdp, algorithm, hparams: Hyperparameters, num_episodes: int, chunk_size: int = 16384,
              executor: str = "ray", **learner_kwargs) -> LearnerResult:
    """Run ``train(mdp, algorithm, hparams, num_episodes, **learner_kwargs)`` in chunks.

    ``executor="ray"`` submits one Ray task per chunk (Ray must be installed and initialised, or is
    initialised locally by ``ray.get``'s auto-init); ``"local"`` runs the chunks one after the other
    in this process (same result; for tests and debugging). Returns the merged :class:`LearnerResult`
    (CPU tensors for Ray tasks).
    """
    chunks = split(hparams, chunk_size)
    if executor == "local":
        return merge([_run_chunk(mdp, algorithm, hp, num_episodes, learner_kwargs) for hp in chunks])
    if executor != "ray":
        raise ValueError(f"executor must be 'ray' or 'local', got {executor!r}")
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - depends on the optional extra
        raise ImportError("run_study(executor='ray') needs the optional extra: pip install 'qirl-torch[ray]'") from exc
    task = ray.remote(_run_chunk)
    refs = [task.remote(mdp, algorithm, hp, num_episodes, learner_kwargs) for hp in chunks]
    return merge(ray.get(refs))
