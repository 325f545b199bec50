"""The ``qirl`` command: ``qirl train | eval | reproduce | sweep | plot`` (``qirl SUBCOMMAND --help``).

One module per subcommand; each defines ``add_parser(subparsers)`` and ``main(args) -> int``. Bad
input (an unknown env or configuration, a bad grid value, a missing run directory) is printed as
``qirl: error: ...`` with exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys

from .common import UsageError

DESCRIPTION = """\
qirl-torch: quantum-inspired reinforcement learning (Dong et al. 2012) in PyTorch.

  qirl train ENV --config NAME ...   train a batch of learners, write a run directory
  qirl eval RUN_DIR                  greedy success and value of a trained run
  qirl reproduce TARGET [--quick]    a paper figure or study (fig3 fig4 robustness fig6 fig7 fig9 neural standard-tasks)
  qirl sweep ENV --configs A,B ...   configurations x hyperparameter grid, batched or as Ray tasks
  qirl plot RUN_DIR...               curves from saved metrics, runs overlaid

Every command writes under outputs/ (or --out) in a run directory <name>-<timestamp>/ holding
config.json, metrics/, checkpoints/ and figures/, and lists what it wrote. Run
`qirl SUBCOMMAND --help` for the options, their valid values and defaults. Docs: docs/cli.md.
"""


def build_parser() -> argparse.ArgumentParser:
    from . import eval as eval_cmd
    from . import plot, reproduce, sweep, train

    parser = argparse.ArgumentParser(prog="qirl", description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    try:
        from importlib.metadata import version

        parser.add_argument("--version", action="version", version=f"qirl-torch {version('qirl-torch')}")
    except Exception:  # pragma: no cover - not installed as a distribution
        pass
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND")
    for module in (train, eval_cmd, reproduce, sweep, plot):
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``qirl`` console script; returns the exit code."""
    os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")  # TorchRL's import-time info lines
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = []
    if "--" in argv:  # `qirl reproduce TARGET -- ARGS`: ARGS go to the example script
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1:]
    args = parser.parse_args(argv)
    if extra:
        if args.command != "reproduce":
            parser.exit(2, f"qirl: error: arguments after -- are for `qirl reproduce` only, got {extra}\n")
        args.extra = extra
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        parser.exit(2, f"qirl: error: {exc}\n")
    except FileNotFoundError as exc:
        text = str(exc) if len(exc.args) == 1 or exc.filename is None else f"{exc.strerror}: {exc.filename!r}"
        parser.exit(2, f"qirl: error: {text}\n")
    except OSError as exc:  # e.g. --out names a file, or a folder that cannot be written
        parser.exit(2, f"qirl: error: {exc}\n")
    except ValueError as exc:  # bad values found by the library (hyperparameters, checkpoints, ...)
        parser.exit(2, f"qirl: error: {exc}\n")
    except ImportError as exc:  # an optional package a chosen option needs (ray, tensorboard, ...)
        parser.exit(2, f"qirl: error: {exc}\n")
    except KeyboardInterrupt:
        print("\nqirl: interrupted", file=sys.stderr)
        return 130


__all__ = ["main", "build_parser", "UsageError"]
