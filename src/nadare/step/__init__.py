"""The semi-implicit MPS time step and its time-step control."""
