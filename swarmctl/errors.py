"""Exceptions for bad input. The CLI turns any `SwarmctlError` into one line and exit code 2."""


class SwarmctlError(Exception):
    """Base class: an error caused by the user's input, never by a bug."""


class ConfigError(SwarmctlError, ValueError):
    """A configuration key that does not exist, or a value of the wrong type or out of range.

    `key` is the dotted name of the offending entry (e.g. ``env.leader.speed_min``).
    """

    def __init__(self, key: str, message: str):
        self.key = key
        self.message = message
        super().__init__(f"{key}: {message}" if key else message)

    def under(self, prefix: str) -> "ConfigError":
        """The same error with `prefix` prepended to its key."""
        return ConfigError(f"{prefix}{self.key}" if self.key else prefix.rstrip("."), self.message)


class ScenarioError(SwarmctlError, ValueError):
    """A scenario placement with a missing field or an impossible geometry."""


class ActionError(SwarmctlError, ValueError):
    """Actions of the wrong shape or containing NaN/inf."""
