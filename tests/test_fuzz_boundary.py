"""Fuzz the learner's validation boundary on every backend, in a subprocess, so that a crash (a
signal: segfault, abort) is a test failure with the case that caused it, not a dead test run.

The cases and what each must satisfy are in tests/fuzz_boundary_worker.py. ``QIRL_FUZZ_EXAMPLES``
sets the number of hypothesis examples (default 150, about 15 s); ``QIRL_FUZZ_SEED`` another fixed
seed (default 0: the same examples every run), e.g. ``QIRL_FUZZ_EXAMPLES=5000 QIRL_FUZZ_SEED=7``.
"""

import os
import signal
import subprocess
import sys

WORKER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fuzz_boundary_worker.py")


def test_fuzzed_inputs_never_crash_and_fail_alike_on_every_backend(tmp_path):
    examples = int(os.environ.get("QIRL_FUZZ_EXAMPLES", "150"))
    seed = os.environ.get("QIRL_FUZZ_SEED", "0")
    progress = tmp_path / "progress.txt"
    done = subprocess.run([sys.executable, WORKER, str(examples), str(progress), seed], capture_output=True, text=True,
                          timeout=60 + examples)
    last = progress.read_text() if progress.exists() else "(none)"
    if done.returncode < 0:
        raise AssertionError(f"the fuzz worker died by {signal.Signals(-done.returncode).name} while running: {last}\n"
                             f"{done.stderr[-4000:]}")
    assert done.returncode == 0, f"{done.stdout[-2000:]}\n{done.stderr[-8000:]}"
    summary = done.stdout.strip().splitlines()[-1]
    print(summary)
    assert f"{examples} examples" in summary and "native" in summary, summary
