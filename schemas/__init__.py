"""JSON Schemas of the dataset card, the manifest columns, the shard arrays and the result records."""

import json
from functools import lru_cache
from pathlib import Path

SCHEMA_DIR = Path(__file__).resolve().parent


@lru_cache(maxsize=None)
def load_schema(name: str) -> dict:
    """The schema ``schemas/<name>.schema.json`` (e.g. ``dataset_card``)."""
    return json.loads((SCHEMA_DIR / f"{name}.schema.json").read_text())
