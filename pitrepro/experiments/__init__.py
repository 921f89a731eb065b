"""Closed-loop experiments: a world, a controller and a reference, run together and logged as arrays."""
