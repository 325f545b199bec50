"""Run directories: where the ``qirl`` command (and ``qirl reproduce``'s examples) put their output.

One run is one folder ``<out>/<name>-<YYYYmmdd-HHMMSS>/`` (default ``out = "outputs"``)::

    config.json     what ran: the resolved configuration, the command line, seeds, versions
    metrics/        scalars through TorchRL's loggers (CSV: metrics/<name>/scalars/<metric>.csv)
    checkpoints/    learner checkpoints (``qirl train --resume`` continues from them)
    figures/        PNGs

:class:`RunDir` records every file written through it and :meth:`RunDir.announce` lists them once
at the end. :func:`progress` is the one progress-bar policy: tqdm on stderr, off with ``quiet`` or
when stderr is not a terminal.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time

CONFIG = "config.json"


def versions() -> dict:
    """Versions of Python, qirl-torch and the libraries a run depends on."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("qirl-torch", "torch", "torchrl", "tensordict", "gymnasium", "numpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


class RunDir:
    """One run's folder (see the module docstring). Create with :meth:`create`, reopen with :meth:`open`."""

    def __init__(self, path: str):
        self.path = os.path.normpath(path)
        self.written: list[str] = []

    @classmethod
    def create(cls, name: str, out: str = "outputs") -> "RunDir":
        """A new, empty ``<out>/<name>-<timestamp>`` (``-2``, ``-3`` ... appended if it exists)."""
        if not name or os.sep in name or name.startswith("."):
            raise ValueError(f"run name must be a plain folder name, got {name!r}")
        stamp = time.strftime("%Y%m%d-%H%M%S")
        base = os.path.join(out, f"{name}-{stamp}")
        path, n = base, 1
        while True:
            try:
                os.makedirs(path)
                break
            except FileExistsError:
                n += 1
                path = f"{base}-{n}"
        return cls(path)

    @classmethod
    def open(cls, path: str) -> "RunDir":
        """An existing run directory (it must hold ``config.json``)."""
        if not os.path.isdir(path):
            raise FileNotFoundError(f"run directory {path!r} does not exist")
        if not os.path.isfile(os.path.join(path, CONFIG)):
            raise FileNotFoundError(f"{path!r} is not a run directory (no {CONFIG})")
        return cls(path)

    def sub(self, folder: str) -> str:
        """``<run>/<folder>`` (``metrics``, ``checkpoints``, ``figures``), created."""
        path = os.path.join(self.path, folder)
        os.makedirs(path, exist_ok=True)
        return path

    def file(self, folder: str, name: str) -> str:
        """A path ``<run>/<folder>/<name>`` (folder created), recorded as written."""
        path = os.path.join(self.sub(folder) if folder else self.path, name)
        self.record(path)
        return path

    def record(self, path: str) -> None:
        path = os.path.normpath(path)
        if path not in self.written:
            self.written.append(path)

    def write_config(self, config: dict, command: list[str] | None = None) -> str:
        """Write ``config.json``: ``config`` plus the command line, the time and :func:`versions`."""
        doc = {"config": config, "command": list(sys.argv if command is None else command),
               "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "versions": versions()}
        path = os.path.join(self.path, CONFIG)
        with open(path, "w") as fh:
            json.dump(doc, fh, indent=1, default=str)
        self.record(path)
        return path

    def read_config(self) -> dict:
        """The ``config`` part of ``config.json``."""
        path = os.path.join(self.path, CONFIG)
        try:
            with open(path) as fh:
                return json.load(fh)["config"]
        except (OSError, ValueError, KeyError) as exc:
            raise ValueError(f"{path!r} is not a qirl run configuration ({type(exc).__name__}: {exc})") from exc

    def logger(self, exp_name: str = "train", backend: str = "csv"):
        """A TorchRL logger writing under ``<run>/metrics`` (:func:`qirl_torch.torchrl.logging.make_logger`)."""
        from .torchrl.logging import make_logger

        return make_logger(exp_name=exp_name, log_dir=self.sub("metrics"), backend=backend)

    def metric_files(self) -> list[str]:
        """Every metrics file under ``<run>/metrics`` (CSV scalars, TensorBoard events), sorted."""
        found = []
        for root, _, files in os.walk(os.path.join(self.path, "metrics")):
            found += [os.path.join(root, f) for f in files]
        return sorted(found)

    def announce(self, stream=None) -> None:
        """Print every file written (once), then the run directory."""
        stream = stream or sys.stdout
        files = list(self.written)
        for f in self.metric_files():
            if os.path.normpath(f) not in files:
                files.append(os.path.normpath(f))
        print(f"run directory {self.path}; wrote:", file=stream)
        for f in files:
            print(f"  {f}", file=stream)


def read_scalars(run_path: str) -> dict[str, dict[str, tuple[list[float], list[float]]]]:
    """Every CSV scalar of a run, per logger experiment: ``{experiment: {metric: (steps, values)}}``
    (TorchRL's CSVLogger layout ``metrics/<experiment>/scalars/<metric>.csv``; the last value wins
    for a step logged twice, e.g. around a resume)."""
    out: dict[str, dict[str, dict[float, float]]] = {}
    root_dir = os.path.join(run_path, "metrics")
    for root, _, files in os.walk(root_dir):
        rel = os.path.relpath(root, root_dir).split(os.sep)
        if "scalars" not in rel:
            continue
        exp = "/".join(rel[: rel.index("scalars")]) or "metrics"
        for f in sorted(files):
            if not f.endswith(".csv"):
                continue
            series = out.setdefault(exp, {}).setdefault(f[:-4], {})
            with open(os.path.join(root, f)) as fh:
                for line in fh:
                    parts = line.strip().split(",")
                    if len(parts) == 2:
                        try:
                            series[float(parts[0])] = float(parts[1])
                        except ValueError:
                            continue
    return {e: {k: (sorted(v), [v[s] for s in sorted(v)]) for k, v in sorted(m.items())} for e, m in sorted(out.items())}


def progress_enabled(quiet: bool = False) -> bool:
    """Progress bars are shown unless ``quiet`` or stderr is not a terminal."""
    return not quiet and sys.stderr.isatty()


def progress(iterable=None, total=None, desc: str | None = None, quiet: bool = False, unit: str = "it"):
    """A tqdm bar on stderr, disabled by ``quiet`` or a non-terminal stderr (:func:`progress_enabled`)."""
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=not progress_enabled(quiet), leave=False,
                dynamic_ncols=True, file=sys.stderr)


__all__ = ["CONFIG", "RunDir", "progress", "progress_enabled", "read_scalars", "versions"]
