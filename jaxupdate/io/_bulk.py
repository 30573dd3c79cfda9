"""Nastran bulk data, the syntax: physical lines -> cards with their fields and where they stand.

The bulk-data rules (MSC Nastran Quick Reference Guide, "Bulk Data Entry
Format"): a card is ten fields; small field is 8 characters per field,
large field (a name ending in `*`) 16 characters for the data fields, so a
card's eight data fields take two physical lines; free field separates
fields with commas (`GRID,1,,0.,0.,0.`). A line continues the card above when
its first field is blank or starts with `+` or `*` (a large-field
continuation); continuation markers are not matched, the cards must be in
order (sorted decks with continuations elsewhere are not read). `$` starts a
comment, `INCLUDE 'file'` inserts a file (relative to the including deck),
everything up to `BEGIN BULK` is executive and case control (read only for
the `SPC = n` selection, the `SET n = ...` sets and the output requests that
select them, `DISP = n`, up to an `OUTPUT(PLOT)`-like section, whose sets
are plot sets), `ENDDATA` ends the deck. A comment
`$ jaxupdate: units = N-mm-t` declares the deck's system of units (the
contract's `units`; SI otherwise). Reals may use Nastran's
shorthand, `1.-3` = `1.0e-3`, `7.85-9`, `2.+5`, `1.5D-3`.

`Card.fields` are the data fields as text (blank: `""`), eight per logical
line in order, so field `k` of the QRG (2..9 on the first line, 2..9 on the
first continuation, ...) is `fields[k - 2]`, `fields[8 + k - 2]`, ...
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from ..base._errors import InputError

#: A deck INCLUDEs at most this deep (a file including itself is a cycle).
MAX_INCLUDE_DEPTH = 20
_SHORT_EXP = re.compile(r"^([+-]?(?:\d+\.?\d*|\.\d+))([+-]\d+)$")
_SPC_SELECT = re.compile(r"^\s*SPC\s*=\s*(\d+)\s*$", re.IGNORECASE)
#: A deck says its system of units (contract v1.1 `units`) in a comment: `$ jaxupdate: units = N-mm-t`.
_UNITS = re.compile(r"^\s*\$\s*jaxupdate\s*:?\s*units\s*=\s*[\"']?([A-Za-z-]+)", re.IGNORECASE)
_SET_CASE = re.compile(r"^\s*SET\s+(\d+)\s*=(.*)$", re.IGNORECASE)
#: A case-control command that selects a set (`DISPLACEMENT(PRINT) = 5`): its name and the set id.
_SET_REQUEST = re.compile(r"^\s*([A-Z][A-Z0-9]*)\s*(?:\([^)]*\))?\s*=\s*(\d+)\s*$", re.IGNORECASE)
#: The case control's output requests that take a set id (QRG, "Case Control Commands"; a command is
#: known by its first four characters): of grids, elements, frequencies, times or modes alike.
OUTPUT_REQUESTS = ("DISPLACEMENT", "VECTOR", "VELOCITY", "ACCELERATION", "SPCFORCES", "MPCFORCES", "OLOAD",
                   "GPFORCE", "GPKE", "GPSTRESS", "GPSDCON", "ESE", "EKE", "EDE", "FORCE", "ELFORCE", "STRESS",
                   "ELSTRESS", "STRAIN", "ELSDCON", "NLSTRESS", "SDISPLACEMENT", "SVECTOR", "SVELOCITY",
                   "SACCELERATION", "THERMAL", "FLUX", "ENTHALPY", "HDOT", "MPRES", "BOUTPUT", "NOUTPUT",
                   "HOUTPUT", "MODALKE", "MODALSE", "OFREQUENCY", "OTIME", "OMODES", "CMSENERGY", "ELSUM")
_OUTPUT_KEYS = frozenset(n[:4] for n in OUTPUT_REQUESTS)
#: The structured sections after the case control proper (plot sets there are of another numbering).
_PLOT_SECTION = re.compile(r"^\s*OUTPUT\s*\(\s*(PLOT|XYPLOT|XYOUT|POST)", re.IGNORECASE)
#: A deck names a set for `--groups deck`: `$ jaxupdate: set 5 = DECK_BEAMS`.
_SET_NAME = re.compile(r"^\s*\$\s*jaxupdate\s*:?\s*set\s+(\d+)\s*=\s*[\"']?([A-Za-z_][A-Za-z0-9_-]*)", re.IGNORECASE)


@dataclasses.dataclass(frozen=True)
class Line:
    """One physical line of the deck: its file, 1-based number and text (without the newline)."""

    file: str
    number: int
    text: str
    eol: str = "\n"


@dataclasses.dataclass
class Card:
    """One bulk-data card: upper-case name (without `*`), data fields, where it stands.

    `lines` are the indices into `Deck.lines` of its physical lines, `style`
    is `"small"`, `"large"` or `"free"` (of its first line).
    """

    name: str
    fields: list[str]
    file: str
    line: int
    lines: list[int]
    style: str

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}"

    def field(self, k: int) -> str:
        """Field `k` (0-based over the data fields), `""` when absent."""
        return self.fields[k] if k < len(self.fields) else ""

    def error(self, message: str, ident=None) -> InputError:
        label = self.name if ident is None else f"{self.name} {ident}"
        return InputError(message, source=self.where, field=label)

    def integer(self, k: int, what: str, default=None, ident=None) -> int | None:
        text = self.field(k).strip()
        if not text:
            if default is None:
                raise self.error(f"{what} (field {_qrg(k)}) is blank", ident or self.field(0).strip() or None)
            return default
        try:
            return int(text)
        except ValueError:
            raise self.error(f"{what} (field {_qrg(k)}) must be an integer, got {text!r}",
                             ident or self.field(0).strip() or None) from None

    def real(self, k: int, what: str, default=None, ident=None) -> float | None:
        text = self.field(k).strip()
        if not text:
            if default is None:
                raise self.error(f"{what} (field {_qrg(k)}) is blank", ident or self.field(0).strip() or None)
            return default
        value = nastran_real(text)
        if value is None:
            raise self.error(f"{what} (field {_qrg(k)}) must be a number, got {text!r}",
                             ident or self.field(0).strip() or None)
        return value


def _qrg(k: int) -> str:
    """The QRG's name of 0-based data field `k`: `3` or `cont 1, field 4`."""
    line, pos = divmod(k, 8)
    return str(pos + 2) if line == 0 else f"{pos + 2} of continuation {line}"


def nastran_real(text: str) -> float | None:
    """A Nastran real (or integer) field as a float: `1.5`, `1.5E-3`, `1.5D-3`, `1.5-3`, `.5+2`; `None` if not one."""
    s = text.strip().upper().replace("D", "E")
    m = _SHORT_EXP.match(s)
    if m:
        s = f"{m.group(1)}E{m.group(2)}"
    try:
        return float(s)
    except ValueError:
        return None


@dataclasses.dataclass
class Deck:
    """A parsed deck: every physical line (INCLUDEs expanded), the bulk cards and the case control's SPC set.

    `includes` maps the index of an `INCLUDE` line in `lines` to the range
    `(start, stop)` of the included lines that follow it.
    """

    path: str
    lines: list[Line]
    cards: list[Card]
    spc_sets: list[int]
    includes: dict[int, tuple[int, int]]
    bulk_start: int
    end: int
    units: str = "SI"
    #: case-control `SET n = ...`: `n -> (text of the list, "file:line")`, continuation lines joined
    case_sets: dict = dataclasses.field(default_factory=dict)
    #: `$ jaxupdate: set n = NAME` comments: `n -> (NAME, "file:line")`
    set_names: dict = dataclasses.field(default_factory=dict)
    #: case-control output requests of a set (`DISP = 5`): `n -> "DISP at file:line"` (the first)
    output_sets: dict = dataclasses.field(default_factory=dict)


def _read_lines(path: Path, out: list[Line], includes: dict, depth: int, chain: tuple) -> None:
    src = str(path)
    if depth > MAX_INCLUDE_DEPTH or path.resolve() in chain:
        raise InputError("INCLUDE cycle (a file includes itself)", source=src)
    try:
        raw = path.read_bytes().decode("latin-1")
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", source=src) from None
    # split at line feeds only (str.splitlines would also split at \x85, \x0c, ... of latin-1 text)
    kept = [piece for piece in re.split(r"(?<=\n)", raw) if piece]
    texts = [t.rstrip("\r\n") for t in kept]
    k = 0
    while k < len(texts):
        text = texts[k]
        out.append(Line(src, k + 1, text, kept[k][len(text):]))
        if text[:7].upper() == "INCLUDE" and (len(text) == 7 or text[7] in " \t'\""):
            here = len(out) - 1
            name, k = _include_name(texts, k, src)
            target = (path.parent / name) if not Path(name).is_absolute() else Path(name)
            if not target.is_file():
                raise InputError(f"INCLUDE {name!r}: no such file (looked for {target})", source=f"{src}:{k + 1}",
                                 field="INCLUDE")
            start = len(out)
            _read_lines(target, out, includes, depth + 1, chain + (path.resolve(),))
            includes[here] = (start, len(out))
        k += 1


def _include_name(texts, k, src):
    """The file name of an INCLUDE at line `k` (a quoted name may continue on the next lines)."""
    rest = texts[k][7:].split("$", 1)[0].strip()
    if not rest.startswith(("'", '"')):
        if not rest:
            raise InputError("INCLUDE without a file name", source=f"{src}:{k + 1}", field="INCLUDE")
        return rest, k
    quote, body = rest[0], rest[1:]
    while quote not in body:
        k += 1
        if k >= len(texts):
            raise InputError("INCLUDE: the quoted file name is not closed", source=src, field="INCLUDE")
        body += texts[k].strip()
    return body.split(quote, 1)[0].strip(), k


def _split(text: str):
    """Fields of one physical line: `(first, data, style)`; data are up to 8 (small, free) or 4 (large) fields."""
    body = text.split("$", 1)[0].rstrip().expandtabs(8)
    if "," in body[:80] or "," in body:
        parts = [p.strip() for p in body.split(",")]
        first = parts[0]
        width = 4 if first.endswith("*") else 8
        data = parts[1 : 1 + width]
        if len(parts) > 2 + width:
            raise ValueError(f"free-field line with more than {width} data fields and a continuation field")
        return first, data + [""] * (width - len(data)), "free"
    first = body[:8].strip()
    if first.endswith("*"):
        data = [body[8 + 16 * i : 24 + 16 * i].strip() for i in range(4)]
        return first, data, "large"
    data = [body[8 + 8 * i : 16 + 8 * i].strip() for i in range(8)]
    return first, data, "small"


def _is_blank(text: str) -> bool:
    body = text.split("$", 1)[0]
    return not body.strip()


def parse_deck(path) -> Deck:
    """Read a bulk-data deck into its cards (syntax only; the cards' meaning is `_nastran`'s)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", source=str(path))
    lines: list[Line] = []
    includes: dict[int, tuple[int, int]] = {}
    _read_lines(path, lines, includes, 0, ())
    bulk = next((k for k, ln in enumerate(lines) if re.match(r"^\s*BEGIN\s+BULK", ln.text, re.IGNORECASE)), None)
    spc_sets = []
    if bulk is not None:
        for ln in lines[:bulk]:
            m = _SPC_SELECT.match(ln.text.split("$", 1)[0])
            if m:
                spc_sets.append(int(m.group(1)))
    start = 0 if bulk is None else bulk + 1
    cards: list[Card] = []
    end = len(lines)
    for k in range(start, len(lines)):
        ln = lines[k]
        if k in includes or _is_blank(ln.text):
            continue
        try:
            first, data, style = _split(ln.text)
        except ValueError as exc:
            raise InputError(str(exc), source=f"{ln.file}:{ln.number}") from None
        upper = first.upper()
        if upper == "ENDDATA":
            end = k
            break
        if upper.startswith(("BEGIN", "INCLUDE")):
            continue
        if not first or first.startswith(("+", "*")):
            if not cards:
                raise InputError("a continuation line without a card before it", source=f"{ln.file}:{ln.number}")
            cards[-1].fields.extend(data)
            cards[-1].lines.append(k)
            continue
        name = upper.rstrip("*")
        if not re.match(r"^[A-Z][A-Z0-9]*$", name):
            raise InputError(f"{first!r} is not a card name", source=f"{ln.file}:{ln.number}")
        cards.append(Card(name, list(data), ln.file, ln.number, [k], style))
    for card in cards:
        # a large-field physical line holds half a logical line: pad so that the
        # last logical line is whole (fields beyond are blank)
        card.fields.extend([""] * (-len(card.fields) % 8))
    units = next((m.group(1) for m in map(_UNITS.match, (ln.text for ln in lines)) if m), "SI")
    names = {}
    for ln in lines:
        m = _SET_NAME.match(ln.text)
        if m:
            names[int(m.group(1))] = (m.group(2), f"{ln.file}:{ln.number}")
    case = _case_control(lines[:bulk] if bulk is not None else [])
    return Deck(str(path), lines, cards, spc_sets, includes, start, end, units, _case_sets(case), names,
                _output_sets(case))


def _case_control(lines) -> list[Line]:
    """The case control proper: the lines before `BEGIN BULK` up to the first `OUTPUT(PLOT)`-like section."""
    stop = next((k for k, ln in enumerate(lines) if _PLOT_SECTION.match(ln.text.split("$", 1)[0])), len(lines))
    return lines[:stop]


def _output_sets(lines) -> dict:
    """The sets that output requests select (`DISP = 5`, `STRESS(PLOT) = 6`): `{n: "DISP at file:line"}`."""
    out = {}
    for ln in lines:
        m = _SET_REQUEST.match(ln.text.split("$", 1)[0])
        if m and m.group(1).upper()[:4] in _OUTPUT_KEYS:
            out.setdefault(int(m.group(2)), f"{m.group(1).upper()} at {ln.file}:{ln.number}")
    return out


def _case_sets(lines) -> dict:
    """The case control's `SET n = 1, 2, 10 THRU 20` (a line ending in a comma continues on the next):
    `{n: (text, where)}`, `text` `None` for an id defined more than once (subcases may each define it)."""
    out, k = {}, 0
    while k < len(lines):
        m = _SET_CASE.match(lines[k].text.split("$", 1)[0])
        if not m:
            k += 1
            continue
        where, text = f"{lines[k].file}:{lines[k].number}", m.group(2).strip()
        while text.endswith(",") and k + 1 < len(lines):
            k += 1
            text += " " + lines[k].text.split("$", 1)[0].strip()
        sid = int(m.group(1))
        # one id per subcase is Nastran's: refused only where the set is to become a group (`_nastran_groups`)
        out[sid] = (None, f"{out[sid][1]} and {where}") if sid in out else (text, where)
        k += 1
    return out


# ---- writing: cards in large field ----


def real16(x: float) -> str:
    """`x` as a Nastran real for a 16-character field: at most 15 characters (one blank keeps the fields apart
    to the eye), with as many digits as fit (10 to 13 significant ones)."""
    x = float(x)
    if x == 0.0:
        return "0."
    text = repr(x)
    if "e" in text:
        mant, exp = text.split("e")
        text = f"{mant if '.' in mant else mant + '.'}E{int(exp)}"
    elif "." not in text:
        text += "."
    if len(text) <= 15:
        return text
    for digits in range(15, 0, -1):
        mant, exp = f"{x:.{digits}E}".split("E")
        short = f"{mant}{int(exp):+d}"
        if len(short) <= 15:
            return short
    raise ValueError(f"{x!r} does not fit 15 characters")


def _field(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (int, str)):
        return str(value)
    return real16(value)


def large_card(name: str, fields: list) -> list[str]:
    """A card in large field: `NAME*` and four 16-character fields a line, `*` continuations."""
    texts = [_field(f) for f in fields]
    while texts and not texts[-1]:
        texts.pop()
    lines = []
    for k in range(0, max(len(texts), 1), 4):
        head = f"{name}*" if k == 0 else "*"
        lines.append((f"{head:<8}" + "".join(f"{t:>16}" for t in texts[k : k + 4])).rstrip())
    return lines
