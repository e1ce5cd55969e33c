"""The servoing modes, one per file, behind :class:`~.base.Mode`; :data:`MODES` by name.

``conventional`` (the paper's baseline), ``extended`` (the paper's method, the VSTIF) and
``dynamic-broyden`` (the landmark-free rival). A fourth mode is a file with a
:class:`~.base.Mode` subclass and its line below (and its name in ``avs_viz.controller.config.MODES``,
which the settings are checked against).
"""

from __future__ import annotations

from ...errors import ConfigError
from .base import FeedForward, Mode, ModeHost
from .conventional import ConventionalMode
from .dynamic_broyden import DynamicBroydenMode
from .extended import ExtendedMode

__all__ = ["MODES", "FeedForward", "Mode", "ModeHost", "mode_class"]

#: every mode by its name (``ControllerConfig.mode``)
MODES: dict[str, type[Mode]] = {
    ConventionalMode.name: ConventionalMode,
    ExtendedMode.name: ExtendedMode,
    DynamicBroydenMode.name: DynamicBroydenMode,
}


def mode_class(name: str) -> type[Mode]:
    """The mode called ``name``; an unknown name is a ``ConfigError``."""
    try:
        return MODES[name]
    except KeyError:
        raise ConfigError(f"unknown mode {name!r}; choose one of {', '.join(MODES)}") from None
