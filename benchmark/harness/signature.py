"""The harness's seal on what it wrote: every record it writes carries ``signature``, an
HMAC-SHA256 of the record's canonical JSON under a key of this machine's harness
(:func:`key_path`: in the user's configuration folder, mode 0600, made on first use; no method's
worker can read it, home being outside every sandbox's allow-list).

A record edited after the harness wrote it (an isolation mode, an environment, a draw, a name
changed by hand) no longer matches and ``verify`` refuses it; a record without a signature, or
one signed by another machine's harness, is shown but never ranked until ``verify --rerun`` (or
``leaderboard --rerun``) reproduces it here.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
from pathlib import Path

KEY_ENV = "HUMANSDF_SIGNING_KEY"       # a file holding the key, in place of the default


def key_path() -> Path:
    return Path(os.environ.get(KEY_ENV) or Path.home() / ".config" / "humansdf-bench" / "signing.key")


def _key() -> bytes:
    path = key_path()
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = path.with_suffix(f".tmp-{os.getpid()}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(secrets.token_hex(32))
        os.replace(tmp, path)
    return bytes.fromhex(path.read_text().strip())


def _canonical(record: dict) -> bytes:
    body = {k: v for k, v in record.items() if k != "signature"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _mac(record: dict) -> str:
    return hmac.new(_key(), _canonical(record), hashlib.sha256).hexdigest()


def signed(record: dict) -> dict:
    """``record`` with its ``signature`` (the record as JSON would hold it)."""
    body = json.loads(json.dumps(record))
    return {**body, "signature": _mac(body)}


def seal_of(record: dict) -> str:
    """``"signed"`` (by this harness, unchanged since), ``"edited"`` (its signature does not match
    this harness's key: edited, or signed by another machine's harness) or ``"unsigned"``."""
    given = record.get("signature")
    if not isinstance(given, str):
        return "unsigned"
    return "signed" if hmac.compare_digest(given, _mac(record)) else "edited"
