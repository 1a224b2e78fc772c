"""`eye render`: writes Fig. 4 and fails with one-line errors on bad scenes or poses."""

import pytest
from click.testing import CliRunner

from guf.errors import GufError
from guf.cli.eye import eye


def test_render_writes_figure(tmp_path):
    out = tmp_path / "fig4.png"
    res = CliRunner().invoke(eye, ["render", "--scene", "corridor", "--x-mm", "0", "--z-mm", "50", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 10000


@pytest.mark.parametrize("args, msg", [(["--scene", "hall"], "unknown scene 'hall'"),
                                       (["--y-mm", "70"], "behind the left wall"),
                                       (["--z-mm", "-1"], "below the floor")])
def test_render_errors(tmp_path, args, msg):
    res = CliRunner().invoke(eye, ["render", *args, "--out", str(tmp_path / "x.png")])
    assert isinstance(res.exception, GufError) and msg in str(res.exception)
