"""Nastran line-element properties: `PBAR`, `PBARL`, `PBEAM`, `PROD` as section constants.

Each reader returns a `Section` in Nastran's element axes: `I1` is the
second moment for bending in plane 1 (the element `x`-`y` plane, about `z`:
jaxupdate's `Iz`), `I2` for plane 2 (`x`-`z`, about `y`: `Iy`), `J` the
torsion constant, `NSM` the non-structural mass per length, `K1`, `K2` the
shear factors (`Ay = K1 A`, `Az = K2 A`; `None`: no shear flexibility).

`PBARL` sections are computed about the centroid from their dimensions, as
the figures of the PBARL entry draw them (MSC Nastran Quick Reference
Guide, PBARL; NX Nastran Element Library, "PBARL shapes"): the section's `y`
axis along the height (`DIM2` of BAR/BOX/CHAN/T/L, `DIM1` of I), `z` along
the width. The torsion constant, which PBARL never gives, follows Young &
Budynas, *Roark's Formulas for Stress and Strain*, 7th ed. (2002), Table
10.7: case 1 (solid circle, `pi r^4 / 2`), case 10 (hollow circle), case 4
(rectangle, `a b^3 [1/3 - 0.21 (b/a) (1 - b^4 / (12 a^4))]`, `a >= b`), case
16 (closed thin-walled rectangular tube, Bredt:
`2 t1 t2 (b - t2)^2 (h - t1)^2 / (b t2 + h t1 - t2^2 - t1^2)`) and case 26
(open thin-walled sections: `sum l t^3 / 3` over the walls, on their
mid-lines).
"""

from __future__ import annotations

import dataclasses
import math

from ._bulk import Card


@dataclasses.dataclass(frozen=True)
class Section:
    """Section constants of one property card, in Nastran's element axes."""

    pid: int
    mid: int
    A: float
    I1: float
    I2: float
    J: float
    NSM: float = 0.0
    K1: float | None = None
    K2: float | None = None
    card: Card | None = None


def _rects_properties(rects):
    """`(A, Izz, Iyy, Iyz)` about the centroid of rectangles `(y_centre, z_centre, height_y, width_z)`."""
    A = sum(h * w for _, _, h, w in rects)
    yc = sum(y * h * w for y, _, h, w in rects) / A
    zc = sum(z * h * w for _, z, h, w in rects) / A
    Izz = sum(w * h**3 / 12.0 + h * w * (y - yc) ** 2 for y, _, h, w in rects)
    Iyy = sum(h * w**3 / 12.0 + h * w * (z - zc) ** 2 for _, z, h, w in rects)
    Iyz = sum(h * w * (y - yc) * (z - zc) for y, z, h, w in rects)
    return A, Izz, Iyy, Iyz


def _rect_torsion(a, b):
    a, b = max(a, b), min(a, b)
    return a * b**3 * (1.0 / 3.0 - 0.21 * (b / a) * (1.0 - b**4 / (12.0 * a**4)))


def _need(card, dims, n, shape, pid):
    if len(dims) < n:
        raise card.error(f"PBARL {shape} needs {n} dimensions, got {len(dims)}", pid)
    if any(d <= 0.0 for d in dims[:n]):
        raise card.error(f"PBARL {shape}: every dimension must be positive, got {dims[:n]}", pid)
    return dims[:n]


def pbarl_constants(card: Card, shape: str, dims: list[float], pid: int):
    """`(A, I1, I2, J)` of a PBARL shape; a refusal naming the card for a shape or a geometry it cannot take."""
    if shape == "ROD":
        (r,) = _need(card, dims, 1, shape, pid)
        return math.pi * r**2, math.pi * r**4 / 4.0, math.pi * r**4 / 4.0, math.pi * r**4 / 2.0
    if shape == "TUBE":
        ro, ri = _need(card, dims, 2, shape, pid)
        if ri >= ro:
            raise card.error(f"PBARL TUBE: inner radius {ri:g} >= outer radius {ro:g}", pid)
        d4 = ro**4 - ri**4
        return math.pi * (ro**2 - ri**2), math.pi * d4 / 4.0, math.pi * d4 / 4.0, math.pi * d4 / 2.0
    if shape == "BAR":
        b, h = _need(card, dims, 2, shape, pid)  # DIM1 along z, DIM2 along y
        return b * h, b * h**3 / 12.0, h * b**3 / 12.0, _rect_torsion(b, h)
    if shape == "BOX":
        b, h, t1, t2 = _need(card, dims, 4, shape, pid)  # t1: top and bottom walls, t2: side walls
        if 2 * t1 >= h or 2 * t2 >= b:
            raise card.error(f"PBARL BOX: the walls ({t1:g}, {t2:g}) leave no hole in {b:g} x {h:g}", pid)
        bi, hi = b - 2 * t2, h - 2 * t1
        J = 2 * t1 * t2 * (b - t2) ** 2 * (h - t1) ** 2 / (b * t2 + h * t1 - t2**2 - t1**2)
        return b * h - bi * hi, (b * h**3 - bi * hi**3) / 12.0, (h * b**3 - hi * bi**3) / 12.0, J
    if shape == "I":
        h, a, b, tw, ta, tb = _need(card, dims, 6, shape, pid)  # a, ta: bottom flange; b, tb: top flange
        hw = h - ta - tb
        if hw <= 0 or tw >= min(a, b):
            raise card.error(f"PBARL I: the flanges or the web do not fit (dims {dims[:6]})", pid)
        rects = [(ta / 2, 0.0, ta, a), (ta + hw / 2, 0.0, hw, tw), (h - tb / 2, 0.0, tb, b)]
        A, Izz, Iyy, _ = _rects_properties(rects)
        J = (a * ta**3 + b * tb**3 + (h - (ta + tb) / 2) * tw**3) / 3.0
        return A, Izz, Iyy, J
    if shape == "H":
        # two flanges of thickness DIM2/2 and height DIM3 on either side of a web
        # DIM1 long (the gap between them) and DIM4 thick: an I lying on its side
        w, t2, hf, tw = _need(card, dims, 4, shape, pid)
        tf = t2 / 2.0
        if tw >= hf:
            raise card.error(f"PBARL H: the web ({tw:g}) is not thinner than the flanges are high ({hf:g})", pid)
        rects = [(0.0, -(w + tf) / 2, hf, tf), (0.0, 0.0, tw, w), (0.0, (w + tf) / 2, hf, tf)]
        A, Izz, Iyy, _ = _rects_properties(rects)
        J = (2 * hf * tf**3 + (w + tf) * tw**3) / 3.0
        return A, Izz, Iyy, J
    if shape == "T":
        b, h, tf, tw = _need(card, dims, 4, shape, pid)  # flange b x tf on top of the web
        if tf >= h or tw >= b:
            raise card.error(f"PBARL T: the flange or the web do not fit (dims {dims[:4]})", pid)
        rects = [(h - tf / 2, 0.0, tf, b), ((h - tf) / 2, 0.0, h - tf, tw)]
        A, Izz, Iyy, _ = _rects_properties(rects)
        return A, Izz, Iyy, (b * tf**3 + (h - tf / 2) * tw**3) / 3.0
    if shape == "CHAN":
        b, h, tw, tf = _need(card, dims, 4, shape, pid)  # flanges b x tf, web tw on the left
        if 2 * tf >= h or tw >= b:
            raise card.error(f"PBARL CHAN: the flanges or the web do not fit (dims {dims[:4]})", pid)
        rects = [(tf / 2, b / 2, tf, b), (h / 2, tw / 2, h - 2 * tf, tw), (h - tf / 2, b / 2, tf, b)]
        A, Izz, Iyy, _ = _rects_properties(rects)
        return A, Izz, Iyy, (2 * (b - tw / 2) * tf**3 + (h - tf) * tw**3) / 3.0
    if shape == "L":
        b, h, t1, t2 = _need(card, dims, 4, shape, pid)  # leg b x t1 at the bottom, leg t2 x (h - t1) on the left
        rects = [(t1 / 2, b / 2, t1, b), (t1 + (h - t1) / 2, t2 / 2, h - t1, t2)]
        A, Izz, Iyy, Iyz = _rects_properties(rects)
        raise card.error(
            f"PBARL L: an angle's principal axes are not the element axes (I12 = {-Iyz:.4g}); jaxupdate's beam has "
            "no product of inertia: give a PBAR with the principal values and orient the bar along them", pid)
    raise card.error(f"PBARL shape {shape!r} is not supported (ROD, TUBE, BAR, BOX, I, H, T, CHAN are)", pid)


def read_pbar(card: Card) -> Section:
    pid = card.integer(0, "PID")
    K1 = card.real(16, "K1", 0.0, pid)
    K2 = card.real(17, "K2", 0.0, pid)
    if card.real(18, "I12", 0.0, pid) != 0.0:
        raise card.error("I12 (product of inertia) is not zero: jaxupdate's beam has principal axes only", pid)
    return Section(pid, card.integer(1, "MID", ident=pid), card.real(2, "A", ident=pid), card.real(3, "I1", 0.0, pid),
                   card.real(4, "I2", 0.0, pid), card.real(5, "J", 0.0, pid), card.real(6, "NSM", 0.0, pid),
                   K1 or None, K2 or None, card)


def read_pbarl(card: Card) -> Section:
    pid = card.integer(0, "PID")
    mid = card.integer(1, "MID", ident=pid)
    shape = card.field(3).strip().upper()
    values = [card.real(k, f"DIM{k - 7}", ident=pid) for k in range(8, len(card.fields)) if card.field(k).strip()]
    count = {"ROD": 1, "TUBE": 2, "BAR": 2, "BOX": 4, "I": 6, "H": 4, "T": 4, "CHAN": 4, "L": 4}.get(shape)
    if count is None:
        pbarl_constants(card, shape, values, pid)  # refuses by name
    dims, nsm = values[:count], (values[count] if len(values) > count else 0.0)
    A, I1, I2, J = pbarl_constants(card, shape, dims, pid)
    return Section(pid, mid, A, I1, I2, J, nsm, None, None, card)


_SO = ("YES", "YESA", "NO")


def read_pbeam(card: Card) -> Section:
    """A PBEAM of one station (end B, if given, equal to end A); tapered beams are refused."""
    pid = card.integer(0, "PID")
    mid = card.integer(1, "MID", ident=pid)
    A = card.real(2, "A", ident=pid)
    I1, I2, I12, J, nsm = (card.real(k, n, 0.0, pid) for k, n in zip(range(3, 8), ("I1", "I2", "I12", "J", "NSM")))
    lines = [card.fields[k : k + 8] for k in range(8, len(card.fields), 8)]
    k = 0
    if k < len(lines) and lines[k][0].strip().upper() not in _SO:
        k += 1  # stress recovery points of end A
    while k < len(lines) and lines[k][0].strip().upper() in _SO:
        so = lines[k][0].strip().upper()
        base = 8 * (k + 1)
        for j, (name, ref) in enumerate(zip(("A", "I1", "I2", "I12", "J", "NSM"), (A, I1, I2, I12, J, nsm))):
            value = card.real(base + 2 + j, name, ref, pid)
            if not math.isclose(value, ref, rel_tol=1e-12, abs_tol=0.0):
                raise card.error(f"tapered beam ({name} {ref:g} at end A, {value:g} at station "
                                 f"{card.field(base + 1) or 'B'}): only uniform beams are supported", pid)
        k += 2 if so == "YES" else 1  # YES: its stress points follow on the next line
    base = 8 * (k + 1)
    K1, K2 = card.real(base, "K1", 1.0, pid), card.real(base + 1, "K2", 1.0, pid)
    offsets = [card.real(base + j, "M/N offset", 0.0, pid) for j in range(8, 16)]
    if any(offsets):
        raise card.error("offsets of the non-structural mass or the neutral axis (M1..N2) are not supported", pid)
    if I12 != 0.0:
        raise card.error("I12 (product of inertia) is not zero: jaxupdate's beam has principal axes only", pid)
    return Section(pid, mid, A, I1, I2, J, nsm, K1 or None, K2 or None, card)


def read_prod(card: Card) -> Section:
    pid = card.integer(0, "PID")
    return Section(pid, card.integer(1, "MID", ident=pid), card.real(2, "A", ident=pid), 0.0, 0.0,
                   card.real(3, "J", 0.0, pid), card.real(5, "NSM", 0.0, pid), None, None, card)


READERS = {"PBAR": read_pbar, "PBARL": read_pbarl, "PBEAM": read_pbeam, "PROD": read_prod}
