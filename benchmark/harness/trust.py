"""What a built method rests on, whichever track scores it: where it ran (the record's
``isolation``), the files it loaded (``provenance``, hashed by the harness) and the training data
the leakage check reads (the training record bound to its checkpoint; without one, what the
method says)."""

from __future__ import annotations

from dataclasses import dataclass

from baselines.base import SDFMethod
from benchmark.harness.provenance import provenance_block
from benchmark.harness.runner import WorkerMethod
from dataset.leakage import training_overlap

NOT_ISOLATED = {"mode": "none", "tool": None, "network": True, "hidden": [], "call_timeout_s": None}


@dataclass(frozen=True)
class Trust:
    """Where a method ran and what it rests on: the record's ``isolation`` and ``provenance``
    blocks (``None`` in-process), and the training data the leakage check reads (the training
    record bound to its checkpoint; without one, what the method says)."""

    isolation: dict
    provenance: dict | None
    trained_on: dict | None
    claimed: dict | None

    def leak(self, identity: dict) -> str | None:
        """What is wrong with scoring the method on a split of ``identity`` (``None``: nothing)."""
        bound = (self.provenance or {}).get("training_record")
        leak = training_overlap(self.trained_on, identity) if bound else None
        if leak:
            return f"its checkpoint's training record ({bound['path']}): {leak}"
        return training_overlap(self.claimed, identity)


def trust_of(method: SDFMethod) -> Trust:
    """The :class:`Trust` of a built method (a :class:`WorkerMethod`'s files hashed now)."""
    claimed = method.training_data()
    if not isinstance(method, WorkerMethod):
        return Trust(NOT_ISOLATED, None, claimed, claimed)
    provenance = provenance_block(method.opened, method.source, method.parameter_count() is not None, claimed)
    bound = provenance["training_record"]
    trained_on = bound.pop("dataset") if bound else claimed
    return Trust(method.isolation.describe(method.walls), provenance, trained_on, claimed)
