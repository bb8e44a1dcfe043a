"""AvaFrame avalanche directories: which file of ``Inputs/`` is which input.

An avalanche directory (AvaFrame's layout, https://docs.avaframe.org, "Input data") is a
folder with ``Inputs/`` holding the DEM (one ``.asc`` or ``.tif`` directly in it) and
one folder per kind of vector input:

- ``REL/``: release areas, one release scenario per shapefile (``thickness`` attribute
  per polygon, m, normal to the slope);
- ``ENT/``: the entrainment area (at most one shapefile; ``thickness`` attribute, m);
- ``RES/``: resistance (forest) areas; ``SECREL/``: secondary release areas;
- ``DAM/``: dam crest lines (PolyLineZ, z = crest elevation; ``slope`` attribute, °);
- ``LINES/``: lines; the avalanche path used by AIMEC is the file with ``aimec`` in
  its name (``pathAB`` is com2AB's alpha–beta profile);
- ``POINTS/``: points (com2AB's split point).

This module only finds the files and says what is missing or not used; turning them
into a scenario is :mod:`nadare.scenario.avadir`'s job.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

#: Raster files that can be the DEM (directly in Inputs/).
DEM_SUFFIXES = (".asc", ".tif", ".tiff")
#: Vector files that AvaFrame reads from the input folders.
VECTOR_SUFFIXES = (".shp",)
#: Input folders nadare maps to a scenario.
USED_FOLDERS = ("REL", "ENT", "DAM", "LINES")
#: Input folders nadare knows and does not use (why, for the warning).
UNUSED_FOLDERS = {
    "RES": "resistance (forest) areas are not modelled by nadare",
    "SECREL": "secondary release areas are not modelled by nadare",
    "POINTS": "points are not used (nadare has no probes yet; com2AB's split point is "
    "for alpha–beta runout)",
}


class AvalancheDirectoryError(ValueError):
    """An avalanche directory that cannot be turned into a run; the message names the
    folder or file."""


@dataclass
class AvalancheInputs:
    """The input files of an avalanche directory (absolute paths) and what was not used."""

    root: Path
    dem: Path
    releases: list[Path]
    entrainment: Path | None = None
    dams: list[Path] = field(default_factory=list)
    path_line: Path | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        """The avalanche's name: the directory's name (AvaFrame's avaName)."""
        return self.root.name


def is_avalanche_directory(path: str | Path) -> bool:
    """``path`` is a folder with an ``Inputs/`` folder (AvaFrame's test for one)."""
    p = Path(path)
    try:
        return p.is_dir() and (p / "Inputs").is_dir()
    except OSError:
        return False


def _files(folder: Path, suffixes: tuple[str, ...]) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in suffixes)


def _show(path: Path, root: Path) -> str:
    try:
        return str(path.relative_to(root))
    except ValueError:
        return str(path)


def find_inputs(root: str | Path) -> AvalancheInputs:
    """The inputs of the avalanche directory ``root``; raises
    :class:`AvalancheDirectoryError` when the DEM or the release is missing or ambiguous.
    Folders and files that are not used are listed in ``warnings``."""
    root = Path(root).resolve()
    inputs = root / "Inputs"
    if not is_avalanche_directory(root):
        raise AvalancheDirectoryError(f"{root}: not an avalanche directory (no Inputs/ folder)")
    warnings: list[str] = []
    dems = _files(inputs, DEM_SUFFIXES)
    if not dems:
        raise AvalancheDirectoryError(
            f"{inputs}: no DEM (an .asc or .tif file directly in Inputs/)"
        )
    if len(dems) > 1:
        names = ", ".join(p.name for p in dems)
        raise AvalancheDirectoryError(
            f"{inputs}: {len(dems)} rasters could be the DEM ({names}); keep one in Inputs/"
        )
    releases = _files(inputs / "REL", VECTOR_SUFFIXES)
    if not releases:
        raise AvalancheDirectoryError(
            f"{inputs / 'REL'}: no release area (a shapefile with polygons and a "
            "'thickness' attribute)"
        )
    entrainment = _files(inputs / "ENT", VECTOR_SUFFIXES)
    if len(entrainment) > 1:
        names = ", ".join(p.name for p in entrainment)
        raise AvalancheDirectoryError(
            f"{inputs / 'ENT'}: {len(entrainment)} shapefiles ({names}); AvaFrame takes one"
        )
    lines = _files(inputs / "LINES", VECTOR_SUFFIXES)
    aimec = [p for p in lines if "aimec" in p.stem.lower()]
    path_line = (aimec or lines or [None])[0]
    for p in lines:
        if p != path_line:
            warnings.append(
                f"{_show(p, root)}: not used (the path is {_show(path_line, root)})"
                if path_line is not None
                else f"{_show(p, root)}: not used"
            )
    for folder, why in UNUSED_FOLDERS.items():
        for p in _files(inputs / folder, VECTOR_SUFFIXES):
            warnings.append(f"{_show(p, root)}: ignored — {why}")
    known = set(USED_FOLDERS) | set(UNUSED_FOLDERS)
    for p in sorted(inputs.iterdir()):
        if p.is_dir() and p.name not in known and any(p.iterdir()):
            warnings.append(f"{_show(p, root)}/: not read by nadare")
    return AvalancheInputs(
        root=root,
        dem=dems[0],
        releases=releases,
        entrainment=entrainment[0] if entrainment else None,
        dams=_files(inputs / "DAM", VECTOR_SUFFIXES),
        path_line=path_line,
        warnings=warnings,
    )
