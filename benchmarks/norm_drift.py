"""Norm drift of successive amplifications: 10^6 updates of one complex64 row (issue 2, Sec. 8).

Each call of ``amplify`` renormalises its output, so the norm error stays at the rounding level of
one update instead of accumulating. The unit test (tests/test_operator.py) runs 2 * 10^4 updates;
this script runs the full 10^6 (about 10 minutes at ~0.5 ms per validated call on one CPU core).

    python benchmarks/norm_drift.py [--updates 1000000] [--json out.json]
"""

import argparse
import json
import math
import time

import torch

from qirl_torch import amplify


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--updates", type=int, default=1_000_000)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    row = torch.randn(5, dtype=torch.complex64, generator=g)
    row = row / row.abs().square().sum().sqrt()
    worst = 0.0
    t0 = time.perf_counter()
    for i in range(args.updates):
        row = amplify(row, torch.tensor(i % 5), 1 + i % 4, 0.5 + (i % 7) * 0.35, math.pi - (i % 5) * 0.4)
        if i % 1000 == 0 or i == args.updates - 1:
            worst = max(worst, abs(float(row.abs().square().sum()) - 1))
    seconds = time.perf_counter() - t0
    final = abs(float(row.abs().square().sum()) - 1)
    print(f"{args.updates} successive amplifications (complex64, A = 5): final |norm^2 - 1| = {final:.3g}, "
          f"worst sampled every 1000 = {worst:.3g}, {seconds:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"updates": args.updates, "final_error": final, "worst_sampled_error": worst,
                       "seconds": seconds}, fh)
    if not final < 1e-5:  # a plain check, kept under python -O
        raise SystemExit(f"norm drift {final:.3g} after {args.updates} amplifications exceeds 1e-5")


if __name__ == "__main__":
    main()
