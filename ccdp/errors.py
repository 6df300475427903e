"""User-facing errors.

Every error that a user can cause by bad input (a malformed recipe, an unknown
name, a missing or corrupt file) is a :class:`CCDPError`. The CLI turns it into
one line on stderr and exit status 2, with no traceback.
"""

from __future__ import annotations


class CCDPError(Exception):
    """Bad input: reported to the user as one line, exit status 2."""


class RecipeError(CCDPError):
    """A recipe problem, located by file and dotted key path (``graph.terms[1].weight``)."""

    def __init__(self, message: str, key: str | None = None, source: str | None = None):
        self.message = message
        self.key = key
        self.source = source
        super().__init__(str(self))

    def __str__(self) -> str:
        where = []
        if self.source:
            where.append(str(self.source))
        if self.key:
            where.append(self.key)
        prefix = ": ".join(where)
        return f"{prefix}: {self.message}" if prefix else self.message

    def located(self, source: str | None = None, prefix: str | None = None) -> "RecipeError":
        """The same error with a file name and/or a key prefix filled in."""
        key = self.key
        if prefix:
            key = f"{prefix}.{key}" if key and not key.startswith("[") else f"{prefix}{key or ''}"
        return RecipeError(self.message, key=key, source=source or self.source)


class DataError(CCDPError):
    """A missing, truncated or inconsistent dataset."""


class CheckpointError(CCDPError):
    """A missing or corrupt checkpoint / run directory."""


class OutputError(CCDPError):
    """An output place that cannot be written, is of the wrong kind, or holds something ccdp did not write."""


class PolicyInputError(CCDPError):
    """An observation or an outcome that a policy cannot act on (wrong type, batch size, non-finite values)."""
