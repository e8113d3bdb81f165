"""Reading and checking a generated dataset (``docs/data.md``): the Python API
(:func:`open_dataset`, :class:`Dataset`), validation, split leakage, and the frames an
evaluation runs on. Shards are decoded by the one reader of the format, :mod:`core.shards`."""

from dataset.reader import Dataset, open_dataset

__all__ = ["Dataset", "open_dataset"]
