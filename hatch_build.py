"""Hatchling build hook: compile SPG's native kernels (src/spg/native/*.c) into the package.

A machine without a C compiler still installs SPG: the hook warns and SPG runs its numpy
implementations (``spg.native.status()`` says why).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

_BUILD = Path(__file__).resolve().parent / "src" / "spg" / "native" / "build.py"


class NativeBuildHook(BuildHookInterface):  # type: ignore[misc]
    """Compile the native library and ship it in the wheel (platform-specific tag)."""

    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        """Build the library before the wheel (standard or editable) is assembled."""
        if self.target_name != "wheel":
            return
        spec = importlib.util.spec_from_file_location("_spg_native_build", _BUILD)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        try:
            library = module.build()
        except (RuntimeError, OSError) as error:  # no compiler, a read-only or full disk
            print(f"spg: warning: native kernels not built, numpy used: {error}", file=sys.stderr)
            return
        relative = library.relative_to(Path(self.root)).as_posix()
        build_data["artifacts"].append(relative)
        build_data["pure_python"] = False
        build_data["infer_tag"] = True
