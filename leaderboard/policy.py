"""What the board decides, apart from how it is written: which records are ranked, what a
calibration record is joined to, and which method the headline recommends for each camera."""

from __future__ import annotations

from dataclasses import dataclass

from benchmark.harness.fresh_draw import ranked_draw
from benchmark.harness.sandbox import RANKED_ISOLATIONS
from benchmark.harness.signature import seal_of
from core.metrics import separation_cost
from generators.sensors.profiles import PROFILES
from runtime.safe_sdf import best_variant

CALIBRATION_ALPHA = 0.01


def not_ranked(record: dict) -> str | None:
    """Why a verified record is not ranked (``None``: it is): the policy of the board, in one place."""
    why = []
    if not ranked_draw(record):
        why.append("public split" if (record.get("draw") or {}).get("kind") != "withheld" else "draw not sealed")
    if (record.get("isolation") or {}).get("mode") not in RANKED_ISOLATIONS:
        why.append("not sandboxed")
    if seal_of(record) != "signed" and "rerun" not in record:
        why.append("not signed by this harness nor re-run here")
    return ", ".join(why) or None


def observation_of(record: dict) -> str:
    """The profile a record's method saw (records from before profiles saw ``ideal``)."""
    return record["dataset"].get("observation", "ideal")


def calibration_key(record: dict) -> tuple:
    """What a calibration record and a result record share: where they were scored, the
    observation and the method. Two withheld draws beside one public dataset are two samples of
    its distribution (each command draws its own), so records on them share the public dataset's
    identity; a record on a public split, that split's content hash."""
    if ranked_draw(record):
        public = record["draw"]["public"]
        where = ("withheld", public["name"], public["version"], public["content_hash"])
    else:
        where = ("public", record["dataset"]["content_hash"])
    return where, observation_of(record), record["method"]["name"]


def draw_text(record: dict) -> str:
    """``withheld draw (seed 123)`` or ``public split (not ranked)``: what a study record was scored on."""
    if ranked_draw(record):
        return f"withheld draw (seed {record['draw']['seed']})"
    return "public split (not ranked)"


def calibrated(record: dict | None, alpha: float = CALIBRATION_ALPHA) -> tuple[float | None, float | None]:
    """The test-split mean margin and clearance given up of a calibration record's variant chosen
    on val (:func:`core.conformal.best_variant`) at ``alpha``; ``(None, None)`` without one."""
    if record is None or f"{alpha:g}" not in record["results"]:
        return None, None
    test = record["results"][f"{alpha:g}"][best_variant(record["results"], alpha)]["test"]
    return test["mean_margin_m"], test["clearance_given_up_m"]


def latency_ms(record: dict) -> float | None:
    """A frame's answer time (ms): the median prepare plus the median query of 1,000 points."""
    t = record.get("timing") or {}
    if not t.get("prepare") or "1000" not in t.get("query", {}):
        return None
    return t["prepare"]["median_ms"] + t["query"]["1000"]["median_ms"]


def separation(record: dict, margin: float | None, speed: float) -> float | None:
    """:func:`core.metrics.separation_cost` of a record's method: its calibrated ``margin`` and
    its :func:`latency_ms`, at ``speed`` (m/s); ``None`` without either."""
    latency = latency_ms(record)
    return None if margin is None or latency is None else separation_cost(margin, latency, speed)


def _calibrated_runs(planning: list[dict], observation: str) -> list[dict]:
    """The planning records on withheld scenes under ``observation`` whose methods kept their
    calibrated margins (planning runs its methods in the harness's process)."""
    return [r for r in planning if (r["protocol"].get("observation") or "ideal") == observation
            and r["protocol"]["margin"] == "calibrated" and ranked_draw(r)]


@dataclass(frozen=True)
class Choice:
    """The headline's pick under one ``profile``: its ``calibration`` record, the ``variant``
    chosen on val at :data:`CALIBRATION_ALPHA` (its block), its ``result`` record on the same
    public dataset (``None`` where there is none), and its collisions in the calibrated planning
    run of ``scenes`` scenes (``None``: no such run)."""

    profile: str
    calibration: dict
    variant: dict
    result: dict | None
    collisions: int | None
    scenes: int | None


def recommend(records: list[dict], studies: dict) -> list[Choice]:
    """Per observation profile with ranked sensor-track calibration records: the one that gives up
    the least clearance at :data:`CALIBRATION_ALPHA` (its variant chosen on val, figures on test)
    among those with no collision in the calibrated-margin planning run on withheld scenes under
    that profile (all of them where no such run exists)."""
    results = {calibration_key(r): r for r in records}
    by_profile: dict[str, list[dict]] = {}
    for c in studies.get("calibration", []):
        if c["method"].get("track", "sensor") == "sensor" and f"{CALIBRATION_ALPHA:g}" in c["results"] \
                and not not_ranked(c):
            by_profile.setdefault(c["dataset"]["observation"], []).append(c)
    out = []
    for profile in [p for p in PROFILES if p in by_profile]:
        runs = _calibrated_runs(studies.get("planning", []), profile)
        collisions = {name: m["summary"]["collision_scenes"] for r in runs for name, m in r["methods"].items()} \
            if runs else None
        scored = []
        for c in by_profile[profile]:
            chosen = c["results"][f"{CALIBRATION_ALPHA:g}"][best_variant(c["results"], CALIBRATION_ALPHA)]
            hits = None if collisions is None else collisions.get(c["method"]["name"])
            if chosen["test"]["clearance_given_up_m"] is not None and (collisions is None or hits == 0):
                scored.append((chosen["test"]["clearance_given_up_m"], c, chosen, hits))
        if scored:
            _, c, chosen, hits = min(scored, key=lambda x: x[0])
            out.append(Choice(profile, c, chosen, results.get(calibration_key(c)), hits,
                              runs[0]["protocol"]["scenes"] if runs else None))
    return out
