"""Files: atomic writes (an interrupted run never leaves a half-written file) and guf's cache folder."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """The folder of guf's caches (fits, designs, hover trims, vision calibrations, eye tables): ``$GUF_CACHE_DIR``,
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
