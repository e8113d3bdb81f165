"""The commands of ``python cli.py``, one module each, in the order ``--help`` lists them.

A command module has ``NAME``, ``HELP``, ``add_arguments(parser)`` (its flags, beside its
handler), ``run(args) -> int`` (the exit code) and, where an interrupted run keeps something,
``ON_INTERRUPT`` (what to tell the user). A handler imports the library it drives when it
runs, so ``--help`` and every other command start without loading torch or the body models.
"""

from commands import (bench, calibrate, curves, doctor, evaluate, export, export_queries, generate, gradients,
                      leaderboard, plan, show, show_motion, stream, train, validate, verify)

COMMANDS = (generate, doctor, validate, show, show_motion, bench, plan, calibrate, gradients, verify, leaderboard,
            train, curves, export, export_queries, evaluate, stream)
