"""Atomic writes: a reader never sees a half-written file or folder."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike, is_dir: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside `final`; rename it onto `final` only if the block succeeds.

    The temporary sits in the same folder so the rename is atomic on one filesystem.
    On any exception the temporary is removed and `final` is left as it was.
    """
    final = Path(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        if is_dir:
            tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent))
        else:
            fd, name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
            os.close(fd)
            tmp = Path(name)
    except OSError as err:  # a read-only or foreign folder: name what was to be written, not the temporary
        from vista_exp.errors import REFUSED, VistaError

        if err.errno not in REFUSED:
            raise
        what, fix = REFUSED[err.errno]
        folder = next((f for f in (final.parent, *final.parent.parents) if f.exists()), final.parent)
        raise VistaError(f"'{final}' cannot be written: its folder '{folder}' {what}", fix) from None
    # mkdtemp/mkstemp create 0700/0600 whatever the umask: give the result the mode a plain mkdir/open would,
    # so colleagues sharing an artifact store can read it
    tmp.chmod((0o777 if is_dir else 0o666) & ~current_umask())
    try:
        yield tmp
        if is_dir and final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException as err:
        from vista_exp.errors import VistaError, full_disk_errno, full_disk_error

        # the size is measured (a folder walked) only for the message of a full disk, before the temporary goes
        full = None if isinstance(err, VistaError) or full_disk_errno(err) is None else full_disk_error(err, final, tree_size(tmp))
        remove_path(tmp)
        if full is not None:
            raise full from None
        raise


def tree_size(path: Path) -> int:
    """Bytes in a file, or in all files under a folder (0 when it is gone)."""
    try:
        if not path.is_dir():
            return path.stat().st_size
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    except OSError:
        return 0


class FailLateFile(io.RawIOBase):
    """A file for writers in native code (h5py/HDF5) that cannot survive a failed write: a write that fails
    (a full disk, the file-size limit) is recorded and reported as done, so the writer finishes in a sound state,
    and `close` raises the first error. HDF5 left to meet the error itself ends in a segmentation fault when it
    closes the file. The bytes after the failure are lost, which is fine: the caller removes the file."""

    def __init__(self, path: str | os.PathLike):
        super().__init__()
        self._file = open(path, "w+b", buffering=0)  # closed by close()
        self.error: OSError | None = None

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        if self.error is None:
            try:
                done = 0
                while done < len(view):
                    done += self._file.write(view[done:])
            except OSError as err:
                self.error = err
        return len(view)

    def readinto(self, buffer) -> int:
        return self._file.readinto(buffer)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._file.seek(offset, whence)

    def tell(self) -> int:
        return self._file.tell()

    def truncate(self, size: int | None = None) -> int:
        try:
            return self._file.truncate(size)
        except OSError as err:
            self.error = self.error or err
            return self.tell() if size is None else size

    def close(self) -> None:
        if not self.closed:
            self._file.close()
            super().close()
            if self.error is not None:
                raise self.error


def write_safetensors(tensors: dict, path: str | os.PathLike, metadata: dict | None = None) -> None:
    """safetensors' save_file, with the mode a plain open() would give (it creates its files 0600, which would
    keep the other users of a shared artifact store from reading the weights)."""
    from safetensors.torch import save_file

    save_file(tensors, str(path), metadata=metadata)
    os.chmod(path, 0o666 & ~current_umask())


def current_umask() -> int:
    """The process umask (reading it needs setting it: set and restore at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def remove_path(path: str | os.PathLike) -> None:
    """Remove a file, a link or a whole folder (a link to a folder is removed, not followed)."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write JSON atomically (indent 2, keys in insertion order)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2) + "\n")


# how to recover each file the project writes, when it is missing or damaged
JSON_FIXES = {
    "stats.json": "delete it: the store recomputes it from its shards",
    "meta.json": "the store's declaration is damaged: write the store again into a new folder (vista-demos, vista-import)",
    "policy.json": "the policy folder is damaged: train it again (vista-run retrains a stage whose artifact folder you delete)",
    "normalizer.json": "the policy folder is damaged: train it again (vista-run retrains a stage whose artifact folder you delete)",
    "results.json": "evaluate again (vista-eval, or vista-run, which reuses the finished stages)",
    "info.json": "the dataset's metadata is damaged: download or export the dataset again",
}


def peek_json(path: str | os.PathLike) -> Any:
    """The parsed file, or None when it is missing or not (yet) valid JSON: for polling files another process
    writes or removes (rank decisions), where absence is an answer, not an error."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def read_json(path: str | os.PathLike, fix: str | None = None) -> Any:
    """The parsed file; a missing, unreadable, empty or truncated one is a VistaError that names it and says
    how to recover (`fix`, else JSON_FIXES by file name)."""
    from vista_exp.errors import VistaError

    path = Path(path)
    fix = fix or JSON_FIXES.get(path.name, "restore the file, or run again the command that wrote it")
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise VistaError(f"'{path}' is missing", fix) from None
    except (OSError, UnicodeDecodeError) as err:
        raise VistaError(f"'{path}' cannot be read as JSON text ({type(err).__name__}: {err})", fix) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        state = "empty" if not text.strip() else f"not valid JSON (truncated or overwritten? {err})"
        raise VistaError(f"'{path}' is {state}", fix) from None


# JSON-lines result logs (episodes.jsonl, chains.jsonl): one finished unit per line, appended as it finishes


def read_jsonl(path: str | os.PathLike) -> list[dict]:
    """The rows of a JSON-lines log; a cut last line (a kill mid-write) is dropped, its unit is played again.
    Any other bad line is a VistaError: the log was damaged, not cut."""
    from vista_exp.errors import VistaError

    path = Path(path)
    if not path.exists():
        return []
    rows, lines = [], path.read_bytes().splitlines()
    for n, line in enumerate(lines):
        try:  # line by line: a kill mid-write may cut a multi-byte character in the last line only
            rows.append(json.loads(line.decode("utf-8")))
        except (UnicodeDecodeError, json.JSONDecodeError):
            if n == len(lines) - 1:
                break
            raise VistaError(
                f"line {n + 1} of '{path}' is not JSON text (the log is damaged or is another file)",
                f"move it away (mv '{path}' '{path}.bad') and run again: its units are played afresh",
            ) from None
    return rows


def write_jsonl(path: str | os.PathLike, rows: Iterable[dict]) -> None:
    """Rewrite a JSON-lines log atomically with exactly `rows` (a resume drops a cut last line this way)."""
    with atomic_path(path) as tmp:
        tmp.write_text("".join(json.dumps(r) + "\n" for r in rows))


def append_jsonl(path: str | os.PathLike, row: dict) -> None:
    """Append one row, flushed and fsynced before the caller counts on it (a kill loses at most this line)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    line = (json.dumps(row) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    at = os.lseek(fd, 0, os.SEEK_END)
    try:
        done = 0
        while done < len(line):
            done += os.write(fd, line[done:])
        os.fsync(fd)
    except OSError as err:
        os.ftruncate(fd, at)  # the log keeps whole rows only: no cut line for the next reader
        from vista_exp.errors import full_disk_error

        full = full_disk_error(err, path)
        if full is not None:
            raise full from None
        raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def open_safetensors(path: str | os.PathLike, fix: str) -> Iterator[Any]:
    """safetensors' safe_open on the CPU; a missing, truncated or foreign file is a VistaError naming it (every
    safetensors read goes through here)."""
    from safetensors import SafetensorError, safe_open

    from vista_exp.errors import VistaError

    path = Path(path)
    if not path.is_file():
        raise VistaError(f"'{path}' is missing", fix)
    try:
        handle = safe_open(str(path), "pt", device="cpu")
    except (SafetensorError, OSError, ValueError) as err:
        raise VistaError(f"'{path}' is not a readable safetensors file (truncated or damaged? {err})", fix) from None
    with handle as f:
        yield f
