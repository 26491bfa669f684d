"""The `poda` command line: one console script, one module per subcommand.

Each module in `COMMANDS` has `register(subparsers)`, which adds its parser and sets
`func=run(args) -> int`. User mistakes (`PodaError`, and flags argparse refuses) print one message per
problem, `poda CMD: ...`, and exit 1; no traceback is ever shown for them. Checks that involve several
flags run before the command (`check=check(args)`, set by the flags' helpers).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ..errors import PodaError

# Subcommands, in the order `poda --help` lists them (module: the name with '-' as '_').
COMMANDS = ("check", "walk", "drive", "studio", "replay", "play", "plot", "preview", "tune", "export", "demo",
            "scan", "find-port", "setup", "jog", "calibrate", "emulate", "warm")


class UsageError(PodaError):
    """A command line argparse refused: `prog` is the (sub)command's, e.g. `poda walk`."""

    def __init__(self, prog: str, message: str):
        super().__init__(message)
        self.prog = prog


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit 1 (a user error), not usage and exit 2."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(self.prog, message.removeprefix("argument "))


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of `only` (one of COMMANDS): a command line naming its
    command first imports that command's module alone (`poda walk` does not load the rig, studio or
    driver modules: ~0.1 s of a later run's time to its first frame, issue 18)."""
    parser = Parser(
        prog="poda",
        description="PODA legged-figure animation (Girard & Maciejewski 1985), streamed to servo puppets.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS if only is None else (only,):
        importlib.import_module(f"{__name__}.{name.replace('-', '_')}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    try:
        args = parser.parse_args(argv)
    except UsageError as e:
        print(f"{e.prog}: {e}", file=sys.stderr)
        return 1
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 1
    try:
        if getattr(args, "check", None):
            args.check(args)
        return int(args.func(args) or 0)
    except PodaError as e:
        for line in str(e).splitlines():
            print(f"poda {args.command}: {line}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:            # output piped into `head` and closed: not an error of ours
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
