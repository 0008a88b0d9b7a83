"""Config trees: nested frozen dataclasses, each validated where it is defined, set from dotted names.

One run's settings are one tree (`jaxnav.train.RunConfig`: `policy.n_layers`, `train.optimizer.schedule.
peak_lr`, ...). This module is what every tree shares, so a setting is written once, in its dataclass,
with its comment:

    build(RunConfig, {"data": ("d",), "policy.n_layers": 6, "lr": 1e-3})  # dotted names or aliases
    load_settings("configs/demo.yaml")                                     # nested or dotted YAML/JSON
    add_flags(parser, RunConfig)   # --policy.n_layers (and --layers), typed, the help its comment

A section checks its own fields in `__post_init__` with `check_int` / `check_number` / `check_choice` /
`refuse`, which raise a `ConfigError` naming fields as `{name}` placeholders: the same error reads
`PolicyConfig.n_layers must be ...` in Python and `--layers (policy.n_layers) must be ...` from the CLI.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import inspect
import json
import os
import re
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from jaxnav.errors import ArgumentError, FileError, finite_number, one_line, positive_int


class ConfigError(ArgumentError):
    """A config field out of its range; `template` names its `fields` as `{field}` placeholders."""

    def __init__(self, template: str, fields: tuple[str, ...], owner: str = ""):
        self.template, self.fields, self.owner = template, tuple(fields), owner
        super().__init__(self.render(lambda f: f"{owner}.{f}" if owner else f))

    def render(self, name: Callable[[str], str]) -> str:
        text = self.template
        for f in self.fields:
            text = text.replace("{" + f + "}", name(f))
        return text

    def within(self, section: str, owner: str) -> ConfigError:
        """The same error seen from the tree above: fields under `section`, named from `owner`."""
        template = self.render(lambda f: "{" + f"{section}.{f}" + "}")
        return ConfigError(template, tuple(f"{section}.{f}" for f in self.fields), owner)


class UnknownFields(KeyError):
    """Names that are no field of the tree (a typo in a config file)."""

    def __init__(self, names: list[str], known: list[str]):
        super().__init__(names)
        self.names, self.known = sorted(names), sorted(known)


def refuse(obj: object, template: str, *fields: str) -> None:
    raise ConfigError(template, fields, type(obj).__name__)


def check_int(obj: object, name: str, low: int = 1, optional: bool = False) -> None:
    """obj.name an integer >= low (None allowed when optional), else a ConfigError naming it."""
    value = getattr(obj, name)
    if optional and value is None:
        return
    try:
        positive_int("{" + name + "}", value, low)
    except ArgumentError as e:
        raise ConfigError(str(e), (name,), type(obj).__name__) from None


def check_number(
    obj: object, name: str, low: float | None = None, high: float | None = None, above: float | None = None
) -> None:
    """obj.name a finite number in [low, high] (and > above when given), else a ConfigError naming it."""
    value = getattr(obj, name)
    try:
        finite_number("{" + name + "}", value, low, high)
    except ArgumentError as e:
        raise ConfigError(str(e), (name,), type(obj).__name__) from None
    if above is not None and value <= above:
        refuse(obj, f"{{{name}}} must be above {above}, got {value!r}", name)


def check_choice(obj: object, name: str, choices: tuple[Any, ...]) -> None:
    value = getattr(obj, name)
    if value not in choices:
        refuse(obj, f"{{{name}}} {value!r}: expected one of {choices}", name)


# --- the tree's fields -------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Leaf:
    path: str  # dotted, from the root: "policy.n_layers"
    kind: Any  # the annotation, None removed: int, tuple[str, ...], Literal[...], ...
    default: Any
    help: str


def _comments(cls: type) -> dict[str, str]:
    """Each field's comment: the one at the end of its line, else the comment lines just above it."""
    found, above = {}, []
    for line in inspect.getsource(cls).splitlines():
        stripped = line.strip()
        if stripped.startswith("#"):
            above.append(stripped.lstrip("# "))
            continue
        m = re.match(r"^    (\w+):[^#]*?(?:#\s*(.*))?$", line)
        if m and not stripped.startswith(("def ", "@")):
            found[m.group(1)] = m.group(2) or " ".join(above)
        above = []
    return found


def _bare(hint: Any) -> Any:
    """X for `X | None` (and Optional[X])."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return args[0] if len(args) == 1 else hint
    return hint


def leaves(cls: type, default: Any = None, prefix: str = "") -> Iterator[Leaf]:
    """Every settable field of the tree under `cls` (a section's own fields recursively), depth first."""
    hints, comments = typing.get_type_hints(cls), _comments(cls)
    for f in dataclasses.fields(cls):
        if f.name.startswith("_"):
            continue
        kind = _bare(hints[f.name])
        value = getattr(default, f.name) if default is not None else _field_default(f)
        if dataclasses.is_dataclass(kind):
            yield from leaves(kind, value, f"{prefix}{f.name}.")
        else:
            yield Leaf(f"{prefix}{f.name}", kind, value, comments.get(f.name, ""))


def _field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else None


# --- building a tree from dotted values --------------------------------------------------------------


def _coerce(kind: Any, value: Any) -> Any:
    """YAML and JSON give lists where the tree holds tuples."""
    if typing.get_origin(kind) is tuple and isinstance(value, list | tuple):
        args = typing.get_args(kind)
        inner = args[0] if args else Any
        return tuple(_coerce(inner, v) for v in value)
    return value


def build(cls: type, values: Mapping[str, Any], base: Any = None, aliases: Mapping[str, str] | None = None) -> Any:
    """`base` (default: `cls` from its defaults) with `values` set: dotted paths ("policy.n_layers"),
    or the tree's aliases ("layers"). Each section is rebuilt, so it validates itself; an error names
    the field from the root. Raises UnknownFields for a name that is no field."""
    aliases = dict(getattr(cls, "ALIASES", {}) if aliases is None else aliases)
    dotted = {aliases.get(k, k): v for k, v in values.items()}
    return _build(cls, dotted, base)


def _build(cls: type, values: Mapping[str, Any], base: Any) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    own: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    unknown = []
    for key, value in values.items():
        head, _, rest = key.partition(".")
        if head not in names:
            unknown.append(key)
        elif rest:
            nested.setdefault(head, {})[rest] = value
        else:
            own[head] = _coerce(_bare(hints[head]), value)
    for head, sub in nested.items():
        kind = _bare(hints[head])
        if kind is dict or typing.get_origin(kind) is dict:  # a mapping field takes its keys as they are
            own[head] = {**(own.get(head) or {}), **sub}
            continue
        if not dataclasses.is_dataclass(kind):
            unknown.extend(f"{head}.{k}" for k in sub)
            continue
        section = getattr(base, head) if base is not None else _field_default(names[head])
        try:
            own[head] = _build(kind, sub, section)
        except UnknownFields as e:
            unknown.extend(f"{head}.{k}" for k in e.names)
        except ConfigError as e:
            raise e.within(head, cls.__name__) from None
    if unknown:
        raise UnknownFields(unknown, [leaf.path for leaf in leaves(cls)])
    if base is not None:
        return dataclasses.replace(base, **own)
    return cls(**own)


def to_dict(obj: Any) -> Any:
    """The tree as JSON types: sections as mappings, tuples as lists."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(x) for x in obj]
    return obj


def flatten(doc: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"policy": {"n_layers": 6}} -> {"policy.n_layers": 6} (dotted keys pass as they are)."""
    out: dict[str, Any] = {}
    for k, v in doc.items():
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def load_settings(path: str, what: str = "--config") -> dict[str, Any]:
    """A YAML (.yaml/.yml) or JSON file of settings, nested or dotted, as dotted values."""
    import yaml

    try:
        with open(path) as f:
            doc = yaml.safe_load(f) if path.endswith((".yaml", ".yml")) else json.load(f)
    except FileNotFoundError:
        raise FileError(f"{what} {path}: no such file") from None
    except (yaml.YAMLError, ValueError) as e:
        kind = "YAML" if path.endswith((".yaml", ".yml")) else "JSON (name a YAML file .yaml)"
        raise FileError(f"{what} {path}: not valid {kind}: {one_line(e)}") from e
    doc = {} if doc is None else doc
    if not isinstance(doc, dict):
        raise FileError(f"{what} {path}: expected a mapping of settings, got {type(doc).__name__}")
    return flatten(doc)


CONFIGS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "configs")


def config_file(name: str) -> str:
    """The path of a config jaxnav ships (jaxnav/configs/<name>.yaml); a path passes as it is."""
    if os.sep in name or name.endswith((".yaml", ".yml", ".json")):
        return name
    path = os.path.join(CONFIGS, f"{name}.yaml")
    if not os.path.isfile(path):
        known = sorted(f[: -len(".yaml")] for f in os.listdir(CONFIGS) if f.endswith(".yaml"))
        raise FileError(f"no config {name!r}: jaxnav ships {known}")
    return path


def build_from_file(cls: type, path: str, overrides: Mapping[str, Any], what: str = "--config") -> Any:
    """`cls` from a settings file, then `overrides` (the command line) on top; unknown names refused."""
    try:
        return build(cls, {**load_settings(path, what), **overrides})
    except UnknownFields as e:
        raise FileError(f"{what} {path}: unknown fields {e.names}; the fields are {e.known}") from None


# --- command-line flags ------------------------------------------------------------------------------


def _short_names(cls: type) -> dict[str, str]:
    """{dotted path: its short name} of the tree's ALIASES."""
    return {path: alias for alias, path in getattr(cls, "ALIASES", {}).items()}


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-") if "." not in name else "--" + name


def _parser_for(kind: Any) -> dict[str, Any]:
    """argparse keywords that parse one value of `kind`."""
    if typing.get_origin(kind) is typing.Literal:
        choices = typing.get_args(kind)
        return {"type": type(choices[0]), "choices": choices}
    if typing.get_origin(kind) is tuple:
        inner = typing.get_args(kind)[0]
        return {"type": lambda text: tuple(inner(x) for x in text.split(",") if x), "metavar": "A,B,..."}
    return {"type": kind}


def add_flags(
    parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = (), required: tuple[str, ...] = ()
) -> list[Leaf]:
    """One flag per leaf of the tree (its dotted path; `cls.ALIASES` add short names), typed by its
    annotation, its help the field's comment. Booleans get --x / --no-x. Every default is None, so
    `given(args, ...)` knows what the command line set. Leaves whose kind cannot be typed on a command
    line (a tuple of pairs) are left to config files."""
    by_path = _short_names(cls)
    made = []
    for leaf in leaves(cls):
        pairs = typing.get_origin(leaf.kind) is tuple and typing.get_origin(typing.get_args(leaf.kind)[0]) is tuple
        if leaf.path in skip or pairs or leaf.kind is dict or typing.get_origin(leaf.kind) is dict:
            continue
        names = [_flag(leaf.path)] + ([_flag(by_path[leaf.path])] if leaf.path in by_path else [])
        shown = ",".join(map(str, leaf.default)) if isinstance(leaf.default, tuple) else leaf.default
        must = leaf.path in required
        help = (leaf.help + ("" if shown in (None, "") or must else f" (default {shown})")).replace("%", "%%")
        metavar = leaf.path.rsplit(".", 1)[-1].upper()
        if leaf.kind is bool:
            parser.add_argument(*names, dest=leaf.path, action=argparse.BooleanOptionalAction, default=None, help=help)
        else:
            typed = _parser_for(leaf.kind)
            if "choices" not in typed:
                typed.setdefault("metavar", metavar)
            parser.add_argument(*names, dest=leaf.path, default=None, help=help, required=must, **typed)
        made.append(leaf)
    return made


def given(args: argparse.Namespace, made: list[Leaf]) -> dict[str, Any]:
    """The dotted values the command line set (flags add_flags made)."""
    return {leaf.path: getattr(args, leaf.path) for leaf in made if getattr(args, leaf.path) is not None}


@contextlib.contextmanager
def flags_named(cls: type) -> Iterator[None]:
    """A ConfigError raised inside, rendered as an ArgumentError naming the flags that set the field."""
    try:
        yield
    except ConfigError as e:
        raise ArgumentError(e.render(flag_names(cls))) from None


def from_flags(cls: type, args: argparse.Namespace, made: list[Leaf]) -> Any:
    """`cls` built from what the command line set (flags add_flags made), errors named as flags."""
    with flags_named(cls):
        return build(cls, given(args, made))


def flag_names(cls: type) -> Callable[[str], str]:
    """How the CLI names a field in an error: its short alias with the dotted path, or the path."""
    by_path = _short_names(cls)

    def name(path: str) -> str:
        return f"{_flag(by_path[path])} ({path})" if path in by_path else _flag(path)

    return name
