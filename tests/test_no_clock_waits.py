"""The suite waits for events, not for guessed durations: no `timeout=` on a wait in a test."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).parent
ALLOWED = {("test_interrupt.py", "finish")}
"""Waits whose timeout is the contract under test (a signalled command must exit)."""


def clock_waits(source: str, name: str) -> list[str]:
    """`file:line` of every call in `source` given a `timeout=` keyword outside ALLOWED."""
    tree = ast.parse(source)
    allowed = {
        id(call)
        for func in ast.walk(tree)
        if isinstance(func, ast.FunctionDef) and (name, func.name) in ALLOWED
        for call in ast.walk(func)
    }
    return sorted(
        f"{name}:{node.lineno}"
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and id(node) not in allowed
        and any(k.arg == "timeout" for k in node.keywords)
    )


def test_no_test_waits_for_a_guessed_duration() -> None:
    found = [hit for p in sorted(TESTS.glob("*.py")) for hit in clock_waits(p.read_text(), p.name)]
    assert found == [], f"timeouts on waits (wait for the event instead): {found}"


def test_the_check_finds_a_timeout() -> None:
    code = "import subprocess\ndef test_x():\n    subprocess.run(['true'], timeout=60)\n"
    assert clock_waits(code, "test_x.py") == ["test_x.py:3"]
