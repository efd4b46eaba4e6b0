"""What every command line of the project shares: a user's mistake is one line on stderr and exit code 2
(`--debug` shows the traceback), Ctrl-C says where the work stopped and exits 130.

Besides the user errors proper (`USER_ERRORS`: bad arguments, unreadable files, a full disk, a folder another
process writes into, a non-finite training loss), running out of memory (XLA's `RESOURCE_EXHAUSTED`, or a
host `MemoryError`) is one line too: how much could not be allocated, and what to lower (`memory_hint`).
"""

from __future__ import annotations

import errno
import re
import sys
import traceback
from typing import Callable

USER_ERRORS = (ValueError, KeyError, AttributeError, TypeError, OSError, ImportError, FloatingPointError)


def one_line(error: BaseException) -> str:
    """The error's message on one line (config_dict quotes its KeyErrors and adds newlines)."""
    text = str(error.args[0]) if isinstance(error, (KeyError, AttributeError)) and error.args else str(error)
    text = text.strip()
    while len(text) > 1 and text[0] == text[-1] and text[0] in "'\"":  # a quoted key, not a value's closing quote
        text = text[1:-1]
    return " ".join(text.replace("\\n", " ").replace("\\'", "'").split())


def is_out_of_memory(error: BaseException) -> bool:
    """XLA's RESOURCE_EXHAUSTED (a `JaxRuntimeError`, a RuntimeError) or a host `MemoryError`."""
    return isinstance(error, MemoryError) or "RESOURCE_EXHAUSTED" in str(error)


def out_of_memory_message(error: BaseException, hint: str = "") -> str:
    """'out of memory (could not allocate 3.2 GB); <hint>' from XLA's or numpy's message."""
    found = re.search(r"allocate (\d+)(?:\s*bytes|B)?", str(error))
    size = f"could not allocate {int(found.group(1)) / 1e9:.2f} GB" if found else "an allocation failed"
    return f"out of memory ({size}){'; ' + hint if hint else ''}"


def error_line(error: BaseException) -> str:
    """The one line a user error is reported as (a full disk says so first)."""
    line = one_line(error)
    if isinstance(error, OSError) and error.errno == errno.ENOSPC and "disk is full" not in line:
        return f"the disk is full: {line}; free some space and run the same command again"
    return line


def run_command(prog: str, body: Callable[[], int], *, debug: bool,
                interrupted: Callable[[], str] = lambda: "",
                memory_hint: Callable[[], str] = lambda: "use smaller inputs") -> int:
    """`body()`'s exit code; user errors and running out of memory as `prog: error: ...` (exit 2), Ctrl-C
    as `prog: interrupted ...` (exit 130), each on one line of stderr.  `memory_hint()` says what to lower."""
    try:
        return body()
    except KeyboardInterrupt:
        where = interrupted()
        print(f"{prog}: interrupted{'; ' + where if where else ''}", file=sys.stderr)
        return 130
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
