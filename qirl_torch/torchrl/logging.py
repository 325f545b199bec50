"""Logging through TorchRL's loggers (``torchrl.record.loggers.get_logger``).

:func:`make_logger` is a thin front of TorchRL's ``get_logger``: it names the backends the way the
``qirl`` command does, checks that the package a backend needs is installed (with an error that
says what to install) and resolves ``"auto"``. The logger it returns is TorchRL's own
(``CSVLogger``, ``TensorboardLogger``, ``WandbLogger``, ``MLFlowLogger``), so anything written for
TorchRL loggers works with it. :func:`log_metrics` logs every scalar of a TensorDict or dict.

Backends:

* ``"csv"``: ``CSVLogger``, one file per scalar, ``LOG_DIR/EXP_NAME/scalars/<name>.csv``;
* ``"tensorboard"``: ``TensorboardLogger`` under ``LOG_DIR/EXP_NAME``; needs ``tensorboard``;
* ``"wandb"``: ``WandbLogger``; needs ``wandb`` (``wandb_kwargs=`` is passed on);
* ``"mlflow"``: ``MLFlowLogger`` with a file store at ``LOG_DIR``; needs ``mlflow``;
* ``"auto"``: TensorBoard when it is installed, else CSV.
"""

from __future__ import annotations

import importlib.util

import torch

#: Backends :func:`make_logger` accepts.
BACKENDS = ("csv", "tensorboard", "wandb", "mlflow", "auto")

#: The package each backend imports (the pip name is the same).
PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb", "mlflow": "mlflow"}


def _installed(package: str) -> bool:
    return importlib.util.find_spec(package) is not None


def tensorboard_available() -> bool:
    return _installed("tensorboard")


def resolve_backend(backend: str) -> str:
    """The concrete backend for ``backend`` (``"auto"``: ``"tensorboard"`` if installed, else ``"csv"``);
    ``ValueError`` for an unknown name, ``ImportError`` naming the package when it is missing."""
    if backend not in BACKENDS:
        raise ValueError(f"logger backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        return "tensorboard" if _installed(PACKAGES["tensorboard"]) else "csv"
    package = PACKAGES.get(backend)
    if package is not None and not _installed(package):
        raise ImportError(f"logger backend {backend!r} needs the {package} package, which is not installed "
                          f"(pip install {package}); 'csv' needs nothing")
    return backend


def make_logger(exp_name: str, log_dir: str, backend: str = "csv", **kwargs):
    """A TorchRL logger: ``torchrl.record.loggers.get_logger(backend, log_dir, exp_name, **kwargs)``.

    Args:
        exp_name: the experiment name (CSV/TensorBoard: a folder under ``log_dir``).
        log_dir: where the logs go (MLflow: the file store).
        backend: one of :data:`BACKENDS` (see the module docstring).
        **kwargs: passed on to ``get_logger`` (``wandb_kwargs=dict(project=...)``, ``mlflow_kwargs``).
    """
    backend = resolve_backend(backend)
    from torchrl.record.loggers import get_logger

    return get_logger(backend, logger_name=str(log_dir), experiment_name=str(exp_name), **kwargs)


def log_metrics(logger, metrics, step: int, prefix: str = "") -> None:
    """Log every scalar of ``metrics`` (a TensorDict or dict of 0-d tensors / floats) at ``step``."""
    items = metrics.items(True, True) if hasattr(metrics, "batch_size") else metrics.items()
    for key, value in items:
        name = prefix + ("/".join(key) if isinstance(key, tuple) else str(key))
        if isinstance(value, torch.Tensor):
            if value.numel() != 1:
                raise ValueError(f"metric {name!r} must be a scalar, got a tensor of shape {tuple(value.shape)}")
            value = value.item()
        logger.log_scalar(name, float(value), step=step)
