"""Benchmarks of the generated controller against the alternatives (``ncsgs bench``):
``suite.run`` measures everything side by side and writes BENCHMARKS.md."""
