"""Checkpoints (HDF5): everything needed to continue a run bit-for-bit.

Two are kept: ``checkpoint.h5`` (the last) and ``checkpoint.prev.h5`` (the one before).
A new one is written to ``checkpoint.h5.tmp`` and renamed into place, and the last one
becomes the previous one first, so a kill or a full disk at any moment leaves at least
one whole checkpoint. :func:`read_latest` falls back to the previous one, with a
warning, when the last cannot be read.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from nadare.state import Particles

#: The last checkpoint and the one before it, newest first.
CHECKPOINT_NAMES = ("checkpoint.h5", "checkpoint.prev.h5")


class CheckpointError(RuntimeError):
    """No checkpoint of a results directory can be read; the message says why for each."""


def write_checkpoint(
    path: Path,
    particles: Particles,
    meta: dict[str, Any],
    state: dict[str, np.ndarray] | None = None,
    previous: Path | None = None,
) -> None:
    """Write atomically (temporary file, then rename) so a kill never leaves half a file.

    ``state``: further arrays a resumed run needs (peak fields, gate counts), by name.
    ``previous``: where the checkpoint being replaced is kept (renamed, not copied).
    """
    path = Path(path)
    tmp = Path(str(path) + ".tmp")
    with h5py.File(tmp, "w") as f:
        for name, arr in particles.arrays().items():
            f.create_dataset(f"particles/{name}", data=arr)
        for name, arr in (state or {}).items():
            f.create_dataset(f"state/{name}", data=np.asarray(arr))
        f.attrs["meta"] = json.dumps(meta)
        f.flush()
        os.fsync(f.id.get_vfd_handle())
    if previous is not None and path.exists():
        path.replace(previous)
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


@dataclass
class Checkpoint:
    """A checkpoint read back whole: its file, particles, meta and state arrays."""

    path: Path
    particles: Particles
    meta: dict[str, Any]
    state: dict[str, np.ndarray]
    #: why the newer checkpoints were passed over ("checkpoint.h5: unreadable (…)")
    skipped: list[str] = field(default_factory=list)


def _read_whole(path: Path) -> Checkpoint:
    particles, meta = read_checkpoint(path)
    for key in ("time", "step", "steps_done", "totals"):
        if key not in meta:
            raise KeyError(f"meta has no '{key}'")
    n = particles.n
    for name, arr in particles.arrays().items():
        if arr.shape[0] != n:
            raise ValueError(f"particles/{name} has {arr.shape[0]} rows, position has {n}")
    return Checkpoint(Path(path), particles, meta, read_state(path))


def read_latest(directory: Path) -> Checkpoint:
    """The newest readable checkpoint of a results directory (``skipped`` says why newer
    ones were passed over). Raises :class:`CheckpointError` when none can be read."""
    problems = []
    for name in CHECKPOINT_NAMES:
        path = Path(directory) / name
        if not path.exists():
            problems.append(f"{name}: missing")
            continue
        try:
            found = _read_whole(path)
        except Exception as exc:  # noqa: BLE001 — h5py raises OSError, KeyError, ValueError…
            problems.append(f"{name}: unreadable ({type(exc).__name__}: {exc})")
            continue
        found.skipped = problems
        return found
    raise CheckpointError(f"{directory}: no readable checkpoint ({'; '.join(problems)})")


def checkpoint_time(directory: Path) -> tuple[float, int, str] | None:
    """(time s, step, file name) of the newest readable checkpoint's meta, or None."""
    for name in CHECKPOINT_NAMES:
        try:
            with h5py.File(Path(directory) / name, "r") as f:
                meta = json.loads(f.attrs["meta"])
            return float(meta["time"]), int(meta["step"]), name
        except Exception:  # noqa: BLE001, S112 — missing or broken: try the previous one
            continue
    return None
