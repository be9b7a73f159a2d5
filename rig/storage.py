"""The one atomic writer: every file the project writes goes through here.

A file is written under a temporary name in its own directory, fsynced, renamed over the
target and the directory fsynced, so a reader sees the old file or the new one, never half
of either, and a power cut leaves no partial file. The temporary file is created with mode
0666 less the user's umask, like any file ``open()`` makes, so colleagues and other programs
(a ROS node reading ``camera.yaml``) can read what the rig wrote.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pydantic import BaseModel


def _fsync_directory(directory: Path) -> None:
    handle = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(handle)
    finally:
        os.close(handle)


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    handle = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
        _fsync_directory(path.parent)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    write_bytes_atomic(path, text.encode())


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> None:
    write_text_atomic(path, json.dumps(data, indent=2) + "\n")


def write_model_atomic(path: str | os.PathLike[str], model: BaseModel) -> None:
    """A pydantic model as indented JSON (what every record and the world file are)."""
    write_text_atomic(path, model.model_dump_json(indent=2) + "\n")


def write_png_atomic(path: str | os.PathLike[str], image: np.ndarray) -> str:
    """Lossless PNG (16-bit stays 16-bit); returns the sha256 of the file's bytes."""
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {Path(path).name} as PNG")
    data = encoded.tobytes()
    write_bytes_atomic(path, data)
    return hashlib.sha256(data).hexdigest()


def write_file_storage_atomic(path: str | os.PathLike[str], entries: dict[str, Any]) -> None:
    """``entries`` (ints, floats, arrays) as OpenCV FileStorage YAML, the format OpenCV and
    ROS camera tools read; built in memory so only the atomic writer touches the disk."""
    storage = cv2.FileStorage(".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    for name, value in entries.items():
        storage.write(name, value)
    write_text_atomic(path, storage.releaseAndGetString())


def append_line_durably(path: str | os.PathLike[str], line: str) -> None:
    """Append one line and fsync before returning: once this returns the line survives."""
    with open(path, "a") as stream:
        stream.write(line.rstrip("\n") + "\n")
        stream.flush()
        os.fsync(stream.fileno())


def sha256_of(path: str | os.PathLike[str]) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def leftover_temporaries(directory: Path) -> list[Path]:
    """Temporary files an interrupted write left behind (never the target files)."""
    return list(directory.rglob(".*.tmp"))
