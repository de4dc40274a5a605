"""Dataclass configs loaded from YAML presets, overridable from the command line.

One convention everywhere: a config is a dataclass whose fields carry a ``help`` entry in
their metadata. A preset is a YAML file with a subset of the fields (nested dataclasses as
nested mappings). On the command line every field is a flag, ``--field value``; nested
fields are ``--section.field value``; underscores may be written as dashes
(``--image-size 64``). Values are parsed as YAML scalars/lists (``--image-size "[96, 96]"``
or ``--image-size 96,96`` for tuples) and then checked against the field's type.

Precedence: dataclass defaults < ``--config PRESET.yaml`` < explicit flags.

A config whose fields moved into sections names the old ones in a class attribute
``renamed_fields`` (old top-level name → new dotted path). Presets, saved configs (a run's
``config.yaml``, ``nav.json``) and flags that use the old names keep working: they are read at
the new place, and an old flag prints where it went.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from lwmnav.errors import LwmnavError
from lwmnav.io import atomic_write_text

T = TypeVar("T")


class ConfigError(LwmnavError, ValueError):
    """A config value has the wrong type or is out of range; the message names the field."""


def field(default: Any = dataclasses.MISSING, *, help: str, default_factory: Any = dataclasses.MISSING):
    """A dataclass field with a help text (shown by ``--help``)."""
    kwargs: dict[str, Any] = {"metadata": {"help": help}}
    if default is not dataclasses.MISSING:
        kwargs["default"] = default
    if default_factory is not dataclasses.MISSING:
        kwargs["default_factory"] = default_factory
    return dataclasses.field(**kwargs)


def _resolved_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Convert a YAML-parsed value to type ``tp``, or raise ConfigError naming ``where``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"`{where}` must be one of {tp}. Got {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"`{where}` must be one of {list(args)}. Got {value!r}")
        return value
    if origin in (tuple, list):
        if isinstance(value, str):
            value = [yaml.safe_load(v) for v in value.split(",") if v.strip() != ""]
        if not isinstance(value, (list, tuple)):
            value = [value]
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"`{where}` must have {len(args)} elements. Got {value!r}")
            return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        elem = args[0] if args else Any
        out = [_coerce(v, elem, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"`{where}` must be a mapping. Got {value!r}")
        return dict(value)
    if _is_dataclass_type(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"`{where}` must be a mapping of {tp.__name__} fields. Got {value!r}")
        return from_dict(tp, value, prefix=f"{where}.")
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "yes", "no", "1", "0"):
            return value.lower() in ("true", "yes", "1")
        raise ConfigError(f"`{where}` must be true or false. Got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ConfigError(f"`{where}` must be an integer. Got {value!r}")
        try:
            as_float = float(value)
        except ValueError:
            raise ConfigError(f"`{where}` must be an integer. Got {value!r}") from None
        if not as_float.is_integer():
            raise ConfigError(f"`{where}` must be an integer. Got {value!r}")
        return int(as_float)
    if tp is float:
        if isinstance(value, bool):
            raise ConfigError(f"`{where}` must be a number. Got {value!r}")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"`{where}` must be a number. Got {value!r}") from None
    if tp is str:
        if isinstance(value, (dict, list)):
            raise ConfigError(f"`{where}` must be a string. Got {value!r}")
        return str(value)
    if tp is Path:
        return Path(str(value))
    return value


def renamed_fields(cls: type) -> dict[str, str]:
    """``cls``'s old top-level field names and where they went (see the module's docstring)."""
    return dict(getattr(cls, "renamed_fields", {}))


def _moved_to_sections(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with the old flat names of ``cls`` moved to their sections; a name that is now a
    section (``episodes``) is old only where its value is not a mapping."""
    renamed = renamed_fields(cls)
    if not renamed:
        return data
    out: dict[str, Any] = {}
    moved: dict[str, Any] = {}
    for key, value in data.items():
        if key in renamed and not isinstance(value, dict):
            moved[renamed[key]] = value
        else:
            out[key] = value
    return merge(nest_dotted(moved), out) if moved else out


def from_dict(cls: type[T], data: dict[str, Any], prefix: str = "") -> T:
    """Build ``cls`` from a (possibly partial) mapping, rejecting unknown keys."""
    if not isinstance(data, dict):
        raise ConfigError(f"config for {cls.__name__} must be a mapping. Got {data!r}")
    data = _moved_to_sections(cls, data)
    hints = _resolved_types(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(
            f"unknown config field(s) {', '.join(prefix + u for u in unknown)} for {cls.__name__}; "
            f"known: {', '.join(sorted(names))}"
        )
    defaults = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {k: _coerce(_over_section_default(defaults[k], hints[k], v), hints[k], prefix + k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{cls.__name__}: {exc}") from None


def _over_section_default(f: dataclasses.Field, tp: Any, value: Any) -> Any:
    """A section's partial mapping over the section's own default instance, so that
    ``--train.out X`` of ``train grpo`` keeps the lr its ``train`` section sets (1e-5), not
    TrainConfig's field default (:func:`effective_default` documents what a run gets)."""
    if not (_is_dataclass_type(tp) and isinstance(value, dict)):
        return value
    default = field_default(f)
    if default is dataclasses.MISSING or not dataclasses.is_dataclass(default):
        return value
    return merge(to_dict(default), _moved_to_sections(tp, value))


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain, YAML-serialisable mapping of a config (tuples become lists, Paths strings)."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, Path):
            return str(v)
        return v

    return plain(cfg)


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


#: a preset's key naming the preset it starts from (a path relative to its own folder)
EXTENDS_KEY = "extends"


def load_yaml(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A YAML preset as a mapping. ``extends: OTHER.yaml`` makes it start from another preset
    (relative to its own folder), whose fields its own override, as ``merge`` does."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config preset {path} does not exist" + (f" (the `{EXTENDS_KEY}` of {_seen[-1]})" if _seen else ""))
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"config preset {path} is not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config preset {path} must hold a mapping of fields. Got {type(data).__name__}")
    if EXTENDS_KEY not in data:
        return data
    base = data.pop(EXTENDS_KEY)
    if not isinstance(base, str) or not base:
        raise ConfigError(f"config preset {path}: `{EXTENDS_KEY}` must name another preset file. Got {base!r}")
    base_path = (path.parent / base).resolve()
    if base_path in _seen or base_path == path.resolve():
        raise ConfigError(f"config preset {path}: `{EXTENDS_KEY}` chain loops back to {base_path}")
    return merge(load_yaml(base_path, (*_seen, path.resolve())), data)


def _walk_fields(cls: type, prefix: str = ""):
    hints = _resolved_types(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if _is_dataclass_type(tp):
            yield from _walk_fields(tp, prefix + f.name + ".")
        else:
            yield prefix + f.name, f, tp


def field_default(f: dataclasses.Field) -> Any:
    """A field's own default (``dataclasses.MISSING`` for a required one)."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return dataclasses.MISSING


def effective_default(cls: type, dotted: str) -> Any:
    """The default of a (nested) field as a run gets it: a section's own default instance wins
    over the nested class's field defaults (``train grpo``'s ``train`` section sets lr 1e-5,
    not TrainConfig's)."""
    *sections, leaf = dotted.split(".")
    owner: Any = cls
    instance: Any = None
    for section in sections:
        f = {x.name: x for x in dataclasses.fields(owner)}[section]
        value = getattr(instance, section) if instance is not None else field_default(f)
        instance = None if value is dataclasses.MISSING else value
        owner = _resolved_types(owner)[section]
    if instance is not None:
        return getattr(instance, leaf)
    return field_default({x.name: x for x in dataclasses.fields(owner)}[leaf])


def _default_repr(cls: type, dotted: str) -> str:
    value = effective_default(cls, dotted)
    return "required" if value is dataclasses.MISSING else repr(value)


def _flag_names(dotted: str) -> list[str]:
    dashed = "--" + dotted.replace("_", "-")
    return [dashed] if dashed == "--" + dotted else [dashed, "--" + dotted]


def _bare_bool(tp: Any) -> dict[str, Any]:
    # A bare boolean flag (`--train.resume`) means true; `--train.resume false` still works.
    return {"nargs": "?", "const": "true"} if tp is bool else {}


def add_config_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """Add ``--config`` and one ``--field`` flag per (nested) dataclass field."""
    parser.add_argument("--config", type=Path, default=None, help="YAML preset (e.g. configs/...); flags override it")
    group = parser.add_argument_group(f"{cls.__name__} fields")
    hints = {}
    for dotted, f, tp in _walk_fields(cls):
        hints[dotted] = tp
        group.add_argument(
            *_flag_names(dotted),
            dest="cfg__" + dotted,
            default=argparse.SUPPRESS,
            metavar=_metavar(tp),
            help=f"{f.metadata.get('help', '')} (default: {_default_repr(cls, dotted)})",
            **_bare_bool(tp),
        )
    for old, new in renamed_fields(cls).items():
        # the old flag still works, hidden from --help; config_from_args says where it went
        group.add_argument(*_flag_names(old), dest="old__" + old, default=argparse.SUPPRESS, help=argparse.SUPPRESS,
                           **_bare_bool(hints.get(new)))


def _metavar(tp: Any) -> str:
    if tp is bool:
        return "BOOL"
    if tp is int:
        return "INT"
    if tp is float:
        return "FLOAT"
    origin = typing.get_origin(tp)
    if origin in (tuple, list):
        return "LIST"
    if origin is typing.Literal:
        return "{" + ",".join(map(str, typing.get_args(tp))) + "}"
    return "VALUE"


def nest_dotted(dotted: dict[str, Any]) -> dict[str, Any]:
    """``{"a.b-c": v}`` → ``{"a": {"b_c": v}}``: dotted overrides as a mapping :func:`merge` takes."""
    out: dict[str, Any] = {}
    for key, value in dotted.items():
        node = out
        parts = key.replace("-", "_").split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def config_from_args(cls: type[T], args: argparse.Namespace) -> T:
    """Defaults, then the ``--config`` preset, then the explicit flags."""
    data: dict[str, Any] = {}
    if getattr(args, "config", None) is not None:
        data = load_yaml(args.config)
    data = _moved_to_sections(cls, data)
    dotted = {key[len("cfg__"):]: _parse_flag_value(raw) for key, raw in vars(args).items() if key.startswith("cfg__")}
    renamed = renamed_fields(cls)
    for key, raw in vars(args).items():
        if key.startswith("old__"):
            old = key[len("old__"):]
            print(f"note: --{old.replace('_', '-')} is now --{renamed[old].replace('_', '-')}", file=sys.stderr)
            dotted.setdefault(renamed[old], _parse_flag_value(raw))
    return from_dict(cls, merge(data, nest_dotted(dotted)))


def _parse_flag_value(raw: str) -> Any:
    try:
        return yaml.safe_load(raw)
    except yaml.YAMLError:
        return raw


def save_config(cfg: Any, path: str | Path) -> None:
    atomic_write_text(Path(path), yaml.safe_dump(to_dict(cfg), sort_keys=False))
