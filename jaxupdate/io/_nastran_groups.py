"""Subdomains of a deck from a groups file or from the deck's element sets (`--groups FILE` / `--groups deck`).

By default a deck's subdomains are its properties, `PID<n>`. `--groups`
regroups some or all of the bar, beam and rod elements:

- `--groups FILE.toml`, a groups file with the model file's own key
  (`formats.md`, `[subdomains]`: name -> element ids):

      [subdomains]
      DECK = [1, 2, 3, 4]
      COLUMNS = [10, 11, 12]

  Every id must be a `CBAR`, `CBEAM`, `CROD` or `CONROD` of the deck
  (otherwise: an error naming the file, its line and the id).
- `--groups deck`: the deck's own sets, bulk-data `SET1` (`SID`, ids,
  `THRU`) and case-control `SET n = 1, 2, 10 THRU 20`. Nastran's case-control
  sets serve output requests, and a set of grid ids cannot be told from one
  of element ids but by what the ids are (`SET 5 = 1 THRU 40` for `DISP = 5`
  lists grids whose numbers may well be elements' too). So a case-control
  set that an output request selects (`DISPLACEMENT`, `VELOCITY`,
  `ACCELERATION`, `SPCFORCES`, `MPCFORCES`, `OLOAD`, `GPFORCE`, `ESE`,
  `FORCE`/`ELFORCE`, `STRESS`, `STRAIN`, `OFREQ`, ...: `_bulk.OUTPUT_REQUESTS`,
  in any subcase) is an output set and no subdomain, even when its ids are
  elements (`STRESS = 6` of bars asks for their stresses); so are the sets of
  an `OUTPUT(PLOT)`-like section. A set that a comment line names,
  `$ jaxupdate: set 5 = DECK`, is a group all the same: the comment says so.
  The other sets (bulk `SET1` whatever selects it, case-control sets no
  output request selects, named sets) are candidates: one all of whose ids
  are bar, beam or rod elements becomes subdomain `SET<n>` or its name; any
  other (of grids, of frequencies, with `EXCEPT` or `ALL`) is not a
  subdomain, which a note says.

Elements that no group names keep their `PID<n>` subdomain; an element in
two groups is an error naming both.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from ..base._errors import InputError
from ._nastran_model import id_list

DECK_SETS = "deck"
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")


def _key_line(text: str, name: str) -> int:
    """The line of `name = ...` under `[subdomains]` (1-based; 1 when it cannot be told)."""
    inside = False
    for k, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if s.startswith("["):
            inside = s.replace(" ", "") in ("[subdomains]",)
            continue
        if inside and re.match(rf"^[\"']?{re.escape(name)}[\"']?\s*=", s):
            return k
    return 1


def read_groups_file(path) -> list[tuple[str, list[int], str]]:
    """The groups of a groups file: `(name, element ids, "file:line")` in the file's order."""
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or exc
        raise InputError(f"cannot read: {why}", source=src, field="--groups") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not a TOML file: {exc}", source=src, field="--groups") from None
    extra = sorted(set(data) - {"subdomains"})
    if extra or not isinstance(data.get("subdomains"), dict) or not data["subdomains"]:
        raise InputError("a groups file has one table, [subdomains] (name = [element ids])"
                         + (f"; unknown keys: {', '.join(extra)}" if extra else ""), source=src, field="subdomains")
    out = []
    for name, ids in data["subdomains"].items():
        where = f"{src}:{_key_line(text, name)}"
        if not _NAME.match(name):
            raise InputError("a subdomain name is letters, digits, _ and -", source=where, field=f"subdomains.{name}")
        if not isinstance(ids, list) or not ids or not all(isinstance(e, int) and not isinstance(e, bool)
                                                           for e in ids):
            raise InputError(f"expected a non-empty list of element ids, got {ids!r}", source=where,
                             field=f"subdomains.{name}")
        out.append((name, list(ids), where))
    return out


def _case_ids(text: str) -> list[int] | None:
    """The ids of a case-control set's list (`1, 2, 10 THRU 20`), `None` when it is not a plain id list."""
    tokens = [t for t in re.split(r"[,\s]+", text.upper()) if t]
    out: list[int] = []
    k = 0
    while k < len(tokens):
        t = tokens[k]
        if t == "THRU" and out and k + 1 < len(tokens) and tokens[k + 1].isdigit():
            hi = int(tokens[k + 1])
            if hi < out[-1]:
                return None
            out.extend(range(out[-1] + 1, hi + 1))
            k += 2
            continue
        if not t.isdigit():
            return None
        out.append(int(t))
        k += 1
    return out or None


def deck_sets(r) -> list[tuple[str, list[int] | None, str, object]]:
    """The deck's candidate sets: `(name, ids or None, "file:line", card or None)`, bulk `SET1` and case control
    (an output set, unless a comment names it, is no candidate: a note says so; see the module)."""
    deck = r.deck
    found: dict[int, tuple] = {}
    for card in r.cards("SET1"):
        sid = card.integer(0, "SID")
        if sid in found:
            raise card.error(f"SET1 {sid} is defined twice (first at {found[sid][2]})", sid)
        found[sid] = (sid, id_list(card, 1, sid, "id"), card.where, card)
    for sid, (text, where) in deck.case_sets.items():
        if sid in deck.output_sets and sid not in deck.set_names:
            r.notes.append(f"set SET{sid} at {where.split(' and ')[0]} is not a subdomain (an output set: "
                           f"{deck.output_sets[sid]})")
            continue
        if text is None:
            raise InputError(f"SET {sid} is defined more than once ({where}): which one is the group?",
                             source=where.split(" and ")[0], field=f"SET {sid}")
        if sid in found:
            raise InputError(f"set {sid} is defined both here and by SET1 at {found[sid][2]}", source=where,
                             field=f"SET {sid}")
        found[sid] = (sid, _case_ids(text), where, None)
    out = []
    for sid, ids, where, card in found.values():
        name = deck.set_names.get(sid, (f"SET{sid}",))[0]
        out.append((name, ids, where, card))
    return out


def grouped_subdomains(r, b, groups, elems) -> dict[str, list[int]]:
    """`b.subdomains` (`PID<n>`) regrouped by `groups` (a groups file's path or `"deck"`; see the module)."""
    members = set(b.kind_of)
    if str(groups) == DECK_SETS:
        chosen = []
        for name, ids, where, card in deck_sets(r):
            stray = None if ids is None else next((e for e in ids if e not in members), None)
            if ids is None or stray is not None:
                why = "not a plain list of ids" if ids is None else f"id {stray} is no bar, beam or rod element"
                r.notes.append(f"set {name} at {where} is not a subdomain ({why})")
                continue
            chosen.append((name, ids, where, card))
        if not chosen:
            r.notes.append("--groups deck: the deck has no set of bar, beam or rod elements; subdomains stay PID<n>")
    else:
        chosen = []
        for name, ids, where in read_groups_file(groups):
            for e in ids:
                if e not in members:
                    what = f"a {elems[e].name}, not a bar, beam or rod" if e in elems else \
                        "not an element of the deck"
                    raise InputError(f"element {e} is {what}", source=where, field=f"subdomains.{name}")
            chosen.append((name, ids, where, None))
    owner: dict[int, tuple[str, str]] = {}
    out: dict[str, list[int]] = {}
    for name, ids, where, card in chosen:
        if name in out:
            raise InputError(f"subdomain {name} is named twice", source=where, field=name)
        for e in ids:
            if e in owner and owner[e][0] != name:
                raise InputError(f"element {e} is in two groups: {owner[e][0]} ({owner[e][1]}) and {name} ({where})",
                                 source=where, field=name)
            owner[e] = (name, where)
        out[name] = list(dict.fromkeys(ids))
        if card is not None:
            b.origin["subdomains"][name] = card
    for pid_name, els in b.subdomains.items():
        rest = [e for e in els if e not in owner]
        if not rest:
            continue
        if pid_name in out:
            raise InputError(f"group {pid_name} has the name of the property subdomain of elements it does not hold "
                             f"({rest[0]}, ...): rename it", source=owner[out[pid_name][0]][1], field=pid_name)
        out[pid_name] = rest
    n = len(owner)
    r.notes.append(f"subdomains from {'the deck sets' if str(groups) == DECK_SETS else groups}: {len(chosen)} "
                   f"group(s) of {n} element(s); the other elements keep PID<n>")
    return out
