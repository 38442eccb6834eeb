"""Every file segctl writes or reads back: one atomic write, and safe loads that say what is wrong.

Writes go to a hidden temp file beside the target, are flushed and fsynced, then renamed
into place: a reader sees the old file or the new one, never half of one, and a full
disk fails in a plain write (never inside HDF5 or torch, which do not recover from it).

Reads of anything from the run store or from a user (JSON, npz, HDF5, torch) turn every
failure into an InputError naming the file and what is wrong with it: a damaged file is
bad input, not a crash. Heavy libraries are imported inside the functions that use them.
"""

from __future__ import annotations

import errno
import io
import json
import os
import secrets
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from segctl.errors import InputError

_DISK_FULL = {errno.ENOSPC: "no space left on device", errno.EDQUOT: "no space left on device (disk quota exceeded)",
              errno.EFBIG: "no space left for the file (file size limit reached)"}


def describe_os_error(error: OSError) -> str:
    """A one-line reason for a failed file operation; a full disk says so in plain words."""
    if error.errno in _DISK_FULL:
        return _DISK_FULL[error.errno]
    reason = error.strerror or str(error)
    return f"{reason}: {short_path(error.filename)}" if error.filename else reason


def replace_durably(source: Path, target: Path) -> None:
    """Rename `source` onto `target` and fsync the folder, so a power loss keeps the new name."""
    os.replace(source, target)
    sync_directory(target.parent)


def sync_directory(folder: Path) -> None:
    """fsync a folder's entry list (where the platform allows it)."""
    try:
        descriptor = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:  # some file systems refuse fsync on a folder; the rename itself stands
        pass
    finally:
        os.close(descriptor)


@contextmanager
def atomic_writer(path: Path) -> Iterator[IO[bytes]]:
    """A binary handle on a temp file beside `path`, renamed onto `path` when the block ends cleanly."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(3)}.tmp")
    try:
        with open(tmp, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        replace_durably(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: Path, data: bytes) -> None:
    with atomic_writer(path) as handle:
        handle.write(data)


def write_text_atomic(path: Path, text: str) -> None:
    write_bytes_atomic(path, text.encode())


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def json_line(data: Any) -> str:
    """Strict JSON (NaN and infinity refused) on one line."""
    return json.dumps(data, allow_nan=False, default=_json_default)


def write_json_atomic(path: Path, data: Any) -> None:
    text = json.dumps(data, indent=2, allow_nan=False, default=_json_default) + "\n"
    write_text_atomic(path, text)


def write_npz_atomic(path: Path, arrays: dict[str, Any]) -> None:
    import numpy as np

    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write_bytes_atomic(path, buffer.getvalue())


def write_npy_atomic(path: Path, array: Any) -> None:
    import numpy as np

    buffer = io.BytesIO()
    np.save(buffer, array)
    write_bytes_atomic(path, buffer.getvalue())


def write_torch_atomic(path: Path, state: Any) -> None:
    """torch.save into memory, then one plain atomic write (torch's writer garbles a full-disk error)."""
    import torch

    buffer = io.BytesIO()
    torch.save(state, buffer)
    write_bytes_atomic(path, buffer.getvalue())


def write_h5_atomic(path: Path, fill: Callable[[Any], None]) -> None:
    """Build an HDF5 file in memory with `fill(handle)`, then write its image in one plain write."""
    import h5py

    handle = h5py.File(f"{path.name}.image", "w", driver="core", backing_store=False)
    try:
        fill(handle)
        handle.flush()
        image = handle.id.get_file_image()
    finally:
        handle.close()
    write_bytes_atomic(path, image)


def append_line(path: Path, line: str, durable: bool = True) -> None:
    """Append one line and flush it to the OS (a crash of the process loses nothing); `durable`
    also fsyncs it (a crash of the machine loses nothing either)."""
    with open(path, "a") as handle:
        handle.write(line + "\n")
        handle.flush()
        if durable:
            os.fsync(handle.fileno())


def sync_file(path: Path) -> None:
    """fsync a file appended to without `durable` (before a checkpoint that counts its lines)."""
    with open(path, "rb") as handle:
        os.fsync(handle.fileno())


def check_file(path: Path, what: str) -> Path:
    """`path` if it is a readable regular file, else an InputError naming it."""
    try:
        if path.is_file():
            return path
        exists = path.exists()
    except OSError as error:  # a name too long for the file system, a loop of links
        raise InputError(f"cannot use {what} {short_path(path)}: {error.strerror or error}") from None
    raise InputError(f"{what} {'is not a file' if exists else 'not found'}: {short_path(path)}")


def path_exists(path: Path) -> bool:
    """Path.exists, with an unusable name (too long, a loop) counted as absent."""
    try:
        return path.exists()
    except OSError:
        return False


def short_path(path: Path | str, limit: int = 200) -> str:
    text = str(path)
    return text if len(text) <= limit else f"{text[:limit // 2]}…{text[-limit // 2:]} ({len(text)} characters)"


def read_json(path: Path, what: str = "file", expect: type = dict) -> Any:
    """A JSON file whose top level is of type `expect`; any failure is an InputError naming the file."""
    try:
        text = path.read_bytes().decode()
        data = json.loads(text)
    except FileNotFoundError:
        raise InputError(f"{what} {path} is missing") from None
    except IsADirectoryError:
        raise InputError(f"{what} {path} is a directory, not a file") from None
    except OSError as error:
        raise InputError(f"cannot read {what} {path}: {describe_os_error(error)}") from None
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise InputError(f"{what} {path} is corrupt (not JSON: {type(error).__name__})") from None
    if not isinstance(data, expect):
        raise InputError(f"{what} {path} is corrupt: its top level is {type(data).__name__}, not {expect.__name__}")
    return data


def load_npz(path: Path, what: str = "file") -> dict[str, Any]:
    """Every array of an .npz file, never unpickling anything."""
    import zipfile

    import numpy as np

    check_file(path, what)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except ValueError as error:
        if "pickle" in str(error):
            raise InputError(f"{what} {path} holds Python objects (refused to unpickle)") from None
        raise InputError(f"{what} {path} is corrupt: {error}") from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as error:
        raise InputError(f"{what} {path} is corrupt or truncated ({type(error).__name__}: {error})") from None


def load_torch(path: Path, what: str = "file") -> Any:
    """A torch file of plain tensors (weights_only=True: a hostile file cannot run code)."""
    import torch

    check_file(path, what)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many kinds for a corrupt or hostile file
        raise InputError(f"{what} {path} is corrupt or not a plain state_dict (refused: {type(error).__name__})") from None
