"""Checkpoints (HDF5): everything needed to continue a run bit-for-bit."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from nadare.state import Particles


def write_checkpoint(
    path: Path,
    particles: Particles,
    meta: dict[str, Any],
    state: dict[str, np.ndarray] | None = None,
) -> None:
    """Write atomically (temporary file, then rename) so a kill never leaves half a file.

    ``state``: further arrays a resumed run needs (peak fields, gate counts), by name.
    """
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    with h5py.File(tmp, "w") as f:
        for name, arr in particles.arrays().items():
            f.create_dataset(f"particles/{name}", data=arr)
        for name, arr in (state or {}).items():
            f.create_dataset(f"state/{name}", data=np.asarray(arr))
        f.attrs["meta"] = json.dumps(meta)
    tmp.replace(path)


def read_state(path: Path) -> dict[str, np.ndarray]:
    """The ``state`` arrays of a checkpoint (empty if it has none)."""
    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        if "state" in f:
            f["state"].visititems(
                lambda name, obj: (
                    out.__setitem__(name, np.asarray(obj[...]))
                    if isinstance(obj, h5py.Dataset)
                    else None
                )
            )
    return out


def read_checkpoint(path: Path) -> tuple[Particles, dict[str, Any]]:
    with h5py.File(path, "r") as f:
        arrays = {}

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                arrays[name] = np.asarray(obj[...])

        f["particles"].visititems(visit)
        meta = json.loads(f.attrs["meta"])
    return Particles.from_saved(arrays), meta
