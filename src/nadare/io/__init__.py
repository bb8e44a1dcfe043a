"""Input/output: the only place file formats (HDF5, VTK, CSV, JSON) are handled."""
