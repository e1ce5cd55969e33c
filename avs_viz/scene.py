"""Scenes as data: a set-up in TOML, the lowest layer of a run's settings.

A scene file holds settings (``avs_viz.config``: by path, alias or field name, or in tables
such as ``[controller]``) and an optional ``description``; every scene describes the
physical set-up (:data:`~avs_viz.world.config.SCENE_FIELDS`: arm, stereo rig, marks, the
target's start) and may hold any other setting, the controller's included: the paper's
scene says that the paper used its 3x3 model. The presets are ``assets/scenes/*.toml``
(``default``: 12 landmarks and 5 calibration marks; ``paper``: the paper's Sec. 5, 3
references at 1.4 m, 5 calibration marks, the target at 1.5 m, the ``paper`` model).

>>> run = scene_run("paper")  # doctest: +SKIP
>>> run.world.landmarks, run.controller.model  # doctest: +SKIP
(3, 'paper')
"""

from __future__ import annotations

from pathlib import Path

from .assets import assets_dir, scene_names, scene_path
from .config import SCENE, RunConfig, WorldConfig, resolve, scene_settings
from .errors import ConfigError

__all__ = ["assets_dir", "load_scene", "scene_names", "scene_path", "scene_run", "scene_world"]


def load_scene(name_or_path: str | Path) -> dict:
    """The scene's :class:`~avs_viz.config.WorldConfig` fields, every one of
    :data:`~avs_viz.world.config.SCENE_FIELDS` (the file's values over the defaults).

    Raises ``ConfigError`` with the file, the key and the reason: a TOML syntax error (with
    its line), an unknown key (the closest setting named), a wrong type, a value out of
    range, or keys that do not fit together (e.g. fewer than 8 marks for the rectification).
    """
    values = scene_settings(name_or_path)
    where = str(scene_path(name_or_path))
    try:
        run = resolve({SCENE: str(name_or_path)}, base=_lenient())
    except ConfigError as e:
        keys = ", ".join(sorted(k.rpartition(".")[2] for k in values))
        raise ConfigError(f"{where}: {keys} do not fit together: {e}") from None
    from .world.config import SCENE_FIELDS

    return {k: getattr(run.world, k) for k in SCENE_FIELDS}


def _lenient() -> RunConfig:
    """The defaults with the model that fits any landmark count, so that a scene's world is
    checked on its own (the model a run uses is checked with the run)."""
    return RunConfig().with_(model="paper")


def scene_world(name_or_path: str | Path, **changes) -> WorldConfig:
    """A :class:`~avs_viz.config.WorldConfig` of the scene, with other fields (``path``,
    ``speed_mm_s``, ``vision``, ...) or scene fields overridden by ``changes``."""
    world = resolve({SCENE: str(name_or_path)}, base=_lenient()).world
    from dataclasses import replace

    return replace(world, **changes)


def scene_run(name_or_path: str | Path, base: RunConfig | None = None, **changes) -> RunConfig:
    """``base`` (default ``RunConfig()``) on the scene: the scene's settings replace the
    base's, then ``changes`` (any setting by field name, path or alias) apply on top, all
    validated together."""
    return resolve({SCENE: str(name_or_path)}, changes, base=base)
