"""Writes that a kill never leaves half done: a temporary file beside the target, then a rename.

``os.replace`` is atomic on POSIX and Windows when both paths are on one file system,
which a file beside its target always is.
"""

from __future__ import annotations

import io
import os
from pathlib import Path


def _temporary(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp")


def write_bytes(path: str | Path, data: bytes) -> None:
    path = Path(path)
    tmp = _temporary(path)
    with open(tmp, "wb") as handle:
        handle.write(data)
    os.replace(tmp, path)


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def torch_save(obj, path: str | Path) -> None:
    """``torch.save`` serialised straight into the temporary file (no in-memory copy: a training checkpoint is
    15–35 MB, and the copy cost a quarter of each write), then renamed."""
    import torch

    path = Path(path)
    tmp = _temporary(path)
    with open(tmp, "wb") as handle:
        torch.save(obj, handle)
    os.replace(tmp, path)


def save_figure(fig, path: str | Path, dpi: int = 110) -> None:
    """Save a matplotlib figure as PNG and close it."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    plt.close(fig)
    write_bytes(path, buffer.getvalue())
