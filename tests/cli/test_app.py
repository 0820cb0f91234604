"""The command registry: ``spg --help`` and ``import spg.cli`` load no command's libraries."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import pytest
import typer.main
from typer.testing import CliRunner

from spg.cli import app
from spg.cli.app import COMMANDS

HEAVY = (
    "matplotlib",
    "sqlalchemy",
    "alembic",
    "cv2",
    "pydicom",
    "fastapi",
    "uvicorn",
    "scipy",
    "PIL",
)
#: What Typer would load for a --help or an option's value: its pydantic adapters and its rich
#: help (``spg.cli._coerce``, ``rich_markup_mode=None``); no help and no ``import spg.cli`` may.
START_UP = ("pydantic", "rich")

# ``spg CMD --help`` and ``spg CMD SUB --help`` for every command and subcommand, in one fresh
# interpreter: heavy libraries never unload, so none in ``sys.modules`` after all of them means
# none loaded by any, and the first command that loads one is named with it.  A help that fails
# fails the probe.  One root group serves every help, as the lazy group loads and builds each
# command on first use (``main`` would rebuild the root, and with it every command loaded so far).
_HELP_PROBE = """
import contextlib, io, json, sys
import typer.main
from spg.cli import app
heavy = {heavy!r}
group = typer.main.get_command(app)
found, codes = {{}}, {{}}
for name in {names!r}:
    argvs = [[name, "--help"]]
    command = group.get_command(None, name)
    argvs += [[name, sub, "--help"] for sub in getattr(command, "commands", {{}})]
    for argv in argvs:
        with contextlib.redirect_stdout(io.StringIO()):
            try:
                group.main(argv, prog_name="spg")
            except SystemExit as end:
                codes[" ".join(argv)] = end.code
        new = [h for h in heavy if h in sys.modules and h not in found]
        found.update(dict.fromkeys(new, " ".join(argv)))
print(json.dumps({{"loaded": found, "codes": codes}}))
"""


def _help_probe(names: list[str]) -> dict[str, dict[str, object]]:
    probe = _HELP_PROBE.format(heavy=HEAVY + START_UP, names=names)
    out = subprocess.run(
        [sys.executable, "-c", probe], check=True, capture_output=True, text=True
    ).stdout
    result: dict[str, dict[str, object]] = json.loads(out.strip().splitlines()[-1])
    return result


def _loaded_after(code: str) -> list[str]:
    """The heavy libraries in ``sys.modules`` of a fresh interpreter after running ``code``."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", probe], check=True, capture_output=True, text=True
    ).stdout
    modules = set(json.loads(out.strip().splitlines()[-1]))
    return [name for name in HEAVY + START_UP if name in modules]


def test_import_spg_cli_loads_no_heavy_library() -> None:
    assert _loaded_after("import spg.cli") == []


def test_a_command_starts_without_pydantic_or_rich() -> None:
    # A real run converts its options directly (spg.cli._coerce) and, with --json, prints no rich.
    code = (
        "import contextlib, io\n"
        "from spg.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    code = main(['align', '--tumour', *'000', '--entry', *'009', '--json'])\n"
        "assert code == 0 and '\"translation\"' in out.getvalue(), out.getvalue()\n"
    )
    assert _loaded_after(code) == []


def test_root_help_lists_every_command_without_importing_them() -> None:
    code = (
        "import contextlib, io\n"
        "from spg.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    main(['--help'])\n"
        "assert 'system-check' in out.getvalue(), out.getvalue()\n"
    )
    assert _loaded_after(code) == []


def test_the_geometry_commands_load_no_heavy_library() -> None:
    # SciPy (the bundle's LAPACK calls) too loads only when a bundle is adjusted.
    assert _loaded_after("import spg.cli.core_commands, spg.cli.calibrate, spg.cli.bundle") == []


def test_every_commands_help_loads_no_heavy_library() -> None:
    # As a user's shell starts them: the command's module and its subcommands' help load
    # neither the records (SQLAlchemy, Alembic), the plots (matplotlib, Pillow), the images
    # (OpenCV, SciPy), DICOM nor the web console (FastAPI, uvicorn).
    result = _help_probe(list(COMMANDS))
    assert result["loaded"] == {}
    codes = result["codes"]
    assert set(codes) >= {f"{name} --help" for name in COMMANDS}
    assert codes["report monitoring --help"] == 0  # subcommands are probed too
    assert all(code == 0 for code in codes.values()), codes


def test_the_help_probe_names_the_command_that_loads_a_library() -> None:
    # The probe is not vacuous: a command whose help loaded a library would be named.  (A small
    # standard module stands in for a heavy one, so that the check costs little.)
    stand_in = "            'audit' in argv and __import__('wave')\n"
    probe = _HELP_PROBE.format(heavy=("wave",), names=["align", "audit"]).replace(
        "            try:", stand_in + "            try:", 1
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], check=True, capture_output=True, text=True
    ).stdout
    assert json.loads(out.strip().splitlines()[-1])["loaded"] == {"wave": "audit --help"}


def test_monitor_help_names_the_default_igtl_port() -> None:
    from spg.cli.monitor import IGTL_PORT
    from spg.devices.igtl import DEFAULT_PORT

    assert IGTL_PORT == DEFAULT_PORT


def test_qa_commands_are_one_per_frequency() -> None:
    from spg.cli.qa import FREQUENCIES
    from spg.workflow.qa.types import Frequency

    assert FREQUENCIES == tuple(f.value for f in Frequency)


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_registry_names_the_module_and_help_of_each_command(name: str) -> None:
    module, help_line = COMMANDS[name]
    importlib.import_module(module)
    built = typer.main.get_command(app)
    assert isinstance(built, typer.core.TyperGroup)
    command = built.commands[name]
    assert (command.help or "").strip().splitlines()[0] == help_line


def test_every_registered_command_is_in_the_registry() -> None:
    for module, _ in COMMANDS.values():
        importlib.import_module(module)
    built = typer.main.get_command(app)
    assert isinstance(built, typer.core.TyperGroup)
    assert set(built.commands) == set(COMMANDS)


def test_a_command_runs_through_the_lazy_group() -> None:
    result = CliRunner().invoke(app, ["align", "--help"])
    assert result.exit_code == 0, result.output
    assert "tumour" in result.output


def test_an_unknown_command_is_a_usage_error() -> None:
    result = CliRunner().invoke(app, ["no-such-command"])
    assert result.exit_code == 2
    assert "no-such-command" in result.output
