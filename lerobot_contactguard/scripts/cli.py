"""The one way every console command ends on bad input or Ctrl-C.

    @cli_main("contactguard-fit")
    def main(argv: list[str] | None = None) -> None:
        cfg = draccus.parse(FitConfig, args=argv)
        ...

Bad input (a draccus parsing error, or a ValueError / KeyError / FileNotFoundError / FileExistsError /
NotADirectoryError raised by the package) prints one line ``<command>: error: <message>`` on stderr and exits
with code 2; Ctrl-C or SIGTERM (a KeyboardInterrupt, or an error raised ``from`` one, such as the simulator's
GenerationInterrupted) prints ``<command>: interrupted: <message>`` and exits with code 130 (a command that
catches the interrupt to say what it left behind raises a KeyboardInterrupt with that message). Anything else is
a bug and keeps its traceback. The decorated entry point carries its command's name as ``cli_prog``.

Each call also sends INFO logging to the stderr the command runs with (``log_format``), replacing the handlers an
import or an earlier command in the same process left: ``logging.basicConfig`` alone keeps the first one, whose
stream may be gone (a second command's log lines then end as "--- Logging error ---" tracebacks).
"""

from __future__ import annotations

import functools
import logging
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from draccus.utils import ParsingError

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
BAD_INPUT_ERRORS: tuple[type[BaseException], ...] = (
    ParsingError,
    ValueError,
    KeyError,
    FileNotFoundError,
    FileExistsError,
    NotADirectoryError,
)
"""What a user's wrong flag, file or folder raises in this package."""
LOG_FORMAT = "%(name)s: %(message)s"
"""The log line of most commands; long-running ones add the time and level."""
TIMED_LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
"""The log line of commands that run for many minutes (contactguard-sim, contactguard-demo)."""
USER_INTERRUPT = "stopped by the user (Ctrl-C)"
"""The message of an interrupt that has none of its own (Ctrl-C)."""

F = TypeVar("F", bound=Callable[..., Any])


def error_message(err: BaseException) -> str:
    """The message a user should read: the cause of draccus's "Couldn't instantiate class ..." wrapper (our
    configs' ``__post_init__`` errors), a KeyError's text without repr quotes, the error itself otherwise."""
    while isinstance(err, ParsingError) and str(err).startswith("Couldn't instantiate") and err.__cause__:
        err = err.__cause__
    if isinstance(err, KeyError) and len(err.args) == 1 and isinstance(err.args[0], str):
        return err.args[0]
    return str(err) or type(err).__name__


def _interrupted(err: BaseException) -> bool:
    return isinstance(err, KeyboardInterrupt) or isinstance(err.__cause__, KeyboardInterrupt)


def _sigterm_to_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def configure_logging(log_format: str = LOG_FORMAT) -> None:
    """INFO logging of every logger to the current ``sys.stderr`` in ``log_format``, replacing the root
    logger's handlers (imports such as lerobot's set their own, at WARNING)."""
    logging.basicConfig(level=logging.INFO, format=log_format, stream=sys.stderr, force=True)


def cli_main(
    prog: str, errors: tuple[type[BaseException], ...] = (), log_format: str = LOG_FORMAT
) -> Callable[[F], F]:
    """Decorates a console entry point: bad input -> one stderr line and exit 2, Ctrl-C -> exit 130; the
    entry point's ``cli_prog`` is ``prog``; logging configured by ``configure_logging(log_format)`` first.

    ``errors``: more exception types that mean bad input for this command (e.g. a failed pipeline step).
    SIGTERM is turned into KeyboardInterrupt while the command runs (as Ctrl-C), unless the command installed
    its own handler."""
    caught = BAD_INPUT_ERRORS + tuple(errors)

    def decorate(main: F) -> F:
        @functools.wraps(main)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            previous = signal.getsignal(signal.SIGTERM)
            own_handler = (
                previous in (signal.SIG_DFL, None) and threading.current_thread() is threading.main_thread()
            )
            if own_handler:
                signal.signal(signal.SIGTERM, _sigterm_to_interrupt)
            configure_logging(log_format)
            try:
                return main(*args, **kwargs)
            except BaseException as err:
                if isinstance(err, SystemExit):
                    raise
                if _interrupted(err):
                    detail = str(err) or USER_INTERRUPT
                    print(f"{prog}: interrupted: {detail}", file=sys.stderr, flush=True)
                    raise SystemExit(EXIT_INTERRUPTED) from None
                if isinstance(err, caught):
                    print(f"{prog}: error: {error_message(err)}", file=sys.stderr, flush=True)
                    raise SystemExit(EXIT_BAD_INPUT) from None
                raise
            finally:
                if own_handler:
                    signal.signal(signal.SIGTERM, signal.SIG_DFL)

        wrapper.cli_prog = prog  # type: ignore[attr-defined]
        return wrapper  # type: ignore[return-value]

    return decorate
