"""Nastran cards -> the parts of a `Frame3DSpec` (called by `_nastran.read_deck`; conventions there)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base._errors import InputError
from ..model._frame3d import Frame3DSpec
from ._nastran_model import RIGID_SHEAR, NastranModel, check_spec, dof_names, id_list
from ._nastran_sections import READERS, Section

_DOF = ("ux", "uy", "uz", "rx", "ry", "rz")
_ROT = ("rx", "ry", "rz")


def _grid(card, k, what, grids, ident):
    g = card.integer(k, what, ident=ident)
    if g not in grids:
        raise card.error(f"{what} {g} is not a defined GRID", ident)
    return g


def _whole_triplets(card, coords, gid, dofs, ident, what):
    """On a grid with rotated `CD` axes only whole component sets (123, 456) mean the same in basic."""
    if not coords.rotated(gid):
        return
    s = set(dofs)
    for trio in (("ux", "uy", "uz"), ("rx", "ry", "rz")):
        if 0 < len(s & set(trio)) < 3:
            raise card.error(f"{what} on grid {gid}, whose CD system is rotated, names part of a component triplet; "
                             "jaxupdate's DOFs are in the basic system: give 123 and/or 456 there", ident)


class _Builder:
    def __init__(self, r, coords, grids, xyz, mats, props, wtmass):
        self.r, self.coords, self.grids, self.xyz, self.mats, self.props = r, coords, grids, xyz, mats, props
        self.wtmass = wtmass
        self.sections: dict[int, Section] = {}
        self.materials_spec: dict[str, dict] = {}
        self.sections_spec: dict[str, dict] = {}
        self.origin = {"nodes": [], "elements": [], "supports": [], "springs": [], "point_masses": [], "releases": [],
                       "rigid_links": [], "materials": {}, "sections": {}, "subdomains": {}}
        self.elements, self.releases, self.links, self.masses, self.springs = [], [], [], [], []
        self.pairs = []  # two-node springs (g1, g2, dof, k, card), grounded where an end is constrained
        self.fixed: dict[int, tuple[set, object]] = {}
        self.element_pid: dict[int, int] = {}
        self.element_cards = {}
        self.subdomains: dict[str, list[int]] = {}
        self.kind_of: dict[int, str] = {}
        self.orient = {}
        for name in ("BAROR", "BEAMOR"):
            cards = r.cards(name)
            if len(cards) > 1:
                raise cards[1].error(f"more than one {name}")
            self.orient[name] = cards[0] if cards else None

    def section(self, pid, card, eid) -> Section:
        if pid not in self.props:
            raise card.error(f"property {pid} is not defined", eid)
        pc = self.props[pid]
        if pc.name not in READERS:
            raise card.error(f"property {pid} is a {pc.name}, not a bar, beam or rod property", eid)
        if card.name in ("CBAR",) and pc.name not in ("PBAR", "PBARL") or card.name == "CBEAM" and pc.name != "PBEAM" \
                or card.name == "CROD" and pc.name != "PROD":
            raise card.error(f"property {pid} is a {pc.name}, which a {card.name} cannot take", eid)
        if pid not in self.sections:
            self.sections[pid] = READERS[pc.name](pc)
        return self.sections[pid]

    def material_name(self, sec: Section, sec_name: str, card, eid) -> str:
        if sec.mid not in self.mats:
            raise card.error(f"material {sec.mid} (of property {sec.pid or sec_name}) is not defined (MAT1)", eid)
        mat = self.mats[sec.mid]
        mass_per_length = (mat["RHO"] * sec.A + sec.NSM) * self.wtmass
        if mass_per_length < 0.0:
            raise mat["card"].error(f"the mass per length RHO A + NSM is negative ({mass_per_length:g})", sec.mid)
        if mat["G"] <= 0.0 and (sec.J > 0.0 or sec.K1 or sec.K2):
            raise mat["card"].error("G is zero (E alone is given, so Nastran sets G = NU = 0) but the property has "
                                    "torsion or shear stiffness: give G or NU", sec.mid)
        name = f"MAT{sec.mid}" if sec.NSM == 0.0 else f"MAT{sec.mid}_{sec_name}"
        entry = {"E": mat["E"], "rho": mass_per_length / sec.A}
        if mat["G"] > 0.0:
            entry["G"] = mat["G"]
        self.materials_spec[name] = entry
        self.origin["materials"][name] = mat["card"]
        return name

    def add_section(self, name, sec: Section, card):
        self.sections_spec[name] = {"A": sec.A, "Iy": sec.I2, "Iz": sec.I1, "J": sec.J, "Ip": 0.0, "Iy_rot": 0.0,
                                    "Iz_rot": 0.0, "_K": (sec.K1, sec.K2)}
        self.origin["sections"][name] = card

    def orientation(self, card, eid, ga, gb):
        text = card.field(4).strip()
        src = card
        default = self.orient["BAROR" if card.name == "CBAR" else "BEAMOR"]
        if not text and default is not None:
            src, text = default, default.field(4).strip()
        if not text:
            raise card.error("no orientation: give X1-X3 or G0 (or a " +
                             ("BAROR" if card.name == "CBAR" else "BEAMOR") + ")", eid)
        offt = (card.field(7).strip() or (default.field(7).strip() if default is not None else "") or "GGG").upper()
        if not offt.isalpha():
            raise card.error(f"OFFT/BIT {offt!r}: only an OFFT code (GGG, BGG, ...) is supported", eid)
        if text.lstrip("+-").isdigit():
            g0 = src.integer(4, "G0", ident=eid)
            if g0 not in self.grids:
                raise card.error(f"G0 {g0} is not a defined GRID", eid)
            if g0 in (ga, gb):
                raise card.error("G0 must not be an end of the element", eid)
            return tuple(float(c) for c in self.xyz[g0] - self.xyz[ga])
        x = np.array([src.real(k, f"X{k - 3}", 0.0, eid) for k in (4, 5, 6)])
        if offt[0] == "G":
            x = self.coords.dof_axes(ga).T @ x
        elif offt[0] != "B":
            raise card.error(f"OFFT {offt!r}: its first letter must be G or B", eid)
        return tuple(float(c) for c in x)

    def line_element(self, card, eid):
        ga = _grid(card, 2, "GA", self.grids, eid)
        gb = _grid(card, 3, "GB", self.grids, eid)
        if ga == gb or np.array_equal(self.xyz[ga], self.xyz[gb]):
            raise card.error(f"zero length: GA {ga} and GB {gb} are at the same point", eid)
        return ga, gb

    def bar(self, card):
        eid = card.integer(0, "EID")
        default = self.orient["BAROR" if card.name == "CBAR" else "BEAMOR"]
        pid = card.integer(1, "PID", default.integer(1, "PID", eid) if default is not None and default.field(1).strip()
                           else eid, eid)
        ga, gb = self.line_element(card, eid)
        sec = self.section(pid, card, eid)
        v = self.orientation(card, eid, ga, gb)
        for k, end in ((8, "i"), (9, "j")):
            if card.field(k).strip() and card.field(k).strip() != "0":
                self.releases.append((eid, end, dof_names(card, card.field(k), f"P{'AB'[k - 8]}", eid), None))
                self.origin["releases"].append(card)
        if any(card.real(k, "offset W", 0.0, eid) for k in range(10, 16)):
            raise card.error("offsets WA/WB are not supported (model the offset with an RBE2)", eid)
        if card.name == "CBEAM" and (card.field(16).strip() or card.field(17).strip()):
            raise card.error("warping scalar points SA/SB are not supported", eid)
        self.add_element(card, eid, ga, gb, sec, f"P{pid}", v, pid)

    def rod(self, card):
        eid = card.integer(0, "EID")
        if card.name == "CROD":
            pid = card.integer(1, "PID", eid, eid)
            ga, gb = self.line_element(card, eid)
            self.add_element(card, eid, ga, gb, self.section(pid, card, eid), f"P{pid}", None, pid)
            return
        g1 = _grid(card, 1, "G1", self.grids, eid)
        g2 = _grid(card, 2, "G2", self.grids, eid)
        if g1 == g2 or np.array_equal(self.xyz[g1], self.xyz[g2]):
            raise card.error(f"zero length: G1 {g1} and G2 {g2} are at the same point", eid)
        sec = Section(0, card.integer(3, "MID", ident=eid), card.real(4, "A", ident=eid), 0.0, 0.0,
                      card.real(5, "J", 0.0, eid), card.real(7, "NSM", 0.0, eid), None, None, card)
        self.add_element(card, eid, g1, g2, sec, f"CONROD{eid}", None, None)

    def add_element(self, card, eid, ga, gb, sec, sec_name, v, pid):
        if sec.A <= 0.0:
            raise card.error(f"the section area A = {sec.A:g} of {sec_name} is not positive", eid)
        mat = self.material_name(sec, sec_name, card, eid)
        if sec_name not in self.sections_spec:
            self.add_section(sec_name, sec, sec.card if sec.card is not None else card)
        self.elements.append((eid, ga, gb, mat, sec_name, v))
        self.origin["elements"].append(card)
        self.element_cards[eid] = card
        self.kind_of[eid] = card.name
        if pid is not None:
            self.element_pid[eid] = pid
            self.subdomains.setdefault(f"PID{pid}", []).append(eid)
            self.origin["subdomains"][f"PID{pid}"] = self.props[pid]

    def fix(self, gid, dofs, card):
        entry = self.fixed.setdefault(gid, (set(), card))
        entry[0].update(dofs)


def _spc_sets(r, b):
    """The SPC set ids that apply: the case control's selection, or the deck's only set when it has none."""

    adds = {}
    for card in r.cards("SPCADD"):
        adds[card.integer(0, "SID")] = id_list(card, 1, card.field(0), "SPC set")
    own = {c.integer(0, "SID") for c in r.cards("SPC", "SPC1")}
    if r.deck.bulk_start > 0:
        chosen = list(dict.fromkeys(r.deck.spc_sets))
        if len(chosen) > 1:
            r.notes.append(f"the case control selects SPC sets {chosen}: the first, {chosen[0]}, is used")
        if not chosen:
            if own or adds:
                r.notes.append("SPC cards are present but the case control selects none (no SPC =): not applied, "
                               "as in Nastran")
            return set()
        top = chosen[:1]
    else:
        tops = set(adds) or own
        if len(tops) > 1:
            card = (r.cards("SPCADD") or r.cards("SPC", "SPC1"))[0]
            raise card.error(f"several SPC sets ({', '.join(map(str, sorted(tops)))}) and no case control selects "
                             "one (add a case control with SPC = n)", card.field(0).strip())
        top = list(tops)
    out = set()
    for sid in top:
        out.update(adds.get(sid, [sid]))
    return out


def _constraints(r, b):
    
    sets = _spc_sets(r, b)
    for card in r.cards("SPC"):
        if card.integer(0, "SID") not in sets:
            continue
        for k in (1, 4):
            if card.field(k).strip():
                g = _grid(card, k, "G", b.grids, card.field(0))
                dofs = dof_names(card, card.field(k + 1), "C", card.field(0))
                _whole_triplets(card, b.coords, g, dofs, card.field(0), "SPC")
                b.fix(g, dofs, card)
    for card in r.cards("SPC1"):
        if card.integer(0, "SID") not in sets:
            continue
        dofs = dof_names(card, card.field(1), "C", card.field(0))
        for g in id_list(card, 2, card.field(0)):
            if g not in b.grids:
                raise card.error(f"grid {g} is not defined", card.field(0))
            _whole_triplets(card, b.coords, g, dofs, card.field(0), "SPC1")
            b.fix(g, dofs, card)
    for gid, card in b.grids.items():
        if card.field(6).strip():
            dofs = dof_names(card, card.field(6), "PS", gid)
            _whole_triplets(card, b.coords, gid, dofs, gid, "PS")
            b.fix(gid, dofs, card)
    for card in r.cards("RBE2"):
        eid = card.integer(0, "EID")
        gn = _grid(card, 1, "GN", b.grids, eid)
        dofs = dof_names(card, card.field(2), "CM", eid)
        slaves = id_list(card, 3, eid)
        if not slaves:
            raise card.error("no dependent grid (GM1 ...)", eid)
        for s in slaves:
            if s not in b.grids:
                raise card.error(f"dependent grid {s} is not defined", eid)
            _whole_triplets(card, b.coords, s, dofs, eid, "RBE2 CM")
        b.links.append((gn, tuple(slaves), dofs))
        b.origin["rigid_links"].append(card)


def _masses(r, b):
    extra_id = max(b.grids) if b.grids else 0
    size = float(np.ptp(np.array(list(b.xyz.values())), axis=0).max()) if b.xyz else 1.0
    slave_of = {s: (m, set(d)) for m, ss, d in b.links for s in ss}
    extra, at_point = [], {}
    for card in r.cards("CONM2"):
        eid = card.integer(0, "EID")
        g = _grid(card, 1, "G", b.grids, eid)
        cid = card.integer(2, "CID", 0, eid)
        m = card.real(3, "M", 0.0, eid) * b.wtmass
        x = np.array([card.real(k, f"X{k - 3}", 0.0, eid) for k in (4, 5, 6)])
        i11, i21, i22, i31, i32, i33 = (card.real(k, n, 0.0, eid) for k, n in
                                        zip(range(8, 14), ("I11", "I21", "I22", "I31", "I32", "I33")))
        inertia = np.array([[i11, -i21, -i31], [-i21, i22, -i32], [-i31, -i32, i33]]) * b.wtmass
        if cid == -1:
            d = x - b.xyz[g]
        elif cid == 0:
            d = x
        else:
            sys = b.coords.system(cid, card, eid)
            if sys.kind != "R":
                raise card.error(f"CID {cid} is not rectangular: only CID -1, 0 or a rectangular system", eid)
            d, inertia = sys.R.T @ x, sys.R.T @ inertia @ sys.R
        off = inertia - np.diag(np.diag(inertia))
        if np.abs(off).max() > 1e-9 * max(np.abs(np.diag(inertia)).max(), 1e-300):
            raise card.error("products of inertia (I21, I31, I32, in basic axes) are not zero: jaxupdate's point "
                             "mass has principal inertias along the basic axes only", eid)
        if m <= 0.0:
            raise card.error("M must be positive (a CONM2 of inertia alone is not supported)", eid)
        entry_inertia = tuple(float(v) for v in np.diag(inertia))
        if np.linalg.norm(d) <= 1e-9 * size:
            b.masses.append((g, m, entry_inertia, card))
            continue
        master = g
        if g in slave_of:
            master, dofs = slave_of[g]
            if dofs != set(_DOF):
                raise card.error(f"an offset CONM2 on grid {g}, which an RBE2 ties to grid {master} in part of its "
                                 "DOFs only, is not supported", eid)
        point = b.xyz[g] + d
        key = (master, tuple(point))
        if key not in at_point:  # CONM2s at one point of one grid share its node
            extra_id += 1
            at_point[key] = extra_id
            extra.append((extra_id, point, card))
            b.links.append((master, (extra_id,), _DOF))
            b.origin["rigid_links"].append(card)
        b.masses.append((at_point[key], m, entry_inertia, card))
    return extra


def _autospc(r, b, used):
    """Rotations that only axial members reach have no stiffness: Nastran's AUTOSPC fixes them; so does this."""
    text = r.params.get("AUTOSPC")
    if text is not None and text.field(1).strip().upper() == "NO":
        return []
    reached = set()
    for eid, ga, gb, _, sec, _ in b.elements:
        s = b.sections_spec[sec]
        if s["Iy"] > 0 or s["Iz"] > 0 or s["J"] > 0:
            reached.update((ga, gb))
    reached |= {n for m, ss, _ in b.links for n in (m, *ss)}
    reached |= {g for g, d, _, _ in b.springs if d in _ROT}
    reached |= {g for g1, g2, d, _, _ in b.pairs if d in _ROT for g in (g1, g2)}
    out = sorted(n for n in used if n not in reached)
    for n in out:
        b.fix(n, _ROT, b.grids[n])
    return out


def build_spec(r, deck, coords, grids, xyz, mats, props, elems, wtmass, coupled):
    b = _Builder(r, coords, grids, xyz, mats, props, wtmass)
    for card in r.cards("CBAR", "CBEAM"):
        b.bar(card)
    for card in r.cards("CROD", "CONROD"):
        b.rod(card)
    if not b.elements:
        raise InputError("no CBAR, CBEAM, CROD or CONROD element", source=deck.path)
    if r.groups is not None:
        from ._nastran_groups import grouped_subdomains

        b.subdomains = grouped_subdomains(r, b, r.groups, elems)
    _constraints(r, b)
    from ._nastran_springs import read_springs, resolve_springs

    read_springs(r, b, _grid)
    extra = _masses(r, b)
    used = {n for e in b.elements for n in e[1:3]} | {n for m, ss, _ in b.links for n in (m, *ss)}
    dropped_grids = sorted(set(grids) - used)
    if dropped_grids:
        r.notes.append(f"{len(dropped_grids)} GRID(s) used by no element or RBE2 dropped (orientation points or "
                       f"unused): {', '.join(map(str, dropped_grids[:8]))}{' ...' if len(dropped_grids) > 8 else ''}")
    auto = _autospc(r, b, {n for n in used if n in grids})
    if auto:
        r.notes.append(f"rotations of {len(auto)} grid(s) reached by axial members only fixed, as Nastran's AUTOSPC")
    fixed = {n: d for n, (d, _) in b.fixed.items()}
    springs, pairs, spring_cards = resolve_springs(r, b, used, fixed)
    b.origin["springs"] += spring_cards
    masses = []
    for g, m, inertia, card in b.masses:
        if g in used:
            masses.append((g, m, inertia))
            b.origin["point_masses"].append(card)
    nodes = []
    for gid in grids:
        if gid in used:
            nodes.append((gid, *(float(c) for c in xyz[gid])))
            b.origin["nodes"].append(grids[gid])
    for nid, pos, card in extra:
        nodes.append((nid, *(float(c) for c in pos)))
        b.origin["nodes"].append(card)
    supports = []
    for n, (dofs, card) in b.fixed.items():
        if n in used:
            supports.append((n, tuple(d for d in _DOF if d in dofs)))
            b.origin["supports"].append(card)
    timoshenko = any(any(s["_K"]) and (s["Iy"] > 0 or s["Iz"] > 0) for s in b.sections_spec.values())
    sections = {}
    for name, s in b.sections_spec.items():
        K1, K2 = s.pop("_K")
        if timoshenko:
            s["Ay"] = s["A"] * (K1 if K1 else RIGID_SHEAR)
            s["Az"] = s["A"] * (K2 if K2 else RIGID_SHEAR)
        sections[name] = s
    spec = Frame3DSpec(
        name=Path(deck.path).stem, mass="consistent" if coupled else "lumped", materials=b.materials_spec,
        sections=sections, nodes=tuple(nodes), elements=tuple(b.elements), supports=tuple(supports),
        springs=tuple(springs), spring_pairs=tuple(pairs), point_masses=tuple(masses),
        subdomains={k: tuple(v) for k, v in b.subdomains.items()},
        beam="timoshenko" if timoshenko else "euler-bernoulli", releases=tuple(b.releases),
        rigid_links=tuple(b.links), units=deck.units,
    )
    spec = check_spec(spec, b.origin, deck.path)
    max_ids = {"node": max([n[0] for n in nodes] + list(grids)), "element": 0, "property": 0, "material": 0}
    for card in deck.cards:
        head = card.field(0).strip()
        if not head.isdigit():
            continue
        key = ("material" if card.name.startswith("MAT") else "property" if card.name.startswith("P")
               and card.name != "PARAM" else "element" if card.name[0] in "CR" and not card.name.startswith("CORD")
               else None)
        if key:
            max_ids[key] = max(max_ids[key], int(head))
            if card.name == "PELAS" and card.field(4).strip().isdigit():
                max_ids[key] = max(max_ids[key], int(card.field(4)))
    return NastranModel(spec, deck, b.sections, mats, b.element_pid, b.element_cards, wtmass, r.dropped, r.notes,
                        max_ids)

