"""Leave a daemon process without interpreter finalisation, once everything is closed.

Seen here about once in ten shutdowns: after every Zenoh session was closed and the final stats line was
printed, the process aborted with glibc's "FATAL: exception not rethrown". During finalisation CPython
ends threads that still try to take the GIL with pthread_exit; when such a thread sits inside Zenoh's
native code, the forced unwind meets Rust's catch_unwind and the process aborts (exit 134 instead of 0).
The daemons have nothing left to finalise at that point, so they flush their streams and _exit.
"""
from __future__ import annotations

import os
import sys


def hard_exit(code: int) -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 - a closed pipe must not change the exit code
            pass
    os._exit(int(code))
