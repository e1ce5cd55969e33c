"""Where the shipped data is: the ``assets`` folder (scene presets, studies) and its scene files.

One copy lives in the repository's ``assets/`` (what a user edits; a checkout or an editable
install reads it there), and a wheel ships the same files inside the package as
``avs_viz/assets/`` (``pyproject.toml`` maps the ``avs_viz.assets`` package onto
``assets/``). One copy in the repository, nothing to keep in step, and a normal install
finds its presets without the repository.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from .errors import ConfigError

_PKG = Path(__file__).resolve().parent


def assets_dir() -> Path:
    """The ``assets`` folder: inside the installed package (a wheel), else the repository's
    (a checkout or an editable install)."""
    inside = _PKG / "assets"
    if (inside / "scenes").is_dir():
        return inside
    repo = _PKG.parent
    if (repo / "assets" / "scenes").is_dir() and (repo / "pyproject.toml").is_file():
        return repo / "assets"
    raise ConfigError(
        f"the scene presets are missing: neither {inside / 'scenes'} nor {repo / 'assets' / 'scenes'} exists"
    )


def scene_names() -> tuple[str, ...]:
    """Names of the preset scenes (``assets/scenes/NAME.toml``), sorted."""
    return tuple(sorted(p.stem for p in (assets_dir() / "scenes").glob("*.toml")))


def is_file_name(text: str) -> bool:
    """A name that is a path (a slash or a suffix), not a preset's name."""
    return "/" in text or "\\" in text or bool(Path(text).suffix)


def scene_path(name_or_path: str | Path) -> Path:
    """The file of a scene: a preset's name (``"paper"``), or a path (anything with a suffix
    or a slash, e.g. ``"my.toml"``, ``"./scenes/lab"``)."""
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or is_file_name(text):
        path = Path(text).expanduser()
        if not path.is_file():
            raise ConfigError(f"scene file not found: {text}")
        return path
    path = assets_dir() / "scenes" / f"{text}.toml"
    if not text or not path.is_file():
        raise ConfigError(
            f"unknown scene {text!r}; presets: {', '.join(scene_names())} "
            "(or give a file: a path with a suffix or a slash, e.g. ./my_scene.toml)"
        )
    return path


def read_scene(name_or_path: str | Path) -> tuple[dict, str]:
    """The settings a scene file holds, as written (``description`` left out), and the file's
    name for messages. Tables (``[controller]``) become dotted names (``controller.model``).
    Raises ConfigError on a missing file, bad UTF-8 or a TOML syntax error (with its line)."""
    path = scene_path(name_or_path)
    where = str(path)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{where}: TOML syntax error: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{where}: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise ConfigError(f"{where}: cannot read the scene: {e.strerror or e}") from None
    desc = data.pop("description", "")
    if not isinstance(desc, str):
        raise ConfigError(f"{where}: description must be a string, got {desc!r}")
    out: dict = {}

    def flatten(prefix: str, table: dict) -> None:
        for k, v in table.items():
            if isinstance(v, dict):
                flatten(f"{prefix}{k}.", v)
            else:
                out[prefix + k] = v

    flatten("", data)
    return out, where
