"""Checkpoints (HDF5): everything needed to continue a run bit-for-bit."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from nadare.state import Particles


def write_checkpoint(path: Path, particles: Particles, meta: dict[str, Any]) -> None:
    """Write atomically (temporary file, then rename) so a kill never leaves half a file."""
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    with h5py.File(tmp, "w") as f:
        for name, arr in particles.arrays().items():
            f.create_dataset(f"particles/{name}", data=arr)
        f.attrs["meta"] = json.dumps(meta)
    tmp.replace(path)


def read_checkpoint(path: Path) -> tuple[Particles, dict[str, Any]]:
    with h5py.File(path, "r") as f:
        arrays = {}

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                arrays[name] = np.asarray(obj[...])

        f["particles"].visititems(visit)
        meta = json.loads(f.attrs["meta"])
    return Particles.from_saved(arrays), meta
