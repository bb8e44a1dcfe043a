"""Particle state: struct-of-arrays, particle kinds."""

from nadare.state.particles import Kind, Particles

__all__ = ["Kind", "Particles"]
