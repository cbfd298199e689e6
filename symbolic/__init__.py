"""Symbolic layer: plants, design specs, closed forms, gains and their verification."""
