"""The ``monoobs`` command line: one entry point, one module per command group.

Each module in :data:`COMMAND_MODULES` defines ``register(subparsers)``, which adds its
sub-command(s) with ``set_defaults(func=...)``.  A command returns an exit code (or ``None``
for 0).  Failures are printed by ``main`` as one line on stderr, with the exit code of their
kind (:data:`EXIT_CODES`): a usage error (argparse, :class:`CLIError`, a ``ValueError`` from a
library check of an argument) exits 2; a runtime failure (``VideoError``, ``ModelError``,
``DatasetError``, ``OSError``: a file that cannot be read, decoded or written) exits 1.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

from monoobs import __version__

#: the library's command modules, each with ``register(subparsers)``
COMMAND_MODULES = (
    "monoobs.cli.features",
    "monoobs.cli.synth",
    "monoobs.cli.demo",
    "monoobs.cli.models",
    "monoobs.cli.agreement",
)

#: entry-point group of further command groups (each a ``register(subparsers)``), e.g. the web
#: app's ``serve``, ``db``, ``user``, ``token``, ``project`` (``app = "app.cli:register"``)
COMMANDS_GROUP = "monoobs.commands"


class CLIError(Exception):
    """A usage error (a bad argument): printed as ``monoobs: error: <message>``, exit code 2."""

    exit_code = 2


class CLIRuntimeError(CLIError):
    """A runtime failure a command words itself (e.g. an output that fails half-way): printed
    like :class:`CLIError`, exit code 1."""

    exit_code = 1


#: the exit codes of ``monoobs``, shown at the end of the top-level ``--help``
EXIT_CODES = """exit codes:
  0    success
  1    runtime failure: a video, image, labelled set or model file that cannot be read or
       used, or an output that cannot be written
  2    usage error: a bad command, option or argument value
  130  interrupted (Ctrl-C); 143 terminated (SIGTERM); partial output is removed"""


def build_parser() -> argparse.ArgumentParser:
    """The ``monoobs`` parser: the library's :data:`COMMAND_MODULES`, then every
    ``register`` of the :data:`COMMANDS_GROUP` entry points (sorted by name).

    A module or entry point that fails to import raises: a broken install fails loudly rather
    than silently missing commands.
    """
    from importlib.metadata import entry_points

    parser = argparse.ArgumentParser(
        prog="monoobs",
        description="Label, learn and review obstacles in indoor monocular video.",
    )
    parser.add_argument("--version", action="version", version=f"monoobs {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    for ep in sorted(entry_points(group=COMMANDS_GROUP), key=lambda e: e.name):
        ep.load()(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code."""
    parser = build_parser()
    parser.epilog = EXIT_CODES
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from monoobs.heap import keep_freed_memory

    keep_freed_memory()  # frame-sized temporaries reused from the heap, not faulted in anew
    previous = _terminate_like_interrupt(args.func)
    try:
        rc = args.func(args)
    except Terminated:
        print("monoobs: terminated", file=sys.stderr)
        return 143
    except CLIError as exc:
        _print_error(exc)
        return exc.exit_code
    except Exception as exc:
        if isinstance(exc, _runtime_errors()):  # runtime: before ValueError (VideoError is one)
            _print_error(exc)
            return 1
        if isinstance(exc, ValueError):
            _print_error(exc)
            return 2
        raise
    except KeyboardInterrupt:
        print("monoobs: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return int(rc or 0)


#: the library's runtime failures, by module: a command that never imported a module cannot
#: have raised its error, so ``main`` looks them up only in ``sys.modules`` (importing
#: ``monoobs.classify`` would cost every command scikit-learn's import, ~2.7 s)
_RUNTIME_ERRORS = (("monoobs.video", "VideoError"), ("monoobs.classify.modelfile", "ModelError"),
                   ("monoobs.dataset", "DatasetError"))


def _runtime_errors() -> tuple[type[BaseException], ...]:
    """``OSError`` and the runtime error classes of the library modules loaded so far."""
    kinds: list[type[BaseException]] = [OSError]
    for module, name in _RUNTIME_ERRORS:
        loaded = sys.modules.get(module)
        if loaded is not None:
            kinds.append(getattr(loaded, name))
    return tuple(kinds)


def _print_error(exc: BaseException) -> None:
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    print(f"monoobs: error: {msg}", file=sys.stderr)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so every command's clean-up (temporary files, partial
    output folders) runs; the process exits with 143."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


def _terminate_like_interrupt(func: object) -> Any:
    """Install the SIGTERM handler for a command (not for ``serve``: uvicorn handles its own
    signals); returns the previous handler, or ``None`` if none was installed (not the main
    thread)."""
    if getattr(func, "__name__", "") == "run_serve" or \
            threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
