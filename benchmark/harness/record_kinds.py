"""The kinds of record the harness writes, in one table: each one's ``kind`` field, its schema,
the ``record_version`` it writes (bumped with every change of its fields; what each version
added is here too, so a reader of an older record knows what it may lack), and whether
``verify`` recomputes its figures from the answers stored beside it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RecordKind:
    """One kind of record: ``kind`` (the record's field; ``None`` for ``evaluate``'s result
    records), ``schema`` (``schemas/<schema>.schema.json``), ``version``, ``recomputed`` (its
    figures recomputed from stored answers by ``verify``; else its schema and signature alone)
    and ``history`` (version: the fields it added)."""

    kind: str | None
    schema: str
    version: str
    recomputed: bool
    history: tuple[tuple[str, str], ...]


KINDS = (
    RecordKind(None, "result", "1.1.0", True,
               (("1.0.0", "the first records"),
                ("1.1.0", "draw, signature, timing.order and timing.check, isolation.walls"))),
    RecordKind("calibration", "calibration_result", "1.1.0", True,
               (("1.0.0", "the first records"), ("1.1.0", "draw (val and test of a withheld draw), signature"))),
    RecordKind("gradients", "gradient_result", "1.1.0", False,
               (("1.0.0", "the first records"), ("1.1.0", "draw, signature, timing.order and timing.check"))),
    RecordKind("planning", "planning_result", "1.1.0", False,
               (("1.0.0", "the first records"), ("1.1.0", "draw (the scene family's seed), isolation, signature"))),
    RecordKind("stream", "stream_result", "1.1.0", True,
               (("1.0.0", "the first records"), ("1.1.0", "draw (val and test of a withheld draw), predictions, "
                                                          "signature"))),
)


def kind_of(record: dict) -> RecordKind:
    """The :class:`RecordKind` of ``record`` (by its ``kind`` field; a result record has none)."""
    name = record.get("kind") if isinstance(record, dict) else None
    for k in KINDS:
        if k.kind == name:
            return k
    return KINDS[0]


def kind_named(name: str | None) -> RecordKind:
    """The :class:`RecordKind` whose ``kind`` field is ``name``."""
    return next(k for k in KINDS if k.kind == name)
