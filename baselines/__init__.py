"""SDF methods behind one interface (the SDFMethod contract of DESIGN.md 2.3)."""
