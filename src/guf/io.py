"""Files: atomic writes (an interrupted run never leaves a half-written file) and guf's cache folder."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """The folder of guf's caches (fits, designs, vision calibrations, eye tables): ``$GUF_CACHE_DIR``,
    default ``~/.cache/guf``. Every entry in it is keyed by a hash of what it depends on."""
    return Path(os.environ.get("GUF_CACHE_DIR", Path.home() / ".cache" / "guf"))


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


def atomic_savefig(path, fig, **kw) -> Path:
    suffix = Path(path).suffix or ".png"

    def w(tmp):
        fig.savefig(tmp, format=suffix.lstrip("."), **kw)

    return atomic(path, w)


def cached_pickle(folder: str, key: str, compute):
    """``compute()``'s value, kept in ``cache_dir() / folder / (key + ".pkl")``: read from there when the file
    is there and whole, else computed and written atomically (a missing, damaged or stale file is replaced).
    ``key`` must change whenever the value would (a hash of everything it depends on)."""
    import pickle

    path = cache_dir() / folder / f"{key}.pkl"
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except Exception:  # noqa: BLE001 - missing, unreadable, damaged or from an older guf: compute it again
        pass
    value = compute()

    def w(tmp):
        with open(tmp, "wb") as fh:
            pickle.dump(value, fh, protocol=pickle.HIGHEST_PROTOCOL)

    atomic(path, w)
    return value
