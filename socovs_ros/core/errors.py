"""Errors of the core with one-line messages that name what is wrong."""


class ConfigError(ValueError):
    """A configuration value (scenario field, parameter, target file) is missing or invalid."""


class SingularOrientationError(ValueError):
    """The roll-pitch-yaw transition matrix T (eq. 2.7) is singular: |cos θ| is near 0."""
