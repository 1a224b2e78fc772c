"""Figures in a paper-ready style (matplotlib, Agg backend, vector-friendly).

matplotlib is imported by the first figure drawn, not with this module (it costs 0.4 s of start-up)."""

from __future__ import annotations

import numpy as np

STYLE = {
    "figure.dpi": 150,
    "savefig.dpi": 200,
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.2,
    "axes.spines.top": False,
    "axes.spines.right": False,
}


def _pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def prepare() -> None:
    """Import matplotlib (on the Agg backend) now, e.g. in a process that will draw later."""
    _pyplot()


def figure(nrows=1, ncols=1, width=6.5, height=None, **kw):
    """A figure of ``nrows`` x ``ncols`` axes (always a 2-D array) in guf's style; width and height in inches
    (height default: 2 in a row + 0.6)."""
    plt = _pyplot()
    plt.rcParams.update(STYLE)
    height = height if height is not None else 2.0 * nrows + 0.6
    return plt.subplots(nrows, ncols, figsize=(width, height), squeeze=False, **kw)


class DrawingProcess:
    """Draws figures in a second process while this one computes (where the OS has fork: Linux, macOS), so a
    command's wall time is its computation's plus the drawing of its figures, not plus importing matplotlib
    (0.4 s) too, and the drawing uses the second core. ``start()`` forks a child that imports matplotlib at
    once and waits; ``submit(func, *args)`` sends it a drawing function (a module-level function, pickled by
    reference) and its arguments; ``result()`` waits for it and returns the function's value, or raises the
    child's error as a GufError. Without fork, in a process with other threads, or if the fork fails,
    ``submit`` draws in this process. Drawing
    functions write their files atomically (guf.plots.save); if this process dies, the child reads the end of
    its pipe and exits."""

    def __init__(self):
        self.pid = None
        self._value = None

    def start(self) -> "DrawingProcess":
        import os
        import threading

        # fork only a single-threaded process (a thread holding a lock at the fork would leave it held in
        # the child); elsewhere (e.g. under a test runner's threads) the figures are drawn in this process
        if not hasattr(os, "fork") or threading.active_count() != 1:
            return self
        r_data, w_data = os.pipe()
        r_res, w_res = os.pipe()
        try:
            pid = os.fork()
        except OSError:
            for fd in (r_data, w_data, r_res, w_res):
                os.close(fd)
            return self
        if pid == 0:  # the child: never returns
            try:
                os.setpgid(0, 0)  # a process group of its own, with the processes it forks to draw (kill())
            except OSError:
                pass
            os.close(w_data)
            os.close(r_res)
            self._child(r_data, w_res)
        os.close(r_data)
        os.close(w_res)
        try:
            os.setpgid(pid, pid)  # also from here: whichever runs first, the group exists before any work
        except OSError:
            pass
        self.pid, self._w, self._r = pid, w_data, r_res
        return self

    @staticmethod
    def _child(r_data: int, w_res: int) -> None:
        import os
        import pickle
        import signal

        code = 1
        try:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            prepare()  # import matplotlib now, while the parent computes
            with os.fdopen(r_data, "rb") as fh:
                job = fh.read()
            if job:
                func, args = pickle.loads(job)
                try:
                    out = ("ok", func(*args))
                except Exception as e:  # noqa: BLE001 - reported to the parent, which raises it
                    out = ("error", f"{type(e).__name__}: {e}")
                with os.fdopen(w_res, "wb") as fh:
                    fh.write(pickle.dumps(out))
            code = 0
        finally:
            os._exit(code)

    def submit(self, func, *args) -> None:
        import os
        import pickle

        if self.pid is None:
            self._value = func(*args)
            return
        blob = pickle.dumps((func, args), protocol=pickle.HIGHEST_PROTOCOL)
        w, self._w = self._w, None  # closed below, whatever happens: close() must not close it again
        with os.fdopen(w, "wb") as fh:
            fh.write(blob)

    def result(self):
        import os
        import pickle

        from guf.errors import GufError

        if self.pid is None:
            return self._value
        r, self._r = self._r, None
        with os.fdopen(r, "rb") as fh:
            blob = fh.read()
        os.waitpid(self.pid, 0)
        self.pid = None
        if not blob:
            raise GufError("the drawing process stopped before it had drawn the figures")
        status, value = pickle.loads(blob)
        if status != "ok":
            raise GufError(f"drawing the figures failed: {value}")
        return value

    def kill(self) -> None:
        """End the child and the processes it forked to draw at once, drawing or not (an interrupted or failed
        write, whose unfinished folder is removed next: no figure arrives after that)."""
        import os
        import signal

        if self.pid is not None:
            try:
                if os.getpgid(self.pid) == self.pid:
                    os.killpg(self.pid, signal.SIGKILL)
                else:
                    os.kill(self.pid, signal.SIGKILL)
            except OSError:
                pass
            self.close()

    def close(self) -> None:
        """Stop a child that was started but given no work (its pipe closes; it exits)."""
        import os

        if self.pid is not None:
            for fd in (self._w, self._r):  # only the ends still open (submit and result close theirs)
                if fd is not None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            self._w = self._r = None
            try:
                os.waitpid(self.pid, 0)
            except ChildProcessError:  # already reaped
                pass
            self.pid = None


def save(fig, path) -> None:
    """Lay ``fig`` out tightly, write it to ``path`` whole or not at all (format from the suffix), close it.

    The tight layout is applied once, as ``Figure.tight_layout`` does, but without leaving a layout engine on
    the figure: ``savefig`` would otherwise draw the whole figure an extra time before drawing it to the file
    (the same pixels; 0.1 s for a 4-panel figure)."""
    from matplotlib.layout_engine import TightLayoutEngine

    from guf.io import atomic_savefig

    TightLayoutEngine().execute(fig)
    atomic_savefig(path, fig)
    _pyplot().close(fig)


def plot_wingbeat(phase, angles_deg, forces, weight, path, title=""):
    """Joint angles and instantaneous wing forces over one wingbeat.

    phase (n,); angles_deg (3, n) stroke, deviation, rotation of the left wing;
    forces: dict name -> (n, 3) force in the world frame (both wings summed).
    """
    fig, ax = figure(2, 1, height=5.0)
    a = ax[0, 0]
    for k, name in enumerate(("stroke", "deviation", "rotation")):
        a.plot(phase, angles_deg[k], label=name)
    a.set_ylabel("angle (deg)")
    a.set_xlim(0, 1)
    a.legend(loc="upper right", ncol=3)
    if title:
        a.set_title(title)
    b = ax[1, 0]
    for name, F in forces.items():
        b.plot(phase, F[:, 2] / weight, label=f"{name}, vertical")
    tot = sum(forces.values())
    b.plot(phase, tot[:, 0] / weight, "k--", label="total, forward")
    b.axhline(1.0, color="grey", lw=0.8, ls=":")
    b.set_xlim(0, 1)
    b.set_xlabel("wing phase (cycles)")
    b.set_ylabel("force / weight")
    b.legend(loc="upper right", ncol=2)
    save(fig, path)


def plot_lift_curve(freq_hz, ratios: dict, path, hover_hz=None):
    """Wingbeat-averaged vertical force / weight against wingbeat frequency."""
    fig, ax = figure(1, 1, width=4.5, height=3.2)
    a = ax[0, 0]
    for name, r in ratios.items():
        a.plot(freq_hz, r, marker="o", ms=3, label=name)
    a.axhline(1.0, color="k", lw=0.8, ls=":", label="weight")
    if hover_hz is not None:
        a.axvline(hover_hz, color="grey", lw=0.8, ls="--", label=f"hover trim {hover_hz:.1f} Hz")
    a.set_xlabel("wingbeat frequency f (Hz)")
    a.set_ylabel("mean vertical force / weight")
    a.legend()
    save(fig, path)


def plot_trajectory(ds, path):
    """Open-loop trajectory: position, velocity, pitch and wing stroke.

    ``ds``: the xarray Dataset of guf.plant.simulate.fly, or a mapping of its names to arrays (time (n,) ms,
    position (n, 3) mm, velocity (n, 3) m/s, pitch/roll/yaw (n,) rad, stroke (n, 2) rad; roll and yaw optional).
    """
    def values(name):
        v = ds[name]
        return getattr(v, "values", v)

    t = values("time")
    fig, ax = figure(4, 1, height=7.0, sharex=True)
    a = ax[0, 0]
    for k, c in enumerate("xyz"):
        a.plot(t, values("position")[:, k], label=c)
    a.set_ylabel("position (mm)")
    a.legend(loc="upper left", ncol=3)
    a = ax[1, 0]
    for k, c in enumerate("xyz"):
        a.plot(t, values("velocity")[:, k], label=f"v{c}")
    a.set_ylabel("velocity (m/s)")
    a.legend(loc="upper left", ncol=3)
    a = ax[2, 0]
    a.plot(t, np.degrees(values("pitch")), label="pitch")
    if "roll" in ds:
        a.plot(t, np.degrees(values("roll")), label="roll")
        a.plot(t, np.degrees(values("yaw")), label="yaw")
    a.set_ylabel("attitude (deg)")
    a.legend(loc="upper left", ncol=3)
    a = ax[3, 0]
    a.plot(t, np.degrees(values("stroke")[:, 0]), lw=0.6, label="left stroke")
    a.set_ylabel("stroke (deg)")
    a.set_xlabel("time (ms)")
    save(fig, path)


def plot_bode(sys, path, title=""):
    """Bode magnitude and phase of a SISO python-control system (time in ms)."""
    w = np.logspace(-4, 0.5, 400)
    resp = sys(1j * w)
    H = np.asarray(resp).reshape(-1)
    fig, ax = figure(2, 1, width=5.0, height=4.5, sharex=True)
    ax[0, 0].loglog(w, np.abs(H))
    ax[0, 0].set_ylabel("|H|")
    if title:
        ax[0, 0].set_title(title)
    ax[1, 0].semilogx(w, np.degrees(np.unwrap(np.angle(H))))
    ax[1, 0].set_ylabel("phase (deg)")
    ax[1, 0].set_xlabel("frequency (rad/ms)")
    save(fig, path)


def plot_envelope(env, path, reference: dict | None = None, reference_label: str = "paper eqs. 15-16"):
    """Trimmed pitch, mean stroke and frequency against forward speed, with the fitted feedforward.

    ``reference``: optional polynomial fits {"theta", "phi", "frequency"} (numpy.polyval order) to overlay.
    """
    v = env.speeds
    vv = np.linspace(v.min(), v.max(), 60)
    fig, ax = figure(1, 3, width=7.5, height=2.6)
    for a, key, fitc, name, unit, k in ((ax[0, 0], "theta", env.theta_fit, "theta*", "deg", 180 / np.pi),
                                        (ax[0, 1], "phi", env.phi_fit, "phi*", "deg", 180 / np.pi),
                                        (ax[0, 2], "frequency", env.f_fit, "f*", "Hz", 1e3)):
        a.plot(v, [getattr(t, key) * k for t in env.trims], "o", ms=3, label="trim")
        a.plot(vv, np.polyval(fitc, vv) * k, "-", label="fit")
        if reference is not None:
            a.plot(vv, np.polyval(reference[key], vv) * k, "k--", label=reference_label)
        a.set_xlabel("forward speed (m/s)")
        a.set_ylabel(f"{name} ({unit})")
    ax[0, 0].legend()
    save(fig, path)
