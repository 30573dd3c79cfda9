"""Nastran bulk data as a `frame3d` model: the cards' meaning (the syntax is `_bulk.py`'s).

A deck becomes the same `Frame3DSpec` a `jaxupdate.model/1` file would give,
so everything downstream is unchanged (a planar deck is a `FrameSpec`,
`_nastran_planar.py`). What maps onto what (MSC Nastran
Quick Reference Guide for each card):

- `GRID` -> node (location in `CP`, resolved through `CORD2R/C/S` and
  `CORD1R/C/S` to the basic system); `PS` -> supports. The model's DOFs are
  in the basic system: a grid whose `CD` system is rotated is accepted only
  where every component set used on it (SPC, RBE2) is whole (`123`, `456`),
  which is the same in any axes.
- `CBAR`, `CBEAM` -> beam elements; orientation by `G0` or the vector `X`
  (in `CD` of end A, or basic with `OFFT` starting with `B`): that vector
  and the axis span plane 1, which is jaxupdate's local `x`-`y` plane, so
  `I1` (bending in plane 1) is `Iz` and `I2` is `Iy`; `PA`/`PB` pin flags ->
  releases; offsets `WA`/`WB` are refused. `CROD`, `CONROD` -> axial members
  (`Iy = Iz = 0`, torsion from `J`).
- `PBAR` (shear flexibility only from `K1`, `K2`), `PBARL`, `PBEAM` (one
  station; default `K1 = K2 = 1`, as Nastran), `PROD` (`_nastran_sections`).
- `MAT1`: `E`, `G`, `NU` completed as Nastran does (two given: the third
  from `E = 2 (1 + NU) G`; `E` alone: `G = NU = 0`), `RHO` (blank: 0, as
  Nastran; a member of `RHO = 0` without `NSM` is massless, a connector whose
  mass CONM2s hold, and its DOFs without other mass are condensed).
- Mass: `PARAM,COUPMASS > 0` -> consistent, else lumped (MSC Nastran's
  default); `NSM` adds to the mass per length; `PARAM,WTMASS` scales every
  mass. For bars and beams the mass is translational only: the coupled one
  is the cubic beam's consistent matrix (Przemieniecki 1968, eq. 11.37;
  axial `[[1/3, 1/6], [1/6, 1/3]]`), the lumped one half the mass at each
  end, with no rotary inertia of bending and no torsional inertia (tested
  against the closed forms in `tests/test_nastran_mass.py`). What the
  sources say, and what was not checked: Autodesk Nastran's reference
  (`PARAM,COUPMASS`) has coupled or *diagonal* mass for CBAR, CBEAM and CROD,
  the diagonal one "formed by scaling the diagonal terms of the coupled mass
  matrix" and "includes rotary inertia terms", and its default is `AUTO`
  (coupled where rigid elements or MPCs are present), not MSC's lumped;
  CoFE's Nastran-like BEAM/BAR (Ricciardi, `getBeamElementMatrices`) has
  the same translational coupled and lumped matrices as here, plus a
  torsional inertia `(rho A + NSM) (I1 + I2) / A` (`L/3`, `L/6`; lumped
  `L/2`). MSC Nastran's own statement (as remembered: `PARAM,BARMASS > 0`
  adds the CBAR's torsional inertia, off by default; a CBEAM has it) could
  not be found in the stored references: a deck's torsion modes of bars and
  beams may differ from Nastran's where the section's polar inertia
  matters. `CONM2` -> point mass with its diagonal inertia; an
  offset CONM2 is a point mass on an added node (ids above the deck's) that a
  rigid link ties to its grid, which is the exact rigid-body mass of the offset.
- `CELAS1`/`PELAS`, `CELAS2` -> grounded springs (`G2` blank) or two-node springs (`Frame3DSpec.spring_pairs`),
  `CBUSH`/`PBUSH` (coincident grids or grounded, `CID = 0`) -> six of them (`_nastran_springs`); `SPC`, `SPC1`,
  `SPCADD` (the set the case control selects) -> supports; `RBE2` -> rigid links.
- A grid that only axial members reach gets its rotations fixed, as Nastran's
  `AUTOSPC` would; grids no element uses are dropped.

Subdomains are `PID<n>`, one per property, unless `groups` regroups them
(`_nastran_groups`: a groups file or the deck's element sets). Every other card is refused by
name, id and line unless `ignore_cards` names its type.
"""

from __future__ import annotations

import math
import re
from collections import Counter

from ..base._errors import InputError
from ..model._frame3d import Frame3DSpec
from ._bulk import Card, Deck, nastran_real, parse_deck
from ._nastran_coords import CoordSystems
from ._nastran_model import NastranModel
from ._nastran_sections import READERS

DECK_SUFFIXES = (".bdf", ".dat", ".nas")
#: Cards without effect on the stiffness and mass of the modes (loads, solver requests): read past.
HARMLESS = {"EIGRL", "EIGR", "FORCE", "FORCE1", "MOMENT", "MOMENT1", "LOAD", "GRAV", "DAREA", "DLOAD", "RLOAD1",
            "RLOAD2", "TLOAD1", "TLOAD2", "FREQ", "FREQ1", "FREQ2", "TABLED1", "TABDMP1", "SPCD", "SUPORT"}
ELEMENTS = ("CBAR", "CBEAM", "CROD", "CONROD", "CONM2", "CELAS1", "CELAS2", "CBUSH", "RBE2")
SUPPORTED = set(ELEMENTS) | set(READERS) | {"GRID", "MAT1", "PELAS", "PBUSH", "SPC", "SPC1", "SPCADD", "PARAM",
                                            "BAROR", "SET1", "BEAMOR", "CORD2R", "CORD2C", "CORD2S", "CORD1R",
                                            "CORD1C", "CORD1S"}
_WHY = {
    "CQUAD4": "shell element", "CQUAD8": "shell element", "CTRIA3": "shell element", "CTRIA6": "shell element",
    "CHEXA": "solid element", "CTETRA": "solid element", "CPENTA": "solid element", "RBE3": "interpolation element "
    "(not rigid)", "CELAS3": "scalar-point spring", "CELAS4": "scalar-point spring",
    "CMASS1": "scalar mass", "CMASS2": "scalar mass", "CONM1": "general mass matrix", "MPC": "general constraint",
    "RBAR": "rigid bar (use RBE2)", "SPOINT": "scalar points", "MAT2": "anisotropic material", "MAT8": "orthotropic "
    "material", "PBEAML": "beam library section (use PBARL or PBEAM)", "CBEND": "curved beam",
}
class _Reader:
    def __init__(self, deck: Deck, ignore_cards, groups=None):
        self.deck = deck
        self.groups = groups
        self.src = deck.path
        self.ignore = {c.strip().upper() for c in ignore_cards if c.strip()}
        self.by: dict[str, list[Card]] = {}
        self.dropped: Counter = Counter()
        self.notes: list[str] = []
        for card in deck.cards:
            if card.name in SUPPORTED:
                self.by.setdefault(card.name, []).append(card)
            elif card.name in self.ignore:
                self.dropped[card.name] += 1
            elif card.name not in HARMLESS:
                why = _WHY.get(card.name, "a card jaxupdate does not read")
                raise card.error(f"not supported ({why}); --ignore-cards {card.name} drops such cards knowingly",
                                 card.field(0).strip() or None)
        self.params = {c.field(0).strip().upper(): c for c in self.by.get("PARAM", [])}

    def cards(self, *names):
        return [c for n in names for c in self.by.get(n, [])]

    def unique(self, names, what):
        out: dict[int, Card] = {}
        for card in self.cards(*names):
            ident = card.integer(0, f"{what} id")
            if ident <= 0:
                raise card.error(f"{what} id must be positive", ident)
            if ident in out:
                raise card.error(f"duplicate {what} id {ident} (first at {out[ident].where})", ident)
            out[ident] = card
        return out

    def param(self, name, default):
        card = self.params.get(name)
        if card is None:
            return default
        value = nastran_real(card.field(1))
        if value is None:
            raise card.error(f"PARAM {name} value must be a number, got {card.field(1)!r}", name)
        return value


def _materials(r: _Reader) -> dict[int, dict]:
    out = {}
    for mid, card in r.unique(("MAT1",), "material").items():
        E, G, nu = (card.real(k, n, math.nan, mid) for k, n in ((1, "E"), (2, "G"), (3, "NU")))
        given = [not math.isnan(x) for x in (E, G, nu)]
        if given == [True, True, False]:
            nu = E / (2 * G) - 1
        elif given == [True, False, True]:
            G = E / (2 * (1 + nu))
        elif given == [False, True, True]:
            E = 2 * (1 + nu) * G
        elif given == [True, False, False]:
            G, nu = 0.0, 0.0
        elif not given[0] or not any(given):
            raise card.error("E is blank and cannot be completed from G and NU", mid)
        rho = card.real(4, "RHO", 0.0, mid)
        out[mid] = {"E": E, "G": G, "NU": nu, "RHO": rho, "card": card}
    return out


def read_deck(path, ignore_cards=(), groups=None) -> NastranModel:
    """Read a bulk-data deck into a validated `Frame3DSpec` and its provenance (see the module's docstring).

    **Arguments:** `ignore_cards`: card types to drop knowingly; `groups`: a groups file or `"deck"` for the
    deck's element sets as subdomains (`_nastran_groups`), `None` for `PID<n>` alone.
    """
    deck = parse_deck(path)
    r = _Reader(deck, ignore_cards, groups)
    wtmass = r.param("WTMASS", 1.0)
    coupled = r.param("COUPMASS", -1.0) > 0
    grids = r.unique(("GRID",), "grid")
    coords = CoordSystems(r, grids)
    xyz = {g: coords.grid_position(g) for g in grids}
    mats = _materials(r)
    props = {}
    for pid, card in r.unique(tuple(READERS) + ("PELAS", "PBUSH"), "property").items():
        props[pid] = card
    elems = r.unique(ELEMENTS, "element")
    from ._nastran_elements import build_spec

    model = build_spec(r, deck, coords, grids, xyz, mats, props, elems, wtmass, coupled)
    model.rotated_grids = frozenset(g for g in grids if coords.rotated(g))
    return model


def read_nastran(path, ignore_cards=(), groups=None) -> Frame3DSpec:
    """The `Frame3DSpec` of a deck (`read_deck(...).spec`)."""
    return read_deck(path, ignore_cards, groups).spec


def dofs_of_grid(grid_cards, err: InputError) -> InputError:
    """A refusal of the assembly ("DOF 7:rx has no stiffness") pointed at that grid's card."""
    m = re.search(r"DOF (\d+):", err.message)
    if m and int(m.group(1)) in grid_cards:
        card = grid_cards[int(m.group(1))]
        return card.error(err.message.replace(": support it", ": constrain it (SPC) or connect it"), m.group(1))
    return err


def deck_summary(model: NastranModel, source) -> list[str]:
    """Lines saying what reading the deck dropped or did on its own (the CLI shows them as warnings)."""
    out = []
    if model.dropped:
        listed = ", ".join(f"{n} {name}" for name, n in sorted(model.dropped.items()))
        out.append(f"{source}: dropped by --ignore-cards: {listed}")
    out += [f"{source}: {note}" for note in model.notes]
    return out


def load_deck(path, kinds, params=None, ignore_cards=(), groups=None):
    """A deck as a `LoadedModel` (the loader's branch for `.bdf`, `.dat`, `.nas`)."""
    import warnings

    from ..model._loaded import LoadedModel
    from ..model._frames import select_model

    model = read_deck(path, ignore_cards, groups)
    spec = deck_spec(model)
    for line in deck_summary(model, str(path)):
        warnings.warn(line, UserWarning, stacklevel=3)
    grids = {c.integer(0, "ID"): c for c in model.deck.cards if c.name == "GRID"}
    try:
        affine = select_model(spec, params, kinds=kinds, source=str(path))
    except InputError as err:
        raise dofs_of_grid(grids, err) from None
    return LoadedModel(affine, spec, str(path))


def deck_spec(model: NastranModel):
    """The model a deck is: a `FrameSpec` when the deck is planar (`_nastran_planar`), else its `Frame3DSpec`."""
    from ._nastran_planar import planar_spec

    planar = planar_spec(model.spec)
    if planar is None:
        return model.spec
    if not any("frame2d" in n for n in model.notes):
        model.notes.append("planar deck (grids in the x-y plane, uz rx ry constrained): read as frame2d")
    return planar[0]
