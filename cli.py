"""The one command-line parser of every entry point: ``key=value`` arguments into a typed dataclass.

Every command (``dreamer.train``, ``dreamer.evaluate``, ``dreamer.export``, ``dreamer.report``,
``dreamer.ablate``, ``dreamer.sweep``, ``dreamer.pretrain_encoder``, ``envs.audit``) declares its
settings as a dataclass and calls :func:`parse`; OmegaConf does the typing and the dotted keys of
nested sections (``model.units=…``).
A mistake is a :class:`UserError` with one line that names the valid choices, which each command's
``main`` prints and answers with exit status 2 before it writes anything (:func:`report` does both
for the commands whose result is one JSON line).

This module sits below ``envs`` and ``dreamer`` (it imports neither), so both raise the same error.
"""
from __future__ import annotations

import dataclasses
import json
import sys
import typing
from collections.abc import Callable, Iterable

__all__ = ["UserError", "parse", "at_least", "one_of", "report"]


class UserError(ValueError):
    """A mistake in what the user asked for (unknown task, bad option): command lines print it in one line."""


def _sections(cls) -> dict[str, type]:
    """Nested dataclass fields of ``cls`` by name (``model`` → ModelConfig)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if dataclasses.is_dataclass(hints[f.name])}


def _type_name(hint) -> str:
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    base = args[0] if args else hint
    name = "true or false" if base is bool else getattr(base, "__name__", str(base))
    return f"{name} or null" if args else name


def _valid_keys(cls, section: str | None) -> str:
    owner = _sections(cls)[section] if section else cls
    names = [f.name for f in dataclasses.fields(owner)]
    return f"valid keys{' of ' + section if section else ''}: {', '.join(names)}"


def parse(argv: Iterable[str], cls, *, base=None, required: dict[str, str] | None = None,
          passthrough: bool = False):
    """``key=value`` arguments → an instance of the dataclass ``cls`` (starting from ``base`` if given).

    ``required`` maps fields the user must give to a placeholder for the message
    (``give logdir=<run directory>``). With ``passthrough``, keys
    that ``cls`` does not have are returned unparsed beside the instance (for a command that forwards
    them to another), instead of being refused."""
    from omegaconf import OmegaConf
    from omegaconf.errors import ConfigKeyError, OmegaConfBaseException, ValidationError

    required = required or {}
    own, rest, seen = [], [], set()  # a key given twice takes its last value
    top = {f.name for f in dataclasses.fields(cls)}
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep:
            raise UserError(f"arguments are key=value, got {arg!r}; {_valid_keys(cls, None)}")
        seen.add(key)
        if passthrough and key.split(".")[0] not in top:
            rest.append(arg)
        else:
            own.append(f"{key}={value}")
    for key, placeholder in required.items():
        if key not in seen:
            raise UserError(f"give {key}={placeholder}")
    structured = OmegaConf.structured(base if base is not None else cls)
    OmegaConf.set_readonly(structured, False)
    try:
        cfg = OmegaConf.to_object(OmegaConf.merge(structured, OmegaConf.from_dotlist(own)))
    except ConfigKeyError as e:
        key = str(e.full_key or e.key)
        section = key.split(".")[0] if "." in key and key.split(".")[0] in _sections(cls) else None
        short = key.split(".")[-1] if section else key
        raise UserError(f"unknown key {short!r}; {_valid_keys(cls, section)}") from None
    except OmegaConfBaseException as e:
        key = str(e.full_key or "")
        if key and isinstance(e, ValidationError) and e.value is not None:
            raise UserError(f"{key} must be {_type_name(_field_type(cls, key))}, got {e.value!r}") from None
        raise UserError(str(e).splitlines()[0]) from None
    except ValueError as e:  # a dataclass's own check (__post_init__)
        raise UserError(str(e).splitlines()[0]) from None
    return (cfg, rest) if passthrough else cfg


def _field_type(cls, dotted: str):
    owner, *path = dotted.split(".")
    hint = typing.get_type_hints(cls)[owner]
    for name in path:
        hint = typing.get_type_hints(hint)[name]
    return hint


def at_least(cfg, minimum: int, names: Iterable[str]) -> None:
    """UserError unless every named integer setting (None: unset, allowed) is ≥ ``minimum``."""
    for name in names:
        value = getattr(cfg, name)
        if value is not None and value < minimum:
            raise UserError(f"{name} must be >= {minimum}, got {value}")


def one_of(name: str, value, valid: Iterable, what: str = "valid") -> None:
    """UserError unless ``value`` is in ``valid``."""
    valid = list(valid)
    if value not in valid:
        raise UserError(f"unknown {name} {value!r}; {what}: {', '.join(map(str, valid))}")


def report(run: Callable[[], dict], errors: tuple[type[Exception], ...] = ()) -> int:
    """The exit status of a command whose result is one JSON line: ``run()``'s report printed, 0 —
    or 1 where the report lists runs that ``failed``; a :class:`UserError` (or one of ``errors``, the
    command's own one-line failures) printed as ``error: …`` on stderr, 2."""
    try:
        result = run()
    except (UserError, *errors) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 1 if result.get("failed") else 0
