"""The configuration reference, generated from the pydantic schema (docs/config-reference.md)."""

from __future__ import annotations

import inspect
import typing

from pydantic import BaseModel

from . import config

__all__ = ["config_reference"]


def _constraints(info) -> str:
    parts = []
    for m in info.metadata:
        for name, sym in (("ge", "≥"), ("gt", ">"), ("le", "≤"), ("lt", "<")):
            v = getattr(m, name, None)
            if v is not None:
                parts.append(f"{sym} {v:g}" if isinstance(v, float | int) else f"{sym} {v}")
        ml = getattr(m, "max_length", None)
        if ml is not None:
            parts.append(f"at most {ml} characters")
    return ", ".join(parts)


def _type_name(ann) -> str:
    origin = typing.get_origin(ann)
    if origin is typing.Annotated:
        return _type_name(typing.get_args(ann)[0])
    if origin is typing.Literal:
        return " \\| ".join(f'`"{a}"`' for a in typing.get_args(ann))
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        names = [_type_name(a) for a in args]
        return " or ".join(names) + (" (optional)" if len(args) < len(typing.get_args(ann))
                                     else "")
    if origin is tuple:
        return "list of " + _type_name(typing.get_args(ann)[0])
    if isinstance(ann, type):
        return {"float": "number", "int": "integer", "str": "string",
                "bool": "boolean"}.get(ann.__name__, ann.__name__)
    return str(ann)


def _default(info) -> str:
    if info.is_required():
        return "required"
    if info.default_factory is not None:
        return "(section)"
    v = info.default
    if v is None:
        return "derived" if True else ""
    if isinstance(v, tuple):
        return "[" + ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    return f'"{v}"' if isinstance(v, str) else str(v)


def _default_count(info) -> str:
    if info.is_required():
        return "required"
    v = info.get_default(call_default_factory=True)
    return f"{len(v)} table{'s' if len(v) != 1 else ''}"


def _models_in(ann) -> list[type[BaseModel]]:
    out = []
    for a in typing.get_args(ann) or (ann,):
        if typing.get_origin(a) is typing.Annotated:
            out += _models_in(typing.get_args(a)[0])
        elif typing.get_origin(a) is not None:
            out += _models_in(a)
        elif isinstance(a, type) and issubclass(a, BaseModel):
            out.append(a)
    return out


def _section(model: type[BaseModel], path: str, lines: list[str], note: str = "") -> None:
    doc = inspect.cleandoc(model.__doc__ or "").split("\n\n")[0].replace("\n", " ")
    if note:
        doc += " " + note
    kind = model.model_fields.get("kind")
    title = path or "(top level)"
    if kind is not None and kind.default is not None:
        title += f' — kind = "{kind.default}"'
    lines += ["", f"### `{title}`", "", doc, "",
              "| key | type | default | unit | allowed |", "|---|---|---|---|---|"]
    nested = []
    for name, info in model.model_fields.items():
        subs = _models_in(info.annotation)
        extra = info.json_schema_extra or {}
        unit = extra.get("unit", "") if isinstance(extra, dict) else ""
        if subs:
            is_list = typing.get_origin(info.annotation) is tuple
            note = (f"The key takes {info.description}." if is_list and info.description
                    else "")
            nested.append((name, subs, note))
            if is_list:
                # a list of tables: written [[path.name]], one table per entry
                full = f"{path}.{name}" if path else name
                limit = _constraints(info).replace("characters", "tables")
                lines.append(f"| `{name}` | list of `[[{full}]]` tables | {_default_count(info)} "
                             f"| | {limit + '; ' if limit else ''}see below |")
            else:
                lines.append(f"| `{name}` | section | | | see below |")
            continue
        allowed = ("true or false" if _type_name(info.annotation) == "boolean"
                   else _constraints(info))
        lines.append(f"| `{name}` | {_type_name(info.annotation)} | {_default(info)} | {unit} "
                     f"| {allowed} |")
    for name, subs, note in nested:
        for sub in subs:
            _section(sub, f"{path}.{name}" if path else name, lines, note)


def config_reference() -> str:
    """Markdown reference of every scenario field (types, defaults, units, allowed ranges)."""
    lines = ["# Scenario configuration reference", "",
             "Generated from the schema by `hipwear config-reference` (do not edit by hand). "
             "SI units; angles in degrees where the key ends in `_deg`. Unknown keys are "
             "errors. An empty file means the paper's defaults (`--preset paper`)."]
    _section(config.Scenario, "", lines)
    return "\n".join(lines) + "\n"
