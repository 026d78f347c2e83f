"""The one convention of the toolkit's three commands (``pixnav-gen``, ``pixnav-train``,
``pixnav-bench``): how a command ends, where it writes, and how it prints JSON.

Exit status (``run_command``):

====  =====================================================================================
0     done
1     a failure: the toolkit's own error (``pixnav_core.errors.PixNavError`` but not a
      ``UsageError``: a ``FileError`` or ``DataError`` of any package, e.g. ``ShardError``,
      ``TrainError``, ``ResultError``) or an ``OSError`` (full disk, permission denied, a path
      through a file); one line on stderr, ``PROG: error: MESSAGE``
2     a usage error: argparse's own (argparse prints the usage and one ``PROG: error:`` line
      and exits 2 itself) or an impossible setting (a ``UsageError``: ``ConfigError``,
      ``BenchConfigError``, ...); one line, ``PROG: error: MESSAGE``
130   Ctrl-C (SIGINT): one line, ``PROG: interrupted`` and what is kept / how to continue
143   SIGTERM (a cluster scheduler's stop): handled as Ctrl-C is (``pixnav_core.interrupts``);
      one line, ``PROG: interrupted by SIGTERM`` and what is kept / how to continue
1     stdout closed by its reader (``pixnav-gen info DIR | head``): quietly, no traceback
====  =====================================================================================

Streams: a command's result (tables, reports, summaries, verdicts, and JSON with ``--json``)
goes to stdout; progress bars, notes of the files written, warnings and errors go to stderr.

JSON (``print_json``, ``to_json``): keys sorted, indent 1, and never a bare ``NaN`` or
``Infinity`` (not JSON; ``json.loads`` elsewhere rejects them): a non-finite float is written
as ``null``, the toolkit's "not defined" (a metric without episodes is ``None`` already).
Known non-JSON types are converted explicitly (numpy and torch arrays and scalars, paths,
enums, dataclasses, sets as sorted lists); any other object is a ``TypeError`` naming its type,
never a silent ``str()``.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
import signal
import sys
from collections.abc import Callable
from pathlib import PurePath

from .errors import PixNavError, UsageError
from .interrupts import EXIT_TERMINATED, sigterm_as_interrupt, signal_of

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def run_command(prog: str, command: Callable[[], int], *,
                interrupted: str | Callable[[], str] = "interrupted") -> int:
    """Run ``command()`` (parse the arguments and dispatch) and map how it ends to the exit
    status above; returns the status. ``interrupted`` is the text after ``PROG: `` on Ctrl-C (a
    callable is asked then, so it can name the run it stopped); SIGTERM ends the command the same
    way (``interrupts``), with exit 143. argparse's ``SystemExit`` passes through untouched."""
    try:
        with sigterm_as_interrupt():
            return command()
    except BrokenPipeError:
        return quiet_broken_pipe()
    except UsageError as exc:
        error_line(prog, str(exc))
        return EXIT_USAGE
    except PixNavError as exc:
        error_line(prog, str(exc))
        return EXIT_FAILURE
    except OSError as exc:
        error_line(prog, os_error_message(exc))
        return EXIT_FAILURE
    except KeyboardInterrupt as exc:
        text = interrupted() if callable(interrupted) else interrupted
        sigterm = signal_of(exc) == signal.SIGTERM
        if sigterm:
            text = text.replace("interrupted", "interrupted by SIGTERM", 1)
        print(f"{prog}: {text}", file=sys.stderr, flush=True)
        return EXIT_TERMINATED if sigterm else EXIT_INTERRUPTED


def error_line(prog: str, message: str) -> None:
    """``PROG: error: MESSAGE`` on stderr, as one line whatever the message holds."""
    if "\n" in message or "\r" in message:
        message = " ".join(message.split())
    print(f"{prog}: error: {message}", file=sys.stderr, flush=True)


def os_error_message(exc: OSError) -> str:
    """An ``OSError`` as ``PATH: reason`` (``out/sub: Not a directory``), or its text when it names no path."""
    if exc.strerror is None:
        return str(exc) or type(exc).__name__
    if exc.filename is None:
        return exc.strerror
    where = os.fsdecode(exc.filename) if isinstance(exc.filename, (str, bytes)) else str(exc.filename)
    if exc.filename2 is not None:
        where += f" -> {os.fsdecode(exc.filename2)}"
    return f"{where}: {exc.strerror}"


def quiet_broken_pipe() -> int:
    """After stdout's reader went away (``pixnav-gen info DIR | head``): no traceback, and no
    second error when Python flushes stdout at exit. Returns the exit code, 1."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return EXIT_FAILURE


# ---------------------------------------------------------------------------- JSON


def jsonable(obj):
    """``obj`` with only JSON's types left: non-finite floats as None, arrays and scalars of numpy
    and torch as lists and numbers, paths as strings, enums as their values, dataclasses as
    dicts, tuples as lists, sets as sorted lists. TypeError for anything else."""
    if obj is None or isinstance(obj, (str, bool, int)):  # str and int enums too: JSON writes their value
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, enum.Enum):
        return jsonable(obj.value)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if type(obj).__module__.split(".")[0] in ("numpy", "torch") and hasattr(obj, "tolist"):
        return jsonable(obj.tolist())
    if isinstance(obj, (set, frozenset)):
        return sorted(jsonable(v) for v in obj)
    raise TypeError(f"no JSON form for a {type(obj).__module__}.{type(obj).__qualname__}: convert it to a dict, "
                    f"list, str or number before printing")


def to_json(obj, indent: int | None = 1) -> str:
    """The toolkit's JSON text of ``obj``: keys sorted, no NaN (see ``jsonable``)."""
    return json.dumps(jsonable(obj), indent=indent, sort_keys=True, allow_nan=False)


def print_json(obj, file=None) -> None:
    """``to_json(obj)`` and a newline on stdout (or ``file``): the form behind every ``--json``."""
    print(to_json(obj), file=sys.stdout if file is None else file)


def run_subcommands(prog: str, build_parser: Callable, commands: dict[str, Callable], argv: list[str] | None,
                    notes: dict[str, str] | None = None) -> int:
    """``run_command`` for a command of subcommands: parse ``argv`` with ``build_parser()`` and run
    ``commands[args.command](args)``; on Ctrl-C or SIGTERM the text is ``notes[command]`` (what the
    stopped subcommand kept), else "interrupted"."""
    ran: dict[str, str] = {}

    def dispatch() -> int:
        args = build_parser().parse_args(argv)
        ran["command"] = args.command
        return commands[args.command](args)

    return run_command(prog, dispatch, interrupted=lambda: (notes or {}).get(ran.get("command"), "interrupted"))

