"""The one checkpoint writer and reader of the library (learner, env runner, TorchRL modules).

Writing is crash-safe: the object goes to a temporary file in the target's folder, which is
flushed and fsynced, then ``os.replace``-d over the target, and the folder is fsynced so the
rename itself survives a power cut. An interrupted save (an exception, a kill, a full disk)
leaves the previous checkpoint untouched and no temporary file behind (a killed process can leave
one ``.NAME.*.tmp``; a later save of the same path removes it once it is 10 minutes old). With ``keep_previous`` the
replaced checkpoint is kept as ``PATH.prev`` (hard-linked before the rename, so ``PATH`` exists at
every moment).

Reading uses ``torch.load(weights_only=True)`` (no code runs from the file) and turns every
failure into :class:`CheckpointError` with the path: a missing file is ``FileNotFoundError``, a
truncated, empty, corrupted or foreign one "checkpoint PATH is truncated or not a qirl-torch
checkpoint (...)", with the size and a one-line reason. What the
file *contains* is checked by the loaders themselves, before they change anything.
"""

from __future__ import annotations

import glob
import os
import shutil
import tempfile
import time

import torch


class CheckpointError(ValueError):
    """A checkpoint file could not be used: truncated, corrupted, not a qirl-torch checkpoint, or
    of another kind, version or set-up than the object loading it."""


def _fsync_directory(directory: str) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. a platform without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _temp_prefix(path: str) -> str:
    return f".{os.path.basename(path)}."


def write_checkpoint(obj, path: str, keep_previous: bool = False) -> None:
    """``torch.save(obj)`` to ``path`` atomically and durably (see the module docstring)."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"cannot write checkpoint {path!r}: folder {directory!r} does not exist")
    _remove_stale_temporaries(path, directory)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=_temp_prefix(path), suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(obj, fh)
            fh.flush()
            os.fsync(fh.fileno())
        if keep_previous and os.path.exists(path):
            _keep_previous(path, directory)
        os.replace(tmp, path)
        _fsync_directory(directory)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


#: A temporary file of a save not touched for this long was left by a killed process.
STALE_AFTER_S = 600


def _remove_stale_temporaries(path: str, directory: str) -> None:
    now = time.time()
    for stale in glob.glob(os.path.join(glob.escape(directory), glob.escape(_temp_prefix(path)) + "*.tmp")):
        try:
            if now - os.lstat(stale).st_mtime > STALE_AFTER_S:
                os.unlink(stale)
        except OSError:
            pass


def _keep_previous(path: str, directory: str) -> None:
    """``PATH.prev`` <- the current ``PATH``, which stays in place (a hard link, or a copy where the
    file system has none), so there is no moment without ``PATH``."""
    fd, link = tempfile.mkstemp(dir=directory, prefix=_temp_prefix(path), suffix=".tmp")
    os.close(fd)
    os.unlink(link)
    try:
        os.link(path, link)
    except OSError:
        shutil.copy2(path, link)
    os.replace(link, path + ".prev")


def _read_failure(exc: Exception, size: int) -> str:
    """A one-line reason for a failed ``torch.load``, without torch's advice to load with
    ``weights_only=False`` (which would run code from an untrusted file)."""
    text = str(exc).strip()
    if size == 0:
        return "the file is empty"
    if isinstance(exc, EOFError) or not text:
        return "the file ends early"
    if isinstance(exc, OSError) or "zip archive" in text or "PytorchStreamReader" in text:
        return f"its zip archive is incomplete or damaged: {type(exc).__name__}: {text.splitlines()[0].split('. ')[0][:120]}"
    if "weights_only" in text or "Weights only load failed" in text:
        return f"{type(exc).__name__}: it is not a torch.save file of tensors and plain containers"
    return f"{type(exc).__name__}: {text.splitlines()[0][:160]}"


def read_checkpoint(path: str, map_location=None, kind: str = "qirl-torch") -> dict:
    """The dict stored at ``path`` (``torch.load(weights_only=True)``).

    Raises ``FileNotFoundError`` for a missing file and :class:`CheckpointError` (naming the path,
    and ``PATH.prev`` where one exists) for one that cannot be read or does not hold a dict."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no checkpoint at {path!r}")
    hint = f"; the previous checkpoint is at {path + '.prev'!r}" if os.path.exists(path + ".prev") else ""
    try:
        obj = torch.load(path, weights_only=True, map_location=map_location)
    except Exception as exc:
        size = os.path.getsize(path)
        raise CheckpointError(f"checkpoint {path!r} is truncated or not a qirl-torch checkpoint "
                              f"(read as a {kind} checkpoint, {size} bytes: {_read_failure(exc, size)}){hint}") from exc
    if not isinstance(obj, dict):
        raise CheckpointError(f"{path!r} is not a {kind} checkpoint (it holds a {type(obj).__name__}, not a dict){hint}")
    return obj


def require(sd: dict, key: str, kind, path_or_what: str):
    """``sd[key]`` of type ``kind``, else :class:`CheckpointError` naming what is missing."""
    if key not in sd:
        raise CheckpointError(f"{path_or_what} has no {key!r} entry (has {sorted(map(str, sd))})")
    value = sd[key]
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise CheckpointError(f"{path_or_what}[{key!r}] must be a {names}, got {type(value).__name__}")
    return value


def tensor_copies(sd: dict, group: str, device, what: str) -> dict:
    """Contiguous copies on ``device`` of the tensors of ``sd[group]`` (a dict; other values are
    passed through for the loader's checks to name), so a loader checks copies before assigning."""
    return {key: t.to(device).clone(memory_format=torch.contiguous_format)
            if isinstance(t, torch.Tensor) and t.device.type != "meta" else t
            for key, t in require(sd, group, dict, what).items()}


def require_same_hparams(sd: dict, hp, what: str, owner: str) -> None:
    """``sd["hparams"]`` equals ``hp.state_dict()`` entry by entry, else :class:`CheckpointError`."""
    saved = require(sd, "hparams", dict, what)
    for key, value in hp.state_dict().items():
        got = saved.get(key)
        if not isinstance(got, torch.Tensor) or got.shape != value.shape or not torch.equal(got.to(value.device), value):
            raise CheckpointError(f"{what} hyperparameter {key!r} differs from this {owner}'s")


def algorithm_fingerprint(algorithm) -> str | None:
    """``repr(algorithm)``: the configuration and its options (e.g. ``JudgedQiRL(kappa=0.2,
    target='action', ...)``), which the family ``name`` (``"qirl_judged"``) does not tell apart;
    None where the repr is an object address (a user's class without a repr), which would differ
    between processes."""
    text = repr(algorithm)
    return None if " at 0x" in text else text


def require_same_algorithm(sd: dict, algorithm, what: str, owner: str) -> None:
    """``sd["algorithm_repr"]`` (when the file and this algorithm both have one) equals this
    algorithm's :func:`algorithm_fingerprint`, else :class:`CheckpointError`. Files written before
    the entry existed carry only the family name, which the loaders check themselves."""
    saved, mine = sd.get("algorithm_repr"), algorithm_fingerprint(algorithm)
    if saved is not None and mine is not None and saved != mine:
        raise CheckpointError(f"{what} is for {saved}, this {owner} runs {mine}")


__all__ = ["CheckpointError", "algorithm_fingerprint", "read_checkpoint", "require", "require_same_algorithm",
           "require_same_hparams", "tensor_copies", "write_checkpoint"]
