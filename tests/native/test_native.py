"""The native library: built at install, loaded only when current, refused honestly otherwise."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

import spg.native as native
from spg.native.build import NATIVE_DIR, build, library_name, sources_digest


def _copy_sources(into: Path) -> Path:
    for path in [*NATIVE_DIR.glob("*.c"), *NATIVE_DIR.glob("*.h")]:
        shutil.copy(path, into / path.name)
    return into


def test_the_installed_library_is_built_and_current() -> None:
    # The development environment and CI build it (`uv sync` runs hatch_build.py; .ci/run installs
    # a C compiler): a missing compiler must show here, not as silently slower kernels.
    state = native.status()
    switch = os.environ.get("SPG_NATIVE", "1").strip()
    if switch.lower() in native._OFF:
        assert not state.available and state.reason == f"disabled by SPG_NATIVE={switch}"
    else:
        assert state.available, state.reason
        assert native.library() is not None
        assert state.path == NATIVE_DIR / library_name()


@pytest.fixture(autouse=True)
def _enabled(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    # The build-and-load tests judge the loader itself: they hold under SPG_NATIVE=0 in the shell.
    if request.node.name != "test_the_installed_library_is_built_and_current":
        monkeypatch.delenv("SPG_NATIVE", raising=False)


def test_a_library_built_here_loads_and_names_its_sources(tmp_path: Path) -> None:
    library = build(_copy_sources(tmp_path))
    assert library == tmp_path / library_name()
    lib, state = native.load(tmp_path)
    assert lib is not None and state.available and state.reason == "loaded"
    assert lib.spg_native_sources().decode() == sources_digest(tmp_path)
    assert lib.spg_native_abi() == native.ABI


def test_a_library_from_other_sources_is_not_loaded(tmp_path: Path) -> None:
    build(_copy_sources(tmp_path))
    with (tmp_path / "abi.c").open("a") as source:
        source.write("/* changed after the build */\n")
    lib, state = native.load(tmp_path)
    assert lib is None and not state.available
    assert state.reason.startswith("built from other sources; rebuild it with `uv sync")


def test_a_missing_library_is_reported_with_the_remedy(tmp_path: Path) -> None:
    lib, state = native.load(_copy_sources(tmp_path))
    assert lib is None
    assert state.reason.startswith("not built; rebuild it with")
    assert state.path == tmp_path / library_name()


def test_spg_native_0_disables_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    build(_copy_sources(tmp_path))
    monkeypatch.setenv("SPG_NATIVE", "0")
    lib, state = native.load(tmp_path)
    assert lib is None and state.reason == "disabled by SPG_NATIVE=0"


def test_a_failing_compile_raises_with_the_compiler_output(tmp_path: Path) -> None:
    (tmp_path / "broken.c").write_text("int f(void) { return undeclared; }\n")
    with pytest.raises(RuntimeError, match="undeclared"):
        build(tmp_path)
    assert not (tmp_path / library_name()).exists()


def test_no_compiler_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="no C compiler"):
        build(_copy_sources(tmp_path), compiler="spg-no-such-compiler")


def test_every_usual_off_value_disables_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # An operator ruling the native kernels out (SPG_NATIVE=off) must not get them silently.
    build(_copy_sources(tmp_path))
    for value in ("off", "false", "No", " 0 "):
        monkeypatch.setenv("SPG_NATIVE", value)
        lib, state = native.load(tmp_path)
        assert lib is None and state.reason == f"disabled by SPG_NATIVE={value.strip()}", value
    monkeypatch.setenv("SPG_NATIVE", "1")
    assert native.load(tmp_path)[0] is not None
