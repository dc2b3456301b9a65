"""Exceptions whose messages are meant for the user (printed without traceback by the CLI)."""


class UserError(RuntimeError):
    """Bad input or a failed external step; the message says what and where."""


class EngineError(UserError):
    """LIGGGHTS (or the launcher) failed; the message quotes its ERROR line and the log path."""
