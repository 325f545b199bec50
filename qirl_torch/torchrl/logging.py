"""Logging through TorchRL's loggers: CSV by default, TensorBoard when it is installed."""

from __future__ import annotations

import importlib.util

import torch

BACKENDS = ("csv", "tensorboard", "auto")


def tensorboard_available() -> bool:
    return importlib.util.find_spec("tensorboard") is not None


def make_logger(exp_name: str, log_dir: str, backend: str = "csv"):
    """A TorchRL logger: ``"csv"`` (``CSVLogger``), ``"tensorboard"`` (``TensorboardLogger``; needs the
    ``tensorboard`` package) or ``"auto"`` (TensorBoard if installed, else CSV)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        backend = "tensorboard" if tensorboard_available() else "csv"
    if backend == "tensorboard":
        if not tensorboard_available():
            raise ImportError("backend='tensorboard' needs the tensorboard package (pip install tensorboard); "
                              "use backend='csv' or 'auto'")
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=exp_name, log_dir=log_dir)
    from torchrl.record.loggers import CSVLogger

    return CSVLogger(exp_name=exp_name, log_dir=log_dir)


def log_metrics(logger, metrics, step: int, prefix: str = "") -> None:
    """Log every scalar of ``metrics`` (a TensorDict or dict of 0-d tensors / floats) at ``step``."""
    items = metrics.items(True, True) if hasattr(metrics, "batch_size") else metrics.items()
    for key, value in items:
        name = prefix + ("/".join(key) if isinstance(key, tuple) else str(key))
        value = value.item() if isinstance(value, torch.Tensor) else float(value)
        logger.log_scalar(name, value, step=step)
