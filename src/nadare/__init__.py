"""nadare — dense flow snow avalanches with the MPS particle method."""

__version__ = "0.1.0"
