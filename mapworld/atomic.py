"""Files written whole or not at all: each write goes to a hidden temporary file beside its target,
which is renamed over the target once complete (``os.replace``, atomic within a file system) and
removed if writing fails, so a reader or a crash never sees half a file."""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import IO, Any


def temporary_beside(path: Path) -> Path:
    """A name in ``path``'s folder that no other process or thread writing ``path`` picks."""
    return path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")


@contextmanager
def atomic_open(path: str | Path, mode: str = "wb", **open_kwargs) -> Iterator[IO]:
    """``open(path, mode)`` whose content appears at ``path`` only when the block ends without error
    (the folder is created; the file gets the umask's permissions, as ``open`` gives)."""
    if not mode.startswith("w"):
        raise ValueError(f"atomic_open: mode {mode!r} must write ('w', 'wb')")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_beside(path)
    try:
        with open(tmp, mode, **open_kwargs) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_atomic(path: str | Path, data: bytes | str) -> Path:
    """``data`` (bytes, or text written as UTF-8) at ``path``, whole or not at all."""
    binary = isinstance(data, bytes)
    with atomic_open(path, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8"})) as f:
        f.write(data)
    return Path(path)


def write_json(path: str | Path, value: Any, **dump_kwargs) -> Path:
    """``value`` as JSON at ``path``, whole or not at all (``dump_kwargs`` go to ``json.dumps``)."""
    return write_atomic(path, json.dumps(value, **dump_kwargs))


def copy_atomic(source: str | Path, path: str | Path) -> Path:
    """A copy of the file ``source`` at ``path``, whole or not at all."""
    import shutil

    with open(source, "rb") as src, atomic_open(path, "wb") as dst:
        shutil.copyfileobj(src, dst)
    return Path(path)
