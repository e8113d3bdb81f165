"""The contract every other folder stands on (``docs/ARCHITECTURE.md``, layout).

What a method sees (:mod:`core.types`), the one error a user can fix (:mod:`core.errors`),
seeded random streams (:mod:`core.seeds`), atomic, byte-deterministic files
(:mod:`core.files`), and the pure metrics and their intervals (:mod:`core.metrics`,
:mod:`core.intervals`). It imports nothing of the project's other folders.
"""
