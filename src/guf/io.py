"""Files: atomic writes (an interrupted run never leaves a half-written file) and guf's cache folder."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
from pathlib import Path

from guf.errors import GufError


class CacheWarning(UserWarning):
    """A damaged cache entry was found and rebuilt (the message names the entry and what was wrong)."""


class CacheDirError(GufError):
    """The cache folder cannot be used (not a folder, or not writable)."""


def cache_dir() -> Path:
    """The folder of guf's caches (fits, designs, hover trims, vision calibrations, eye tables): ``$GUF_CACHE_DIR``,
    default ``~/.cache/guf``, created if missing. Every entry in it is keyed by a hash of what it depends on and
    carries that key and a checksum of its payload (:func:`cached`). A folder that cannot be used (a file,
    not writable, not creatable) is a :class:`CacheDirError`: guf does not silently compute without its
    cache, since a sweep would then redo minutes of work per run without notice."""
    path = Path(os.environ.get("GUF_CACHE_DIR", Path.home() / ".cache" / "guf"))
    if not path.is_dir():
        if path.exists() or path.is_symlink():
            raise CacheDirError(f"cache folder {path} is not a folder (set GUF_CACHE_DIR to a writable folder)")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise CacheDirError(f"cache folder {path} cannot be created ({e.strerror or e}); "
                                "set GUF_CACHE_DIR to a writable folder") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise CacheDirError(f"cache folder {path} is not writable (set GUF_CACHE_DIR to a writable folder)")
    return path


def atomic(path, write, suffix: str = ".tmp") -> Path:
    """Write ``path`` whole or not at all: ``write(tmp)`` fills a temporary file beside it, which is then
    renamed over ``path`` (the temporary file is removed if ``write`` fails or is interrupted); ``suffix``: the
    temporary file's (for writers that choose the format by the name's extension, e.g. ".mp4")."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (a temporary file, fsynced, renamed over it: a reader sees
    the old file or the new one, never a part). Returns the path."""
    def w(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    return atomic(path, w)


def atomic_write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically (:func:`atomic_write_text`; numpy scalars as
    floats). Returns the path."""
    return atomic_write_text(path, json.dumps(obj, indent=2, default=float))


def atomic_write_netcdf(path, ds) -> Path:
    """Write an xarray Dataset (in memory) to netCDF4 atomically.

    The write runs on dask's synchronous scheduler: on a Dask worker xarray would otherwise guard the
    HDF5 library with a cluster-wide lock, a round trip to the scheduler per variable (0.3 s a file)."""
    try:
        import dask
    except ImportError:  # pragma: no cover - dask is a dependency
        return atomic(path, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4"))

    def w(tmp):
        with dask.config.set(scheduler="synchronous"):
            ds.to_netcdf(tmp, engine="netcdf4")

    return atomic(path, w)


def atomic_write_netcdf_arrays(path, variables: dict, attrs: dict) -> Path:
    """Write named numpy arrays to a netCDF4 file atomically, with the netCDF4 library alone.

    ``variables``: ``{name: (dims, array, attrs)}`` in file order (a Dataset's data variables, then its
    coordinates); arrays of float64, int8 or str only (0-d too); ``attrs``: global attributes (str or numbers). The calls
    are the ones ``xarray.Dataset(...).to_netcdf(path, engine="netcdf4")`` makes for such arrays, so the file
    is the same byte for byte (floats get ``_FillValue`` NaN as xarray's CF encoding gives them, str arrays
    become variable-length strings; tests compare the bytes). For short commands: it needs neither xarray
    nor the dask that xarray imports to probe for dask arrays (0.5-1 s of start-up)."""
    import netCDF4
    import numpy as np

    variables = {k: (tuple(d), np.asarray(a), dict(va)) for k, (d, a, va) in variables.items()}
    dims: dict = {}
    for name, (d, a, _) in variables.items():
        if a.dtype not in (np.float64, np.int8) and a.dtype.kind != "U":
            raise TypeError(f"{name}: only float64, int8 and str arrays are written this way, not {a.dtype}")
        if len(d) != a.ndim:
            raise ValueError(f"{name}: {len(d)} dimension names for an array of {a.ndim} dimensions")
        for dim, n in zip(d, a.shape):
            if dims.setdefault(dim, n) != n:
                raise ValueError(f"{name}: dimension {dim!r} has length {n}, elsewhere {dims[dim]}")

    def w(tmp):
        nc = netCDF4.Dataset(tmp, mode="w", clobber=True, diskless=False, persist=False, format="NETCDF4")
        try:
            for k, v in attrs.items():
                nc.setncattr(k, v)
            for dim, n in dims.items():
                nc.createDimension(dim, n)
            for name, (d, a, va) in variables.items():
                text = a.dtype.kind == "U"
                fill = np.nan if a.dtype == np.float64 else None  # xarray's CF encoding: NaN fill for floats only
                var = nc.createVariable(name, str if text else a.dtype, d, zlib=False, complevel=4, shuffle=True,
                                        fletcher32=False, contiguous=False, chunksizes=None, endian="native",
                                        least_significant_digit=None, fill_value=fill)
                var.setncatts(va)
                var.set_auto_maskandscale(False)
                var[...] = a.astype(object) if text else a
        finally:
            nc.close()

    return atomic(path, w)


#: metadata that would make a figure file differ from run to run (a creation date), left out per format
_NO_DATE = {"pdf": {"CreationDate": None}, "svg": {"Date": None}, "eps": {"CreationDate": None},
            "ps": {"CreationDate": None}}


def atomic_savefig(path, fig, **kw) -> Path:
    """Write the matplotlib figure ``fig`` to ``path`` whole or not at all (:func:`atomic`), in the format its
    suffix names (none: png). PDF, SVG and (E)PS files carry no creation date, so that drawing the same figure
    twice writes the same bytes; ``kw`` go to ``Figure.savefig``. Returns the path."""
    fmt = (Path(path).suffix or ".png").lstrip(".").lower()
    if fmt in _NO_DATE and "metadata" not in kw:
        kw = {**kw, "metadata": _NO_DATE[fmt]}

    def w(tmp):
        fig.savefig(tmp, format=fmt, **kw)

    return atomic(path, w)


# ---------------------------------------------------------------- cache entries
#: First line of every cache entry file; the second line is a JSON header {"key", "sha256", "size"}; the
#: payload's bytes follow.
ENTRY_MAGIC = b"guf-cache-entry 1\n"


class DamagedEntry(Exception):
    """A cache entry that is not whole or not the one asked for (the message says what is wrong)."""


def digest(data: bytes) -> str:
    """The checksum of a cache payload: sha256 of its bytes, in hex."""
    return hashlib.sha256(data).hexdigest()


def pack_entry(key: str, payload: bytes) -> bytes:
    """A cache entry's bytes: :data:`ENTRY_MAGIC`, a one-line JSON header with ``key``, the payload's sha256
    and its size, then the payload."""
    head = json.dumps({"key": key, "sha256": digest(payload), "size": len(payload)}, sort_keys=True)
    return ENTRY_MAGIC + head.encode() + b"\n" + payload


def unpack_entry(key: str, blob: bytes) -> bytes:
    """The payload of an entry made by :func:`pack_entry`; :class:`DamagedEntry` when the entry is empty,
    cut short, garbled, or another key's."""
    if not blob:
        raise DamagedEntry("empty")
    if not blob.startswith(ENTRY_MAGIC):
        raise DamagedEntry("not a guf cache entry (garbled or from an older guf)")
    end = blob.find(b"\n", len(ENTRY_MAGIC))
    if end < 0:
        raise DamagedEntry("cut short in its header")
    try:
        head = json.loads(blob[len(ENTRY_MAGIC):end])
        want_key, want_sum, size = head["key"], head["sha256"], head["size"]
    except (ValueError, KeyError, TypeError):
        raise DamagedEntry("its header is garbled") from None
    if want_key != key:
        raise DamagedEntry(f"another key's entry ({str(want_key)[:40]!r})")
    payload = blob[end + 1:]
    if len(payload) != size:
        raise DamagedEntry(f"{len(payload)} bytes of payload instead of {size} (cut short or padded)")
    if digest(payload) != want_sum:
        raise DamagedEntry("its payload does not match its checksum (changed or garbled)")
    return payload


def write_entry(path, key: str, payload: bytes) -> Path:
    """Write ``payload`` as the cache entry ``key`` at ``path``, atomically."""
    blob = pack_entry(key, payload)

    def w(tmp):
        with open(tmp, "wb") as fh:
            fh.write(blob)

    return atomic(path, w)


def read_entry(path, key: str) -> bytes | None:
    """The payload of the cache entry ``key`` at ``path``; None when there is no such file;
    :class:`DamagedEntry` when it is there but unreadable, partial, garbled or another key's."""
    try:
        with open(path, "rb") as fh:
            blob = fh.read()
    except FileNotFoundError:
        return None
    except OSError as e:
        raise DamagedEntry(f"unreadable ({e.strerror or e})") from None
    return unpack_entry(key, blob)


def warn_rebuilt(path, reason: str, stacklevel: int = 3) -> None:
    """The one-line :class:`CacheWarning` that the cache entry at ``path`` was ``reason`` and is rebuilt."""
    warnings.warn(CacheWarning(f"cache entry {path} is damaged ({reason}); rebuilding it"), stacklevel=stacklevel)


def cached(folder: str, key: str, compute, dump, load, suffix: str = ".entry"):
    """``compute()``'s value, kept in ``cache_dir() / folder / (key + suffix)`` (``folder`` "" for the cache's
    top level) as an entry of :func:`pack_entry`: ``dump(value) -> bytes`` makes its payload and
    ``load(bytes) -> value`` reads it back (any exception of ``load`` marks the payload damaged). An entry
    that is missing is computed and written atomically; one that is unreadable, partial, garbled, another
    key's or fails to load is computed again, replaced atomically and reported by one :class:`CacheWarning`.
    ``key`` must change whenever the value would (a hash of everything it depends on)."""
    path = cache_dir() / folder / f"{key}{suffix}"
    try:
        payload = read_entry(path, key)
        if payload is not None:
            try:
                return load(payload)
            except Exception as e:  # noqa: BLE001 - whatever a damaged payload makes the loader raise
                raise DamagedEntry(f"its payload does not load: {type(e).__name__}") from None
    except DamagedEntry as e:
        warn_rebuilt(path, str(e))
    value = compute()
    write_entry(path, key, dump(value))
    return value


def cached_pickle(folder: str, key: str, compute):
    """:func:`cached` with a pickle payload (``key + ".pkl"`` in ``cache_dir() / folder``): for values only guf
    writes and reads (designs, fits); the checksum is verified before anything is unpickled."""
    import pickle

    return cached(folder, key, compute, lambda v: pickle.dumps(v, protocol=pickle.HIGHEST_PROTOCOL),
                  pickle.loads, suffix=".pkl")


def npz_bytes(**arrays) -> bytes:
    """An npz archive of ``arrays`` in memory (float64 and the like stored exactly), for a cache payload."""
    import io

    import numpy as np

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def npz_arrays(payload: bytes) -> dict:
    """The arrays of an npz payload made by :func:`npz_bytes` (no pickles), read whole."""
    import io

    import numpy as np

    with np.load(io.BytesIO(payload), allow_pickle=False) as z:
        return {k: np.array(z[k]) for k in z.files}


# ------------------------------------------------------------------------------------- whole result sets
# A command's result set (guf run: results.nc, summary.json, ... ; guf fly: trajectory.nc, trajectory.png) is
# written into a hidden folder beside the target, ``.NAME.guf-new.PID.RAND``, and swapped in as one: on Linux
# by one atomic exchange of the two folders (renameat2 RENAME_EXCHANGE), elsewhere by two renames (the old
# folder aside as ``.NAME.guf-old.PID.RAND``, the new one in); the old set is then removed. A reader sees the
# old set or the new one, never a mix. Every set carries ``SET_LIST``, the names of its files, so that a later
# write knows which folders it may replace (docs/experiments.md, "What is written when").

#: the file in every result set that lists the set's files (written last into the hidden folder)
SET_LIST = ".guf-set.json"
#: the files guf's commands wrote before result sets carried their list (accepted as a result folder's files)
KNOWN_RESULT_FILES = frozenset({"results.nc", "summary.json", "config.toml", "report.md", "fig8.png", "fig9.png",
                                "comparison.png", "trajectory.nc", "trajectory.png"})
#: a hidden temporary (file or folder) whose writer's process is gone, or that nothing touched for this long
#: (s; a guard against reused process ids), is stale and removed by the next write beside it
STALE_AFTER_S = 600.0


def _result_folder_error(message: str):
    """A guf.errors.ResultFolderError (imported here: guf.errors is a module of the same layer)."""
    from guf.errors import ResultFolderError

    return ResultFolderError(message)


def _temp_parts(name: str):
    """``(target name, "new" | "old", pid)`` of a hidden result-set folder's name, or None."""
    import re

    m = re.fullmatch(r"\.(.+)\.guf-(new|old)\.(\d+)\.[A-Za-z0-9_]+", name)
    return (m.group(1), m.group(2), int(m.group(3))) if m else None


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists (on this machine)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    except OSError:
        return False
    return True


def _last_touched(path: Path) -> float:
    """The newest modification time of ``path`` and (a folder) its entries."""
    times = [path.lstat().st_mtime]
    if path.is_dir() and not path.is_symlink():
        for p in path.iterdir():
            try:
                times.append(p.lstat().st_mtime)
            except OSError:
                pass
    return max(times)


def _stale(path: Path, pid) -> bool:
    """Whether a hidden temporary is left over: its writer ``pid`` (None: not known) is gone, or it is old."""
    import time

    try:
        if pid is not None and not _alive(pid):
            return True
        return time.time() - _last_touched(path) > STALE_AFTER_S
    except FileNotFoundError:
        return False


def _remove(path: Path) -> None:
    """Remove a file or a folder tree (a few tries: a dying writer may still add a file to the folder)."""
    import shutil

    if path.is_dir() and not path.is_symlink():
        for _ in range(5):
            shutil.rmtree(path, ignore_errors=True)
            if not path.exists():
                return
    else:
        path.unlink(missing_ok=True)


def remove_stale_temporaries(folder, tmp_files: bool = False) -> list[Path]:
    """Remove what killed writers left in ``folder``: hidden result-set folders (``.NAME.guf-new|old.PID.RAND``)
    whose writer is gone and, with ``tmp_files`` (for a folder only guf writes into: a user's folder may hold
    hidden .tmp files of its own), hidden ``.*.tmp`` files of :func:`atomic` untouched for
    :data:`STALE_AFTER_S`. A set moved aside whose target is missing (a writer killed between the two renames
    of a swap) is put back. Returns the paths removed or restored."""
    folder = Path(folder)
    done = []
    try:
        entries = list(folder.iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return done
    for p in sorted(entries, key=lambda p: p.name):
        parts = _temp_parts(p.name)
        if parts is not None:
            target, kind, pid = parts
            if not _stale(p, pid):
                continue
            if kind == "old" and not (folder / target).exists():
                try:
                    os.rename(p, folder / target)  # the old set back: the new one never arrived
                    done.append(folder / target)
                    continue
                except OSError:
                    pass
            _remove(p)
            done.append(p)
        elif tmp_files and p.name.startswith(".") and p.name.endswith(".tmp") and p.is_file():
            if _stale(p, None):  # atomic()'s names hold no pid: only its age tells
                p.unlink(missing_ok=True)
                done.append(p)
    return done


def check_result_folder(path) -> Path:
    """``path`` as a folder a result set may be written to (it need not exist yet), or a
    :class:`guf.errors.ResultFolderError`: a path that is a file, a folder holding files that are not a guf result set's
    (guf never replaces a folder with files it did not write: a folder qualifies when it is empty, when every file
    in it is listed in its :data:`SET_LIST`, or, written by a guf older than the list, when it holds results.nc or
    trajectory.nc and only :data:`KNOWN_RESULT_FILES`), the current folder, a place that is not writable."""
    path = Path(os.path.abspath(path))
    if path.is_symlink():
        raise _result_folder_error(f"{path} is a symbolic link; give the folder it points to")
    if path.exists() and not path.is_dir():
        raise _result_folder_error(f"{path} exists and is not a folder; give a folder for the results")
    parent = path.parent
    p = parent
    while not p.exists():  # the nearest existing ancestor must be a writable folder
        p = p.parent
    if not p.is_dir():
        raise _result_folder_error(f"cannot create {path}: {p} is not a folder")
    if not os.access(p, os.W_OK | os.X_OK):
        raise _result_folder_error(f"cannot write {path}: {p} is not writable")
    if path.is_dir():
        if not os.access(parent, os.W_OK | os.X_OK):
            raise _result_folder_error(f"cannot replace {path}: its folder {parent} is not writable")
        try:
            cwd = Path.cwd().resolve()
        except OSError:  # the current folder was removed
            cwd = None
        if cwd is not None and cwd.is_relative_to(path.resolve()):
            raise _result_folder_error(f"{path} is the current folder or holds it; give a folder below it")
        names = {n.name for n in path.iterdir() if not (n.name.startswith(".") and n.name.endswith(".tmp"))}
        try:
            listed = set(json.loads((path / SET_LIST).read_text())["files"]) | {SET_LIST}
        except (OSError, ValueError, KeyError, TypeError):  # none: a folder older guf wrote, or not guf's
            listed = set(KNOWN_RESULT_FILES) if names & {"results.nc", "trajectory.nc"} else set()
        foreign = sorted(names - listed)
        if foreign:
            more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
            raise _result_folder_error(f"{path} holds files that are not a guf result set's "
                                       f"({', '.join(foreign[:3])}{more}); not replacing it: move them away or "
                                       f"choose another output folder")
    return path


def _exchange(a: Path, b: Path) -> bool:
    """Swap two folders' names in one atomic step (Linux renameat2 RENAME_EXCHANGE); False where the OS or the
    filesystem cannot (the caller then renames twice)."""
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    import errno

    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(a))


def _swap_in(new: Path, path: Path, token: str) -> None:
    """Put the complete set ``new`` at ``path``, the old set there (if any) removed."""
    if path.is_dir():
        if _exchange(new, path):
            _remove(new)  # now the old set
            return
        old = path.with_name(f".{path.name}.guf-old.{token}")
        os.rename(path, old)
        try:
            os.rename(new, path)
        except BaseException:
            if not path.exists():
                os.rename(old, path)
            raise
        finally:
            if path.exists():
                _remove(old)
    else:
        os.rename(new, path)


class result_folder:
    """Write a result set whole: ``with result_folder(path) as tmp:`` the files are written into ``tmp``, a
    hidden folder beside ``path``; when the block ends without an error, the list of the set's files
    (:data:`SET_LIST`) is written and the folder takes ``path``'s place in one step (the previous set there is
    removed; an interrupted or failed block leaves the previous set as it was and no temporary folder).
    ``path`` is checked first (:func:`check_result_folder`), and the hidden folders that killed writers left
    beside it are removed (:func:`remove_stale_temporaries`; their .tmp files inside the old set go with it)."""

    def __init__(self, path):
        self.path = Path(os.path.abspath(path))

    def __enter__(self) -> Path:
        import secrets

        check_result_folder(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.path.parent)
        self.token = f"{os.getpid()}.{secrets.token_hex(4)}"
        self.tmp = self.path.with_name(f".{self.path.name}.guf-new.{self.token}")
        try:
            self.tmp.mkdir()
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self.tmp, 0o777 & ~umask)
        except BaseException:
            _remove(self.tmp)
            raise
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            _remove(self.tmp)
            return False
        try:
            files = sorted(p.name for p in self.tmp.iterdir()
                           if not (p.name.startswith(".") and p.name.endswith(".tmp")))
            atomic_write_json(self.tmp / SET_LIST, {"files": files})
            check_result_folder(self.path)  # nothing foreign arrived while the set was written
            _swap_in(self.tmp, self.path, self.token)
        except OSError as e:  # e.g. another writer's set arrived at the same moment (without an exchange)
            _remove(self.tmp)
            raise _result_folder_error(f"could not put the new set at {self.path}: {e.strerror or e}") from e
        except BaseException:
            _remove(self.tmp)
            raise
        return False


# ---------------------------------------------------------------------- output paths, checked before work
#: the longest name a config or sweep may carry (it becomes a folder name)
MAX_NAME_CHARS = 100


def safe_name(v):
    """``v`` if it is a safe file name (:func:`name_problem`), else ValueError("not a safe file name: ...")
    (pydantic field validators of config and sweep names)."""
    why = name_problem(v)
    if why is not None:
        raise ValueError(f"not a safe file name: {why}")
    return v


def name_problem(name) -> str | None:
    """Why ``name`` is not a safe file name (one path component inside the results folder), or None.

    Safe: a non-empty str of at most MAX_NAME_CHARS printable characters, without path separators
    (``/``, ``\\``), not starting with a dot (so neither ``.`` nor ``..`` nor a hidden file)."""
    if not isinstance(name, str):
        return f"must be a string, got {type(name).__name__}"
    if not name:
        return "must not be empty"
    if len(name) > MAX_NAME_CHARS:
        return f"must be at most {MAX_NAME_CHARS} characters, got {len(name)}"
    if "/" in name or "\\" in name or (os.altsep and os.altsep in name):
        return f"{name!r} must be a plain file name, without path separators"
    if name.startswith("."):
        return f"{name!r} must not start with a dot"
    if not name.isprintable():
        return f"{name!r} must hold printable characters only"
    if name != name.strip():
        return f"{name!r} must not start or end with white space"
    return None


class OutputPathError(GufError):
    """An output folder or figure path guf cannot write (raised before any work: bad input)."""


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p):
        if p.parent == p:
            break
        p = p.parent
    return p


def _check_writable_folder(folder: Path, what: str) -> None:
    """``folder`` exists and is a folder this process can create files in (probed with a temporary file,
    which also catches read-only filesystems and root's blind spots of os.access)."""
    if not folder.is_dir():
        raise OutputPathError(f"{what} {str(folder)!r} is not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".guf-probe.", suffix=".tmp", dir=folder)
    except OSError as e:
        raise OutputPathError(f"{what}: cannot write in {str(folder)!r} ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(tmp)


def check_output_folder(path, what: str = "output folder") -> Path:
    """Check, before any work, that ``path`` can be the output folder: an existing folder this process can
    write in, or a path whose nearest existing ancestor is one (the folder is created later). Raises
    OutputPathError naming the problem: an existing file, a path through a file, no permission. Creates
    nothing."""
    path = Path(path)
    if os.path.lexists(path) and not path.is_dir():
        raise OutputPathError(f"{what} {str(path)!r} is a file, not a folder")
    base = _nearest_existing(path)
    if not base.is_dir():
        raise OutputPathError(f"{what} {str(path)!r} passes through {str(base)!r}, which is not a folder")
    _check_writable_folder(base, what)
    return path


def figure_formats() -> set:
    """The figure file extensions (without the dot) matplotlib can write here: its backends' registry
    (``FigureCanvasBase.get_supported_filetypes``; imports matplotlib, not pyplot)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return set(FigureCanvasBase.get_supported_filetypes())


#: the figure formats guf's commands offer (``--format``): PNG, and PDF and SVG for vector figures (EPS is
#: left out: PostScript has no transparency, so guf's translucent grid and estimate lines would turn opaque;
#: the library's figure functions still write any format matplotlib knows)
FIGURE_FORMATS = ("png", "pdf", "svg")
#: the formats a figure is written in when none are asked for (what guf always wrote)
DEFAULT_FIGURE_FORMATS = ("png",)


def figure_format_list(formats=None, allowed=None) -> tuple:
    """``formats`` as a tuple of file extensions (lower case, no dot, each once, in the order given):
    None -> :data:`DEFAULT_FIGURE_FORMATS`; a string of comma-separated names ("png,pdf,svg", ".PDF"); or
    an iterable of names. ``allowed``: the names accepted (default: every format matplotlib can write here,
    :func:`figure_formats`, which imports matplotlib). Raises OutputPathError naming an unknown or empty
    format."""
    if formats is None:
        return DEFAULT_FIGURE_FORMATS
    items = formats.split(",") if isinstance(formats, str) else list(formats)
    out = []
    for f in items:
        if not isinstance(f, str):
            raise OutputPathError(f"figure format {f!r} is not a name such as 'png' or 'pdf'")
        f = f.strip().lstrip(".").lower()
        if f and f not in out:
            out.append(f)
    if not out:
        raise OutputPathError(f"no figure format in {formats!r}; give e.g. 'png' or 'png,pdf,svg'")
    known = tuple(allowed) if allowed is not None else tuple(sorted(figure_formats()))
    bad = [f for f in out if f not in known]
    if bad:
        raise OutputPathError(f"figure format{'s' if len(bad) > 1 else ''} {', '.join(bad)} not known; choose from "
                              + ", ".join(known))
    return tuple(out)


def figure_paths(path, formats=None) -> list:
    """The files a figure at ``path`` is written to: ``path`` itself when ``formats`` is None (its suffix
    names the format; none: png), else ``path`` with each format's suffix in its place (``fig8.png`` with
    ("png", "pdf") -> fig8.png, fig8.pdf). ``formats`` as :func:`figure_format_list` takes them."""
    path = Path(path)
    if formats is None:
        return [path]
    return [path.with_suffix(f".{f}") for f in figure_format_list(formats)]


def check_figure_path(path, what: str = "figure") -> Path:
    """Check, before any work, that a figure can be written to ``path``: not a folder, an extension
    matplotlib knows (none: png, as atomic_savefig writes), and a writable folder to put it in. Raises
    OutputPathError naming the problem. Creates nothing."""
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{what} {str(path)!r} is a folder; give a file name such as {str(path / 'figure.png')!r}")
    ext = path.suffix.lstrip(".").lower()
    if ext:
        known = figure_formats()
        if ext not in known:
            raise OutputPathError(f"{what} {str(path)!r}: matplotlib cannot write .{ext} files (it writes "
                                  + ", ".join(sorted(known)) + ")")
    base = _nearest_existing(path.parent)
    if not base.is_dir():
        raise OutputPathError(f"{what} {str(path)!r} passes through {str(base)!r}, which is not a folder")
    _check_writable_folder(base, what)
    return path


# ---------------------------------------------------------------------- TOML input files
def parse_toml(text: str, source: str, error: type[GufError], what: str) -> dict:
    """The data of TOML ``text``, or ``error`` (one line naming ``source``): not valid TOML, or tables nested too
    deeply to be a ``what`` ("config", "world")."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{source}: not valid TOML: {e}") from None
    except RecursionError:
        raise error(f"{source}: not a {what}: its tables or arrays are nested too deeply") from None
    except ValueError as e:  # e.g. an integer with more digits than Python converts
        raise error(f"{source}: not valid TOML: {str(e).splitlines()[0]}") from None


def read_toml_text(path: Path, error: type[GufError], what: str) -> str:
    """The text of the TOML file ``path``, or ``error`` (one line): no such ``what`` file, not UTF-8 text, or
    unreadable."""
    path = Path(path)
    if not path.is_file():
        raise error(f"no {what} file {str(path)!r}")
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(f"{path}: not a TOML file (TOML is UTF-8 text; byte {e.start} is not)") from None
    except OSError as e:
        raise error(f"{path}: cannot be read: {e.strerror}") from None
