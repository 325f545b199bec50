"""Shared helpers of the benchmarks: machine/load description, timing, table printing, JSON output."""

from __future__ import annotations

import json
import os
import platform
import time

import torch


def machine() -> dict:
    """The machine and its load now (1/5/15-minute load averages from os.getloadavg)."""
    return {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "torch_threads": torch.get_num_threads(), "torch": torch.__version__, "load": list(os.getloadavg())}


def load() -> str:
    return "%.2f %.2f %.2f" % os.getloadavg()


def best_time(fn, repeat: int = 3) -> float:
    """Best wall-clock seconds of ``repeat`` calls of ``fn()``."""
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def print_table(rows: list[dict], columns: list[str]) -> None:
    widths = {c: max(len(c), *(len(str(r.get(c, ""))) for r in rows)) for c in columns}
    print(" | ".join(c.ljust(widths[c]) for c in columns))
    print("-|-".join("-" * widths[c] for c in columns))
    for r in rows:
        print(" | ".join(str(r.get(c, "")).ljust(widths[c]) for c in columns))


def add_row(rows: list[dict], row: dict) -> None:
    """Append ``row`` and print it at once (long benchmarks show progress)."""
    rows.append(row)
    print(" | ".join(str(v) for v in row.values()), flush=True)


def finish(rows: list[dict], json_path: str | None, **payload) -> None:
    """The closing table of a benchmark, and its JSON (``rows`` plus ``payload``) when asked for."""
    print()
    print_table(rows, list(rows[0]))
    write_json(json_path, {**payload, "rows": rows})


def write_json(path: str | None, payload: dict) -> None:
    if path:
        with open(path, "w") as fh:
            json.dump({"machine": machine(), **payload}, fh, indent=2)
        print(f"wrote {path}")


def time_learner(learner, steps: int) -> tuple[float, float]:
    """(learner-steps/s over ``steps`` lockstep steps, seconds of the 5 warm-up/compile steps before them)."""
    import time

    t = time.perf_counter()
    learner.run(max_steps=5)
    warm = time.perf_counter() - t
    t = time.perf_counter()
    learner.run(max_steps=steps)
    return learner.hp.batch_size * steps / (time.perf_counter() - t), warm
