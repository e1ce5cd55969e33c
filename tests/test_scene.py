"""Scenes as data: the presets in assets/scenes/, their validation, flags over scenes."""

import tomllib
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from avs_viz.cli import build_parser, run_config_from_args
from avs_viz.config import SCENE_FIELDS, RunConfig, WorldConfig
from avs_viz.errors import ConfigError
from avs_viz.scene import assets_dir, load_scene, scene_names, scene_path, scene_run, scene_world
from avs_viz.world.world import World

ROOT = Path(__file__).resolve().parents[1]


def _write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_the_presets_are_found_in_the_repository():
    assert assets_dir() == ROOT / "assets"
    assert {"default", "paper"} <= set(scene_names())
    assert scene_path("paper") == ROOT / "assets" / "scenes" / "paper.toml"


def test_the_default_scene_is_worldconfigs_defaults_key_by_key():
    """default.toml writes every scene field out, each equal to WorldConfig's default (so
    the file a user copies tells the truth, and neither drifts from the other)."""
    written = tomllib.loads((ROOT / "assets" / "scenes" / "default.toml").read_text())
    assert set(written) - {"description"} == set(SCENE_FIELDS)
    defaults = WorldConfig()
    for key in SCENE_FIELDS:
        assert written[key] == getattr(defaults, key), key
    assert load_scene("default") == {k: getattr(defaults, k) for k in SCENE_FIELDS}


def test_scene_fields_are_worldconfig_fields_and_no_run_settings():
    names = {f.name for f in fields(WorldConfig)}
    assert set(SCENE_FIELDS) <= names
    # what the target does, how it is seen and injected faults belong to the run
    assert not set(SCENE_FIELDS) & {
        "path",
        "speed_mm_s",
        "amplitude_m",
        "vision",
        "noise_px",
        "occlusions",
        "moving_landmark",
    }


def test_the_paper_scene_is_the_papers_section_5():
    """3 references about 1.4 m away, 5 calibration marks, the target about 1.5 m away."""
    s = load_scene("paper")
    assert s["landmarks"] == 3 and s["calibration_marks"] == 5
    assert s["landmark_distance"] == 1.4 and s["target_distance"] == 1.5
    w = World(scene_world("paper"), np.random.default_rng(0))
    rig = w.T_world_rig0
    depth = lambda p: (np.asarray(p) - rig[:3, 3]) @ rig[:3, 2]  # along the rig's optical axis [m]
    assert depth(w.target_start) == pytest.approx(1.5, abs=1e-12)
    assert len(w.landmarks) == 3 and np.all(np.abs(depth(w.landmarks) - 1.4) <= 0.3)  # the ring's depth spread
    p = w.project(margin=20.0)
    assert p.target_visible and p.landmarks_visible.all() and p.calibration_visible.all()
    assert len(p.calibration_left) == 5


def test_the_paper_scene_says_the_paper_used_its_own_model():
    """A scene may hold any setting: the paper's names its 3x3 model, which fits its 3 references."""
    run = scene_run("paper")
    assert run.world.landmarks == 3 and run.controller.model == "paper"
    # a setting given over the scene wins, and a model that does not fit 3 landmarks says so
    with pytest.raises(ConfigError, match="needs at least 5 landmarks, got 3 .models that fit 3: paper"):
        scene_run("paper", model="projective")
    run = scene_run("paper", model="paper", speed_mm_s=600.0)
    assert run.world.landmarks == 3 and run.controller.model == "paper" and run.world.speed_mm_s == 600.0
    # a base run keeps its own settings; the scene replaces only the scene's fields
    base = RunConfig(duration=5.0, seed=3).with_(vision="geometric", landmarks=20, focal_px=400.0)
    run = scene_run("paper", base, model="paper")
    assert (run.duration, run.seed, run.world.vision) == (5.0, 3, "geometric")
    assert run.world.landmarks == 3 and run.world.focal_px == 324.0


def test_a_file_sets_only_its_keys_over_the_defaults(tmp_path):
    p = _write(tmp_path, '# a lab\ndescription = "two metres"\nlandmarks = 8\nfocal_px = 400\ntarget_distance = 2.0\n')
    s = load_scene(p)
    assert s["landmarks"] == 8 and s["focal_px"] == 400.0 and isinstance(s["focal_px"], float)
    assert s["target_distance"] == 2.0 and s["baseline"] == WorldConfig().baseline
    assert load_scene(str(p)) == s  # a path as text: it has a suffix
    # no suffix but a slash: a file too
    _write(tmp_path, "landmarks = 9\n", name="lab")
    assert load_scene(f"{tmp_path}/lab")["landmarks"] == 9


@pytest.mark.parametrize(
    "text, words",
    [
        ("landmark = 3\n", ["unknown setting 'landmark' (did you mean 'landmarks'?)", "--settings lists them"]),
        ("landmarks = 3.0\n", ["landmarks (world.landmarks) must be a whole number ([3, 100]), got 3.0 (float)"]),
        ("landmarks = true\n", ["landmarks (world.landmarks) must be a whole number"]),
        ('focal_px = "324"\n', ["focal_px (world.focal_px) must be a number ((0, inf) px), got '324' (str)"]),
        ("focal_px = nan\n", ["focal_px (world.focal_px) must be a number"]),
        ("arm = 5\n", ["arm (world.arm) must be text (one of panda, ur5), got 5 (int)"]),
        ('arm = "pa10"\n', ["unknown arm (world.arm) 'pa10'; choose one of panda, ur5"]),
        ("baseline = 5.0\n", ["baseline (world.baseline) must be in [0.01, 1] m, got 5"]),
        ("landmarks = 2\n", ["landmarks (world.landmarks) must be in [3, 100], got 2"]),
        ("landmarks = 3\ncalibration_marks = 4\n", ["calibration_marks, landmarks do not fit together", ">= 8 marks"]),
        ("description = 3\n", ["description must be a string"]),
        ("# ok\nlandmarks = 3\nfocal_px = = 2\n", ["TOML syntax error", "line 3"]),
        ("[rig]\nbaseline = 0.1\n", ["unknown setting 'rig.baseline' (did you mean 'world.baseline'?)"]),
        ("[controller]\nmodel = 3\n", ["controller.model must be text"]),
    ],
)
def test_bad_scene_files_name_the_file_the_key_and_the_reason(tmp_path, text, words):
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_scene(p)
    msg = str(e.value)
    assert msg.startswith(str(p)) and "\n" not in msg
    for w in words:
        assert w in msg


def test_a_file_that_is_not_text_is_refused(tmp_path):
    p = tmp_path / "scene.toml"
    p.write_bytes(b'landmarks = 3\ndescription = "\xff"\n')
    with pytest.raises(ConfigError, match="not UTF-8 text .byte 29"):
        load_scene(p)


def test_unknown_presets_and_missing_files_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="unknown scene 'lab'; presets: default, paper"):
        load_scene("lab")
    with pytest.raises(ConfigError, match="scene file not found"):
        load_scene("lab.toml")
    with pytest.raises(ConfigError, match="scene file not found"):
        load_scene(tmp_path / "no" / "such")


def _run(*argv):
    return run_config_from_args(build_parser().parse_args(list(argv)))


def test_explicit_flags_override_the_scene_and_only_they_do(tmp_path):
    assert _run("--scene", "paper", "--model", "paper").world.landmarks == 3
    assert _run("--landmarks", "5", "--scene", "paper", "--model", "paper").world.landmarks == 5
    assert _run("--scene", "paper", "--model", "paper", "--landmarks", "12").world.landmarks == 12  # = the default
    p = _write(tmp_path, 'arm = "ur5"\nlandmarks = 7\nbaseline = 0.2\n')
    run = _run("--scene", str(p))
    assert (run.world.arm, run.world.landmarks, run.world.baseline) == ("ur5", 7, 0.2)
    assert _run("--scene", str(p), "--arm", "panda").world.arm == "panda"
    # without --scene: WorldConfig's defaults, which the default scene repeats
    assert _run().world == WorldConfig() == _run("--scene", "default").world


def test_the_package_data_ships_the_presets():
    """A normal (non-editable) install gets assets/ as the package avs_viz.assets."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "avs_viz.assets" in cfg["packages"] and cfg["package-dir"]["avs_viz.assets"] == "assets"
    assert any(Path("scenes/paper.toml").match(g) for g in cfg["package-data"]["avs_viz.assets"])
