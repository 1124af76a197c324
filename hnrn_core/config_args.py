"""Command-line options generated from a config dataclass, and the dataclass built back from them.

A field `max_wall_s: float = 1800.0` with a docstring below it becomes `--max-wall-s` (argparse
dest `max_wall_s`, type float, default the field's, help the docstring's first sentence plus
the default); a nested dataclass field (TrainConfig.ddpg) contributes its own fields beside
the outer ones, unprefixed, with the outer instance's defaults. Where a field's flag is not that
(another name, a comma-separated list, a sentinel like `none`, a bool flag that clears the
field), a `Flag` says so: the field is still declared once, in its dataclass.

    add_config_arguments(parser, TrainConfig(), {"scenario_mix": Flag("--scenarios", ...)})
    cfg = config_from_args(TrainConfig(), args, same_flags)

Why not tyro (cleanrl's): it builds its own parser, so it cannot add options to the `hnrn`
sub-command tree, and its lists are space-separated, its bools `--x/--no-x` and its nested
fields `--ddpg.actor-lr`, which would rename flags users know.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import re
import textwrap
import typing
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable


@dataclass(frozen=True)
class Flag:
    """How one field appears on the command line where the defaults of `add_config_arguments` do not fit."""

    names: tuple[str, ...] | str = ()
    """Option strings, e.g. ("--max-wall-s", "--duration"); default `--field-name`."""
    help: str | None = None
    """Help text; default the first sentence of the field's docstring."""
    parse: Callable[[str], Any] | None = None
    """argparse `type`; default the field's type (int, float, str)."""
    to_field: Callable[[Any], Any] | None = None
    """Parsed value -> field value, applied by `config_from_args` (its errors are the caller's to report)."""
    show: Callable[[Any], Any] | None = None
    """Field default -> the option's default as typed on the command line (e.g. a tuple -> 'a,b')."""
    choices: tuple | None = None
    clear: bool = False
    """A bool field that defaults to True: the flag (store_false) sets it to False."""
    skip: bool = False
    """Not on the command line: the field (a nested dataclass: all of its fields) keeps its default."""


SKIP = Flag(skip=True)


def comma_list(kind: Callable[[str], Any] = str, **kw) -> Flag:
    """A tuple field typed as comma-separated values, e.g. --hidden 256,256 (kw: the other Flag fields)."""
    return Flag(to_field=lambda text: tuple(kind(x) for x in str(text).split(",")),
                show=lambda v: ",".join(map(str, v)), **kw)


@lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """{field: docstring} of a dataclass: the string literal right below each annotated field."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {}
    body = next((n.body for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name == cls.__name__), [])
    docs = {}
    for node, after in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs


def first_sentence(text: str) -> str:
    """The docstring's first sentence, on one line (a period followed by a capital ends it), in
    argparse's style: lower-case first word unless an acronym, no final period."""
    text = " ".join(text.split())
    m = re.match(r"(.+?[.!?])\s+(?=[A-Z`'\"(])", text)
    text = (m.group(1) if m else text).rstrip(".")
    return text[0].lower() + text[1:] if text[1:2].islower() else text


def config_fields(config, flags: dict[str, Flag] | None = None) -> list[tuple[str, Any, Any, type]]:
    """(name, type annotation, default, owning class) of every leaf field of a dataclass
    instance, nested dataclass fields flattened in declaration order (but for those `flags`
    skips whole)."""
    out = []
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            if not (flags or {}).get(f.name, Flag()).skip:
                out.extend(config_fields(value, flags))
        else:
            out.append((f.name, hints.get(f.name), value, type(config)))
    return out


def _scalar(hint) -> type | None:
    """int/float/str/bool of an annotation (Optional[X] -> X), None for anything else."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if hint in (int, float, str, bool):
        return hint
    return args[0] if len(args) == 1 and args[0] in (int, float, str, bool) else None


def _option(name: str, hint, default, owner: type, flag: Flag) -> tuple[list[str], dict]:
    names = [flag.names] if isinstance(flag.names, str) else list(flag.names) or [option_name(name)]
    help_text = flag.help if flag.help is not None else first_sentence(field_docs(owner).get(name, ""))
    kind = _scalar(hint)
    if kind is bool and flag.parse is None:
        if default and not flag.clear:
            raise TypeError(f"{owner.__name__}.{name} defaults to True: give it a Flag(clear=True, names=...)")
        return names, {"dest": name, "action": _GivenOption, "nargs": 0, "const": not flag.clear, "default": default,
                       "help": help_text}
    parse = flag.parse or (kind if kind in (int, float) else None)
    if parse is None and kind is not str and flag.to_field is None:
        raise TypeError(f"{owner.__name__}.{name} ({hint}) needs a Flag with parse or to_field")
    shown = flag.show(default) if flag.show else default
    if "%(default" not in help_text:
        help_text = f"{help_text.rstrip('.')} (default: %(default)s)".lstrip()
    kw = {"dest": name, "default": shown, "help": help_text, "metavar": names[0].lstrip("-").replace("-", "_").upper(),
          "action": _GivenOption}
    if parse is not None:
        kw["type"] = parse
    if flag.choices is not None:
        kw["choices"], kw["metavar"] = flag.choices, None
    return names, {k: v for k, v in kw.items() if v is not None}


GIVEN = "_config_options_given"
"""Namespace attribute: the dests of the config options the command line gave (a frozenset)."""


class _GivenOption(argparse.Action):
    """argparse's `store` (`store_const` with nargs=0) that also remembers that the option was
    given, so that a config can be built from another base than the parser's defaults
    (`config_from_args(..., only=given_options(args))`)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, self.const if self.nargs == 0 else values)
        setattr(namespace, GIVEN, getattr(namespace, GIVEN, frozenset()) | {self.dest})


def given_options(args: argparse.Namespace) -> frozenset | None:
    """The config fields whose options were on the command line; None for a namespace that
    `add_config_arguments`' parser did not make."""
    return getattr(args, GIVEN, None)


def option_name(name: str, flags: dict[str, Flag] | None = None) -> str:
    """The (first) option string of a field, e.g. 'collision_terminal' -> '--collision-bootstrap'."""
    flag = (flags or {}).get(name, Flag())
    names = [flag.names] if isinstance(flag.names, str) else list(flag.names)
    return names[0] if names else "--" + name.replace("_", "-")


def changed_fields(config, default, names) -> list[str]:
    """Which of `names` (leaf fields, nested ones included) differ between two configs."""
    values = {n: v for n, _, v, _ in config_fields(config)}
    base = {n: v for n, _, v, _ in config_fields(default)}
    return [n for n in names if values[n] != base[n]]


def add_config_arguments(parser: argparse.ArgumentParser, config, flags: dict[str, Flag] | None = None,
                         title: str | None = None) -> None:
    """One option per field of `config` (an instance: its values are the defaults), as `flags` says."""
    flags = flags or {}
    nested = {f.name for f in dataclasses.fields(config) if dataclasses.is_dataclass(getattr(config, f.name))}
    unknown = set(flags) - nested - {name for name, *_ in config_fields(config)}
    if unknown:
        raise KeyError(f"flags for no field of {type(config).__name__}: {sorted(unknown)}")
    group = parser.add_argument_group(title) if title else parser
    parser.set_defaults(**{GIVEN: frozenset()})
    for name, hint, default, owner in config_fields(config, flags):
        flag = flags.get(name, Flag())
        if not flag.skip:
            names, kw = _option(name, hint, default, owner, flag)
            group.add_argument(*names, **kw)


def config_from_args(config, args: argparse.Namespace, flags: dict[str, Flag] | None = None,
                     only: frozenset | set | None = None):
    """`config` with every field that has an option replaced by the parsed value (through
    `Flag.to_field`); nested dataclasses likewise. With `only` (e.g. `given_options(args)`),
    just those fields: the others keep `config`'s values, whatever the parser's defaults."""
    flags = flags or {}
    changes = {}
    for f in dataclasses.fields(config):
        value, flag = getattr(config, f.name), flags.get(f.name, Flag())
        if flag.skip or not (dataclasses.is_dataclass(value) or hasattr(args, f.name)):
            continue
        if dataclasses.is_dataclass(value):
            changes[f.name] = config_from_args(value, args, flags, only)
            continue
        if only is not None and f.name not in only:
            continue
        parsed = getattr(args, f.name)
        changes[f.name] = flag.to_field(parsed) if flag.to_field else parsed
    return dataclasses.replace(config, **changes)
