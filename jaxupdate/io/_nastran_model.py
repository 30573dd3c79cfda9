"""What the Nastran reader's modules share: the deck read as a model (`NastranModel`), the cards' DOF and id
fields, and the spec's validation pointed back at the cards.
"""

from __future__ import annotations

import dataclasses
import re
from collections import Counter

from ..base._errors import InputError
from ..model._frame3d import Frame3DSpec, validate3d
from ._bulk import Card, Deck
from ._nastran_sections import Section

#: Nastran's components 1-6 by name.
DOFS = ("ux", "uy", "uz", "rx", "ry", "rz")
#: Rigid-shear stand-in for a bar without shear flexibility in a deck that has some (`Ay = A x this`): phi ~ 1e-12 phi_A.
RIGID_SHEAR = 1.0e12


@dataclasses.dataclass
class NastranModel:
    """A deck read as a `frame3d` spec, with what the updated-deck writer needs.

    `sections[pid]` and `materials[mid]` (`E`, `G`, `NU`, `RHO` as in the
    deck, completed) are the deck's; `element_pid[eid]` the property of each
    bar, beam or rod; `extra_nodes` the nodes added for offset CONM2s;
    `dropped` counts the card types `ignore_cards` dropped; `notes` say what
    was done that the deck does not state (AUTOSPC, unused grids).
    """

    spec: Frame3DSpec
    deck: Deck
    sections: dict[int, Section]
    materials: dict[int, dict]
    element_pid: dict[int, int]
    element_cards: dict[int, Card]
    wtmass: float
    dropped: Counter
    notes: list[str]
    max_ids: dict[str, int]
    rotated_grids: frozenset = frozenset()


def dof_names(card, text, what, ident):
    """The DOF names of a Nastran component string (`123456`), else the card's one-line refusal."""
    text = text.strip()
    if not text or not text.isdigit() or any(c not in "123456" for c in text) or len(set(text)) != len(text):
        raise card.error(f"{what} must be a component string of digits 1-6 such as 123456, got {text!r}", ident)
    return tuple(DOFS[int(c) - 1] for c in sorted(text))


def id_list(card, start, ident, what="grid"):
    """Integers from field `start` on, with `A THRU B`; stops at a real (a trailing ALPHA)."""
    out, k = [], start
    while k < len(card.fields):
        text = card.field(k).strip().upper()
        k += 1
        if not text:
            continue
        if text == "THRU":
            hi = card.integer(k, f"{what} after THRU", ident=ident)
            k += 1
            if not out or hi < out[-1]:
                raise card.error(f"{what} THRU range is empty", ident)
            out.extend(range(out[-1] + 1, hi + 1))
            continue
        if "." in text or "E" in text:
            break
        out.append(card.integer(k - 1, what, ident=ident))
    return out


def where_of(model_or_origin, err: InputError, origin) -> InputError:
    """`err` from the spec's validation, re-pointed at the card it came from (`origin`: spec field -> card)."""
    field = err.field or ""
    m = re.match(r"^(\w+)\[(\d+)\]", field)
    card = None
    if m and m.group(1) in origin and int(m.group(2)) < len(origin[m.group(1)]):
        card = origin[m.group(1)][int(m.group(2))]
    m2 = re.match(r"^(materials|sections|subdomains)\.([^.]+)", field)
    if m2 and m2.group(2) in origin.get(m2.group(1), {}):
        card = origin[m2.group(1)][m2.group(2)]
    message = err.message
    if "implausibly" in message:
        message += " (a deck declares its units in a comment line: $ jaxupdate: units = N-mm-t)"
    if card is None:
        return InputError(message, source=model_or_origin, field=field or None)
    return card.error(message, card.field(0).strip() or None)


def check_spec(spec: Frame3DSpec, origin, source) -> Frame3DSpec:
    from ..base._units import unit_system

    unit_system(spec.units, source, "$ jaxupdate: units")
    try:
        return validate3d(spec, source)
    except InputError as err:
        raise where_of(source, err, origin) from None
