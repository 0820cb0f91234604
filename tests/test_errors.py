"""spg.errors: the one way an unexpected exception is named in reasons, logs and replies."""

from __future__ import annotations

import re
from pathlib import Path

from spg.errors import describe_exception

SRC = Path(__file__).resolve().parents[1] / "src" / "spg"


def test_describe_exception_names_the_type_and_the_message() -> None:
    assert describe_exception(ValueError("bad value")) == "ValueError: bad value"
    assert describe_exception(KeyboardInterrupt()) == "KeyboardInterrupt"
    assert describe_exception(OSError(5, "I/O error")) == "OSError: [Errno 5] I/O error"


def test_no_module_writes_its_own_copy() -> None:
    # ``f"{type(exc).__name__}: {exc}"`` written out again is a second helper with its own
    # treatment of an empty message: every module calls describe_exception instead.
    copy = re.compile(r"type\(\w+\)\.__name__\}: \{")
    found = [
        f"{path.relative_to(SRC)}:{n}"
        for path in sorted(SRC.rglob("*.py"))
        if path != SRC / "errors.py"
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if copy.search(line)
    ]
    assert found == [], found
