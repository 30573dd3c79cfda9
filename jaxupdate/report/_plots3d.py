"""Figures of 3-D frames: the frame with its localized members, and mode shapes. matplotlib imported lazily.

The viewpoint is an axonometric one from the side of the frame's first
octant (elevation 22 degrees, azimuth -58 degrees), with equal scales on the
three axes, so that a tall tower stays tall and a floor stays square. Rigid
links are drawn dashed from their master; supports as black triangles.
"""

from __future__ import annotations

import numpy as np

from ..model._dofs import FRAME3D_DOFS
from ..model._links import rigid_body_row

VIEW = (22.0, -58.0)


def _axes(figsize=(5.5, 6.0), n=1):
    from ._figure import pyplot

    plt = pyplot()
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
    from ._figure import save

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
    save(fig, path)


def frame_changes3d(path, spec, changes, extensions, alternatives=frozenset(), title: str = "") -> None:
    """`_plots.frame_changes` of a space frame: members coloured by the identified relative change of
    their subdomain, extensions as symbols at their nodes (hollow: an alternative), alternatives dashed."""
    from matplotlib import colors, lines

    from ._figure import EXTENSION_MARKERS, pyplot, save

    plt = pyplot()
    pos = {nid: np.array(c, dtype=np.float64) for nid, *c in spec.nodes}
    owner = {e: sd for sd, els in spec.subdomains.items() for e in els}
    fig, (ax,) = _axes((6.5, 6.5))
    vmax = max([abs(v) for v, _ in changes.values()] + [1e-3])
    norm = colors.TwoSlopeNorm(vcenter=0.0, vmin=-vmax, vmax=vmax)
    cmap = plt.get_cmap("RdBu")
    for eid, a, b, *_ in spec.elements:
        p = np.array([pos[a], pos[b]])
        sd = owner.get(eid)
        if sd in changes:
            ax.plot(*p.T, "-", color=cmap(norm(changes[sd][0])), lw=4.5, zorder=3)
        elif sd in alternatives:
            ax.plot(*p.T, "--", color="C4", lw=2.2, zorder=2)
        else:
            ax.plot(*p.T, "-", color="0.7", lw=1.1, zorder=1)
    for master, slaves, _ in spec.rigid_links:
        for s in slaves:
            ax.plot(*np.array([pos[master], pos[s]]).T, ":", color="C0", lw=0.6, alpha=0.5)
    ends = {eid: (a, b) for eid, a, b, *_ in spec.elements}
    for sd, (_, label) in changes.items():
        pts = np.array([pos[n] for e in spec.subdomains.get(sd, ()) for n in ends[e]])
        if len(pts):
            ax.text(*pts.mean(axis=0), " " + label, fontsize=7.5, zorder=5,
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.8", "alpha": 0.85})
    for nid, items in extensions.items():
        if nid not in pos:
            continue
        for kind, label in items:
            m, c = EXTENSION_MARKERS.get(kind.split("-")[0], ("s", "C1"))
            hollow = kind.endswith("-alternative")
            ax.scatter(*pos[nid], marker=m, s=80, facecolors="white" if hollow else c, edgecolors=c if hollow else "k",
                       linewidths=2 if hollow else 1, depthshade=False, zorder=6)
            ax.text(*pos[nid], "  " + label, fontsize=7.5, zorder=6)
    linked = {n for m, ss, _ in spec.rigid_links for n in (m, *ss)}
    for nid, _ in spec.supports:
        if nid not in linked:
            ax.scatter(*pos[nid], marker="^", color="k", s=45, depthshade=False)
    _finish(ax, np.array(list(pos.values())))
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.1, label="identified relative change (red: less, blue: more)",
                 format="{x:+.0%}")
    kinds = {k.split("-")[0] for items in extensions.values() for k, _ in items}
    handles = [lines.Line2D([], [], marker=m, color=c, ls="", mec="k", label=f"{kind} added")
               for kind, (m, c) in EXTENSION_MARKERS.items() if kind in kinds]
    if alternatives:
        handles.append(lines.Line2D([], [], ls="--", color="C4", lw=2.2, label="alternative the data cannot rule out"))
    handles.append(lines.Line2D([], [], marker="^", color="k", ls="", label="support"))
    ax.legend(handles=handles, loc="upper left", fontsize=7, frameon=False)
    ax.set_title(title, fontsize=9)
    save(fig, path)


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
    from ._figure import save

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
    save(fig, path)
