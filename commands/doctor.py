"""``python cli.py doctor``: its arguments and its handler."""

from __future__ import annotations

NAME = "doctor"
HELP = ("check the install: required and optional packages, the Anny cache, a GPU, "
        "your licensed files; says what each missing piece would enable")


def add_arguments(parser) -> None:
    """doctor takes no arguments."""


def sandbox_check():
    """Whether a method can be sandboxed here (a ranked record needs it), and with what."""
    from benchmark.harness.sandbox import LANDLOCK_MIN_ABI, bubblewrap, install_hint, landlock_abi
    from generators.doctor import Check

    tool, abi = bubblewrap(), landlock_abi()
    walls = [w for w in (tool and f"{tool} (capabilities dropped, uid 65534)",
                         abi >= LANDLOCK_MIN_ABI and f"Landlock ABI {abi}") if w]
    detail = " + ".join(walls) if walls else f"neither bubblewrap nor Landlock ABI {LANDLOCK_MIN_ABI}+: {install_hint()}"
    return Check("sandbox", bool(walls), detail, "evaluate's default isolation; only sandboxed records are ranked")


def run(args) -> int:
    from generators.doctor import report, run_checks

    checks = run_checks() + [sandbox_check()]
    print(report(checks))
    return 1 if any(c.required and not c.ok for c in checks) else 0
