"""Errors that describe a user's bad input.

A :class:`InputError` names the file, the stream and the sample index, so the CLI
can print it as a single line and exit with status 2 instead of a traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: a file, stream or value that cannot be used as given."""

    def __init__(self, message: str, *, file: str | None = None,
                 stream: str | None = None, index: int | None = None) -> None:
        self.message = message
        self.file = None if file is None else str(file)
        self.stream = stream
        self.index = None if index is None else int(index)
        super().__init__(self.one_line())

    def one_line(self) -> str:
        """``FILE: stream S, index I: message`` with whatever parts are known."""
        where = []
        if self.stream is not None:
            where.append(f"stream {self.stream}")
        if self.index is not None:
            where.append(f"index {self.index}")
        prefix = f"{self.file}: " if self.file else ""
        location = (", ".join(where) + ": ") if where else ""
        return f"{prefix}{location}{self.message}".replace("\n", " ")

    def with_file(self, file: str) -> InputError:
        """The same error attributed to ``file`` where no file was named yet."""
        if self.file is None:
            return InputError(self.message, file=file, stream=self.stream, index=self.index)
        return self


def describe(exc: BaseException) -> str:
    """``TypeName: first line of the message`` (or just ``TypeName``): a foreign library's error in one line."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class DegenerateMotionError(InputError):
    """Calibration data that does not excite the unknowns; the message says what motion to add."""
