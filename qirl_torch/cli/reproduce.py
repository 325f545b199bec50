"""``qirl reproduce``: each of the paper's figures and our studies in one command (the examples, run
through their ``main(argv)``, so there is one implementation)."""

from __future__ import annotations

import argparse
import importlib
import time

from .common import UsageError

#: target -> (example module, full argv = what the docs' tables ran, quick argv, docs page, about)
TARGETS = {
    "fig3": ("markov58", ["--episodes", "1500", "--seeds", "10", "--threads", "1"], ["--quick"],
             "docs/results-markov58.md", "58-state chain: steps per episode per start (Fig. 3) and P(optimal) vs eta "
                                         "(Fig. 4); QiRL paper/matched, TD(0), Q-learning"),
    "fig4": ("markov58", ["--episodes", "1500", "--seeds", "10", "--threads", "1"], ["--quick"],
             "docs/results-markov58.md", "the same run as fig3 (one figure holds both)"),
    "robustness": ("robustness_study", ["--methods", "judged-action,judged-action-fast,judged"], ["--quick"],
                   "docs/results-robustness.md", "the judged configurations x 21 graphs x 12 rates x 4 starts x 100 seeds "
                                                 "(the page merges an earlier run of the others)"),
    "fig6": ("grid_navigation", ["--parts", "fig6"], ["--parts", "fig6", "--quick", "--seeds", "4", "--wander-steps", "3e4", "--wander-limit", "1000"],
             "docs/results-navigation.md", "grid world obstacle avoidance, four methods, both maps"),
    "fig7": ("grid_navigation", ["--parts", "fig7"], ["--parts", "fig7", "--quick", "--seeds", "4", "--nav-steps", "3e4", "--nav-limit", "300", "--checkpoints", "2"],
             "docs/results-navigation.md", "grid world goal navigation from a fixed start, four methods, both maps"),
    "fig9": ("corridor", ["--room", "3", "--noise", "1", "--checkpoints", "8"], ["--quick"],
             "docs/results-navigation-corridor.md", "office corridor robot, room north 3, four methods"),
    "neural": ("neural_corridor", [], ["--quick"], "docs/neural.md",
               "neural QiRL (AmplificationLoss) on the corridor's pointed room (north 3), the room study's choice"),
    "neural-cartpole": ("neural_cartpole", [], ["--quick"], "docs/neural.md",
                        "CartPole-v1: neural QiRL (AmplificationLoss) vs amplitude-PPO, PPO and DQN; search, 10 seeds, lr x0.3/x3"),
    "standard-tasks": ("standard_tasks", ["--seeds", "30", "--segment", "5000"], ["--quick"],
                       "docs/results-standard-tasks.md",
                       "Taxi, CliffWalking, FrozenLake 4x4/8x8: every configuration vs TD(0) and Q-learning"),
}
#: wall time of the full command as the docs report it (2-core Xeon, shared)
FULL_TIMES = {"fig3": "807 s", "fig4": "807 s", "robustness": "1844 s for those three methods",
              "fig6": "10 min (four methods; judged-boltzmann, added since, comes on top)",
              "fig7": "4.6 min (four methods; judged-boltzmann, added since, comes on top)",
              "fig9": "3 min (four methods; judged-boltzmann, added since, comes on top)",
              "neural": "256 s on one core (2-core EPYC, 2026-12-24); --quick about 20 s of CPU",
              "neural-cartpole": "152 runs, about 2.5 h of one core (two shards in parallel: docs/neural.md); --quick about 70 s of CPU",
              "standard-tasks": "1892 s (13 methods; judged-boltzmann, added since, comes on top)"}


def _description() -> str:
    lines = ["Run one of the paper's figures or our studies and keep everything in a run directory",
             "<out>/<target>[-quick]-<timestamp>/: config.json (the example, its arguments, versions), metrics/",
             "(the example's JSON of every number) and figures/ (its PNGs).", "",
             "Targets, and the full command each runs (what the docs' tables ran, with the wall time the docs",
             "report on a shared 2-core machine). --quick is a smoke run of the same code at small budgets",
             "(10-40 s of CPU each here); its numbers are not the docs'.", ""]
    for t, (module, full, quick, page, about) in TARGETS.items():
        lines.append(f"  {t:15s} {about}")
        lines.append(f"  {'':15s}   python examples/{module}.py {' '.join(full)}   # {FULL_TIMES[t]}; {page}")
        lines.append(f"  {'':15s}   --quick: {' '.join(quick)}")
    lines += ["", "Examples:", "  qirl reproduce fig4 --quick", "  qirl reproduce fig7 --quick --out /tmp/runs",
              "  qirl reproduce fig7 -- --seeds 5      # arguments after -- go to the example script"]
    return "\n".join(lines)


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="a paper figure or study in one command (writes a run directory)",
                       description=_description(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("target", metavar="TARGET", help="one of: " + ", ".join(TARGETS))
    p.add_argument("--quick", action="store_true", help="small budgets (a smoke run, see above)")
    p.add_argument("--out", default="outputs", help="parent folder of the run directory (default outputs)")
    p.add_argument("--name", default=None, help="run name (default TARGET or TARGET-quick)")
    p.set_defaults(func=main, extra=[])


def example_argv(target: str, quick: bool, run_path: str, extra=()) -> tuple[str, list[str]]:
    """(module name, argv) that ``qirl reproduce`` runs for ``target`` into ``run_path``."""
    if target not in TARGETS:
        raise UsageError(f"unknown target {target!r}; choose from {', '.join(TARGETS)}")
    module, full, quick_argv, _, _ = TARGETS[target]
    import os

    argv = list(quick_argv if quick else full) + ["--out", os.path.join(run_path, "metrics"),
                                                  "--figures", os.path.join(run_path, "figures")] + list(extra)
    return module, argv


def main(args) -> int:
    from ..run_dir import RunDir

    extra = list(args.extra or [])  # what followed "--" on the command line (qirl_torch.cli.main)
    if args.target not in TARGETS:
        raise UsageError(f"unknown target {args.target!r}; choose from {', '.join(TARGETS)}")
    run = RunDir.create(args.name or (args.target + ("-quick" if args.quick else "")), args.out)
    module, argv = example_argv(args.target, args.quick, run.path, extra)
    run.sub("metrics")
    run.sub("figures")
    run.write_config({"kind": "reproduce", "target": args.target, "quick": args.quick, "example": f"examples/{module}.py",
                      "argv": argv, "docs": TARGETS[args.target][3],
                      "equivalent_command": f"python examples/{module}.py {' '.join(argv)}"})
    print(f"{args.target}: python examples/{module}.py {' '.join(argv)}", flush=True)
    t0 = time.perf_counter()
    example = importlib.import_module(f"qirl_examples.{module}")
    try:
        written = example.main(argv) or []
    except SystemExit as exc:  # the example's own argparse error
        if exc.code not in (0, None):
            raise UsageError(f"examples/{module}.py refused the arguments {argv}") from None
        written = []
    for f in written:
        run.record(f)
    print(f"{args.target} done in {time.perf_counter() - t0:.0f} s")
    run.announce()
    return 0
