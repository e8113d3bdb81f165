"""Where a dataset is written: a local folder, or any fsspec URL (``s3://bucket/data``,
``gs://...``, ``file:///shared/data``, ``memory://...``) that every worker can reach.

Every file appears whole or not at all: on a local disk it is written to ``<name>.tmp-<pid>``
beside its final name, synced and renamed; elsewhere it is uploaded under the temporary name and
moved (an object store creates the final object in one piece).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from core.errors import UserError
from core.files import atomic_write

TEMP_MARK = ".tmp-"


class Storage:
    """A folder, named by a path or a URL; files inside it are named by ``/``-relative names."""

    def __init__(self, location: str | os.PathLike) -> None:
        import fsspec

        self.location = str(location)
        try:
            self.fs, self.root = fsspec.core.url_to_fs(self.location)
        except (ImportError, ValueError) as exc:
            raise UserError(f"--out {self.location}: {exc} (install the fsspec backend of that URL, e.g. s3fs)") from None
        self.root = self.root.rstrip("/")
        self.local = "file" in self.fs.protocol or "local" in self.fs.protocol

    def __repr__(self) -> str:
        return self.location

    def path(self) -> Path | str:
        """The folder as a ``Path`` on a local disk, else its URL."""
        return Path(self.root) if self.local else self.location

    def _full(self, name: str) -> str:
        return f"{self.root}/{name}" if name else self.root

    def child(self, name: str) -> "Storage":
        """The subfolder ``name``."""
        return Storage(self._full(name) if self.local else f"{self.location.rstrip('/')}/{name}")

    def exists(self, name: str = "") -> bool:
        return self.fs.exists(self._full(name))

    def is_empty(self) -> bool:
        return not self.exists() or not self.fs.ls(self.root, detail=False)

    def makedirs(self, name: str = "") -> None:
        self.fs.makedirs(self._full(name), exist_ok=True)

    def read_bytes(self, name: str) -> bytes:
        return self.fs.cat_file(self._full(name))

    def write_bytes(self, name: str, data: bytes) -> None:
        """Write ``data`` to ``name``: whole or not at all."""
        final = self._full(name)
        if self.local:
            atomic_write(Path(final), data)
            return
        tmp = f"{final}{TEMP_MARK}{os.getpid()}"
        self.fs.pipe_file(tmp, data)
        self.fs.mv(tmp, final)

    def sha256(self, name: str) -> str:
        return hashlib.sha256(self.read_bytes(name)).hexdigest()

    def names(self, name: str = "") -> list[str]:
        """The file names directly in subfolder ``name`` (none if it does not exist)."""
        if not self.exists(name):
            return []
        return sorted(p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(self._full(name), detail=False))

    def remove(self, name: str) -> None:
        """Delete file ``name`` if it is there."""
        if self.exists(name):
            self.fs.rm(self._full(name))

    def remove_temporaries(self, name: str = "") -> None:
        """Delete the temporary files an interrupted writer left in subfolder ``name``."""
        for file in self.names(name):
            if TEMP_MARK in file:
                self.fs.rm(self._full(f"{name}/{file}" if name else file))
