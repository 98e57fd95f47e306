"""What every stage CLI shares: error handling, common options, logging of progress."""

from __future__ import annotations

import functools
import sys
from typing import Callable

import click

from .errors import RegrindError


def run_cli(fn: Callable) -> Callable:
    """Wrap a click command body: a RegrindError becomes one line on stderr and exit code 2,
    so Make sees the failure and the user sees what to fix."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except RegrindError as e:
            click.echo(f"error: {e}", err=True)
            sys.exit(2)
        except OSError as e:  # a file the checks could not foresee (permissions, a full disk)
            if e.filename is None:
                raise
            click.echo(f"error: {e.filename}: {e.strerror or e}", err=True)
            sys.exit(2)

    return wrapper


_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())


class _UsageLine(click.ClickException):
    """A click usage error (bad option value, missing argument) as the one ``error:`` line that
    every other bad input gets, instead of click's usage block."""

    exit_code = 2

    def show(self, file=None) -> None:
        click.echo(f"error: {self.format_message()} (see --help)", err=True)


def _one_line(call: Callable, *args):
    """``call(*args)`` with a click usage error turned into a `_UsageLine` (no-args help stays)."""
    try:
        return call(*args)
    except click.UsageError as e:
        if isinstance(e, _NO_ARGS_IS_HELP):
            raise
        raise _UsageLine(e.format_message()) from None


class Command(click.Command):
    """click.Command whose usage errors are one line (``@click.command(cls=Command)``)."""

    def parse_args(self, ctx, args):
        return _one_line(super().parse_args, ctx, args)


class Group(click.Group):
    """click.Group whose subcommands are `Command`s (``@click.group(cls=Group)``) and whose own
    usage errors (an unknown subcommand, a bad group option) are one line too."""

    command_class = Command

    def parse_args(self, ctx, args):
        return _one_line(super().parse_args, ctx, args)

    def resolve_command(self, ctx, args):
        return _one_line(super().resolve_command, ctx, args)


class FiniteFloat(click.FloatRange):
    """A float option that must be finite and (optionally) in a range: click's FloatRange lets NaN
    through every bound (NaN compares false), and inf through an open top."""

    name = "finite float"

    def convert(self, value, param, ctx):
        import math

        v = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(v):
            self.fail(f"{v} is not a finite number.", param, ctx)
        return super().convert(v, param, ctx)


force_option = click.option("--force", is_flag=True, help="Overwrite an existing output.")
seed_option = click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")


def progress(iterable, total: int | None = None, desc: str = "", disable: bool | None = None):
    """A progress bar on stderr for long loops (hidden when stderr is not a terminal)."""
    from tqdm.auto import tqdm

    if disable is None:
        disable = not sys.stderr.isatty()
    return tqdm(iterable, total=total, desc=desc, disable=disable, leave=False)


def scene_for_reference(reference, scene=None):
    """The scene MJCF a stage uses with a reference: ``scene`` if given (it must be a file), else
    ``scene.xml`` beside the reference if there is one, else None (the stage builds the pair's)."""
    from pathlib import Path

    if scene is None:
        beside = Path(reference).parent / "scene.xml"
        return beside if beside.is_file() else None
    if not Path(scene).is_file():
        from .errors import InputError

        raise InputError(scene, None, "does not exist or is not a file (a scene MJCF .xml)")
    return Path(scene)
