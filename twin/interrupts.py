"""Ctrl-C that cannot be lost. Python turns SIGINT into a KeyboardInterrupt at the next bytecode, but when the
signal lands while native code runs (SAPIEN's first render builds pipelines for seconds) the exception can be
raised and swallowed inside that library, and the run goes on as if nothing happened (seen: `twin train`
ignored a Ctrl-C 2 to 3 s after its start). The handler installed here also sets a flag that the long loops
check, so the interrupt always arrives."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Iterator
from typing import NoReturn

_requested = False


def _on_sigint(signum, frame) -> None:
    global _requested
    _requested = True
    raise KeyboardInterrupt


def install() -> None:
    """Routes SIGINT through the flag (the `twin` command does this first; a library may call it too)."""
    signal.signal(signal.SIGINT, _on_sigint)


def check() -> None:
    """Raises KeyboardInterrupt if Ctrl-C was pressed, even if the first one was swallowed."""
    if _requested:
        raise KeyboardInterrupt


def requested() -> bool:
    """Whether Ctrl-C was pressed (an exception a library made of it may be another type: ImportError)."""
    return _requested


def clear() -> None:
    """Forgets a handled interrupt (for a caller that goes on, such as a test)."""
    global _requested
    _requested = False


def leave(message: str) -> NoReturn:
    """Prints one line and exits 130 without running destructors: interrupted while SAPIEN was still starting,
    its half-built scene can segfault when the frames holding it are freed (seen 1 in 3 on a loaded 2-core CI).
    Every finally block has run by then and everything written is closed."""
    print(message, file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(130)


@contextlib.contextmanager
def leave_on_interrupt(program: str, hint: str) -> Iterator[None]:
    """Installs the handler; Ctrl-C or `kill -INT` in the block (a background worker's inherited, ignored SIGINT
    included) ends the program with '<program>: interrupted (...); <hint>' and exit 130. So does another
    exception raised once Ctrl-C was pressed: `import sapien` turns one into an ImportError."""
    install()
    try:
        yield
    except KeyboardInterrupt as e:
        leave(f"{program}: interrupted ({e or 'Ctrl-C'}); {hint}")
    except Exception:
        if requested():
            leave(f"{program}: interrupted (Ctrl-C); {hint}")
        raise
