"""What a method's collision checks keep from the person: a fixed margin, or the one its
calibration record (``python cli.py calibrate``, :mod:`core.conformal`) fitted at a
violation rate ``alpha``.

A calibrated margin is applied to the field itself: :class:`MarginedMethod` returns ``pred -
m(pred)`` (one m, one per predicted-distance band, or the scaled per-point spread), and the
planner asks for a positive clearance of that field. A fixed margin keeps the field as it is and
asks for a clearance above the margin.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.base import SDFMethod
from core.conformal import VARIANTS
from core.errors import UserError
from core.files import file_name
from core.types import Observation
from runtime.safe_sdf import chosen_margin, fitted_margins, point_margins


@dataclass(frozen=True)
class Margin:
    """``kind`` ``"fixed"`` (``value_m`` metres) or ``"calibrated"`` (``variant`` of the record at
    ``source`` fitted at ``alpha``; ``fitted`` as :func:`core.conformal.fit_margins` gives it)."""

    kind: str
    value_m: float | None = None
    variant: str | None = None
    alpha: float | None = None
    fitted: dict | None = None
    source: str | None = None

    @property
    def threshold(self) -> float:
        """The clearance the planner asks of the (margined) field."""
        return self.value_m if self.kind == "fixed" else 0.0

    def to_dict(self) -> dict:
        return {"kind": self.kind, "value_m": self.value_m, "variant": self.variant, "alpha": self.alpha,
                "fitted": self.fitted, "source": self.source}


def calibrated_margin(name: str, directory: Path, observation: str, alpha: float, variant: str = "best") -> Margin:
    """Method ``name``'s margin from ``directory/<name>.json``, a calibration record under
    ``observation``: ``variant`` (``best``: the one that gave up the least clearance on val)."""
    path = Path(directory) / file_name(name)
    try:
        record = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"--margin calibrated: {path} does not exist; run python cli.py calibrate --method {name} "
                        f"--observation {observation} --out {directory}") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"--margin calibrated: {path} is not valid JSON ({exc})") from None
    if record.get("kind") != "calibration":
        raise UserError(f"--margin calibrated: {path} is not a calibration record")
    if record["dataset"]["observation"] != observation:
        raise UserError(f"--margin calibrated: {path} was calibrated under {record['dataset']['observation']!r}, "
                        f"the robot sees {observation!r}")
    try:
        chosen, results = chosen_margin(record, alpha, variant)
    except ValueError as exc:
        raise UserError(f"--margin calibrated: {path}: {exc} (--margin-variant: best or one of "
                        f"{', '.join(VARIANTS)})") from None
    return Margin("calibrated", results[chosen]["margin_m"], chosen, alpha, fitted_margins(results), str(path))


class MarginedMethod(SDFMethod):
    """``method`` with its calibrated ``margin`` subtracted from every distance it returns."""

    version = "1"

    def __init__(self, method: SDFMethod, margin: Margin) -> None:
        super().__init__(method.device)
        if margin.kind != "calibrated":
            raise ValueError("MarginedMethod takes a calibrated margin")
        self.method, self.margin = method, margin
        self.name, self.inputs, self.version = method.name, method.inputs, method.version

    def get_params(self) -> dict:
        return self.method.get_params()

    def parameter_count(self) -> int | None:
        return self.method.parameter_count()

    def training_data(self) -> dict | None:
        return self.method.training_data()

    def prepare(self, obs: Observation):
        return self.method.prepare(obs)

    def query(self, state, points: np.ndarray) -> np.ndarray:
        if self.margin.variant == "normalised":
            pred, spread = self.method.query_with_uncertainty(state, points)
            if spread is None:
                raise ValueError(f"{self.name} gave no uncertainty, which its normalised margin scales")
        else:
            pred, spread = self.method.query(state, points), None
        pred = np.asarray(pred, np.float64)
        return (pred - point_margins(self.margin.variant, self.margin.fitted, pred, spread)).astype(np.float32)
