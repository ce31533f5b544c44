"""The one exception bag tools raise; its message is the line a user reads."""


class BagError(RuntimeError):
    """A bag cannot be read or written as asked (missing, truncated, unknown type...)."""
