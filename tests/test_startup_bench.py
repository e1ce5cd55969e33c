"""bench/calibration/startup.py: a cell's row carries the posture offset, ``--set`` changes a
setting of every run, and a bad ``--set`` exits 2 with a one-line message (no timing asserted)."""

import importlib.util
import json
import math
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "calibration" / "startup.py"


@pytest.fixture(scope="module")
def startup():
    spec = importlib.util.spec_from_file_location("startup_bench", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_cell_reports_the_posture_and_set_reaches_every_run(startup, tmp_path, capsys, monkeypatch):
    seen = []
    real = startup.SIMULATIONS["pooled"]

    class Seen(real):
        def __init__(self, run, **kw):
            seen.append(run.controller.null_gain)
            super().__init__(run, **kw)

    monkeypatch.setitem(startup.SIMULATIONS, "pooled", Seen)
    out = tmp_path / "rows.json"
    argv = ["--seeds", "2", "--first-seed", "3", "--noises", "0.3", "--visions", "geometric", "--scenes", "default"]
    argv += ["--duration", "1.5", "--set", "null_gain=0.5", "--json", str(out)]
    assert startup.main(argv) == 0
    text = capsys.readouterr().out
    assert "--set null_gain=0.5" in text and "posture" in text.splitlines()[1]
    rows = json.loads(out.read_text())
    assert [r["seed"] for r in rows] == [3, 4] and seen == [0.5, 0.5]
    for r in rows:
        assert r["started"] and math.isfinite(r["posture_rad"]) and 0.0 < r["posture_rad"] < 1.0


@pytest.mark.parametrize("bad", ["nonsense=1", "null_gain=-1", "null_gain"])
def test_a_bad_setting_exits_2_with_a_message(startup, capsys, bad):
    with pytest.raises(SystemExit) as e:
        startup.main(["--seeds", "1", "--set", bad])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--set" in err and "Traceback" not in err


def test_a_setting_is_parsed_as_a_literal_a_float_a_truth_or_text():
    """The one KEY=VALUE parser of the benches' --set (config.parse_setting)."""
    from avs_viz.config import parse_setting

    assert parse_setting("gain=4") == ("gain", 4) and isinstance(parse_setting("gain=4")[1], int)
    assert parse_setting("x_od=(1, 2, 3, 4)") == ("x_od", (1, 2, 3, 4))
    assert parse_setting("null_speed_max=inf") == ("null_speed_max", math.inf)
    assert parse_setting("ff_fill=false") == ("ff_fill", False) and parse_setting("ff_fill=True") == ("ff_fill", True)
    assert parse_setting("mode=conventional") == ("mode", "conventional")
    for bad in ("gain", "=4"):
        with pytest.raises(ValueError, match="PATH=VALUE"):
            parse_setting(bad)
