"""The suite waits for events, not for guessed durations: no `timeout=` on a wait in a test."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).parent
ALLOWED = {("test_interrupt.py", "finish")}
"""Waits whose timeout is the contract under test (a signalled command must exit)."""


def clock_waits(source: str, name: str) -> list[str]:
    """`file:line` of every call in `source` given a `timeout=` keyword outside ALLOWED."""
    found = []
    for func in ast.walk(ast.parse(source)):
        if not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Module)):
            continue
        if (name, getattr(func, "name", "")) in ALLOWED:
            continue
        for node in ast.walk(func):
            if isinstance(node, ast.Call) and any(k.arg == "timeout" for k in node.keywords):
                found.append(f"{name}:{node.lineno}")
    return sorted(set(found) - allowed_lines(source, name))


def allowed_lines(source: str, name: str) -> set[str]:
    """The `file:line` of timeouts inside the ALLOWED functions (a module walk also sees them)."""
    lines = set()
    for func in ast.walk(ast.parse(source)):
        if isinstance(func, ast.FunctionDef) and (name, func.name) in ALLOWED:
            lines |= {f"{name}:{n.lineno}" for n in ast.walk(func) if isinstance(n, ast.Call)}
    return lines


def test_no_test_waits_for_a_guessed_duration() -> None:
    found = [hit for p in sorted(TESTS.glob("*.py")) for hit in clock_waits(p.read_text(), p.name)]
    assert found == [], f"timeouts on waits (wait for the event instead): {found}"


def test_the_check_finds_a_timeout() -> None:
    code = "import subprocess\ndef test_x():\n    subprocess.run(['true'], timeout=60)\n"
    assert clock_waits(code, "test_x.py") == ["test_x.py:3"]
