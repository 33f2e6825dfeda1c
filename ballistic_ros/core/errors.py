"""Errors the core raises: one family, each with a one-line message for the user."""


class BallisticError(Exception):
    """Base of every error the package raises on purpose (message is one line)."""


class ConfigError(BallisticError):
    """A parameter or params file is invalid: which parameter, what was expected."""


class InputError(BallisticError):
    """An input message or sample is malformed (wrong width, fields, stamps)."""


class BagError(BallisticError):
    """A bag cannot be read or lacks what is needed."""
