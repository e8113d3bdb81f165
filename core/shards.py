"""The one reader of the shard format (``docs/ARCHITECTURE.md``, a dataset on disk).

A shard ``shards/<split>-<NNNNN>.npz`` holds the arrays of up to ``shard_size`` samples, one
row each: the ground truth and the ``ideal`` observation under their own names, every other
observation profile's arrays under ``<profile>/<name>`` (:func:`observed_key`).
:class:`Shard` decodes each array on first use, so a reader pays only for what it reads;
a file that is not a readable archive gives one line (:class:`core.errors.UserError`).
"""

from __future__ import annotations

import io
import re
import zipfile
from pathlib import Path

import numpy as np

from core.errors import UserError
from core.types import IDEAL

OBSERVED = ("keypoints", "keypoint_confidence", "surface_points", "camera_poses")
READ_ERRORS = (zipfile.BadZipFile, ValueError, OSError, EOFError)


def observed_key(key: str, observation: str) -> str:
    """The name under which a shard stores observed array ``key`` of profile ``observation``."""
    return key if observation == IDEAL else f"{observation}/{key}"


SHARD_NAME = re.compile(r"(train|val|test)-\d{5,}")


def shard_path(root: Path, name: str) -> Path:
    """The file of shard ``name`` (``train-00000``) of the dataset at ``root``; any other name (a
    manifest edited to point elsewhere, ``../../somewhere``) is refused, so a reader never leaves
    the dataset's folder."""
    if not isinstance(name, str) or not SHARD_NAME.fullmatch(name):
        raise UserError(f"{root}: the manifest names a shard {name!r}, not one of shards/<split>-<NNNNN>.npz; "
                        "the dataset was edited: run python cli.py validate")
    return Path(root) / "shards" / f"{name}.npz"


class Shard:
    """One shard's arrays, each decoded on first use and kept. ``source`` is the file's path,
    or its bytes (a shard read from remote storage); ``name`` names it in errors."""

    def __init__(self, source: Path | bytes, name: str | None = None) -> None:
        self.source = source
        self.name = name or (Path(source).stem if not isinstance(source, bytes) else "shard")
        self.files = tuple(self._read(lambda z: list(z.files)))
        self._arrays: dict[str, np.ndarray] = {}

    def _read(self, take):
        try:
            with np.load(io.BytesIO(self.source) if isinstance(self.source, bytes) else self.source) as z:
                return take(z)
        except READ_ERRORS as exc:
            raise UserError(f"{self.name}: unreadable ({exc}); regenerate the dataset") from None

    def __contains__(self, key: str) -> bool:
        return key in self.files

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._arrays:
            if key not in self.files:
                raise UserError(f"{self.name}: array {key!r} is missing")
            self._arrays[key] = self._read(lambda z: z[key])
        return self._arrays[key]

    def arrays(self, keys=None) -> dict[str, np.ndarray]:
        """The arrays named by ``keys`` that the shard holds (all of them if ``None``), decoded
        in one pass over the file."""
        wanted = [k for k in (self.files if keys is None else keys) if k in self.files]
        todo = [k for k in wanted if k not in self._arrays]
        if todo:
            self._arrays.update(self._read(lambda z: {k: z[k] for k in todo}))
        return {k: self._arrays[k] for k in wanted}
