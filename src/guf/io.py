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


def atomic(path, write) -> Path:
    """Write ``path`` whole or not at all: ``write(tmp)`` fills a temporary file beside it, which is then
    renamed over ``path`` (the temporary file is removed if ``write`` fails or is interrupted)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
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
    def w(tmp):
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    return atomic(path, w)


def atomic_write_json(path, obj) -> Path:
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


def atomic_savefig(path, fig, **kw) -> Path:
    suffix = Path(path).suffix or ".png"

    def w(tmp):
        fig.savefig(tmp, format=suffix.lstrip("."), **kw)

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
