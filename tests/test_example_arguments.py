"""The examples refuse counts < 1 on the command line, naming the flag and the value, before any work.

A negative ``--frames`` used to reach TorchRL's collectors, which read ``total_frames < 0`` as "without
end" (frozenlake.py and torchrl_collector.py then ran until killed), or ran and wrote results with no
training (corridor.py --steps -5, neural_cartpole.py --frames -5, neural_corridor.py --frames 0).
"""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("script, argv", [
    ("frozenlake.py", ["--frames", "-5"]),
    ("torchrl_collector.py", ["--frames", "-5"]),
    ("neural_cartpole.py", ["search", "--frames", "-5"]),
    ("neural_corridor.py", ["--frames", "0"]),
    ("corridor.py", ["--steps", "-5"]),
    ("grid_navigation.py", ["--nav-steps", "-5"]),
])
def test_a_count_below_one_is_refused_before_any_work(script, argv, tmp_path):
    out = subprocess.run([sys.executable, os.path.join(ROOT, "examples", script), *argv], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr[-2000:]
    assert f"argument {argv[-2]}: need a number >= 1, got '{argv[-1]}'" in out.stderr
    assert list(tmp_path.iterdir()) == []   # nothing written (the examples write under outputs/ of the cwd)


@pytest.mark.parametrize("text, value", [("300000", 300000), ("3e5", 300000), ("1E6", 1_000_000), ("1.0e1", 10)])
def test_positive_int_reads_whole_numbers_and_exponents(text, value):
    from qirl_torch.cli.common import positive_int
    assert positive_int(text) == value


@pytest.mark.parametrize("text, message", [
    ("1.5e0", "'1.5e0' is not a whole number"),     # used to be truncated to 1 without a word
    ("2.5e-1", "'2.5e-1' is not a whole number"),
    ("1e400", "'1e400' is not a whole number"),     # inf: used to escape as an OverflowError
    ("-1e400", "'-1e400' is not a whole number"),
    ("abc", "'abc' is not a whole number"),
    ("nan", "'nan' is not a whole number"),
    ("0", "need a number >= 1, got '0'"),
    ("-3e2", "need a number >= 1, got '-3e2'"),
])
def test_positive_int_refuses_by_value(text, message):
    import argparse
    import re

    from qirl_torch.cli.common import positive_int
    with pytest.raises(argparse.ArgumentTypeError, match=re.escape(message)):
        positive_int(text)
