"""``python cli.py doctor``: its arguments and its handler."""

from __future__ import annotations

NAME = "doctor"
HELP = ("check the install: required and optional packages, the Anny cache, a GPU, "
        "your licensed files; says what each missing piece would enable")


def add_arguments(parser) -> None:
    """doctor takes no arguments."""


def run(args) -> int:
    from generators.doctor import report, run_checks

    checks = run_checks()
    print(report(checks))
    return 1 if any(c.required and not c.ok for c in checks) else 0
