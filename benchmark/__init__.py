"""The harness: evaluation of SDF methods (frames, metrics, timing, result records) and the
benchmarks of our own components (``python cli.py evaluate``, ``python cli.py bench``)."""
