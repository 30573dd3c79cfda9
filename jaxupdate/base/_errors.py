"""Errors raised at the edge of the engine.

Bad input is refused at once with one line naming the file and the field
(or the argument): `InputError` carries both so that the CLI can print
`file: field: what is wrong` and exit with code 2.
"""

from __future__ import annotations


class InputError(ValueError):
    """A file or an argument that the engine refuses.

    **Arguments:**

    - `message`: what is wrong, in plain words.
    - `source`: the file (or `"argument"` / the argument's name) it came from.
    - `field`: the key, column or index inside the source, e.g. `nodes[3]`.
    """

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        self.message = message
        self.source = source
        self.field = field
        super().__init__(self.one_line())

    def one_line(self) -> str:
        parts = [p for p in (self.source, self.field) if p]
        text = " ".join(self.message.split())
        return ": ".join([*parts, text]) if parts else text

    def at(self, source: str | None = None, field: str | None = None) -> "InputError":
        """The same error with the source and/or field filled in where missing."""
        return InputError(
            self.message,
            source=self.source or source,
            field=self.field or field,
        )


class NumericalError(RuntimeError):
    """A model the numerics cannot treat: a mechanism, a non-positive-definite mass."""


#: Longest quotation of a user's value in a refusal: enough to recognize it,
#: short enough that the message stays one readable line.
EXCERPT_CHARS = 60


def excerpt(value, limit: int = EXCERPT_CHARS) -> str:
    """`repr(value)`, cut to `limit` characters with `...` (a refusal quotes a value, not a whole document)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
