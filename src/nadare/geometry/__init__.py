"""Geometry: lattices, tanks and release shapes — maths only, no particles state."""
