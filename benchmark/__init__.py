"""The harness: benchmarks of our components (``python cli.py bench ...``)."""
