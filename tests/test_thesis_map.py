"""docs/THESIS_MAP.md stays true to the citations in the source."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("thesis_map", ROOT / "scripts" / "thesis_map.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("thesis_map", module)
    spec.loader.exec_module(module)
    return module


def test_the_map_is_up_to_date() -> None:
    script = _script()
    expected = script.render(script.collect())
    current = (ROOT / "docs" / "THESIS_MAP.md").read_text(encoding="utf-8")
    assert current == expected, (
        "docs/THESIS_MAP.md is out of date: run python scripts/thesis_map.py"
    )


def test_ranges_expand_within_their_section() -> None:
    expand = _script()._expand
    assert expand("2.48-2.51") == ["2.48", "2.49", "2.50", "2.51"]
    assert expand("8.1.3-4") == ["8.1.3", "8.1.4"]
    assert expand("2.45, 2.48-2.49") == ["2.45", "2.48", "2.49"]
    assert expand("8.4-8.5") == ["8.4", "8.5"]


def test_a_citation_is_attributed_to_the_innermost_function(tmp_path: Path) -> None:
    package = tmp_path / "spg"
    package.mkdir()
    (package / "demo.py").write_text(
        '"""Module (§8.5)."""\n\n\nclass A:\n    def f(self):\n        return 1  # Eq. 2.50\n',
        encoding="utf-8",
    )
    cited = _script().collect(package)
    assert cited["eq", "2.50"] == {"spg.demo.A.f"}
    assert cited["sec", "8.5"] == {"spg.demo"}


def test_the_map_names_the_dlt_where_it_is_implemented() -> None:
    text = (ROOT / "docs" / "THESIS_MAP.md").read_text(encoding="utf-8")
    line = next(x for x in text.splitlines() if x.startswith("- **Eq. 2.50 "))
    assert "spg.geometry" in line
