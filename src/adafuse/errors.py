"""Exceptions shared by the library and the command line."""

from __future__ import annotations


class AdafuseError(Exception):
    """Base class of the errors this library raises on purpose."""


class ShapeError(AdafuseError, ValueError):
    """An argument has the wrong shape; the message names the argument and its shape."""


class CalibrationError(AdafuseError, ValueError):
    """A calibration file or camera is malformed or degenerate; the message names the file/key/camera."""


class ConfigError(AdafuseError, ValueError):
    """A config file has an unknown key or a value of the wrong type; the message names the key."""


class MissingDependencyError(AdafuseError, RuntimeError):
    """An optional model or package is missing; the message is one line with the command that installs it."""
