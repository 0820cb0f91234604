#!/usr/bin/env python3
"""Generate docs/THESIS_MAP.md from the thesis citations in the source.

Every ``Eq. 2.50``, ``Eq. 2.48-2.51``, ``§8.5``, ``§8.4.1-8.4.5`` and ``Fig. 8.5`` written in a
comment or docstring under ``src/spg`` is attributed to the innermost function or class that
contains it (or to the module), and the map lists, for each equation, section and figure of the
thesis, where SPG implements or relies on it.

    python scripts/thesis_map.py            # rewrite docs/THESIS_MAP.md
    python scripts/thesis_map.py --check    # exit 1 if the file is out of date

The section titles and the section each numbered equation and figure stands in are taken from the
thesis body (the specification) once and kept below, so the map needs nothing outside the project.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOURCE = ROOT / "src" / "spg"
OUTPUT = ROOT / "docs" / "THESIS_MAP.md"

SECTIONS = {
    "1": "Introduction", "1.1": "Real-time photogrammetry",
    "1.2": "The stereo-photogrammetric (SPG) system", "1.3": "Overview",
    "2": "Basic theory", "2.1": "Theory of collinearity", "2.2": "The bundle adjustment",
    "2.2.1": "Partitioning", "2.2.2": "Additional parameters",
    "2.3": "The direct linear transformation (DLT)", "2.4": "Aspect ratio in digital images",
    "3": "Hardware of the SPG system", "3.1": "CCD cameras",
    "3.2": "MVP-AT frame-grabbing and image processing board",
    "3.3": "Suitable PC and external monitors", "4": "Image processing with the MVP-AT",
    "4.1": "MVP-AT system overview", "4.2": "Basic image processing routines using the MVP-AT",
    "4.2.1": "Initialising the board", "4.2.2": "Capturing, displaying and transferring images",
    "4.2.3": "Thresholding", "4.2.4": "Graphic overlays", "4.3": "Further image routines",
    "4.3.1": "Image search and target centering", "4.3.2": "Target matching",
    "5": "The proton therapy treatment project", "6": "Image creation",
    "6.1": "Camera / object configuration", "6.2": "Control targets", "6.3": "Targets and lighting",
    "7": "The treatment environment", "7.1": "The systems involved", "7.2": "Treatment room",
    "7.3": "Proton beam", "7.4": "Mechanical chair", "8": "The proposed photogrammetric sequence",
    "8.1": "Calibrating the cameras", "8.1.1": "Setting up", "8.1.2": "Choosing the camera data",
    "8.1.3": "Thresholding, capturing and searching the image",
    "8.1.4": "Identification of targets", "8.1.5": "Calibration",
    "8.2": "Determining the position, shape and size of the tumour", "8.2.1": "Reference targets",
    "8.2.2": "Obtaining three-dimensional coordinates from a CT scan", "8.2.3": "The collimator",
    "8.3": "Checking the system before use", "8.4": "Initial patient positioning",
    "8.4.1": "Determining the coordinates of the reference targets in the beam system",
    "8.4.2": "Determining the position of the tumour and entry points in the beam system",
    "8.4.3": "Solution of the alignment problem", "8.4.4": "Moving the patient into the beam line",
    "8.4.5": "Checking the patient's position and orienting the collimator",
    "8.5": "Monitoring the patient", "9": "Evaluation of the SPG system",
    "9.1": "Calibration results", "9.2": "Test of target positioning accuracy",
    "9.3": "Tests with the chair", "9.4": "Monitoring results",
    "9.5": "Efficiency of the thresholding and target search routines",
    "9.6": "The target identification process", "10": "Conclusions", "10.1": "Hardware",
    "10.2": "Image processing routines", "10.3": "Camera / object configuration",
    "10.4": "Control targets", "10.5": "Targets and lighting", "10.6": "The mechanical chair",
    "10.7": "Software development", "10.8": "Camera calibration routine", "10.12": "Monitoring",
    "10.13": "Efficiency and reliability of the SPG system", "11": "Recommendations",
    "12": "Closing remarks",
}  # fmt: skip
# The section in which each numbered equation of the thesis body stands.
EQUATIONS = {
    **{f"2.{n}": "2.1" for n in range(1, 16)},
    **{f"2.{n}": "2.2" for n in range(16, 29)},
    **{f"2.{n}": "2.2.1" for n in range(29, 45)},
    **{f"2.{n}": "2.2.2" for n in range(45, 50)},
    "2.50": "2.3", "2.51": "2.3", "2.52": "2.4", "2.53": "2.4",
    "8.1": "8.4.2", "8.2": "8.4.2",
    **{f"8.{n}": "8.4.3" for n in range(3, 9)},
}  # fmt: skip
FIGURES = {
    "1.1": "1.2", "2.1": "2.1", "2.2": "2.2.1", "2.3": "2.4", "3.1": "3", "3.2": "3.1",
    "3.3": "3.2", "3.4": "3.3", "4.1": "4.1", "4.2": "4.2.3", "4.3": "4.3.1", "4.4": "4.3.1",
    "5.1": "5", "6.1": "6.1", "6.2": "6.1", "6.3": "6.2", "6.4": "6.2", "6.5": "6.3",
    "6.6": "6.3", "6.7": "6.3", "6.8": "6.3", "7.1": "7.1", "7.2": "7.2", "7.3": "7.2",
    "7.4": "7.2", "7.5": "7.4", "7.6": "7.4", "8.1": "8.2.3", "8.2": "8.4.3", "8.3": "8.4.3",
    "8.4": "8.4.5", "8.5": "8.5", "9.1": "9", "9.2": "9", "9.3": "9.1", "9.4": "9.1",
    "9.5": "9.2", "9.6": "9.3", "9.7": "9.3", "11.1": "11",
}  # fmt: skip

_NUM = r"\d+(?:\.\d+)*"
_LIST = rf"{_NUM}(?:\s*(?:[-–]|,|and|to)\s*{_NUM})*"
CITATION = re.compile(rf"(?P<kind>Eqs?\.|§+|Figs?\.|Figures?)\s?(?P<nums>{_LIST})")


def _expand(text: str) -> list[str]:
    """``2.48-2.51, 2.45`` → 2.48 2.49 2.50 2.51 2.45; ``8.1.3-4`` → 8.1.3 8.1.4."""
    numbers: list[str] = []
    for part in re.split(r"\s*(?:,|and)\s*", text):
        bounds = re.split(r"\s*(?:[-–]|to)\s*", part)
        first = bounds[0]
        if len(bounds) == 1:
            numbers.append(first)
            continue
        last = bounds[-1]
        head, _, low = first.rpartition(".")
        if "." not in last:  # "8.1.3-4"
            last = f"{head}.{last}" if head else last
        last_head, _, high = last.rpartition(".")
        if head == last_head and low.isdigit() and high.isdigit() and int(high) >= int(low):
            numbers.extend(
                f"{head}.{n}" if head else str(n) for n in range(int(low), int(high) + 1)
            )
        else:
            numbers.extend([first, last])
    return [n.rstrip(".") for n in numbers if n]


def _scopes(tree: ast.Module) -> list[tuple[int, int, str]]:
    """(first line, last line, qualified name) of every function and class, outermost first."""
    found: list[tuple[int, int, str]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}{child.name}"
                start = min([child.lineno, *(d.lineno for d in child.decorator_list)])
                found.append((start, child.end_lineno or child.lineno, name))
                visit(child, name + ".")

    visit(tree, "")
    return found


def _owner(scopes: list[tuple[int, int, str]], line: int) -> str | None:
    inner = [s for s in scopes if s[0] <= line <= s[1]]
    return max(inner, key=lambda s: s[0])[2] if inner else None


def collect(source: Path = SOURCE) -> dict[tuple[str, str], set[str]]:
    """Map (kind, number) → the set of ``module`` or ``module.qualname`` citing it."""
    cited: dict[tuple[str, str], set[str]] = defaultdict(set)
    for path in sorted(source.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        module = ".".join(path.relative_to(source.parent).with_suffix("").parts)
        module = module.removesuffix(".__init__")
        scopes = _scopes(ast.parse(text))
        for number, line in enumerate(text.splitlines(), start=1):
            for match in CITATION.finditer(line):
                marker = match.group("kind")
                kind = "eq" if marker.startswith("Eq") else "sec" if marker[0] == "§" else "fig"
                owner = _owner(scopes, number)
                where = f"{module}.{owner}" if owner else module
                for value in _expand(match.group("nums")):
                    cited[kind, value].add(where)
    return cited


def _key(number: str) -> tuple[int, ...]:
    return tuple(int(p) for p in number.split(".") if p.isdigit())


def render(cited: dict[tuple[str, str], set[str]]) -> str:
    """The markdown document."""
    out = [
        "# Thesis map",
        "",
        "Where SPG implements or relies on each equation, section and figure of the thesis (the",
        "specification). Generated from the `Eq.`/`§`/`Fig.` citations in `src/spg` by",
        "`python scripts/thesis_map.py`; `tests/test_thesis_map.py` fails when this file is out of",
        "date. An entry names the function or class that carries the citation (or the module, for",
        "a citation in its docstring).",
        "",
    ]
    unknown: list[str] = []
    for kind, heading, table in (
        ("eq", "Equations", EQUATIONS),
        ("sec", "Sections", SECTIONS),
        ("fig", "Figures", FIGURES),
    ):
        out += [f"## {heading}", ""]
        for number in sorted({n for k, n in cited if k == kind}, key=_key):
            owners = sorted(cited[kind, number])
            if kind == "sec":
                if number not in SECTIONS:
                    unknown.append(f"§{number}")
                    continue
                label = f"§{number} {SECTIONS[number]}"
            else:
                if number not in table:
                    unknown.append(f"{'Eq.' if kind == 'eq' else 'Fig.'} {number}")
                    continue
                section = table[number]
                name = "Eq." if kind == "eq" else "Fig."
                label = f"{name} {number} (in §{section} {SECTIONS[section]})"
            out.append(f"- **{label}**: " + ", ".join(f"`{o}`" for o in owners))
        out.append("")
    if unknown:
        out += [
            "## Citations not found in the thesis body",
            "",
            "These are cited in the source but are not numbered in the thesis body (the",
            "appendices are not part of it): " + ", ".join(sorted(set(unknown))) + ".",
            "",
        ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Write the map, or with ``--check`` report whether it is up to date."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the map is out of date")
    args = parser.parse_args(argv)
    text = render(collect())
    if args.check:
        current = OUTPUT.read_text(encoding="utf-8") if OUTPUT.exists() else ""
        if current != text:
            print(f"{OUTPUT.relative_to(ROOT)} is out of date: run python scripts/thesis_map.py")
            return 1
        return 0
    OUTPUT.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
