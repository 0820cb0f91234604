"""The Typer application that every ``spg`` command module registers on, and the registry that
loads a command module only when its command runs.

Command modules stay thin: they parse arguments, call one library or workflow function and render
the result (a readable report, or one JSON object with ``--json``). :data:`COMMANDS` names the
module of each command with its one-line help, so ``spg --help`` lists every command without
importing any of them, and ``spg CMD`` imports only ``CMD``'s module and builds only ``CMD``'s
Click command (:func:`_build`). A command module imports at its top only light modules (typer,
:mod:`spg.cli._options`, :mod:`spg.cli._render`, :mod:`spg.errors`, the enums and constants its
options name); rich tables and progress bars, NumPy, the workflow and everything heavy its work
needs (SQLAlchemy and Alembic through the records, OpenCV and SciPy through the images and the
room, matplotlib and Pillow for a plot, pydicom, FastAPI and uvicorn) are imported inside the
function that uses them, and only on the path that needs them (matplotlib only when a plot is
asked for). Type names for signatures come from ``TYPE_CHECKING`` imports. The help is Click's
plain layout (``rich_markup_mode=None``: Typer's rich help loads rich.markdown) and option values
are converted by :mod:`spg.cli._coerce` (Typer's own conversion loads pydantic). So
``spg CMD --help`` starts as fast as ``spg --help``; ``tests/cli/test_app.py`` fails when the help
of any command or subcommand loads one of them, rich or pydantic.
A new command is registered on :data:`app` in its module *and* listed in :data:`COMMANDS`
(``tests/cli/test_app.py`` checks that the two agree).
"""

from __future__ import annotations

import importlib
from typing import Annotated, Any

import typer
import typer.main
from typer import _click
from typer.core import TyperGroup

from spg.cli import _coerce
from spg.errors import InputError

__all__ = ["COMMANDS", "LazyCommandGroup", "app", "spg_version"]


def spg_version() -> str:
    """The installed version of SPG (distribution ``spg-positioning``)."""
    from importlib.metadata import PackageNotFoundError, version  # only for --version

    try:
        return version("spg-positioning")
    except PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
        return "unknown"


# Values are converted without pydantic where they are plain (``_coerce``): Typer's adapters
# would import it for the first option any command parses.
_coerce.install()

COMMANDS: dict[str, tuple[str, str]] = {
    "calibrate-room": (
        "spg.cli.workflow",
        "Calibrate every camera at its station (§8.1) and check the calibrations (§9.1).",
    ),
    "system-check": (
        "spg.cli.workflow",
        "Coordinate the chair targets at chair zero and compare with their survey (§8.3).",
    ),
    "position": (
        "spg.cli.position",
        "Identify the reference targets and align the patient with the beam (§8.4).",
    ),
    "monitor": (
        "spg.cli.monitor",
        "Monitor the patient with the beam on until the dose, Ctrl-C or a movement (§8.5).",
    ),
    "demo": (
        "spg.cli.demo",
        "Run the full simulated treatment: calibrate, check, position, monitor (chapter 8).",
    ),
    "console": ("spg.cli.console", "Serve the operator console in a browser (docs/CONSOLE.md)."),
    "users": ("spg.cli.console", "Console users (therapist, physicist, admin)."),
    "plan": (
        "spg.cli.plan",
        "Patient plans: import from the treatment planning system (DICOM RT).",
    ),
    "records": (
        "spg.cli.records",
        "List and show the recorded patients, plans, sessions (fractions) and monitoring.",
    ),
    "report": (
        "spg.cli.report",
        "Thesis-style reports and plots of the recorded calibrations, checks, positioning and "
        "monitoring.",
    ),
    "audit": (
        "spg.cli.audit",
        "The append-only, hash-chained audit log of the records database.",
    ),
    "qa": (
        "spg.cli.qa",
        "The QA programme: daily, monthly and annual tests, trends and reports (docs/QA.md).",
    ),
    "devices": ("spg.cli.devices", "The treatment room's devices."),
    "sim": ("spg.cli.devices", "Device simulators, each run as its own process."),
    "calibrate": (
        "spg.cli.calibrate",
        "Calibrate one camera by the DLT (Eq. 2.50-2.51); exit 1 when the result is rejected.",
    ),
    "intersect": (
        "spg.cli.core_commands",
        "Intersect targets seen by two or more calibrated cameras (§8.1.5, §8.3).",
    ),
    "transform": (
        "spg.cli.core_commands",
        "Fit new = t + s·R·old to common points (Eq. 8.1-8.2) and transform further points.",
    ),
    "align": (
        "spg.cli.core_commands",
        "Translations and rotations that put tumour and entry point on the beam (Eq. 8.3-8.8).",
    ),
    "detect": (
        "spg.cli.imaging",
        "Find and centre the targets on a grey image (thesis §4.2.3, §4.3.1).",
    ),
    "render": (
        "spg.cli.imaging",
        "Render a scene of circular retro-reflective targets through its camera.",
    ),
    "bundle": (
        "spg.cli.bundle",
        "Adjust a bundle of images with additional parameters (§2.2); exit 1 if not converged.",
    ),
    "survey": (
        "spg.cli.bundle",
        "Coordinate targets from theodolite angles by fictitious images (§6.2).",
    ),
}
"""Command name -> (module that registers it on :data:`app`, its one-line help)."""


class LazyCommandGroup(TyperGroup):
    """The root ``spg`` group: commands are listed from :data:`COMMANDS` and imported on use."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._listing = False

    def list_commands(self, ctx: Any) -> list[str]:
        """Every registered name, in :data:`COMMANDS` order, then any registered elsewhere."""
        return list(COMMANDS) + [name for name in self.commands if name not in COMMANDS]

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        """The command ``cmd_name``: a help-only stand-in while listing, else the real one."""
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        entry = COMMANDS.get(cmd_name)
        if entry is None:
            return None
        if self._listing:
            return typer.core.TyperCommand(cmd_name, help=entry[1], short_help=entry[1])
        return self._load(cmd_name, entry[0])

    def _load(self, cmd_name: str, module: str) -> Any:
        importlib.import_module(module)
        command = _build(cmd_name)
        if command is None:
            msg = f"{module} does not register the command {cmd_name!r} that spg.cli.app names"
            raise RuntimeError(msg)
        self.commands[cmd_name] = command
        return command

    def invoke(self, ctx: Any) -> Any:
        """Run the command; an option given too few numbers says so (``_options``)."""
        args = [*ctx._protected_args, *ctx.args]
        try:
            return super().invoke(ctx)
        except _click.exceptions.UsageError as error:
            from spg.cli._options import number_count_error

            message = number_count_error(self, ctx, args, error)
            if message is None:
                raise
            raise InputError(message) from None

    def format_help(self, ctx: Any, formatter: Any) -> None:
        """The root help, listing commands from the registry without importing them."""
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False


app = typer.Typer(
    name="spg",
    help="SPG: stereo-photogrammetric patient positioning and monitoring.",
    cls=LazyCommandGroup,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    # Click's plain help and usage errors: Typer's rich panels import rich.markdown (markdown-it,
    # pygments), longer than NumPy takes to import, for every --help and usage error.
    rich_markup_mode=None,
)


def _build(cmd_name: str) -> Any:
    """The Click command or group registered on :data:`app` as ``cmd_name``, or None.

    Only that command is built (as ``typer.main.get_command(app)`` would build it, with the root's
    settings): building every registered one costs a command's start the others' options.
    """
    for info in app.registered_commands:
        name = info.name or typer.main.get_command_name(getattr(info.callback, "__name__", ""))
        if name == cmd_name:
            return typer.main.get_command_from_info(
                info,
                pretty_exceptions_short=app.pretty_exceptions_short,
                rich_markup_mode=app.rich_markup_mode,
            )
    for group in app.registered_groups:
        if group.name == cmd_name:
            return typer.main.get_group_from_info(
                group,
                pretty_exceptions_short=app.pretty_exceptions_short,
                suggest_commands=app.suggest_commands,
                rich_markup_mode=app.rich_markup_mode,
            )
    return None


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"spg {spg_version()}")
        raise typer.Exit(0)


@app.callback()
def _main(
    _version: Annotated[
        bool,
        typer.Option(
            "--version",
            help="Print the version of SPG and exit.",
            callback=_print_version,
            is_eager=True,
        ),
    ] = False,
) -> None:
    """SPG: stereo-photogrammetric patient positioning and monitoring."""
