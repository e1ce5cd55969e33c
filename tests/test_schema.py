"""The one settings schema: every setting declared once, named by path, alias or field name,
resolved with one precedence, and the committed rows' keys unchanged by it."""

import json
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest

from avs_viz import experiments as ex
from avs_viz.config import SCHEMA, RunConfig, canonical, config_dict, entry, resolve, settings_of
from avs_viz.controller.config import ControllerConfig
from avs_viz.errors import ConfigError
from avs_viz.tracker import TrackerConfig
from avs_viz.world.config import WorldConfig

ROOT = Path(__file__).resolve().parents[1]


def _app(*args, timeout=120):
    return subprocess.run(
        [sys.executable, str(ROOT / "app.py"), *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def test_every_field_of_every_owner_is_one_setting_of_the_schema():
    paths = set(SCHEMA)
    owners = (("run", RunConfig), ("world", WorldConfig), ("controller", ControllerConfig), ("tracker", TrackerConfig))
    for owner, cls in owners:
        for f in fields(cls):
            if f.name in ("world", "controller", "tracker"):
                continue
            assert f"{owner}.{f.name}" in paths
            e = SCHEMA[f"{owner}.{f.name}"]
            assert e.setting.help and e.default == getattr(cls(), f.name) if owner != "run" else True
    aliases = [e.alias for e in SCHEMA.values() if e.alias]
    assert len(aliases) == len(set(aliases))  # one setting per alias


def test_an_alias_a_path_and_a_field_name_name_the_same_setting_in_their_units():
    by_alias = resolve({"servo_lag": 16})
    by_path = resolve({"world.servo_tau_s": 0.016})
    by_name = resolve({"servo_tau_s": 0.016})
    assert by_alias == by_path == by_name and by_alias.world.servo_tau_s == 0.016
    assert entry("null_gain") is SCHEMA["controller.null_gain"] is entry("controller.null_gain")
    # one canonical form (the rows' settings) whatever the spelling
    assert canonical({"servo_lag": 16}) == canonical({"world.servo_tau_s": 0.016}) == {"seed": 0, "servo_lag": 16.0}
    assert canonical({"null_gain": 0.5}) == {"controller.null_gain": 0.5, "seed": 0}
    # a default given is left out; an alias whose flag has no default of its own is kept
    assert canonical({"mode": "extended", "speed": 150, "landmarks": 12}) == {"landmarks": 12, "seed": 0}


def test_the_precedence_is_scene_then_preset_then_settings(tmp_path):
    scene = tmp_path / "lab.toml"
    scene.write_text('landmarks = 7\nplant = "paper"\nservo_lag = 30\n[controller]\ngain = 4.0\n')
    run = resolve({"scene": str(scene)})
    assert (run.world.landmarks, run.world.plant, run.world.servo_tau_s, run.controller.gain) == (7, "paper", 0.03, 4.0)
    assert run.world.accel_limit == 7.5  # the preset's other values
    # the settings' preset replaces the scene's plant values, then their own values apply
    run = resolve({"scene": str(scene), "plant": "ideal", "exposure": 5, "landmarks": 9})
    assert (run.world.servo_tau_s, run.world.exposure_s, run.world.landmarks, run.controller.gain) == (
        0.0,
        0.005,
        9,
        4.0,
    )
    # a later layer wins over an earlier one
    assert resolve({"gain": 2.0}, {"controller.gain": 3.0}).controller.gain == 3.0


@pytest.mark.parametrize(
    "settings, words",
    [
        ({"controller.null_gian": 1}, "unknown setting 'controller.null_gian' (did you mean 'controller.null_gain'?)"),
        ({"gain": -1.0}, "gain (controller.gain) must be in [0, inf) 1/s, got -1"),
        ({"servo_lag": 2000}, "servo_lag (world.servo_tau_s) must be in [0, 1000] ms, got 2000"),
        ({"world.vision": "lidar"}, "unknown world.vision 'lidar'; choose one of render, geometric"),
        ({"controller.guard": "yes"}, "controller.guard must be true or false"),
        ({"latency": 2.5}, "latency (controller.latency_ticks) must be a whole number ([0, 30] ticks)"),
    ],
)
def test_a_bad_name_or_value_says_the_setting_and_its_range(settings, words):
    with pytest.raises(ConfigError) as e:
        resolve(settings)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_set_on_the_command_line_reaches_any_setting_and_refuses_a_bad_one():
    p = _app(
        "--headless",
        "--vision",
        "geometric",
        "--duration",
        "1.5",
        "--set",
        "controller.null_gain=0.25",
        "--set",
        "null_speed_max=inf",
        "--set",
        "world.target_distance=1.6",
        "--json",
        "-",
    )
    assert p.returncode == 0, p.stderr
    cfg = json.loads(p.stdout)["config"]
    assert cfg["controller.null_gain"] == 0.25 and cfg["controller.null_speed_max"] == "inf"
    assert cfg["world.target_distance"] == 1.6 and cfg["world.vision"] == "geometric"
    for bad, words in (
        ("controller.gian=1", "unknown setting 'controller.gian'"),
        ("controller.gain=fast", "'fast' is not a number"),
        ("controller.rho=1.5", "controller.rho must be in (0, 1], got 1.5"),
        ("gain", "expected PATH=VALUE"),
    ):
        p = _app("--headless", "--set", bad)
        assert p.returncode == 2 and words in p.stderr and "Traceback" not in p.stderr, (bad, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1


def test_settings_lists_every_path_with_its_unit_range_default_and_alias():
    p = _app("--settings")
    assert p.returncode == 0
    lines = p.stdout.splitlines()
    for path, e in SCHEMA.items():
        line = next(ln for ln in lines if ln.split()[0] == path)
        if e.alias:
            assert e.flag in line
        if e.setting.unit:
            assert e.setting.unit in line
    row = next(ln for ln in lines if ln.startswith("world.servo_tau_s "))
    assert "--servo-lag [ms]" in row and "[0, 1]" in row
    assert "defaults < scene < presets (plant, controller)" in p.stdout


def test_the_papers_scene_runs_with_its_own_model():
    p = _app("--headless", "--scene", "paper", "--vision", "geometric", "--duration", "1.5", "--json", "-")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert (r["model"], r["landmarks"]) == ("paper", 3) and r["config"]["controller.model"] == "paper"


def test_the_config_object_holds_every_setting_and_reads_back():
    run = resolve({"plant": "paper", "speed": 900, "null_gain": 0.5, "seed": 4})
    cfg = config_dict(run)
    assert set(cfg) == set(SCHEMA)
    json.dumps(cfg, allow_nan=False)
    assert resolve(cfg) == run  # the config object is settings too
    assert resolve(settings_of(run)) == run


def test_every_committed_row_keeps_its_settings_and_key():
    """The schema gives every committed row's settings back as they are, and the same key: the
    stores in docs/ stay readable (--report, --rerun, resume)."""
    n = 0
    for runs in sorted(ROOT.glob("docs/**/runs.jsonl")):
        for key, row in ex.read_rows(runs.parent).items():
            assert canonical(row["settings"]) == row["settings"], (runs, key)
            assert ex.run_key(row["settings"]) == key
            resolve(row["settings"])
            n += 1
    assert n > 1000


def test_every_committed_study_file_expands_to_its_rows():
    for copy in sorted(ROOT.glob("docs/**/study.toml")):
        study = ex.load_study(copy)
        rows = ex.read_rows(copy.parent)
        assert {r.key for r in study.unique_runs()} <= set(rows), copy


def test_a_study_takes_paths_aliases_and_field_names():
    text = """seeds = 1
[base]
vision = "geometric"
"controller.null_gain" = 0.5
[grid]
servo_lag = [0, 20]
[[variant]]
name = "no-guard"
"controller.guard" = false
"""
    study = ex.parse_study(text)
    assert [r.settings for r in study.runs] == [
        {"controller.guard": False, "controller.null_gain": 0.5, "seed": 0, "servo_lag": 0.0, "vision": "geometric"},
        {"controller.guard": False, "controller.null_gain": 0.5, "seed": 0, "servo_lag": 20.0, "vision": "geometric"},
    ]
    run = resolve(study.runs[1].settings)
    assert (run.controller.null_gain, run.controller.guard, run.world.servo_tau_s) == (0.5, False, 0.02)


def test_the_avs_viz_command_is_declared():
    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["avs-viz"] == "avs_viz.cli:main"
    from avs_viz.cli import main

    assert main(["settings"]) == 0


def test_the_published_controller_is_a_preset_of_the_switches():
    from avs_viz.controller.config import CONTROLLER_PRESETS

    run = resolve({"controller": "published"})
    c = run.controller
    assert c.preset == "published"
    for name, value in CONTROLLER_PRESETS["published"].items():
        assert getattr(c, name) == value, name
    assert (c.guard, c.drive_id, c.ff_filter, c.null_gain, c.damping) == (False, False, False, 0.0, 0.0)
    # a setting given with the preset overrides it; ours is every default
    assert resolve({"controller": "published", "null_gain": 1.0}).controller.null_gain == 1.0
    assert resolve({"controller": "ours"}).controller == RunConfig().controller.__class__(preset="ours")
    assert canonical({"controller": "published"}) == {"controller": "published", "seed": 0}


def test_a_default_that_overrides_a_scene_or_a_preset_is_part_of_the_key():
    """Two different runs never share a row: a value equal to its default is left out of the
    canonical settings, unless a scene or a preset given with it would set it otherwise."""
    assert canonical({"controller": "published", "guard": True}) != canonical({"controller": "published"})
    assert resolve({"controller": "published", "guard": True}).controller.guard is True
    assert canonical({"scene": "paper", "model": "projective", "landmarks": 5}) == {
        "landmarks": 5,
        "model": "projective",
        "scene": "paper",
        "seed": 0,
    }
    assert canonical({"mode": "extended"}) == {"seed": 0}  # a default over nothing is no setting
    study = ex.load_study(ROOT / "assets" / "studies" / "published-ablation.toml")
    assert len(study.unique_runs()) == len(study.runs)  # every variant is a run of its own


def test_with_takes_the_flags_aliases_and_applies_a_preset_as_resolve_does():
    base = RunConfig()
    # the flag's alias of world.engine, as a study file writes it
    assert base.with_(world="mujoco").world.engine == "mujoco"
    # a preset sets its settings (not only its label); a change given with it wins
    for layers in ({"controller.preset": "published"}, {"world.plant": "paper", "world.exposure_s": 0.0}):
        assert base.with_(**layers) == resolve(layers)
    assert base.with_(controller="published", damping=0.01).controller.damping == 0.01
    with pytest.raises(ConfigError, match="preset"):
        base.with_(controller="nonesuch")
