"""Concrete physics models (rheology, collision), each behind a small interface."""
