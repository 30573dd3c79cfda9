"""Plain-text tables for the terminal."""

from __future__ import annotations


def table(headers: list[str], rows: list[list], title: str | None = None) -> str:
    """A right-aligned monospace table; floats are formatted by the caller."""
    cells = [[str(c) for c in r] for r in rows]
    widths = [max([len(h)] + [len(r[k]) for r in cells]) for k, h in enumerate(headers)]
    line = "  ".join(h.rjust(w) for h, w in zip(headers, widths))
    out = [title] if title else []
    out += [line, "-" * len(line)]
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    return "\n".join(out)
