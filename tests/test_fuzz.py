"""Property-based fuzzing of configs and CLI arguments (hypothesis, derandomised: the same inputs every run).

Each generated input is checked for what issue 15 promises: no traceback (only guf's one-line errors), no
config accepted by validation that then crashes in run, and no run that ends "ok" with a NaN among its
figures. 200 inputs per property in the default suite, 1000 with GUF_SLOW=1.
"""

import json
import math
import os

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from guf.errors import GufError  # noqa: E402
from guf.experiments import config as C  # noqa: E402

N = 1000 if os.environ.get("GUF_SLOW") else 200
FUZZ = settings(max_examples=N, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

#: a short ideal-sensor flight: the base every run-fuzzed config mutates
BASE = {"name": "fuzz", "duration_ms": 200.0, "sensors": {"kind": "ideal"},
        "reference": {"step_at_ms": 50.0}, "analysis": {"settle_ms": 100.0, "compare_models": False}}


def _leaves(d, prefix=""):
    for k, v in d.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict) and k != "params":
            yield from _leaves(v, path + ".")
        else:
            yield path


DEFAULT = C.validate(BASE).to_dict()
FIELDS = sorted(_leaves(DEFAULT))
#: fields a flight can be fuzzed in without leaving the ideal-sensor, cheap regime (the eye, scene and vision
#: sensors are fuzzed by validation only: a new eye or scene would calibrate the vision for minutes)
STRUCTURAL = ("controller.A", "controller.B", "controller.C", "controller.D", "controller.num", "controller.den",
              "controller.gains", "controller.kind", "disturbances.gusts", "disturbances.turbulence", "reference.kind",
              "reference.times_ms", "reference.speeds_m_s")
RUN_FIELDS = [f for f in FIELDS if not f.startswith(("eye.", "scene.", "sensors.")) and f not in
              ("duration_ms", "name") + STRUCTURAL]

nasty_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10**30, max_value=10**30),
    st.sampled_from([0, 0.0, -0.0, 1e-300, 1e300, -1.0, 0.5, 0.25, 1.0, 5000.0, 2**63, -(2**63)]))
values = st.one_of(nasty_numbers, st.booleans(), st.none(), st.text(max_size=12),
                   st.lists(nasty_numbers, max_size=4), st.dictionaries(st.text(max_size=5), nasty_numbers, max_size=2),
                   st.sampled_from(["../../x", "/abs", "", "ideal", "vision", "rk2", "zoh", "paper", "corridor"]))


def _plausible(path):
    """Values of the field's own kind near its range (so that many mutated configs are valid and run)."""
    from typing import Literal, get_args, get_origin

    model = C.ExperimentConfig
    parts = path.split(".")
    for p in parts[:-1]:
        ann = model.model_fields[p].annotation
        model = next((a for a in get_args(ann) if isinstance(a, type)), ann) if get_origin(ann) else ann
    f = model.model_fields[parts[-1]]
    ann = f.annotation
    if get_origin(ann) is Literal:
        return st.sampled_from(get_args(ann))
    if ann is bool:
        return st.booleans()
    lo = next((m.ge for m in f.metadata if getattr(m, "ge", None) is not None), None)
    lo = next((m.gt for m in f.metadata if getattr(m, "gt", None) is not None), lo)
    hi = next((m.le for m in f.metadata if getattr(m, "le", None) is not None), None)
    hi = next((m.lt for m in f.metadata if getattr(m, "lt", None) is not None), hi)
    d = f.default if isinstance(f.default, (int, float)) and not isinstance(f.default, bool) else 1.0
    lo = -abs(d) * 2 - 1 if lo is None else lo
    hi = abs(d) * 2 + 1 if hi is None else hi
    if ann is int:
        return st.integers(int(lo) - 1, int(min(hi, lo + 10**6)) + 1)
    if isinstance(f.default, tuple) and f.default and isinstance(f.default[0], float):
        return st.lists(st.floats(-1.0, 1.0), min_size=len(f.default), max_size=len(f.default))
    return st.floats(lo - 0.1 * abs(hi - lo), hi + 0.1 * abs(hi - lo), allow_nan=False)


def _field_values(fields):
    """(field index, value) draws: half plausible for the field, half nasty."""
    return st.integers(0, len(fields) - 1).flatmap(
        lambda i: st.tuples(st.just(i), st.one_of(_safe_plausible(fields[i]), _safe_plausible(fields[i]),
                                                  _safe_plausible(fields[i]), values)))


def _safe_plausible(path):
    try:
        return _plausible(path)
    except Exception:  # noqa: BLE001 - a field whose kind the walker does not know: nasty values only
        return values


def _mutated(data, fields, draws):
    d = json.loads(json.dumps(data))
    for path, value in draws:
        d = C.set_path(d, fields[path % len(fields)], value)
    return d


def _nan_free_if_ok(out):
    from guf.experiments.run import SUMMARY_META

    if out.status == "ok":
        bad = [k for k in SUMMARY_META if isinstance(out.summary[k], float) and not math.isfinite(out.summary[k])]
        assert not bad, f"status ok with NaN metrics {bad}"


@FUZZ
@given(st.lists(_field_values(FIELDS), min_size=1, max_size=3))
def test_validation_accepts_or_names_the_problem(draws):
    """Any mutation of any field: a valid config or one ConfigError line, nothing else."""
    data = _mutated(DEFAULT, FIELDS, draws)
    try:
        cfg = C.validate(data, "fuzz")
    except C.ConfigError as e:
        assert "\n" not in str(e) and str(e).startswith("fuzz: ")
        return
    assert C.loads(cfg.to_toml()) == cfg  # what check accepts round-trips through TOML


@FUZZ
@given(st.lists(_field_values(RUN_FIELDS), min_size=1, max_size=2))
def test_what_validation_accepts_runs(draws):
    """A config validation accepts runs to an outcome (ok, lost_control or diverged) without an exception,
    and an ok run has no NaN figure."""
    from guf.experiments.run import run

    data = _mutated(DEFAULT, RUN_FIELDS, draws)
    try:
        cfg = C.validate(data, "fuzz")
    except C.ConfigError:
        return
    if cfg.duration_ms > 400.0 or cfg.plant.steps_per_beat > 200 or cfg.plant.strips > 40:
        return  # accepted but long: the property is about crashing, not about patience
    out = run(cfg)
    assert out.status in ("ok", "lost_control", "diverged")
    _nan_free_if_ok(out)


toml_text = st.one_of(
    st.text(max_size=200),
    st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
    st.lists(st.tuples(st.sampled_from(FIELDS), values), max_size=4).map(
        lambda kv: "\n".join(f"{k.rsplit('.', 1)[-1]} = {json.dumps(v) if not isinstance(v, float) or math.isfinite(v) else 1}"
                             for k, v in kv)),
)


@FUZZ
@given(toml_text)
def test_config_text_is_a_config_or_one_line(text):
    try:
        C.loads(text, "fuzz.toml")
    except C.ConfigError as e:
        assert "\n" not in str(e)


@settings(FUZZ, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                      HealthCheck.function_scoped_fixture])
@given(cmd=st.sampled_from(["trim", "forces", "envelope"]), vals=st.lists(values, min_size=1, max_size=2))
def test_cli_numbers_are_refused_in_one_line(capsys, cmd, vals):
    """Fast commands with fuzzed numeric options: an answer or one line `guf: error: ...`, exit 0, 1 or 2."""
    from guf.cli import main

    opt = {"trim": ["--speed-m-s"], "forces": ["--frequency-hz", "--pitch-deg"], "envelope": ["--max-speed-m-s"]}[cmd]
    args = [cmd]
    for o, v in zip(opt, vals):
        args += [o, str(v)]
    if cmd == "trim":
        args.append("--json")
    with pytest.raises(SystemExit) as e:
        main(args)
    err = capsys.readouterr().err
    assert e.value.code in (0, 1, 2)
    assert "Traceback" not in err
    if e.value.code == 2:
        assert err.startswith("guf: error:") or "Usage:" in err or "Error:" in err
