"""The ``qirl`` command (placeholder while it is built; see ``qirl --help``)."""


def main(argv=None) -> int:
    raise SystemExit("qirl: the command is being built")
