"""The ``splitsearch`` command line: a thin layer over :mod:`splitsearch.study` (commands in
:mod:`~splitsearch.cli.screening` and :mod:`~splitsearch.cli.benchmarks`, the app and shared options in
:mod:`~splitsearch.cli.app`).

Only this package prints and sets exit codes: 0 on success, 2 on bad input (one line on stderr,
no traceback), 3 when ``ddp --from-screen`` benchmarked nothing (no survivor or none feasible),
1 on an unexpected internal error.
"""

from __future__ import annotations

import sys

import typer

from splitsearch.cli import screening  # noqa: F401, I001  (the commands register on the app, in this order)
from splitsearch.cli import benchmarks  # noqa: F401
from splitsearch.cli import estimate  # noqa: F401
from splitsearch.cli.app import app
from splitsearch.errors import SplitsearchError, WorkerDiedError

__all__ = ["app", "main"]


def main(argv: list[str] | None = None) -> int:
    """Console entry point (the console script passes the returned code to ``sys.exit``).

    Bad input becomes one line on stderr and exit code 2.
    """
    try:
        result = app(args=argv, prog_name="splitsearch", standalone_mode=False)
    except WorkerDiedError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 1
    except SplitsearchError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    except (typer.Exit, typer.Abort) as exc:
        return getattr(exc, "exit_code", 130)
    except MemoryError as exc:  # past the memory guard (a raised --memory-limit): still one line
        typer.echo(f"error: out of memory: {exc or 'allocation failed'}; use coarser grids (this allocation was not foreseen by the memory guard)", err=True)
        return 2
    except Exception as exc:
        # Usage errors (unknown option, bad value) come from typer's bundled click: duck-typed
        # so this works whichever click typer ships.
        if getattr(exc, "exit_code", None) == 2 and hasattr(exc, "format_message"):
            if not exc.format_message():  # no arguments at all: help was printed
                return 2
            ctx = getattr(exc, "ctx", None)
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            typer.echo(f"error: {exc.format_message().replace('Value error, ', '')}{hint}", err=True)
            return 2
        if type(exc).__name__ == "Exit":
            return int(getattr(exc, "exit_code", 0))
        if type(exc).__name__ == "Abort":
            typer.echo("aborted", err=True)
            return 130
        raise
    return result if isinstance(result, int) else 0


if __name__ == "__main__":
    sys.exit(main())
