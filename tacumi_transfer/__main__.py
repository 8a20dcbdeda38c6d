"""``python -m tacumi_transfer``: the console script's :func:`~tacumi_transfer.cli.entry`, run as a module.

An interrupted run leaves here with ``os._exit`` after the interpreter's exit handlers. CPython (3.11-3.13
measured) ends a ``-m`` run by killing itself with SIGINT, whatever ``sys.exit`` asked, once any ``exec`` or
``eval`` of a string was left by a ``KeyboardInterrupt``, even one caught and handled, and no later one ran:
``run_eval_code_obj`` sets ``_Py_UnhandledKeyboardInterrupt``. namedtuple and dataclass creation exec strings,
so a Ctrl-C landing in one during a lazy import (pyarrow's, in CI) turned our exit 130 into -2 (SIGINT). The
console script runs as a file, which exits as asked.
"""

import atexit
import contextlib
import os
import sys

from .cli import entry

try:
    entry()
except SystemExit as exc:
    code = exc.code
    if isinstance(code, int) and code > 128:  # 130 (SIGINT), 128 + SIGTERM or SIGHUP: interrupted
        atexit._run_exitfuncs()  # what Py_Finalize would run: multiprocessing's and logging's clean-up, ...
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):  # a closed pipe changes nothing now
                stream.flush()
        os._exit(code)
    raise
