"""Exception types shared by the whole package.

Every error raised on bad input derives from :class:`ManwayError`, so a caller can catch the
package's own errors apart from bugs. Each carries the offending field and value in its message.
"""

from __future__ import annotations

__all__ = ["ConfigError", "GeometryError", "ManwayError", "CommandError"]


class ManwayError(ValueError):
    """Base class of the package's input errors."""


class GeometryError(ManwayError):
    """A manway, tray or column that cannot exist (non-positive size, hole outside the tray...)."""


class ConfigError(ManwayError):
    """A malformed or out-of-range configuration value (experiment file, override, parameter)."""


class CommandError(ManwayError):
    """A command of the wrong shape or with non-finite entries (NaN, inf)."""
