"""guf.plots.DrawingProcess: figures drawn in a forked process are the figures drawn here, and its errors
reach the caller (run in a fresh single-threaded interpreter: a test runner's threads make it draw inline)."""

import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent('''
    import sys, threading
    import numpy as np
    from guf.plots import DrawingProcess, plot_trajectory
    from guf.errors import GufError

    t = np.linspace(0.0, 20.0, 201)
    ds = {"time": t, "position": np.column_stack([t, 0 * t, 0.1 * t]), "velocity": np.ones((t.size, 3)),
          "pitch": 0.1 * np.sin(t), "stroke": np.column_stack([np.sin(t), np.cos(t)])}
    out = sys.argv[1]
    assert threading.active_count() == 1
    d = DrawingProcess().start()
    assert d.pid is not None, "no child was forked"
    d.submit(plot_trajectory, ds, out + "/child.png")
    d.result()
    plot_trajectory(ds, out + "/here.png")
    d = DrawingProcess().start()
    d.submit(np.log, "not a number")
    try:
        d.result()
    except GufError as e:
        print("error:", e)
    d = DrawingProcess().start()
    d.close()  # given no work: the child exits
    print("ok")
''')


def test_figures_drawn_in_a_child_process_are_the_same(tmp_path):
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "error: drawing the figures failed: " in r.stdout and "ok" in r.stdout
    a, b = (tmp_path / "child.png").read_bytes(), (tmp_path / "here.png").read_bytes()
    assert len(a) > 1000 and a == b
