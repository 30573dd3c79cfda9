"""Small frames built in the tests (independent of the bundled example)."""

from jaxupdate.model._frame import FrameSpec, validate

E = 2.1e11
RHO = 7850.0
A = 6.0e-3
I = 7.56e-6


def beam(n_el: int, length: float = 1.0, *, supports=(), mass="consistent", springs=(), point_masses=()) -> FrameSpec:
    """A straight beam along x with `n_el` elements, nodes 1..n_el+1."""
    nodes = tuple((k + 1, length * k / n_el, 0.0) for k in range(n_el + 1))
    elements = tuple((k + 1, k + 1, k + 2, "steel", "bar") for k in range(n_el))
    return validate(
        FrameSpec(
            name="beam",
            mass=mass,
            materials={"steel": {"E": E, "rho": RHO}},
            sections={"bar": {"A": A, "I": I}},
            nodes=nodes,
            elements=elements,
            supports=tuple(supports),
            springs=tuple(springs),
            point_masses=tuple(point_masses),
            subdomains={"left": tuple(range(1, n_el // 2 + 1)), "right": tuple(range(n_el // 2 + 1, n_el + 1))},
        )
    )


def portal(n_per: int = 4, *, mass="consistent", pinned=False) -> FrameSpec:
    """A portal frame (two columns, one beam), `n_per` elements per member, with a spring and a point mass."""
    h, w = 3.0, 4.0
    corners = [(0.0, 0.0), (0.0, h), (w, h), (w, 0.0)]
    nodes, elements, subdomains = [], [], {}
    nid = 1
    chain_ids = []
    for (x0, y0), (x1, y1) in zip(corners[:-1], corners[1:]):
        ids = [nid] if not chain_ids else [chain_ids[-1][-1]]
        if not chain_ids:
            nodes.append((nid, x0, y0))
        for k in range(1, n_per + 1):
            nid += 1
            t = k / n_per
            nodes.append((nid, x0 + t * (x1 - x0), y0 + t * (y1 - y0)))
            ids.append(nid)
        chain_ids.append(ids)
    eid = 0
    for m, ids in enumerate(chain_ids):
        els = []
        for a, b in zip(ids[:-1], ids[1:]):
            eid += 1
            elements.append((eid, a, b, "steel", "col" if m != 1 else "beam"))
            els.append(eid)
        subdomains[["C1", "B1", "C2"][m]] = tuple(els)
    base = "ux uy" if pinned else "ux uy rz"
    last = chain_ids[-1][-1]
    return validate(
        FrameSpec(
            name="portal",
            mass=mass,
            materials={"steel": {"E": E, "rho": RHO}},
            sections={"col": {"A": A, "I": I}, "beam": {"A": 4.0e-3, "I": 5.0e-6}},
            nodes=tuple(nodes),
            elements=tuple(elements),
            supports=((1, tuple(base.split())), (last, tuple(base.split()))),
            springs=((1, "rz", 2.0e6),) if pinned else (),
            point_masses=((chain_ids[1][n_per // 2], 25.0),),
            subdomains=subdomains,
        )
    )
