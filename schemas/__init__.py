"""JSON Schemas of the dataset card, the manifest columns, the shard arrays and the result records."""

import json
from functools import lru_cache
from pathlib import Path

SCHEMA_DIR = Path(__file__).resolve().parent


@lru_cache(maxsize=None)
def load_schema(name: str) -> dict:
    """The schema ``schemas/<name>.schema.json`` (e.g. ``dataset_card``)."""
    return json.loads((SCHEMA_DIR / f"{name}.schema.json").read_text())


@lru_cache(maxsize=1)
def _registry():
    """Every schema of the folder with an ``$id``, so that one may refer to another by it (``draw``'s)."""
    from referencing import Registry, Resource

    schemas = [json.loads(p.read_text()) for p in sorted(SCHEMA_DIR.glob("*.schema.json"))]
    return Registry().with_resources((s["$id"], Resource.from_contents(s)) for s in schemas if "$id" in s)


def schema_errors(name: str, obj: dict) -> list[str]:
    """Where ``obj`` breaks ``schemas/<name>.schema.json``: one line per error (empty: valid)."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(load_schema(name), registry=_registry())
    return [f"{e.message} (at /{'/'.join(map(str, e.path))})" for e in validator.iter_errors(obj)]
