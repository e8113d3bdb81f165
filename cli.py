"""HumanSDF Bench: the one entry point. ``python cli.py COMMAND --help`` for each command.

Thin by design: each command's arguments and handler live in ``commands/<command>.py``; this
file builds the parser from them and dispatches. Mistakes a user can fix exit with code 2 and
one line on stderr; no traceback.
"""

from __future__ import annotations

import argparse
import os
import sys

from commands import COMMANDS
from commands.options import Parser
from core.errors import UserError
from generators.backends import VERBOSE_ENV


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="cli.py", description="HumanSDF Bench: human-body signed distance fields for HRC.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        p = sub.add_parser(command.NAME, help=command.HELP)
        command.add_arguments(p)
        p.add_argument("--verbose", action="store_true",
                       help="show what backends print (Warp's banner and kernel loads, driver warnings)")
        p.set_defaults(func=command.run, on_interrupt=getattr(command, "ON_INTERRUPT", "nothing was written"))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = None
    try:
        args = build_parser().parse_args(argv)
        if args.verbose:
            os.environ[VERBOSE_ENV] = "1"
        return args.func(args)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted: {getattr(args, 'on_interrupt', 'nothing was written')}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
