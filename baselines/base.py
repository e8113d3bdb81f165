"""The one interface every method implements (``docs/ARCHITECTURE.md``, methods).

A method sees one frame at a time. :meth:`SDFMethod.prepare` gets the frame's
:class:`Observation` once (its cost is the method's preprocessing); :meth:`SDFMethod.query`
then answers any number of point batches from the state ``prepare`` returned. The harness
fills in only the inputs a method declares in ``inputs`` and never shows it the ground truth.
Every array a method is handed is read-only: copy before changing one.

A new method in ten minutes::

    class Sphere(SDFMethod):
        name = "sphere"
        inputs = frozenset({"keypoints"})

        def __init__(self, radius: float = 0.5, device: str = "cpu") -> None:
            super().__init__(device)
            self.radius = radius

        def prepare(self, obs):
            return obs.keypoints[0]                      # the pelvis

        def query(self, state, points):
            return (np.linalg.norm(points - state, axis=1) - self.radius).astype(np.float32)

Parameters are the keyword arguments of ``__init__``, stored under the same names (as in
scikit-learn); ``--param radius=0.3`` sets one from the command line.

A stream (``docs/streaming.md``): the streaming harness replays a take in time order through
:meth:`SDFMethod.reset` (a new take begins) and :meth:`SDFMethod.update` (the frame at ``t``
seconds, which returns the state :meth:`query` reads, as ``prepare`` does). By default a
method remembers nothing: ``update`` is ``prepare`` on the latest frame, so every method runs
on a stream unchanged. A method that remembers overrides both, keeping what it carries
between frames on ``self`` and clearing it in ``reset``.

Two queries are optional. :meth:`SDFMethod.gradient` (the field's spatial gradient, what a
trajectory optimiser follows) defaults to central differences through ``query``; a method
overrides it where it has the gradient analytically or by autograd. :meth:`SDFMethod.uncertainty`
(a per-point scale of the method's error, which ``calibrate`` turns into a per-point margin)
defaults to ``None``: the method gives none, and calibration uses one margin for every point.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np

from core.types import INPUTS, Camera, Mesh, Observation

# A method author needs one import: the interface and the types it is handed.
__all__ = ["SDFMethod", "Observation", "Mesh", "Camera", "INPUTS", "GRADIENT_STEP_M", "DEVICES"]

GRADIENT_STEP_M = 1e-3      # the central-difference step of the default gradient
DEVICES = ("cpu", "cuda")


class SDFMethod(ABC):
    """A signed distance function of the human body: metres, positive outside.

    Class attributes: ``name`` (registry name), ``version`` (bump when results change),
    ``inputs`` (a subset of :data:`INPUTS`), ``requires`` (those of its inputs it cannot do
    without: a method that fuses depth cameras requires ``cameras``, which the ``ideal`` profile
    does not give, so ``--method all`` leaves it out there), ``devices`` (those it runs on; the
    first is the default), ``kernels`` (the dotted names of the modules whose numba kernels,
    compiled with ``cache=True``, it calls: the harness hands each sandboxed worker a copy of
    their compiled cache, so that they do not compile again in every worker).
    """

    name: ClassVar[str]
    version: ClassVar[str] = "1"
    inputs: ClassVar[frozenset[str]]
    requires: ClassVar[frozenset[str]] = frozenset()
    devices: ClassVar[tuple[str, ...]] = ("cpu",)
    kernels: ClassVar[tuple[str, ...]] = ()

    def __init__(self, device: str = "cpu") -> None:
        self.device = device

    @property
    def track(self) -> str:
        """``"oracle"`` if the method reads the mesh, else ``"sensor"``."""
        return "oracle" if "mesh" in self.inputs else "sensor"

    @classmethod
    def param_names(cls) -> list[str]:
        """The names of the method's parameters (keyword arguments of ``__init__`` but ``device``)."""
        sig = inspect.signature(cls.__init__)
        return [p for p in list(sig.parameters)[1:] if p != "device" and sig.parameters[p].kind is not inspect.Parameter.VAR_KEYWORD]

    def get_params(self) -> dict[str, Any]:
        """The parameters as set, for the result record."""
        return {name: getattr(self, name) for name in self.param_names()}

    def parameter_count(self) -> int | None:
        """Learned parameters (``None`` for methods that learn nothing)."""
        return None

    def training_data(self) -> dict | None:
        """What a learned method was trained on (``name``, ``version``, ``content_hash`` of the
        dataset), so that a leaderboard can tell training on test sequences; ``None`` otherwise."""
        return None

    @abstractmethod
    def prepare(self, obs: Observation) -> Any:
        """Per-frame preprocessing; returns the state :meth:`query` reads."""

    def reset(self) -> None:
        """Forget every frame seen: a new take (another person, or the same after a cut) begins.
        Default: nothing to forget."""

    def update(self, obs: Observation, t: float) -> Any:
        """The next frame of a take, observed at ``t`` seconds (increasing within a take);
        returns the state :meth:`query` reads, which may draw on the frames before. Default:
        :meth:`prepare` of ``obs`` alone."""
        return self.prepare(obs)

    @abstractmethod
    def query(self, state: Any, points: np.ndarray) -> np.ndarray:
        """``(N,)`` float32 signed distance (metres, positive outside) of ``points`` ``(N, 3)`` float32."""

    def gradient(self, state: Any, points: np.ndarray) -> np.ndarray:
        """``(N, 3)`` float32 spatial gradient of the field at ``points`` ``(N, 3)`` (unit-free: m/m;
        of a true SDF, the unit normal of the nearest surface, pointing outward). Default: central
        differences of :meth:`query` with step :data:`GRADIENT_STEP_M`, the 6 N points in one call."""
        points = np.asarray(points, np.float32)
        steps = (GRADIENT_STEP_M * np.concatenate([np.eye(3), -np.eye(3)])).astype(np.float32)      # (6, 3)
        probes = (points[None, :, :] + steps[:, None, :]).reshape(-1, 3)
        values = np.asarray(self.query(state, probes), np.float64).reshape(6, len(points))
        return ((values[:3] - values[3:]).T / (2 * GRADIENT_STEP_M)).astype(np.float32)

    def uncertainty(self, state: Any, points: np.ndarray) -> np.ndarray | None:
        """``(N,)`` float32 per-point scale of the error of :meth:`query` at ``points`` (metres, > 0;
        a standard deviation or any spread that grows with the error), or ``None`` (the default)
        when the method gives none. ``calibrate`` scales it into a margin (normalised conformal
        prediction), so it need not be calibrated itself."""
        return None

    def query_with_uncertainty(self, state: Any, points: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``(query, uncertainty)`` of the same points; a method whose two share work overrides it."""
        return self.query(state, points), self.uncertainty(state, points)
