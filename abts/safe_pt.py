"""Reading abts's ``.pt`` files without running code: policies, checkpoints, evaluation snapshots.

A ``.pt`` file is a pickle, and a pickle may call any function while it is read (``os.system`` in a
``__reduce__``).  Every file abts reads goes through :func:`load`: ``torch.load(weights_only=True)``,
whose unpickler builds tensors, dicts, lists, tuples, numbers and strings and refuses every other
global before it builds anything.  Beside those it allows only :data:`ALLOWED`: NumPy's array
reconstruction, which a checkpoint's replay buffer and noise state use (NumPy arrays of numbers;
an array of objects unpickles its elements through the same restricted unpickler).
"""

from __future__ import annotations

import io
import pickle
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np


class UnsafeFileError(ValueError):
    """A ``.pt`` file that abts refuses to read (it would run code, is damaged, or holds no dict); one line."""


def _allowed() -> list:
    reconstruct = np._core.multiarray._reconstruct
    return [
        np.ndarray,
        np.dtype,
        reconstruct,
        # files written with NumPy 1.x name the same function by its old module
        (reconstruct, "numpy.core.multiarray._reconstruct"),
        np._core.multiarray.scalar,
        (np._core.multiarray.scalar, "numpy.core.multiarray.scalar"),
        *{type(np.dtype(code)) for code in "?bBhHiIlLqQefdgFD"},  # NumPy ≥ 1.25 pickles some dtypes by class
        bytes,  # pickle protocol 2 writes an empty array's b"" data as a call of bytes()
    ]


ALLOWED = _allowed()
"""The globals a file may name besides torch's own: NumPy arrays, scalars and dtypes of numbers, and bytes."""


def load(path: str | Path, what: str = "file", data=None) -> dict:
    """The dict in ``path`` (``data``: its bytes, already read), read without running code.

    Raises :class:`UnsafeFileError`, one line naming the file and why: a global outside torch's and
    :data:`ALLOWED` (a pickled call), a truncated or foreign file, an object other than a dict.  A missing
    file raises ``FileNotFoundError``, as ``open`` does.
    """
    with io.BytesIO(data) if data is not None else open(path, "rb") as source:  # a missing file: FileNotFoundError
        loaded = _load(source, path, what)
    if not isinstance(loaded, dict):
        raise UnsafeFileError(f"{path}: not an abts {what} (it holds a {type(loaded).__name__}, not a dict)")
    return loaded


def _load(source, path, what: str):
    """What torch's weights-only unpickler reads from the open file ``source``; one line if it refuses."""
    import torch

    if not zipfile.is_zipfile(source):  # torch.save writes a zip archive; a cut one has no central directory
        raise UnsafeFileError(f"{path}: truncated or corrupt, or not a torch archive (not an abts {what})")
    source.seek(0)
    try:
        with torch.serialization.safe_globals(ALLOWED), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch warns of pickle protocols it was not written with
            return torch.load(source, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:  # the restricted unpickler's refusal
        raise UnsafeFileError(f"{path}: refused, {_refused(err)}; {_HOLDS}") from None
    except Exception as err:  # torch raises many kinds for a damaged or foreign file
        raise UnsafeFileError(f"{path}: {_unreadable(err, what)}") from None


_HOLDS = "an abts file holds only tensors, numbers, strings and NumPy arrays"


def _refused(err: pickle.UnpicklingError) -> str:
    """What the unpickler refused, from torch's several-line message."""
    found = re.search(r"GLOBAL (\S+)", str(err))
    if found:
        return f"it would run code on loading (it names {found.group(1)})"
    first = (str(err).strip().splitlines() or ["not a weights-only file"])[0]
    return f"its pickle is not one abts writes ({first[:160]})"


def _unreadable(err: Exception, what: str) -> str:
    """One line on why torch could not read a file (its own messages run to several lines)."""
    text = str(err)
    first = text.strip().splitlines()[0] if text.strip() else type(err).__name__
    return f"cannot read {what} ({type(err).__name__}: {first[:160]})"
