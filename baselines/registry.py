"""Finding methods: by registry name, by the entry-point group ``humansdf.methods``, or as
``module:Class``; and building one from string parameters (``--param key=value``).

A plugin package makes its method known to every HumanSDF Bench command with::

    [project.entry-points."humansdf.methods"]
    my-method = "my_package.module:MyMethod"
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass, field
from importlib.metadata import entry_points

from baselines.base import DEVICES, SDFMethod
from core.errors import UserError

ENTRY_POINT_GROUP = "humansdf.methods"


@dataclass(frozen=True)
class MethodSpec:
    """A name bound to a class and the parameter values that make the variant."""

    name: str
    target: str                     # "module:Class"
    defaults: dict = field(default_factory=dict)
    parent: str | None = None       # the per-frame method this one extends (the streaming track compares the two)


BUILTIN = {s.name: s for s in (
    MethodSpec("exact-gt", "baselines.mesh_gt:ExactGT"),
    MethodSpec("trimesh-gt", "baselines.mesh_gt:TrimeshGT"),
    MethodSpec("voxel32", "baselines.voxel:VoxelGrid", {"resolution": 32}),
    MethodSpec("voxel64", "baselines.voxel:VoxelGrid", {"resolution": 64}),
    MethodSpec("capsules19", "baselines.capsules:Capsules"),
    MethodSpec("capsules19-fit", "baselines.capsules:Capsules", {"fit": True}),
    MethodSpec("aabb", "baselines.aabb:AxisAlignedBox"),
    MethodSpec("nearest-point", "baselines.nearest_point:NearestPoint", {"sign": "normal"}),
    MethodSpec("nearest-point-wn", "baselines.nearest_point:NearestPoint", {"sign": "wn"}),
    MethodSpec("posefilm", "baselines.posefilm.method:PoseFiLMMethod"),
    MethodSpec("posefilm-bf16", "baselines.posefilm.method:PoseFiLMMethod", {"precision": "bf16"}),
    MethodSpec("posefilm-fast", "baselines.posefilm.method:PoseFiLMMethod", {"precision": "bf16", "compiled": True}),
    # the paper's loss read literally, and the ablations, all at the budget of configs/cpu.json
    MethodSpec("posefilm-literal", "baselines.posefilm.method:PoseFiLMMethod", {"checkpoint": "posefilm-literal.pt"}),
    MethodSpec("posefilm-no-film", "baselines.posefilm.method:PoseFiLMMethod", {"checkpoint": "posefilm-no-film.pt"}),
    MethodSpec("posefilm-no-keypoint-encoder", "baselines.posefilm.method:PoseFiLMMethod",
               {"checkpoint": "posefilm-no-keypoint-encoder.pt"}),
    MethodSpec("posefilm-uniform-only", "baselines.posefilm.method:PoseFiLMMethod",
               {"checkpoint": "posefilm-uniform-only.pt"}),
    # ours, one checkpoint per observation profile (configs/skelshell-*.json)
    MethodSpec("skelshell", "baselines.skelshell.method:SkelShell", {"checkpoint": "skelshell-ideal.pt"}),
    MethodSpec("skelshell-tof1", "baselines.skelshell.method:SkelShell", {"checkpoint": "skelshell-tof1.pt"}),
    MethodSpec("skelshell-tof2", "baselines.skelshell.method:SkelShell", {"checkpoint": "skelshell-tof2.pt"}),
    # the streaming track (docs/streaming.md): the stacks' fusion baseline, and SkelShell that remembers
    MethodSpec("tsdf-fusion", "baselines.tsdf:TSDFFusion"),
    MethodSpec("skelshell-temporal-tof1", "baselines.skelshell.temporal:TemporalSkelShell",
               {"checkpoint": "skelshell-temporal-tof1.pt"}, parent="skelshell-tof1"),
    MethodSpec("skelshell-temporal-tof2", "baselines.skelshell.temporal:TemporalSkelShell",
               {"checkpoint": "skelshell-temporal-tof2.pt"}, parent="skelshell-tof2"),
)}


def plugin_specs() -> dict[str, MethodSpec]:
    """Methods installed by other packages under the entry-point group ``humansdf.methods``."""
    return {ep.name: MethodSpec(ep.name, ep.value) for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available() -> dict[str, MethodSpec]:
    """Built-in methods, then plugins (a plugin cannot shadow a built-in name)."""
    return {**BUILTIN, **{name: spec for name, spec in plugin_specs().items() if name not in BUILTIN}}


def find_method(name: str) -> MethodSpec:
    """The spec of a registered name, or of a ``module:Class`` path."""
    specs = available()
    if name in specs:
        return specs[name]
    if ":" in name:
        return MethodSpec(name, name)
    raise UserError(f"unknown method {name!r}; available: {', '.join(specs)} (or pass module:Class)")


def load_class(spec: MethodSpec) -> type[SDFMethod]:
    module_name, _, attr = spec.target.partition(":")
    try:
        cls = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise UserError(f"method {spec.name!r}: cannot load {spec.target} ({exc})") from None
    if not (inspect.isclass(cls) and issubclass(cls, SDFMethod)):
        raise UserError(f"method {spec.name!r}: {spec.target} is not an SDFMethod subclass")
    return cls


def _coerce(cls: type[SDFMethod], key: str, text: str):
    """``text`` converted to the type of the parameter's default (or annotation)."""
    param = inspect.signature(cls.__init__).parameters[key]
    kind = type(param.default) if param.default is not inspect.Parameter.empty and param.default is not None else str
    if kind is bool:
        if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise UserError(f"--param {key}={text}: expected true or false")
        return text.lower() in ("true", "1", "yes")
    try:
        return kind(text)
    except ValueError:
        raise UserError(f"--param {key}={text}: expected {kind.__name__}") from None


def make_method(name: str, params: dict[str, str] | None = None, device: str = "cpu") -> SDFMethod:
    """Build method ``name`` with string ``params`` (converted by each parameter's default type)
    on ``device`` (a method that supports only the CPU runs there)."""
    spec = find_method(name)
    cls = load_class(spec)
    if device not in DEVICES:
        raise UserError(f"unknown device {device!r}; choose one of: {', '.join(DEVICES)}")
    names = cls.param_names()
    values = dict(spec.defaults)
    for key, text in (params or {}).items():
        if key not in names:
            raise UserError(f"method {spec.name!r} has no parameter {key!r}; it takes: {', '.join(names) or 'none'}")
        values[key] = _coerce(cls, key, text)
    try:
        method = cls(device=device if device in cls.devices else cls.devices[0], **values)
    except (TypeError, ValueError) as exc:
        raise UserError(f"method {spec.name!r}: {exc}") from None
    method.name = spec.name
    return method
