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

    return wrapper


force_option = click.option("--force", is_flag=True, help="Overwrite an existing output.")
seed_option = click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")


def progress(iterable, total: int | None = None, desc: str = "", disable: bool | None = None):
    """A progress bar on stderr for long loops (hidden when stderr is not a terminal)."""
    from tqdm.auto import tqdm

    if disable is None:
        disable = not sys.stderr.isatty()
    return tqdm(iterable, total=total, desc=desc, disable=disable, leave=False)
