"""What every command line of the project shares: a user's mistake is one line on stderr and exit code 2
(`--debug` shows the traceback), Ctrl-C says where the work stopped and exits 130, and SIGTERM (what `timeout`,
Slurm and `docker stop` send) does the same as `terminated`, exit code 143.

SIGTERM raises `Terminated`, a `KeyboardInterrupt`, in the main thread, so every `except KeyboardInterrupt` and
`finally` cleans up for it as for Ctrl-C; a second SIGTERM during that cleanup is ignored.  Besides the user
errors proper (`USER_ERRORS`), running out of memory (XLA's or the host's, `rgbnir_jax.out_of_memory`) is one
line too: how much could not be allocated, and what to lower (`memory_hint`).
"""

from __future__ import annotations

import contextlib
import errno
import signal
import sys
import threading
import traceback
from typing import Callable, Iterator

from rgbnir_jax.out_of_memory import is_out_of_memory, out_of_memory_message

USER_ERRORS = (ValueError, KeyError, AttributeError, TypeError, OSError, ImportError, FloatingPointError)


def one_line(error: BaseException) -> str:
    """The error's message on one line (config_dict quotes its KeyErrors and adds newlines)."""
    text = str(error.args[0]) if isinstance(error, (KeyError, AttributeError)) and error.args else str(error)
    text = text.strip()
    while len(text) > 1 and text[0] == text[-1] and text[0] in "'\"":  # a quoted key, not a value's closing quote
        text = text[1:-1]
    return " ".join(text.replace("\\n", " ").replace("\\'", "'").split())


INTERRUPTED_EXIT = 130  # 128 + SIGINT, what a shell reports for Ctrl-C
TERMINATED_EXIT = 143  # 128 + SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived while `run_command` ran its body (a KeyboardInterrupt, so it is handled as Ctrl-C)."""


def stopped_how(stop: BaseException) -> str:
    """The word a command line says for a `KeyboardInterrupt`: 'terminated' for SIGTERM, else 'interrupted'."""
    return "terminated" if isinstance(stop, Terminated) else "interrupted"


@contextlib.contextmanager
def sigterm_raises_terminated(received: list[int]) -> Iterator[None]:
    """Inside the block, the first SIGTERM raises `Terminated` in the main thread and is appended to `received`;
    later ones are ignored, so the cleanup it starts runs to its end.  Outside the main thread nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if not received:
            received.append(signum)
            raise Terminated("SIGTERM")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def error_line(error: BaseException) -> str:
    """The one line a user error is reported as (a full disk says so first)."""
    line = one_line(error)
    if isinstance(error, OSError) and error.errno == errno.ENOSPC and "disk is full" not in line:
        return f"the disk is full: {line}; free some space and run the same command again"
    return line


def run_command(prog: str, body: Callable[[], int], *, debug: bool,
                interrupted: Callable[[], str] = lambda: "",
                memory_hint: Callable[[], str] = lambda: "use smaller inputs") -> int:
    """`body()`'s exit code; user errors and running out of memory as `prog: error: ...` (exit 2, `memory_hint()`
    saying what to lower), Ctrl-C as `prog: interrupted; <interrupted()>` (exit 130) and SIGTERM as `prog:
    terminated; ...` (exit 143), each one line of stderr.  A body that catches the interruption and returns 130
    keeps its own line (the exit code becomes 143 after a SIGTERM)."""
    received: list[int] = []
    try:
        with sigterm_raises_terminated(received):
            code = body()
    except KeyboardInterrupt as stop:
        where = interrupted()
        print(f"{prog}: {stopped_how(stop)}{'; ' + where if where else ''}", file=sys.stderr)
        return TERMINATED_EXIT if received else INTERRUPTED_EXIT
    except USER_ERRORS as error:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {error_line(error)}", file=sys.stderr)
        return 2
    except (RuntimeError, MemoryError) as error:
        if not is_out_of_memory(error):
            raise
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {out_of_memory_message(error, memory_hint())}", file=sys.stderr)
        return 2
    if not received:
        return code
    if code != INTERRUPTED_EXIT:  # the body stopped early on the SIGTERM and said nothing of it
        where = interrupted()
        print(f"{prog}: terminated{'; ' + where if where else ''}", file=sys.stderr)
    return TERMINATED_EXIT
