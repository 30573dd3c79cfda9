"""The updated deck: the user's bulk data with the identified changes in it.

Every line of the deck is written back byte for byte (INCLUDEd files
inline, between `$` comments, so that the updated deck stands alone), except
the first line of each element card of a changed subdomain, whose property
id is pointed at a new property. The new cards go in one block before
`ENDDATA`, in large field (16-character fields, numbers of at most 15: 10 to 13 significant digits,
with Nastran's exponent shorthand where it buys digits), with `$` comments
saying what changed and by how much:

- a changed subdomain `PID<n>` gets a new `MAT1` (`E' = E f_a`,
  `G' = G f_t`, `RHO' = RHO f_m`, `NU` blank so that Nastran completes it)
  and a new `PBAR`, `PBEAM` or `PROD` (`A`, `I1' = I1 f_z / f_a`,
  `I2' = I2 f_y / f_a`, `J`, `NSM' = NSM f_m`; shear factors so that
  `G' K' A` follows the bending change), which is `_updated3d`'s updated
  section in Nastran's fields; a PBARL becomes the PBAR of its constants;
- a `CONROD` of a changed group (it carries its own `MID`, `A`, `J`,
  `NSM`: there is no property card to point at new values) is replaced:
  its lines stay as `$` comments under one that says so, followed by a new
  `CONROD` with the same grids, `A`, `J`, `C`, `NSM' = NSM f_m` and the
  `MID` of a new `MAT1` (one per group and material, as above), which is
  the same axial stiffness `E' A` and mass `RHO' A + NSM'`;
- `mass.<node>` a `CONM2` (its mass divided by `WTMASS`), on an offset
  CONM2's point through `CID = -1`;
- `spring.<node>.<dof>` a `CELAS2` to ground;
- `joint.<element>.<end>.<dof>` a new grid at the node carrying the
  element's end, an `RBE2` tying its other five components and a `CELAS2`
  with the joint's stiffness (`_nastran_joints`).
"""

from __future__ import annotations

from pathlib import Path

from ..base._errors import InputError
from ..model._updated3d import updated_spec3d
from ._atomic import atomic_write_bytes
from ._bulk import large_card, real16
from ._nastran import read_deck
from ._nastran_model import NastranModel

_COMPONENT = {"ux": 1, "uy": 2, "uz": 3, "rx": 4, "ry": 5, "rz": 6}
_PROPERTY_OF = {"CBAR": "PBAR", "CBEAM": "PBEAM", "CROD": "PROD"}


def _with_fields(text: str, style: str, values: dict[int, int]) -> str:
    """The first line of a card with data fields `k` (0-based: 1 is the PID, 2 and 3 GA and GB) set to integers."""
    body, sep, comment = text.partition("$")
    tail = sep + comment
    if style == "free":
        parts = body.rstrip().split(",")
        parts += [""] * (max(values) + 2 - len(parts))
        for k, v in values.items():
            parts[k + 1] = str(v)
        return ",".join(parts) + tail
    width = 16 if style == "large" else 8
    line = body.expandtabs(8)
    for k, v in values.items():
        start = 8 + width * k
        padded = line.ljust(start + width)
        line = padded[:start] + f"{v:>{width}}" + padded[start + width :]
    return line.rstrip() + (" " + tail if tail else "")


def _pct(f: float) -> str:
    return f"{100.0 * (f - 1.0):+.4g} %"


def updated_deck_text(model: NastranModel, names, values) -> str:
    """The updated deck's text (see the module's docstring)."""
    spec = model.spec
    new = updated_spec3d(spec, names, values, name_suffix="")
    deck = model.deck
    ids = dict(model.max_ids)

    def next_id(key):
        ids[key] += 1
        return ids[key]

    block = ["$", "$ jaxupdate update: the cards below carry the identified changes", "$"]
    edits: dict[int, dict[int, int]] = {}  # element id -> {data field: new integer} on its first line
    replaced: dict[int, list[str]] = {}  # element id -> the lines in place of its card (a CONROD's)
    old_elements = {e[0]: e for e in spec.elements}
    done: set[str] = set()
    conrods: dict[tuple[str, int], list[tuple[int, str, str]]] = {}
    for eid, _, _, mat, sec, _ in new.elements:
        if "@" not in sec or sec in done:
            continue
        done.add(sec)
        sd = sec.split("@", 1)[1]
        old = old_elements[eid]
        if eid not in model.element_pid:  # a CONROD: no property card, its own card is replaced
            conrods.setdefault((sd, model.element_cards[eid].integer(3, "MID")), []).append((eid, old[3], mat))
            continue
        block += _property_cards(model, spec, new, sd, old[3], old[4], mat, sec, eid, next_id, edits, old_elements)
    for (sd, mid), rods in conrods.items():
        block += _conrod_cards(model, spec, new, sd, mid, rods, next_id, replaced)
    for name, value in zip(names, values, strict=True):
        parts = name.split(".")
        if parts[0] == "mass":
            block += _conm2(model, int(parts[1]), float(value), next_id("element"))
        elif parts[0] == "spring":
            block += _celas2(model, int(parts[1]), parts[2], float(value), next_id("element"))
    joints: dict[tuple[int, str], list] = {}
    for name, value in zip(names, values, strict=True):
        parts = name.split(".")
        if parts[0] == "joint":
            joints.setdefault((int(parts[1]), parts[2]), []).append((parts[3], float(value)))
    from ._nastran_joints import joint_cards

    for (eid, end), springs in joints.items():
        block += joint_cards(model, eid, end, springs, next_id, edits)
    return _assemble(deck, model, edits, replaced, block)


def _material_factors(spec, new, old_mat, mat, deck_mat) -> tuple[float, float, float]:
    """`f_a`, `f_t`, `f_m` of a changed element: its material's `E`, `G` and `rho` ratios (`_updated3d`)."""
    m0, m1 = spec.materials[old_mat], new.materials[mat]
    f_t = new.shear_modulus(mat) / spec.shear_modulus(old_mat) if deck_mat["G"] > 0 else 1.0
    # a massless member (RHO = 0, no NSM) keeps no mass to scale
    return m1["E"] / m0["E"], f_t, m1["rho"] / m0["rho"] if m0["rho"] > 0 else 1.0


def _mat1(new_mid, deck_mat, f_a, f_t, f_m) -> list[str]:
    """The new MAT1 (`NU` blank so that Nastran completes it from `E` and `G`)."""
    G = deck_mat["G"] * f_t if deck_mat["G"] > 0 else None
    return large_card("MAT1", [new_mid, deck_mat["E"] * f_a, G, None, deck_mat["RHO"] * f_m])


def _conrod_cards(model, spec, new, sd, mid, rods, next_id, replaced) -> list[str]:
    """One new MAT1 for the CONRODs `rods` (`(eid, old material, new material)`) of group `sd` on deck material
    `mid`; each rod's card is replaced (into `replaced`) by one pointing at it, its old lines kept as comments."""
    deck_mat = model.materials[mid]
    _, old_mat, mat = rods[0]
    f_a, f_t, f_m = _material_factors(spec, new, old_mat, mat, deck_mat)
    new_mid = next_id("material")
    lines = [f"$ subdomain {sd}: its CONRODs of MID {mid} ({len(rods)} of them) now MID {new_mid} (cards replaced "
             "in place):", f"$   E {_pct(f_a)}, G {_pct(f_t)}, RHO and NSM {_pct(f_m)}"]
    lines += _mat1(new_mid, deck_mat, f_a, f_t, f_m)
    for eid, _, _ in rods:
        card = model.element_cards[eid]
        kept = [t if len(t) <= 15 else real16(card.real(k, "field", ident=eid))
                for k, t in ((k, card.field(k).strip()) for k in (1, 2, 4, 5, 6))]
        nsm = card.real(7, "NSM", 0.0, eid)
        fields = [eid, *kept[:2], new_mid, *kept[2:], nsm * f_m if nsm else None]
        replaced[eid] = ([f"$ jaxupdate update: CONROD {eid} (subdomain {sd}) replaced by the one below, MID {mid} -> "
                          f"{new_mid}" + (f", NSM {_pct(f_m)}" if nsm else "") + "; it was:"]
                         + ["$ " + model.deck.lines[k].text for k in card.lines] + large_card("CONROD", fields))
    return lines


def _property_cards(model, spec, new, sd, old_mat, old_sec, mat, sec, eid, next_id, edits, old_elements):
    pid = model.element_pid[eid]
    members = [e for e in spec.subdomains[sd] if old_elements[e][3:5] == (old_mat, old_sec)]
    card_name = model.element_cards[eid].name
    ref = model.sections[pid]
    deck_mat = model.materials[ref.mid]
    s0, s1 = spec.sections[old_sec], new.sections[sec]
    f_a, f_t, f_m = _material_factors(spec, new, old_mat, mat, deck_mat)
    f_z = s1["Iz"] * f_a / s0["Iz"] if s0["Iz"] > 0 else 1.0
    f_y = s1["Iy"] * f_a / s0["Iy"] if s0["Iy"] > 0 else 1.0
    new_mid, new_pid = next_id("material"), next_id("property")
    lines = [(f"$ subdomain {sd} (its elements of PID {pid}, {len(members)} of them) now PID {new_pid}, "
              f"MID {new_mid}:"),
             f"$   E {_pct(f_a)}, G {_pct(f_t)}, RHO and NSM {_pct(f_m)}, E*I1 {_pct(f_z)}, E*I2 {_pct(f_y)}"]
    lines += _mat1(new_mid, deck_mat, f_a, f_t, f_m)
    kind = _PROPERTY_OF[card_name]
    nsm = ref.NSM * f_m
    if kind == "PROD":
        lines += large_card("PROD", [new_pid, new_mid, s1["A"], s1["J"], None, nsm])
    else:
        K1 = ref.K1 * f_z / f_t if ref.K1 else (None if kind == "PBAR" else 0.0)
        K2 = ref.K2 * f_y / f_t if ref.K2 else (None if kind == "PBAR" else 0.0)
        head = [new_pid, new_mid, s1["A"], s1["Iz"], s1["Iy"], s1["J"] if kind == "PBAR" else 0.0, nsm]
        if kind == "PBAR":
            lines += large_card("PBAR", [*head, None] + [None] * 8 + [K1, K2])
        else:
            # PBEAM: A I1 I2 I12 J NSM, stress points of end A (blank), then K1 K2
            # PBEAM: end A, its stress points (blank), end B equal to A (YESA, X/XB = 1), then K1 K2
            end = [s1["A"], s1["Iz"], s1["Iy"], 0.0, s1["J"], nsm]
            lines += large_card("PBEAM", [new_pid, new_mid, *end] + [0.0] + [None] * 7 + ["YESA", 1.0, *end]
                                + [K1, K2])
    for e in members:
        edits.setdefault(e, {})[1] = new_pid
    return lines


def _conm2(model, node, mass, eid):
    links = {s: m for m, ss, _ in model.spec.rigid_links for s in ss}
    grids = {c.integer(0, "ID") for c in model.deck.cards if c.name == "GRID"}
    lines = [f"$ identified mass at node {node}: {mass:.6g} (model units; M = mass / WTMASS)"]
    if node in grids:
        return lines + large_card("CONM2", [eid, node, 0, mass / model.wtmass])
    pos = next(n[1:] for n in model.spec.nodes if n[0] == node)
    return lines + large_card("CONM2", [eid, links[node], -1, mass / model.wtmass, *map(float, pos)])


def _celas2(model, node, dof, k, eid):
    if node in model.rotated_grids:
        raise InputError(f"spring.{node}.{dof}: grid {node} has a rotated CD system, so no CELAS2 component is "
                         f"along basic {dof} (write the updated model as .toml)", source="argument", field="--out")
    return [f"$ identified grounded spring at {node}:{dof}: {k:.6g}"] + large_card(
        "CELAS2", [eid, float(k), node, _COMPONENT[dof]])


def _assemble(deck, model, edits, replaced, block) -> str:
    first_line = {card.lines[0]: card for card in model.element_cards.values() if card.field(0).strip()
                  and int(card.field(0)) in edits}
    # a replaced card: its first line gives way to the new lines, the others to nothing
    instead = {card.lines[0]: replaced[eid] for eid, card in model.element_cards.items() if eid in replaced}
    skipped = {k for eid in replaced for k in model.element_cards[eid].lines[1:]}
    out = []
    inline_end: dict[int, list[str]] = {}
    end = deck.end if deck.end < len(deck.lines) else None
    for k, ln in enumerate(deck.lines):
        for name in reversed(inline_end.pop(k, [])):
            out.append(f"$ jaxupdate: end of INCLUDE {name}\n")
        if end is not None and k == end:
            out += [b + "\n" for b in block]
        if k in deck.includes:
            start, stop = deck.includes[k]
            out.append(f"$ jaxupdate: INCLUDE {Path(deck.lines[start].file).name if stop > start else ''} "
                       f"inline (was: {ln.text.strip()})\n")
            inline_end.setdefault(stop, []).append(Path(deck.lines[start].file).name if stop > start else "")
            continue
        if k in instead:
            out += [t + "\n" for t in instead[k]]
        elif k in skipped:
            continue
        elif k in first_line:
            card = first_line[k]
            out.append(_with_fields(ln.text, card.style, edits[int(card.field(0))]) + ln.eol)
        else:
            out.append(ln.text + ln.eol)
    for name in reversed(inline_end.pop(len(deck.lines), [])):
        out.append(f"$ jaxupdate: end of INCLUDE {name}\n")
    if end is None:
        if out and not out[-1].endswith("\n"):
            out[-1] += "\n"
        out += [b + "\n" for b in block]
    return "".join(out)


def write_updated_deck(model_path, names, values, out, inputs=(), ignore_cards=(), groups=None) -> None:
    """Write the updated deck of `model_path` at `p = values` to `out`, atomically, never over an input."""
    from ._nastran_planar import names_in_3d, planar_spec

    model = read_deck(model_path, ignore_cards, groups)
    planar = planar_spec(model.spec)
    if planar is not None:  # the plane model's parameters, as the deck's space frame names them
        names = names_in_3d(names, *planar[1:])
    text = updated_deck_text(model, names, values)
    atomic_write_bytes(out, text.encode("latin-1"), inputs)
