"""Every Ray the project starts goes through bnash.runtime.ray_session: loopback only, watched.

A direct ``ray.init(...)`` elsewhere (a benchmark's, say) starts a Ray whose servers listen on every
interface; this scan of the source finds one before it ships.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
FOLDERS = ("bnash", "benchmarks", "launchers", "examples", "tests", "tools")
THE_SESSION = REPO / "bnash" / "runtime" / "ray_session.py"


def ray_init_calls(path: Path) -> list[int]:
    """Lines of ``ray.init(...)`` calls in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    return [node.lineno for node in ast.walk(tree)
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "init"
            and isinstance(node.func.value, ast.Name) and node.func.value.id == "ray"]


def test_ray_is_started_only_by_the_session_helper() -> None:
    found = {str(p.relative_to(REPO)): lines for folder in FOLDERS for p in sorted((REPO / folder).rglob("*.py"))
             if p != THE_SESSION and (lines := ray_init_calls(p))}
    assert found == {}, f"ray.init outside bnash/runtime/ray_session.py (use start_local_ray or connect_ray): {found}"
    assert ray_init_calls(THE_SESSION)  # the scan does see a call where there is one
