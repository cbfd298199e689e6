"""Benchmarks of the generated controller against the alternatives (`ncsgs bench`)."""
