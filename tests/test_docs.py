"""README.md and docs/ stay true to the code: every module, class or function they name exists."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
DOTTED = re.compile(r"(?<![\w/])spg(?:\.[A-Za-z_]\w*)+")
PACKAGES = (
    "geometry|imaging|identify|room|formats|devices|store|report|config|workflow|sim|assembly|cli"
)
SOURCE_PATH = re.compile(rf"(?<![\w./])((?:src/spg/)?(?:{PACKAGES})/[\w/]+\.py)")


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


@pytest.mark.parametrize("document", DOCUMENTS, ids=lambda p: p.name)
def test_every_named_module_and_function_exists(document: Path) -> None:
    text = document.read_text(encoding="utf-8")
    missing = sorted({name for name in DOTTED.findall(text) if not _resolves(name)})
    assert not missing, f"{document.name} names what the code does not have: {missing}"


@pytest.mark.parametrize("document", DOCUMENTS, ids=lambda p: p.name)
def test_every_named_source_file_exists(document: Path) -> None:
    text = document.read_text(encoding="utf-8")
    paths = {m if m.startswith("src/") else f"src/spg/{m}" for m in SOURCE_PATH.findall(text)}
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert not missing, f"{document.name} names source files that do not exist: {missing}"
