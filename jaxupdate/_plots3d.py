"""Figures of 3-D frames: the frame with its localized members, and mode shapes. matplotlib imported lazily.

The viewpoint is an axonometric one from the side of the frame's first
octant (elevation 22 degrees, azimuth -58 degrees), with equal scales on the
three axes, so that a tall tower stays tall and a floor stays square. Rigid
links are drawn dashed from their master; supports as black triangles.
"""

from __future__ import annotations

import numpy as np

from ._dofs import FRAME3D_DOFS
from ._links import rigid_body_row

VIEW = (22.0, -58.0)


def _axes(figsize=(5.5, 6.0), n=1):
    from ._plots import _plt

    plt = _plt()
    fig = plt.figure(figsize=(figsize[0] * n, figsize[1]))
    axes = [fig.add_subplot(1, n, k + 1, projection="3d") for k in range(n)]
    return fig, axes


def _finish(ax, xyz):
    span = np.ptp(xyz, axis=0)
    ax.set_box_aspect(np.maximum(span, 1e-3 * span.max()))
    ax.view_init(*VIEW)
    ax.set_xlabel("x", fontsize=7)
    ax.set_ylabel("y", fontsize=7)
    ax.set_zlabel("z", fontsize=7)
    ax.tick_params(labelsize=6)


def frame_drawing3d(path, spec, highlight: dict[str, str], nodes: dict[int, str], title: str) -> None:
    """The space frame with highlighted subdomains (`name -> label`) and nodes (`id -> label`)."""
    from ._plots import _save

    pos = {nid: np.array(c, dtype=np.float64) for nid, *c in spec.nodes}
    owner = {e: sd for sd, els in spec.subdomains.items() for e in els}
    fig, (ax,) = _axes()
    for eid, a, b, *_ in spec.elements:
        p = np.array([pos[a], pos[b]])
        hot = owner.get(eid) in highlight
        ax.plot(*p.T, "-", color="C3" if hot else "0.55", lw=3.5 if hot else 1.2, zorder=3 if hot else 1)
    for master, slaves, _ in spec.rigid_links:
        for s in slaves:
            p = np.array([pos[master], pos[s]])
            ax.plot(*p.T, "--", color="C0", lw=0.7, alpha=0.6)
    ends = {eid: (a, b) for eid, a, b, *_ in spec.elements}
    for sd, label in highlight.items():
        pts = np.array([pos[n] for e in spec.subdomains.get(sd, ()) for n in ends[e]])
        if len(pts):
            ax.text(*pts.mean(axis=0), " " + label, fontsize=7, color="C3")
    for nid, label in nodes.items():
        if nid in pos:
            ax.scatter(*pos[nid], marker="s", color="C1", s=40, depthshade=False)
            ax.text(*pos[nid], " " + label, fontsize=7, color="C1")
    linked = {n for m, ss, _ in spec.rigid_links for n in (m, *ss)}
    for nid, _ in spec.supports:
        if nid not in linked:  # a linked node's "support" only removes DOFs the link leaves idle
            ax.scatter(*pos[nid], marker="^", color="k", s=45, depthshade=False)
    _finish(ax, np.array(list(pos.values())))
    ax.set_title(title, fontsize=9)
    _save(fig, path)


def node_translations(spec, dof_labels, shape) -> dict[int, np.ndarray]:
    """Translations `(ux, uy, uz)` of every node from a shape on the model's DOFs (links expanded)."""
    value = dict(zip(dof_labels, np.asarray(shape, dtype=np.float64)))
    pos = {nid: np.array(c, dtype=np.float64) for nid, *c in spec.nodes}
    master_of = {(s, d): m for m, ss, ds in spec.rigid_links for s in ss for d in ds}
    out = {}
    for nid in pos:
        u = np.zeros(3)
        for k, d in enumerate(("ux", "uy", "uz")):
            if (nid, d) in master_of:
                m = master_of[(nid, d)]
                row = rigid_body_row(d, pos[nid] - pos[m])
                u[k] = sum(c * value.get(f"{m}:{FRAME3D_DOFS[a]}", 0.0) for a, c in enumerate(row) if c)
            else:
                u[k] = value.get(f"{nid}:{d}", 0.0)
        out[nid] = u
    return out


def mode_shapes3d(path, spec, dof_labels, shapes, frequencies_hz, title: str = "mode shapes") -> None:
    """Up to four mode shapes (`shapes`: `(dof, mode)` on `dof_labels`) drawn over the undeformed frame."""
    from ._plots import _save

    shapes = np.asarray(shapes)
    n = min(4, shapes.shape[1])
    pos = {nid: np.array(c, dtype=np.float64) for nid, *c in spec.nodes}
    xyz = np.array(list(pos.values()))
    size = np.ptp(xyz, axis=0).max()
    fig, axes = _axes(figsize=(3.6, 5.0), n=n)
    for k, ax in enumerate(axes):
        u = node_translations(spec, dof_labels, shapes[:, k])
        umax = max(np.linalg.norm(v) for v in u.values()) or 1.0
        scale = 0.15 * size / umax
        for _, a, b, *_ in spec.elements:
            p = np.array([pos[a], pos[b]])
            ax.plot(*p.T, "-", color="0.8", lw=0.8)
            q = p + scale * np.array([u[a], u[b]])
            ax.plot(*q.T, "-", color="C0", lw=1.3)
        _finish(ax, xyz)
        ax.set_title(f"mode {k + 1}: {frequencies_hz[k]:.3g} Hz", fontsize=8)
    fig.suptitle(title, fontsize=9)
    _save(fig, path)
