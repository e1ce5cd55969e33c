"""Exceptions raised by avs-viz. Each carries a message meant for the user."""


class AVSError(Exception):
    """Base class of every error avs-viz raises on purpose."""


class ConfigError(AVSError, ValueError):
    """A configuration value is out of range or inconsistent."""


class RectificationError(AVSError, ValueError):
    """Uncalibrated stereo rectification could not be computed from the given points."""


class TransitionFitError(AVSError, ValueError):
    """A stationary-point transition model could not be fitted to the landmarks."""
