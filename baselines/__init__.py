"""SDF methods behind one interface (the SDFMethod contract of docs/ARCHITECTURE.md, methods)."""
