"""``amplify`` alone at large batch: rows/s and bytes/s vs a plain copy (bandwidth yardstick) and the dense form.

Three implementations: ``operator._amplify`` (eager, the readable oracle),
``qirl_torch.fast_amplify.amplify_fast`` (compiled real layout, the Grover closed form at
phi1 = phi2 = pi) and ``qirl_torch.native.amplify`` (C, the recurrence of eq. 11 for L <= 16; one
thread per torch thread); their agreement with the oracle is printed as "max |diff|". Phases pi,
L = 1 or 2.

Bytes moved by amplify = read + write of the complex64 rows (2 * N * A * 8), the same as ``clone``.
The dense form builds Q (eqs. 8-10) as an A x A complex matrix per row and applies Q^L by batched
matrix products (L squarings would be log L; here L = 1, one product).

    python benchmarks/amplify.py [--rows 1048576] [--actions 2 4 8 16] [--json out.json]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(__file__))

from _common import add_row, best_time, finish, load  # noqa: E402
from qirl_torch import native  # noqa: E402
from qirl_torch.fast_amplify import amplify_fast  # noqa: E402
from qirl_torch.operator import _amplify  # noqa: E402


def dense_amplify(rows, action, phi1, phi2):
    """Q Phi with Q = -(I - (1 - e^{i phi1}) |Phi><Phi|)(I - (1 - e^{i phi2}) |a><a|) formed densely."""
    n, a = rows.shape
    eye = torch.eye(a, dtype=rows.dtype)
    proj = rows.unsqueeze(-1) * rows.conj().unsqueeze(-2)
    good = torch.nn.functional.one_hot(action, a).to(rows.dtype)
    p1 = eye - (1 - torch.polar(torch.ones(()), torch.tensor(phi1))).to(rows.dtype) * proj
    p2 = eye - (1 - torch.polar(torch.ones(()), torch.tensor(phi2))).to(rows.dtype) * torch.diag_embed(good)
    return -(p1 @ (p2 @ rows.unsqueeze(-1))).squeeze(-1)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, default=1 << 20)
    p.add_argument("--actions", type=int, nargs="+", default=[2, 4, 8, 16])
    p.add_argument("--json")
    args = p.parse_args(argv)
    g = torch.Generator().manual_seed(0)
    rows_out = []
    for a in args.actions:
        n = args.rows
        rows = torch.randn(n, a, dtype=torch.complex64, generator=g)
        rows = rows / rows.abs().square().sum(-1, keepdim=True).sqrt()
        action = torch.randint(0, a, (n,), generator=g)
        L = torch.randint(1, 3, (n,), generator=g)
        phi = torch.full((n,), math.pi, dtype=torch.float64)
        nbytes = 2 * rows.numel() * rows.element_size()
        t = time.perf_counter()
        fast = amplify_fast(rows, action, L)  # compiles (once per shape)
        compile_s = time.perf_counter() - t
        err = float((fast - _amplify(rows, action, L, phi, phi)).abs().max())
        t_fast = best_time(lambda: amplify_fast(rows, action, L))
        err_native = float((native.amplify(rows, action, L) - _amplify(rows, action, L, phi, phi)).abs().max())
        t_native = best_time(lambda: native.amplify(rows, action, L))
        t_amp = best_time(lambda: _amplify(rows, action, L, phi, phi))
        t_copy = best_time(lambda: rows.clone())
        dn = min(n, 1 << 16)  # the dense form is O(A^2) memory per row: time a slice, scale per row
        t_dense = best_time(lambda: dense_amplify(rows[:dn], action[:dn], math.pi, math.pi)) * n / dn
        add_row(rows_out, {"A": a, "rows": n, "copy GB/s": f"{nbytes / t_copy / 1e9:.2f}",
                           "compiled rows/s": f"{n / t_fast:.3g}", "compiled GB/s": f"{nbytes / t_fast / 1e9:.2f}",
                           "compiled/copy": f"{t_copy / t_fast:.2f}", "native rows/s": f"{n / t_native:.3g}",
                           "native GB/s": f"{nbytes / t_native / 1e9:.2f}", "native/copy": f"{t_copy / t_native:.2f}",
                           "native max |diff|": f"{err_native:.1e}", "eager rows/s": f"{n / t_amp:.3g}",
                           "eager/copy": f"{t_copy / t_amp:.3f}", "dense rows/s": f"{n / t_dense:.3g}",
                           "max |diff|": f"{err:.1e}", "compile s": f"{compile_s:.0f}", "load": load()})
    finish(rows_out, args.json)


if __name__ == "__main__":
    main()
