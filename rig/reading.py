"""Reading a user's or a session's text file, with every way it can fail in one line."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def read_text(path: Path, error: Callable[[str], Exception]) -> str:
    """The UTF-8 text of ``path``; ``error(message)`` for a missing file, a folder, bytes
    that are not UTF-8 (a damaged file, or not the one meant) or an unreadable file."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path} does not exist; check the path") from None
    except IsADirectoryError:
        raise error(f"{path} is a folder, not a file; check the path") from None
    except UnicodeDecodeError as decode_error:
        raise error(f"{path} is not UTF-8 text (byte {decode_error.start}); it is damaged or not the file meant") from None
    except OSError as os_error:
        raise error(f"{path} cannot be read ({os_error.strerror})") from None
