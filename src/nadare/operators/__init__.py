"""Numba MPS kernels that know nothing about snow."""
