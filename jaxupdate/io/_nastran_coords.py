"""Nastran coordinate systems (`CORD2R/C/S`, `CORD1R/C/S`) and grid positions in the basic system.

A system is an origin and three unit axes in basic (rows of `R`); its type
says how a point's three coordinates are read: rectangular `(x, y, z)`,
cylindrical `(r, theta deg, z)` or spherical `(r, theta deg from z, phi deg)`
(MSC Nastran QRG, CORD2R/CORD2C/CORD2S). `CORD2x` gives its origin `A`, a
point `B` on its `z` axis and a point `C` in its `x`-`z` plane in the
coordinates of its reference system `RID`; `CORD1x` the same three points
as grids. The displacement directions of a grid in its `CD` system are the
system's local axes at the grid's position (for C and S systems they turn
with the position).
"""

from __future__ import annotations

import math

import numpy as np

_KIND = {"CORD2R": "R", "CORD2C": "C", "CORD2S": "S", "CORD1R": "R", "CORD1C": "C", "CORD1S": "S"}


class _System:
    def __init__(self, kind, origin, R):
        self.kind, self.origin, self.R = kind, np.asarray(origin, float), np.asarray(R, float)

    def local_cartesian(self, x):
        x1, x2, x3 = (float(c) for c in x)
        if self.kind == "R":
            return np.array([x1, x2, x3])
        if self.kind == "C":
            t = math.radians(x2)
            return np.array([x1 * math.cos(t), x1 * math.sin(t), x3])
        t, p = math.radians(x2), math.radians(x3)
        return np.array([x1 * math.sin(t) * math.cos(p), x1 * math.sin(t) * math.sin(p), x1 * math.cos(t)])

    def to_basic(self, x):
        return self.origin + self.R.T @ self.local_cartesian(x)

    def axes_at(self, point_basic):
        """Rows: the system's three displacement directions (in basic) at a point given in basic."""
        if self.kind == "R":
            return self.R
        p = self.R @ (np.asarray(point_basic, float) - self.origin)
        phi = math.atan2(p[1], p[0])
        c, s = math.cos(phi), math.sin(phi)
        if self.kind == "C":
            local = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        else:
            theta = math.atan2(math.hypot(p[0], p[1]), p[2])
            ct, st = math.cos(theta), math.sin(theta)
            local = np.array([[st * c, st * s, ct], [ct * c, ct * s, -st], [-s, c, 0.0]])
        return local @ self.R


BASIC = _System("R", np.zeros(3), np.eye(3))


def _axes(a, b, c):
    """Origin `a`, `z` toward `b`, `x`-`z` plane through `c` -> rows `(x, y, z)`, or `None` when degenerate."""
    ez = b - a
    if np.linalg.norm(ez) == 0.0:
        return None
    ez = ez / np.linalg.norm(ez)
    ey = np.cross(ez, c - a)
    if np.linalg.norm(ey) < 1e-12 * max(np.linalg.norm(c - a), 1e-300):
        return None
    ey = ey / np.linalg.norm(ey)
    return np.stack([np.cross(ey, ez), ey, ez])


class CoordSystems:
    """The deck's coordinate systems, resolved on demand (a cycle of references is refused)."""

    def __init__(self, reader, grids):
        self.grids = grids
        self.cards = {}
        for card in reader.cards(*_KIND):
            entries = [(0, 1)] if card.name.startswith("CORD2") else [(0, 1), (4, 5)]
            for at, _ in entries:
                if at and not card.field(at).strip():
                    continue
                cid = card.integer(at, "CID")
                if cid <= 0:
                    raise card.error("CID must be positive", cid)
                if cid in self.cards:
                    raise card.error(f"duplicate coordinate system id {cid} (first at {self.cards[cid][0].where})", cid)
                self.cards[cid] = (card, at)
        self.systems = {0: BASIC}
        self.positions: dict[int, np.ndarray] = {}
        self._busy: set = set()

    def system(self, cid, card, ident):
        if cid in self.systems:
            return self.systems[cid]
        if cid not in self.cards:
            raise card.error(f"coordinate system {cid} is not defined", ident)
        if ("C", cid) in self._busy:
            raise card.error(f"coordinate system {cid} is defined through itself (a cycle)", ident)
        self._busy.add(("C", cid))
        ccard, at = self.cards[cid]
        kind = _KIND[ccard.name]
        if ccard.name.startswith("CORD2"):
            rid = ccard.integer(1, "RID", 0, cid)
            ref = self.system(rid, ccard, cid)
            a, b, c = (ref.to_basic([ccard.real(k + j, f"{n}{j + 1}", 0.0, cid) for j in range(3)])
                       for k, n in ((2, "A"), (5, "B"), (8, "C")))
        else:
            a, b, c = (self.grid_position(ccard.integer(at + j, f"G{j + 1}", ident=cid), ccard, cid) for j in (1, 2, 3))
        rows = _axes(a, b, c)
        if rows is None:
            raise ccard.error("the points defining the system are coincident or collinear", cid)
        self._busy.discard(("C", cid))
        self.systems[cid] = _System(kind, a, rows)
        return self.systems[cid]

    def grid_position(self, gid, card=None, ident=None):
        if gid in self.positions:
            return self.positions[gid]
        if gid not in self.grids:
            raise card.error(f"grid {gid} is not defined", ident)
        if ("G", gid) in self._busy:
            raise self.grids[gid].error("its position depends on itself through coordinate systems", gid)
        self._busy.add(("G", gid))
        g = self.grids[gid]
        cp = g.integer(1, "CP", 0, gid)
        x = [g.real(k, f"X{k - 1}", 0.0, gid) for k in (2, 3, 4)]
        self.positions[gid] = self.system(cp, g, gid).to_basic(x)
        self._busy.discard(("G", gid))
        return self.positions[gid]

    def dof_axes(self, gid):
        """Rows: the grid's displacement directions (its `CD` system) in basic."""
        g = self.grids[gid]
        cd = g.integer(5, "CD", 0, gid)
        if cd == -1:
            cd = 0
        return self.system(cd, g, gid).axes_at(self.grid_position(gid))

    def rotated(self, gid) -> bool:
        return not np.allclose(self.dof_axes(gid), np.eye(3), rtol=0.0, atol=1e-12)
