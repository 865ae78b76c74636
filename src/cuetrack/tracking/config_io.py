"""Config files: frozen dataclass configs <-> nested dicts / YAML, with ``KEY=VALUE`` overrides.

Every stage has one frozen ``kw_only`` dataclass config (defaults from the paper); a YAML file
maps onto them 1:1: top-level keys are the :class:`~cuetrack.tracking.config.TrackerConfig`
fields, nested sections the stage configs. Unknown keys are errors naming the key.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import yaml

from cuetrack.errors import ConfigError, FileFormatError, read_text


def config_to_dict(config) -> dict:
    """A dataclass config as a nested dict of plain YAML-friendly values."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = config_to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def _field_types(cls) -> dict:
    hints = typing.get_type_hints(cls)
    return {f.name: hints.get(f.name) for f in dataclasses.fields(cls)}


def config_from_dict(cls, data: dict | None, where: str = "config", base=None):
    """Build ``cls`` from a (partial) nested dict; missing keys keep their defaults.

    ``base`` is the instance whose values the missing keys keep (default ``cls()``); nested
    sections start from the enclosing default's value, so a section given in part keeps the
    rest of that default (e.g. the tracker's region config, which differs from ``RegionConfig()``).
    """
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError(f"expected a mapping for `{where}`, got {type(data).__name__}")
    types = _field_types(cls)
    defaults = cls() if base is None else base
    kwargs = {}
    for key, value in data.items():
        if key not in types:
            raise ConfigError(f"unknown key `{where}.{key}`; expected one of {sorted(types)}")
        default = getattr(defaults, key)
        if value is None and type(None) in typing.get_args(types[key]):
            kwargs[key] = None  # an optional setting switched off (``null``)
        elif dataclasses.is_dataclass(default):
            kwargs[key] = config_from_dict(type(default), value, f"{where}.{key}", base=default)
        elif isinstance(default, tuple):
            if isinstance(value, str):
                value = [v.strip() for v in value.split(",") if v.strip()]
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f"expected a list for `{where}.{key}`, got {value!r}")
            kwargs[key] = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"expected true or false for `{where}.{key}`, got {value!r}")
            kwargs[key] = value
        elif isinstance(default, (int, float)) and not isinstance(default, bool):
            if isinstance(value, str):
                # PyYAML reads exponents without a dot (``1e-9``) as strings
                try:
                    value = float(value)
                except ValueError:
                    raise ConfigError(f"expected a number for `{where}.{key}`, got {value!r}") from None
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"expected a number for `{where}.{key}`, got {value!r}")
            kwargs[key] = type(default)(value) if isinstance(default, float) or float(value).is_integer() else value
        else:
            kwargs[key] = value
    try:
        return dataclasses.replace(defaults, **kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid value in `{where}`: {exc}") from None


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``section.key=value`` strings (YAML-parsed values) to a nested dict."""
    data = dict(data)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"expected KEY=VALUE, got {item!r}")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        node = data
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"`{key}`: `{part}` is not a section")
        node[parts[-1]] = value
    return data


def load_config_file(path) -> dict:
    path = Path(path)
    try:
        data = yaml.safe_load(read_text(path))
    except yaml.YAMLError as exc:
        raise FileFormatError(path, f"invalid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise FileFormatError(path, "expected a mapping of config sections at the top level")
    return data


def field_docs(cls) -> dict[str, str]:
    """Descriptions of a config class's fields from its numpydoc ``Parameters`` section."""
    import inspect
    import re

    doc = inspect.getdoc(cls) or ""
    out: dict[str, str] = {}
    current = None
    for line in doc.splitlines():
        match = re.match(r"^(\w+)(?:, (\w+))* : ", line)
        if match:
            names = [n.strip() for n in line.split(" : ")[0].split(",")]
            current = names
            for name in names:
                out[name] = ""
        elif current and line.startswith("    ") and line.strip():
            for name in current:
                out[name] = (out[name] + " " + line.strip()).strip()
        elif not line.strip():
            continue
        else:
            current = None
    return out


def dump_config(config, comments: bool = True) -> str:
    """YAML of a config; with ``comments`` every key gets its description from the docstrings."""
    if not comments:
        return yaml.safe_dump(config_to_dict(config), sort_keys=False)
    lines: list[str] = []
    _dump_commented(config, lines, 0)
    return "\n".join(lines) + "\n"


def _dump_commented(config, lines: list[str], indent: int) -> None:
    import textwrap

    docs = field_docs(type(config))
    pad = "  " * indent
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        text = docs.get(f.name)
        if text:
            for chunk in textwrap.wrap(text, width=96 - len(pad)):
                lines.append(f"{pad}# {chunk}")
        if dataclasses.is_dataclass(value):
            lines.append(f"{pad}{f.name}:")
            _dump_commented(value, lines, indent + 1)
        else:
            plain = list(value) if isinstance(value, tuple) else value
            dumped = yaml.safe_dump({f.name: plain}, default_flow_style=True, sort_keys=False).strip()
            if dumped.startswith("{") and dumped.endswith("}"):
                dumped = dumped[1:-1]
            lines.append(f"{pad}{dumped}")
