"""The shared tokeniser, number parser and file readers: every defect names the file and line."""

from __future__ import annotations

from pathlib import Path

import pytest

from spg.errors import InputError
from spg.formats.text import (
    data_lines,
    expect_fields,
    new_id,
    parse_numbers,
    read_json,
    read_text,
)


def test_data_lines_split_on_commas_and_whitespace_and_drop_comments() -> None:
    text = "# header\n\n a, 1  2 # note\n,,b\t3\n"
    assert list(data_lines(text)) == [(3, ["a", "1", "2"]), (4, ["b", "3"])]


def test_numbers_must_be_finite_numbers_named_by_position() -> None:
    assert parse_numbers(["1", "-2.5e1"], first_position=2, source="f", line=3) == [1.0, -25.0]
    with pytest.raises(InputError, match=r"f.*line 3.*field 3 \('x'\) is not a number"):
        parse_numbers(["1", "x"], first_position=2, source="f", line=3)
    with pytest.raises(InputError, match=r"field 2 \('nan'\) is not finite"):
        parse_numbers(["nan"], first_position=2, source="f", line=1)


def test_field_count_and_duplicate_ids() -> None:
    expect_fields(["a", "1"], 2, "an id and 1 numbers", source="f", line=1)
    with pytest.raises(InputError, match=r"expected an id and 1 numbers, found 3 field\(s\)"):
        expect_fields(["a", "1", "2"], 2, "an id and 1 numbers", source="f", line=1)
    seen: dict[str, int] = {}
    assert new_id(seen, "A", source="f", line=4) == "A"
    with pytest.raises(InputError, match=r"duplicate id 'A' \(first on line 4\)"):
        new_id(seen, "A", source="f", line=9)


def test_read_text_and_json_report_the_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_text(tmp_path / "missing.txt")
    bad = tmp_path / "bad.json"
    bad.write_text('{"a": 1,\n "b": }\n', encoding="utf-8")
    with pytest.raises(InputError, match=r"bad.json.*line 2.*not valid JSON") as info:
        read_json(bad)
    assert info.value.line == 2
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputError, match="cannot read the file"):
        read_json(binary)
    good = tmp_path / "good.json"
    good.write_text('{"a": [1, 2]}', encoding="utf-8")
    assert read_json(good) == {"a": [1, 2]}
