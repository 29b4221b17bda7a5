"""Exceptions raised by bcf_trl."""


class BCFError(Exception):
    """Base class of the errors this package raises on purpose."""


class ConfigError(BCFError, ValueError):
    """A configuration value is invalid; the message names the field."""


class ArenaError(ConfigError):
    """An arena file is malformed; the message names the field."""


class CheckpointError(BCFError):
    """A checkpoint is missing or does not match the requested configuration."""


class ActionError(BCFError, ValueError):
    """An environment was given a non-finite action (a policy or controller bug upstream)."""
