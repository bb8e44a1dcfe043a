"""Read scenario files (TOML) and built-in scenarios; apply ``--set key=value`` overrides."""

from __future__ import annotations

import difflib
import hashlib
import json
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, get_args

import tomli_w
from pydantic import BaseModel, ValidationError

from nadare.io.avaframe import is_avalanche_directory
from nadare.scenario.schema import KeyProblem, Scenario


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the file and the key. It is one
    line: control characters in it (a newline in a file name, say) are escaped."""

    def __init__(self, message: object = "", *args: object) -> None:
        super().__init__(one_line(str(message)), *args)


def one_line(text: str) -> str:
    """``text`` with its control characters written as escapes (\\n, \\x00, …)."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def builtin_names() -> list[str]:
    """Names of the scenarios shipped inside the package."""
    folder = resources.files("nadare.scenario") / "builtin"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    return (resources.files("nadare.scenario") / "builtin" / f"{name}.toml").read_text()


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return text


#: ``--set key=none`` removes the key, so that its default applies (e.g. no stop criterion).
UNSET = ("none", "null")


def _kind(node: Any) -> str:
    if isinstance(node, bool):
        return "a boolean"
    if isinstance(node, int | float):
        return "a number"
    if isinstance(node, str):
        return "a string"
    return f"a {type(node).__name__}"


def apply_overrides(data: dict, overrides: list[str], source: str) -> dict:
    """Set dotted keys (``numerics.spacing_m=0.01``); list items as ``release.0.max_m``;
    ``key=none`` removes the key (its default applies). A bad item raises
    :class:`ScenarioError` naming it."""
    for item in overrides:
        where = f"{source}: --set {item!r}"
        if "=" not in item:
            raise ScenarioError(f"{where}: expected key=value (e.g. numerics.spacing_m=0.01)")
        key, value = item.split("=", 1)
        key, value = key.strip(), value.strip()
        parts = key.split(".")
        if not key:
            raise ScenarioError(f"{where}: the key before '=' is empty")
        if any(not p.strip() for p in parts):
            raise ScenarioError(
                f"{where}: the key {key!r} has an empty part (keys are dotted names, "
                "e.g. numerics.spacing_m or release.0.max_m)"
            )
        parts = [p.strip() for p in parts]
        remove = value.lower() in UNSET
        node: Any = data
        for depth, part in enumerate(parts):
            here = ".".join(parts[:depth]) or "the scenario"
            last = depth == len(parts) - 1
            if isinstance(node, list):
                if not part.isdigit():
                    raise ScenarioError(
                        f"{where}: {here} is a list of {len(node)} item(s): {part!r} is not "
                        f"an index (use {here}.0"
                        + (f" … {here}.{len(node) - 1})" if len(node) > 1 else ")")
                    )
                index = int(part)
                if index >= len(node):
                    span = f"0–{len(node) - 1}" if node else "none: the list is empty"
                    raise ScenarioError(
                        f"{where}: {here} has {len(node)} item(s): index {index} is out of "
                        f"range ({span})"
                    )
                if last:
                    if remove:
                        raise ScenarioError(
                            f"{where}: list items cannot be removed with 'none' "
                            f"(set the whole list, e.g. {here}=[...])"
                        )
                    node[index] = _parse_value(value)
                else:
                    node = node[index]
            elif isinstance(node, dict):
                if last:
                    if remove:
                        node.pop(part, None)
                    else:
                        node[part] = _parse_value(value)
                elif part in node:
                    node = node[part]
                elif remove:
                    break  # nothing there to remove
                else:
                    node = node.setdefault(part, {})
            else:
                raise ScenarioError(
                    f"{where}: {here} is {_kind(node)} ({node!r}), not a table or a list: "
                    f"it has no key {part!r}"
                )
    return data


def _models_in(tp: Any) -> list[type[BaseModel]]:
    """The pydantic models inside a field's annotation (through list, Optional, unions)."""
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    out: list[type[BaseModel]] = []
    for arg in get_args(tp):
        out.extend(m for m in _models_in(arg) if m not in out)
    return out


def _tag(model: type[BaseModel]) -> Any:
    field = model.model_fields.get("kind")
    return field.default if field is not None else None


def _clean_loc(loc: tuple) -> tuple[list, list[type[BaseModel]]]:
    """An error location as the user's key (without the tags pydantic adds for the
    ``kind`` of a union) and the models found at its end."""
    out: list = []
    models: list[type[BaseModel]] = [Scenario]
    for part in loc:
        if isinstance(part, int):
            out.append(part)
            continue
        if models and all(part not in m.model_fields for m in models):
            tagged = [m for m in models if _tag(m) == part]
            if tagged:
                models = tagged
                continue
        field = next((m.model_fields[part] for m in models if part in m.model_fields), None)
        out.append(part)
        models = _models_in(field.annotation) if field is not None else []
    return out, models


def _fields_at(loc: tuple) -> list[str]:
    """Names of the fields valid at ``loc`` (for 'did you mean')."""
    models = _clean_loc(tuple(loc[:-1]))[1]
    return [name for m in models for name in m.model_fields]


def _show(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


#: At most this many problems are listed in one message.
MAX_PROBLEMS = 5


def format_error(err: ValidationError, source: str) -> str:
    """A pydantic error as one :class:`ScenarioError` message: ``source``, then each
    problem by its user key (unknown keys with a 'did you mean', at most MAX_PROBLEMS)."""
    lines = []
    for e in err.errors():
        loc = _clean_loc(tuple(e["loc"]))[0]
        key = ".".join(str(x) for x in loc)
        kind, given = e["type"], e.get("input")
        problem = (e.get("ctx") or {}).get("error")
        if kind == "extra_forbidden":
            hint = difflib.get_close_matches(str(e["loc"][-1]), _fields_at(e["loc"]), n=1)
            extra = f" (did you mean '{hint[0]}'?)" if hint else ""
            lines.append(f"unknown key '{key}'{extra}")
            continue
        if kind == "missing":
            lines.append(f"missing key '{key}'")
            continue
        show = not isinstance(given, dict)
        if isinstance(problem, KeyProblem):
            key = ".".join(k for k in (key, problem.key) if k)
            msg, given, show = problem.message, problem.value, problem.show_value
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            ctx = e.get("ctx") or {}
            key = ".".join(k for k in (key, str(ctx.get("discriminator", "kind")).strip("'")) if k)
            at = _clean_loc(tuple(e["loc"]))[1]
            tags = ", ".join(repr(t) for t in (_tag(m) for m in at) if t is not None)
            msg = f"must be one of {ctx.get('expected_tags') or tags}"
            if kind == "union_tag_not_found":
                lines.append(f"missing key '{key}' ({msg})")
                continue
            given, show = ctx.get("tag"), True
        elif kind in ("model_type", "model_attributes_type", "dict_type"):
            msg = "must be a table ([section] or {key = value, …})"
        else:
            msg = e["msg"]
            for prefix in ("Value error, ", "Assertion failed, "):
                msg = msg.removeprefix(prefix)
        where = f"'{key}'" if key else "scenario"
        got = _show(given) if show else "a table" if isinstance(given, dict) else None
        lines.append(f"{where}: {msg}" + (f" (got {got})" if got else ""))
    if len(lines) > MAX_PROBLEMS:
        lines = lines[:MAX_PROBLEMS] + [f"and {len(lines) - MAX_PROBLEMS} more"]
    return f"{source}: " + "; ".join(lines)


def _read_text(path: Path) -> str:
    """A scenario file's text: UTF-8 (a byte-order mark is allowed)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ScenarioError(
            f"{path}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start} "
            f"(line {line}, column {column}); save the file as UTF-8"
        ) from None


def load_scenario(name_or_path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """A validated :class:`Scenario` from a built-in name, a TOML file path or an AvaFrame
    avalanche directory (docs/avaframe.md); the input files it names must exist."""
    name_or_path = str(name_or_path)
    path = Path(name_or_path)
    if _file_problem(path) is None:
        source, base = str(path), path.parent
        data = _parse(_read_text(path), source)
    elif is_avalanche_directory(path):
        source, base = f"avalanche directory {path}", path
        data = import_avalanche_directory(path).data
    elif name_or_path in builtin_names():
        source = f"built-in scenario '{name_or_path}'"
        base = Path(str(resources.files("nadare.scenario"))) / "builtin"
        data = _parse(builtin_text(name_or_path), source)
    else:
        near = difflib.get_close_matches(name_or_path, builtin_names(), n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        raise ScenarioError(
            f"no scenario file, avalanche directory (a folder with Inputs/) or built-in "
            f"scenario named {name_or_path!r}{hint}; built-in: {', '.join(builtin_names())}"
        )
    data = apply_overrides(data, overrides or [], source)
    data = with_avaframe_parent(data, base, source, from_builtin=source.startswith("built-in"))
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(format_error(exc, source)) from None
    for key, value in input_files(scenario):
        if "\x00" in value:
            raise ScenarioError(f"{source}: '{key}': a file name cannot hold a NUL character")
    scenario = _absolute_paths(scenario, base)
    check_input_files(scenario, source)
    return scenario


def _parse(text: str, source: str) -> dict:
    """A scenario file's TOML as a dict; bad TOML raises :class:`ScenarioError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: not valid TOML: nested too deeply") from None


#: What a child of an AvaFrame parent takes from the avalanche directory's import.
INHERITED_FROM_AVADIR = ("dimension", "material", "domain", "structures")


def with_avaframe_parent(data: dict, base: Path, source: str, from_builtin: bool) -> dict:
    """A scenario with ``nest.parent_avaframe`` takes the avalanche directory's terrain,
    dams, material and path (docs/avakot.md), under the keys it gives itself (tables
    merged key by key). A relative directory is relative to the scenario file, or to the
    current directory for a built-in scenario. Other scenarios are returned as they are."""
    nest = data.get("nest")
    if not isinstance(nest, dict) or not isinstance(nest.get("parent_avaframe"), str):
        return data
    path = Path(nest["parent_avaframe"])
    if not path.is_absolute():
        path = (Path.cwd() if from_builtin else base) / path
    path = path.resolve()
    if not is_avalanche_directory(path):
        hint = (
            "; a built-in scenario reads it relative to the current directory: run from "
            "the folder that holds it, or give it with --set nest.parent_avaframe=PATH"
            if from_builtin
            else ""
        )
        raise ScenarioError(
            f"{source}: nest.parent_avaframe: {path} is not an AvaFrame avalanche "
            f"directory (a folder with Inputs/){hint}"
        )
    imported = import_avalanche_directory(path).data
    inherited = {k: imported[k] for k in INHERITED_FROM_AVADIR if k in imported}
    if "path_file" in imported.get("output", {}):
        inherited["output"] = {"path_file": imported["output"]["path_file"]}
    merged = _merge(inherited, data)
    merged["nest"]["parent_avaframe"] = str(path)
    return merged


def _merge(under: dict, over: dict) -> dict:
    """``over`` on top of ``under``: tables merged key by key, other values replaced."""
    out = dict(under)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def import_avalanche_directory(path: str | Path):
    """The :class:`~nadare.scenario.avadir.AvalancheImport` of an avalanche directory;
    its problems raise :class:`ScenarioError`."""
    from nadare.io.avaframe import AvalancheDirectoryError
    from nadare.scenario.avadir import avalanche_scenario

    try:
        return avalanche_scenario(path)
    except AvalancheDirectoryError as exc:
        raise ScenarioError(f"avalanche directory {path}: {exc}") from None


#: Scenario fields that name files; relative paths are relative to the scenario file.
PATH_FIELDS = ("path", "file", "path_file", "hydrograph_file", "parent_file")


def _absolute_paths(model: BaseModel, base: Path) -> BaseModel:
    """Make every file path in the scenario absolute (relative to ``base``), so that the
    resolved scenario saved with the results still points at the inputs."""
    for name in type(model).model_fields:
        value = getattr(model, name)
        if name in PATH_FIELDS and isinstance(value, str) and not Path(value).is_absolute():
            setattr(model, name, str((base / value).resolve()))
        elif isinstance(value, BaseModel):
            _absolute_paths(value, base)
        elif isinstance(value, list):
            for item in value:
                if isinstance(item, BaseModel):
                    _absolute_paths(item, base)
    return model


def input_files(model: BaseModel, prefix: str = "") -> list[tuple[str, str]]:
    """(dotted key, path) of every input file the scenario names."""
    out = []
    for name in type(model).model_fields:
        value = getattr(model, name)
        key = f"{prefix}{name}"
        if name in PATH_FIELDS and isinstance(value, str):
            out.append((key, value))
        elif isinstance(value, BaseModel):
            out.extend(input_files(value, f"{key}."))
        elif isinstance(value, list):
            for i, item in enumerate(value):
                if isinstance(item, BaseModel):
                    out.extend(input_files(item, f"{key}.{i}."))
    return out


def _file_problem(path: Path) -> str | None:
    """Why ``path`` is not a readable file (None when it is one)."""
    try:
        if path.is_file():
            return None
        return "is a directory, not a file" if path.is_dir() else "no such file"
    except OSError as exc:  # e.g. a name too long for the file system
        return f"cannot be used as a file name ({exc.strerror or exc})"


def check_input_files(scenario: Scenario, source: str) -> None:
    """Every input file (DEM, release / erodible / dam files, path file) must exist."""
    for key, value in input_files(scenario):
        problem = _file_problem(Path(value))
        if problem is not None:
            shown = value if len(value) <= 200 else value[:199] + "…"
            raise ScenarioError(f"{source}: '{key}': {problem}: {shown}")


def resolved_toml(scenario: Scenario) -> str:
    """The scenario with every default filled in, as TOML text."""
    return tomli_w.dumps(scenario.model_dump(mode="json", exclude_none=True))


def scenario_hash(scenario: Scenario) -> str:
    return hashlib.sha256(resolved_toml(scenario).encode()).hexdigest()


def expand_variants(scenario: Scenario) -> list[tuple[str, Scenario]]:
    """(name, scenario) per variant of a comparison: the base (its variants removed)
    with the variant's overrides, named BASE-VARIANT."""
    base = scenario.model_dump(mode="json", exclude_none=True)
    base.pop("variants", None)
    out = []
    for v in scenario.variants:
        data = apply_overrides(json.loads(json.dumps(base)), v.set, f"variant {v.name}")
        data["name"] = f"{scenario.name}-{v.name}"
        if v.description:
            data["description"] = f"{scenario.description} — {v.description}".strip(" —")
        try:
            out.append((v.name, Scenario.model_validate(data)))
        except ValidationError as exc:
            raise ScenarioError(format_error(exc, f"variant '{v.name}'")) from None
    return out
