"""Field docstrings of config dataclasses (the string under each field, CleanRL style)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap


def field_docs(cls: type) -> dict[str, str]:
    """`{field: first line of its docstring}` for a dataclass; fields without one are absent."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):  # defined in a REPL or a frozen module: no source to read
        return {}
    body = ast.parse(source).body
    if not body or not isinstance(body[0], ast.ClassDef):
        return {}
    docs: dict[str, str] = {}
    statements = body[0].body
    for stmt, following in zip(statements, statements[1:]):
        if (
            isinstance(stmt, ast.AnnAssign)
            and isinstance(stmt.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[stmt.target.id] = following.value.value.strip().splitlines()[0]
    names = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()
    return {k: v for k, v in docs.items() if not names or k in names}


def settings_help(
    cls: type, preset: dict[str, object] | None = None, prefix: str = ""
) -> list[str]:
    """One line per field: `--set` key, default (after the preset) and meaning."""
    preset = preset or {}
    docs = field_docs(cls)
    instance = cls()
    lines = []
    for f in dataclasses.fields(cls):
        default = preset.get(f.name, getattr(instance, f.name))
        meaning = docs.get(f.name, "")
        lines.append(f"  {prefix}{f.name}={default}" + (f"  {meaning}" if meaning else ""))
    return lines
