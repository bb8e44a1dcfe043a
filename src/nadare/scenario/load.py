"""Read scenario files (TOML) and built-in scenarios; apply ``--set key=value`` overrides."""

from __future__ import annotations

import difflib
import hashlib
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import BaseModel, ValidationError

from nadare.scenario.schema import Scenario


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the file and the key."""


def builtin_names() -> list[str]:
    """Names of the scenarios shipped inside the package."""
    folder = resources.files("nadare.scenario") / "builtin"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    return (resources.files("nadare.scenario") / "builtin" / f"{name}.toml").read_text()


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


#: ``--set key=none`` removes the key, so that its default applies (e.g. no stop criterion).
UNSET = ("none", "null")


def apply_overrides(data: dict, overrides: list[str], source: str) -> dict:
    """Set dotted keys (``numerics.spacing_m=0.01``); list items as ``release.0.max_m``;
    ``key=none`` removes the key (its default applies)."""
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected key=value")
        key, value = item.split("=", 1)
        parts = key.strip().split(".")
        node: Any = data
        for part in parts[:-1]:
            if isinstance(node, list):
                node = node[int(part)]
            else:
                node = node.setdefault(part, {})
        last = parts[-1]
        if isinstance(node, list):
            node[int(last)] = _parse_value(value.strip())
        elif value.strip().lower() in UNSET:
            node.pop(last, None)
        else:
            node[last] = _parse_value(value.strip())
    return data


def _fields_at(model: type[BaseModel], loc: tuple) -> list[str]:
    """Names of the fields valid at ``loc`` (for 'did you mean')."""
    current: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = getattr(current, "model_fields", {}).get(part)
        if field is None:
            return []
        ann = field.annotation
        args = getattr(ann, "__args__", ()) or (ann,)
        nxt = next((a for a in args if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if nxt is None:
            return []
        current = nxt
    return list(getattr(current, "model_fields", {}))


def _format_error(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"])
        if e["type"] == "extra_forbidden":
            known = _fields_at(Scenario, e["loc"])
            hint = difflib.get_close_matches(str(e["loc"][-1]), known, n=1)
            extra = f" (did you mean '{hint[0]}'?)" if hint else ""
            lines.append(f"unknown key '{loc}'{extra}")
        elif e["type"] == "missing":
            lines.append(f"missing key '{loc}'")
        else:
            where = f"'{loc}'" if loc else "scenario"
            lines.append(f"{where}: {e['msg']} (got {e.get('input')!r})")
    return f"{source}: " + "; ".join(lines)


def load_scenario(name_or_path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """A validated :class:`Scenario` from a built-in name or a TOML file path."""
    name_or_path = str(name_or_path)
    path = Path(name_or_path)
    if path.is_file():
        source = str(path)
        text = path.read_text()
    elif name_or_path in builtin_names():
        source = f"built-in scenario '{name_or_path}'"
        text = builtin_text(name_or_path)
    else:
        raise ScenarioError(
            f"no scenario file or built-in scenario named {name_or_path!r}; "
            f"built-in: {', '.join(builtin_names())}"
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    data = apply_overrides(data, overrides or [], source)
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(_format_error(exc, source)) from None
    base = path.parent if path.is_file() else Path(str(resources.files("nadare.scenario")))
    return _absolute_paths(scenario, base / "builtin" if not path.is_file() else base)


#: Scenario fields that name files; relative paths are relative to the scenario file.
PATH_FIELDS = ("path", "file", "path_file")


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


def resolved_toml(scenario: Scenario) -> str:
    """The scenario with every default filled in, as TOML text."""
    return tomli_w.dumps(scenario.model_dump(mode="json", exclude_none=True))


def scenario_hash(scenario: Scenario) -> str:
    return hashlib.sha256(resolved_toml(scenario).encode()).hexdigest()
