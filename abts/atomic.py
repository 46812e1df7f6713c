"""Writes that a kill or a full disk never leaves half done: a temporary file beside the target, then a rename.

``os.replace`` is atomic on POSIX and Windows when both paths are on one file system,
which a file beside its target always is.
"""

from __future__ import annotations

import io
import os
from pathlib import Path


def _temporary(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp")


def _replace(path: str | Path, write) -> None:
    """``write(handle)`` into the temporary file, then rename it over ``path``.  If the write fails (a full disk,
    an interrupt) the temporary file is removed and ``path`` keeps what it held."""
    path = Path(path)
    tmp = _temporary(path)
    try:
        with open(tmp, "wb") as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, OSError) and err.filename in (None, str(tmp)):  # name the file the user knows
            raise OSError(err.errno, err.strerror, str(path)) from None
        raise


def write_bytes(path: str | Path, data: bytes) -> None:
    _replace(path, lambda handle: handle.write(data))


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def write_lines(path: str | Path, lines) -> None:
    """The strings ``lines`` yields, written as UTF-8 one after another (no whole text in memory)."""
    _replace(path, lambda handle: handle.writelines(line.encode("utf-8") for line in lines))


class _KeepsWriteError:
    """A file whose failed write is kept: ``torch.save`` turns it into an unrelated ``RuntimeError``."""

    def __init__(self, handle):
        self.handle, self.error = handle, None

    def write(self, data) -> int:
        try:
            return self.handle.write(data)
        except OSError as err:
            self.error = err
            raise

    def flush(self) -> None:
        self.handle.flush()


def torch_save(obj, path: str | Path) -> None:
    """``torch.save`` serialised straight into the temporary file (no in-memory copy: a training checkpoint is
    15–35 MB, and the copy cost a quarter of each write), then renamed.  A failed write raises its ``OSError``."""
    import torch

    def write(handle) -> None:
        kept = _KeepsWriteError(handle)
        try:
            torch.save(obj, kept)
        except RuntimeError:
            if kept.error is not None:
                raise kept.error from None
            raise

    _replace(path, write)


def save_figure(fig, path: str | Path, dpi: int = 110) -> None:
    """Save a matplotlib figure as PNG and close it."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    plt.close(fig)
    write_bytes(path, buffer.getvalue())
