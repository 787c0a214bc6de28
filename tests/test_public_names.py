"""The table of public names in qpcontrol/__init__.py: the same as its TYPE_CHECKING imports, and every name loads.

Ground truth: the TYPE_CHECKING block of the file, parsed here (the package itself reads only its table).
"""

from __future__ import annotations

import ast
from pathlib import Path

import qpcontrol


def _block() -> dict[str, str]:
    tree = ast.parse(Path(qpcontrol.__file__).read_text(encoding="utf-8"))
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    return {a.asname or a.name: "." * n.level + (n.module or "") for n in block.body
            if isinstance(n, ast.ImportFrom) for a in n.names}


def test_the_table_is_the_type_checking_block():
    assert qpcontrol._ORIGINS == _block()


def test_every_public_name_loads_from_its_module():
    assert set(qpcontrol.__all__) - {"__version__"} <= set(qpcontrol._ORIGINS)
    for name in qpcontrol.__all__:
        assert getattr(qpcontrol, name) is not None, name
    assert qpcontrol.ControlLoop.__module__ == "qpcontrol.loop.control"
