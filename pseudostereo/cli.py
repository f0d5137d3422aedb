"""``pseudostereo`` command line: one sub-command per task.

Each command lives in the module that owns its subject; that module exposes ``add_parser(subparsers)``
which registers the sub-command and sets ``func`` (called with the parsed namespace, returns an exit code).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

# (module, ...) in the order shown by --help; each module defines add_parser(subparsers).
COMMAND_MODULES = [
    "pseudostereo.train_cli",
    "pseudostereo.evaluate",
    "pseudostereo.data.commands",
    "pseudostereo.models.cli",
]


class CLIError(Exception):
    """An error caused by the user's input: printed as one line, exit code 2, no traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pseudostereo", description="Self-supervised stereo matching with pseudo-stereo inputs: one sub-command per task."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (CLIError, FileNotFoundError, ValueError) as exc:
        if os.environ.get("PSEUDOSTEREO_DEBUG"):
            raise
        print(f"pseudostereo {args.command}: error: {exc}", file=sys.stderr)
        return 2
