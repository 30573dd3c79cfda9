"""The 3-D beam element (12 DOFs): axial, torsion and two bending parts, kept apart.

Local DOF order per end `(u, v, w, tx, ty, tz)`, element `(end i, end j)`;
local `x` runs from node `i` to node `j`, `y`, `z` from the orientation
vector `v` (Nastran CBAR convention, `frame3d_rotation`). The global matrices
are `T^T k T` with `T = diag(R, R, R, R)` (Przemieniecki, *Theory of Matrix
Structural Analysis*, 1968, sec. 5.6 and 11.9).

The stiffness comes in four parts, each scaled by one section property, so
that the contract's parameters are exact affine combinations of element
matrices: axial (`EA`), torsion (`GJ`), bending in the local `x`-`z` plane
(`EIy`, DOFs `w`, `ty`, with `ty = -dw/dx`) and in the `x`-`y` plane (`EIz`,
DOFs `v`, `tz`, `tz = dv/dx`).

**Timoshenko beams** (`beam = "timoshenko"`): the bending parts use the
shape functions that solve the homogeneous Timoshenko equations exactly
(Friedman & Kosmatka, *Comput. Struct.* 47 (1993) 473-481), with
`phi_y = 12 E Iz / (G Ay L^2)` for the `x`-`y` plane and
`phi_z = 12 E Iy / (G Az L^2)` for the `x`-`z` plane. The stiffness is the
classical one (Przemieniecki eq. 5.116), `EI / ((1 + phi) L^3)` times a matrix
of `phi`; it is affine in `EI` at fixed `phi`, so the parameter `EIz` of a
Timoshenko model scales the flexural and the shear stiffness of that plane
together (`E Iz` and `G Ay` by one factor: a modulus change at fixed
Poisson's ratio, the usual damage model), which keeps `K(p)` exactly affine.

**Mass** (consistent): `rhoA` times the integral of the translational shape
functions, `rho Iz` (`rho Iy`) times that of the rotation fields (rotary
inertia, Archer 1965; with shear deformation Friedman & Kosmatka's), and
`rho Ip L / 6 [[2, 1], [1, 2]]` for torsion with `Ip` the polar moment of the
section (default `Iy + Iz`, the polar moment of any section about its
centroid by the perpendicular-axis theorem, so the default is exact when
shear centre and centroid coincide; `J`, a stiffness constant, is far smaller
than `Ip` for open sections and is not used). Codes differ here, as far as their manuals were
recalled (not re-checked for this module): Nastran's CBEAM coupled mass takes
the polar moment `I1 + I2` and CBAR's only a non-structural mass moment
(`NSI`); Abaqus' beam general sections default to `I11 + I22`. Give `Ip`
explicitly to match another code's model.
The integrals are evaluated by 4-point Gauss quadrature, exact for the
polynomials of degree 6 involved. A member without bending stiffness in a
plane (a brace, `Iy = Iz = J = 0`) has the linear (bar) transverse mass
there, not coupled to its nodes' rotations. **Lumped**: half the element's
translational mass on each end node's translations, no rotary or torsional
inertia.

**End releases** (a hinge at an end): the released local DOFs are condensed
statically, `u_c = -K_cc^{-1} K_cr u_r`, and the element is transformed by
`T_c = [I; -K_cc^{-1} K_cr]` as `T_c^T k T_c` and `T_c^T m T_c`: the mass is
that of the released element's own (static) shape functions, which is
Przemieniecki's consistent mass of a released beam (sec. 11.9); an exact
static condensation of mass does not exist. Because the four parts share no
DOF in local axes, `T_c` of a released bending DOF depends on that plane's
part alone, which it leaves proportional to its `EI`: releases keep every
part exactly affine.

Host-side numpy, vectorized over elements: these are the constant matrices of
the affine model (derivatives are taken with respect to `p`).
"""

from __future__ import annotations

import numpy as np

from .release import release_transform

#: Local DOF indices of each part (end i, end j).
AXIAL = np.array([0, 6])
TORSION = np.array([3, 9])
BEND_Y = np.array([2, 4, 8, 10])  # w, ty: the x-z plane, E Iy
BEND_Z = np.array([1, 5, 7, 11])  # v, tz: the x-y plane, E Iz
#: Part names in the order `frame3d_element_matrices` returns them.
PARTS = ("axial", "torsion", "bend_y", "bend_z")

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)
_XI = (_GAUSS_X + 1.0) / 2.0
_WQ = _GAUSS_W / 2.0


def bending_stiffness(L, phi):
    """Unit (`EI = 1`) bending stiffness on `(v1, t1, v2, t2)`, `(elem, 4, 4)`; `phi = 0`: Euler-Bernoulli."""
    L = np.asarray(L, dtype=np.float64)[:, None, None]
    f = np.asarray(phi, dtype=np.float64)[:, None, None]
    one = np.ones_like(L)
    k = np.concatenate(
        [
            np.concatenate([12 * one, 6 * L, -12 * one, 6 * L], axis=2),
            np.concatenate([6 * L, (4 + f) * L**2, -6 * L, (2 - f) * L**2], axis=2),
            np.concatenate([-12 * one, -6 * L, 12 * one, -6 * L], axis=2),
            np.concatenate([6 * L, (2 - f) * L**2, -6 * L, (4 + f) * L**2], axis=2),
        ],
        axis=1,
    )
    return k / ((1.0 + f) * L**3)


def _shape_functions(L, phi, xi):
    """Friedman-Kosmatka deflection `N` and rotation `R` fields at `xi`, each `(elem, q, 4)`."""
    L = L[:, None]
    f = phi[:, None]
    x = xi[None, :]
    d = 1.0 + f
    N = np.stack(
        [
            (2 * x**3 - 3 * x**2 - f * x + d) / d,
            L * (x**3 - (2 + f / 2) * x**2 + (1 + f / 2) * x) / d,
            (-2 * x**3 + 3 * x**2 + f * x) / d,
            L * (x**3 - (1 - f / 2) * x**2 - (f / 2) * x) / d,
        ],
        axis=-1,
    )
    R = np.stack(
        [
            6 * (x**2 - x) / (d * L),
            (3 * x**2 - (4 + f) * x + d) / d,
            -6 * (x**2 - x) / (d * L),
            (3 * x**2 - (2 - f) * x) / d,
        ],
        axis=-1,
    )
    return N, R


def bending_mass(L, phi):
    """Unit translational and rotary mass on `(v1, t1, v2, t2)`: `(m_trans, m_rot)`, each `(elem, 4, 4)`.

    `rhoA m_trans + rho I m_rot` is the consistent bending mass (Archer 1965
    for `phi = 0`; Friedman & Kosmatka 1993 with shear deformation).
    """
    L = np.asarray(L, dtype=np.float64)
    N, R = _shape_functions(L, np.asarray(phi, dtype=np.float64), _XI)
    w = _WQ[None, :, None, None] * L[:, None, None, None]
    mt = (w * N[:, :, :, None] * N[:, :, None, :]).sum(axis=1)
    mr = (w * R[:, :, :, None] * R[:, :, None, :]).sum(axis=1)
    return mt, mr


def frame3d_rotation(xyz_i, xyz_j, v):
    """Rows `(x, y, z)` of the local axes, `(elem, 3, 3)`, and the lengths `(elem,)`.

    `v` (global components, `(elem, 3)`; rows of NaN for "not given") lies in
    the local `x`-`y` plane: `z = x cross v`, `y = z cross x`. Without `v`:
    global `z`, or global `x` for a member parallel to global `z`.
    """
    d = np.asarray(xyz_j, dtype=np.float64) - np.asarray(xyz_i, dtype=np.float64)
    L = np.linalg.norm(d, axis=1)
    ex = d / L[:, None]
    v = np.array(v, dtype=np.float64).reshape(-1, 3)
    missing = np.isnan(v).any(axis=1)
    vertical = np.linalg.norm(np.cross(ex, [0.0, 0.0, 1.0]), axis=1) < 1e-6
    v[missing] = np.where(vertical[missing, None], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    ez = np.cross(ex, v)
    nz = np.linalg.norm(ez, axis=1)
    if np.any(nz < 1e-9):
        bad = int(np.nonzero(nz < 1e-9)[0][0])
        raise ValueError(f"element {bad}: the orientation vector v is parallel to the element axis")
    ez = ez / nz[:, None]
    ey = np.cross(ez, ex)
    return np.stack([ex, ey, ez], axis=1), L


def local_parts(L, phi_y, phi_z):
    """Unit local stiffness parts `(elem, 4, 12, 12)` (axial, torsion, bend_y, bend_z; `EA = GJ = EIy = EIz = 1`)."""
    n = len(L)
    k = np.zeros((n, 4, 12, 12))
    bar = np.array([[1.0, -1.0], [-1.0, 1.0]])[None] / L[:, None, None]
    k[:, 0][:, AXIAL[:, None], AXIAL[None, :]] = bar
    k[:, 1][:, TORSION[:, None], TORSION[None, :]] = bar
    s = np.array([1.0, -1.0, 1.0, -1.0])  # ty = -dw/dx
    k[:, 2][:, BEND_Y[:, None], BEND_Y[None, :]] = bending_stiffness(L, phi_z) * np.outer(s, s)
    k[:, 3][:, BEND_Z[:, None], BEND_Z[None, :]] = bending_stiffness(L, phi_y)
    return k


def local_mass(L, rhoA, rhoIp, rhoIy, rhoIz, phi_y, phi_z, lumped=False, bar_y=None, bar_z=None):
    """Local mass `(elem, 12, 12)`: consistent (with rotary and torsional inertia) or lumped.

    `bar_y` (`bar_z`): elements without bending stiffness in the `x`-`z`
    (`x`-`y`) plane, whose transverse mass there is that of linear shape
    functions (a bar's: `rhoA L / 6 [[2, 1], [1, 2]]`, no coupling to the
    nodes' rotations, which such a member does not carry).
    """
    n = len(L)
    m = np.zeros((n, 12, 12))
    if lumped:
        for d in (0, 1, 2, 6, 7, 8):
            m[:, d, d] = rhoA * L / 2.0
        return m
    bar = np.array([[2.0, 1.0], [1.0, 2.0]])[None] * (L / 6.0)[:, None, None]
    m[:, AXIAL[:, None], AXIAL[None, :]] = rhoA[:, None, None] * bar
    m[:, TORSION[:, None], TORSION[None, :]] = rhoIp[:, None, None] * bar
    s = np.array([1.0, -1.0, 1.0, -1.0])
    mt, mr = bending_mass(L, phi_z)
    my = (rhoA[:, None, None] * mt + rhoIy[:, None, None] * mr) * np.outer(s, s)
    mt, mr = bending_mass(L, phi_y)
    mz = rhoA[:, None, None] * mt + rhoIz[:, None, None] * mr
    line = np.zeros((n, 4, 4))
    line[:, 0::2, 0::2] = rhoA[:, None, None] * bar
    if bar_y is not None:
        my = np.where(np.asarray(bar_y)[:, None, None], line, my)
    if bar_z is not None:
        mz = np.where(np.asarray(bar_z)[:, None, None], line, mz)
    m[:, BEND_Y[:, None], BEND_Y[None, :]] = my
    m[:, BEND_Z[:, None], BEND_Z[None, :]] = mz
    return m


def frame3d_element_matrices(
    xyz_i, xyz_j, v, EA, GJ, EIy, EIz, rhoA, rhoIp, rhoIy, rhoIz, phi_y, phi_z, released=None, lumped=False
):
    """Global element matrices of all elements at once.

    **Arguments:** end-node coordinates `(elem, 3)`, orientation vectors
    `(elem, 3)` (NaN rows: the default), the stiffnesses `EA`, `GJ`, `EIy`,
    `EIz`, the mass per length `rhoA` and the inertias per length `rho Ip`,
    `rho Iy`, `rho Iz`, the shear parameters `phi_y`, `phi_z` (0:
    Euler-Bernoulli), `released`: boolean `(elem, 12)` of released local
    DOFs, `lumped` for the lumped mass.

    **Returns:** `(k_parts, m, mech)`: `k_parts` `(elem, 4, 12, 12)` global
    stiffness parts already scaled by their stiffness (axial, torsion,
    bend_y, bend_z; sum them for `k`), `m` `(elem, 12, 12)` and the
    mechanism flags of `release_transform`.
    """
    R, L = frame3d_rotation(xyz_i, xyz_j, v)
    n = len(L)
    T = np.zeros((n, 12, 12))
    for b in range(4):
        T[:, 3 * b : 3 * b + 3, 3 * b : 3 * b + 3] = R
    stiff = np.stack([EA, GJ, EIy, EIz], axis=1).astype(np.float64)
    k = local_parts(L, np.asarray(phi_y, float), np.asarray(phi_z, float)) * stiff[:, :, None, None]
    m = local_mass(L, *(np.asarray(a, float) for a in (rhoA, rhoIp, rhoIy, rhoIz, phi_y, phi_z)), lumped=lumped,
                   bar_y=np.asarray(EIy) == 0.0, bar_z=np.asarray(EIz) == 0.0)
    mech = np.zeros(n, dtype=bool)
    if released is not None and np.any(released):
        Tc, mech = release_transform(k.sum(axis=1), np.asarray(released, dtype=bool))
        k = np.einsum("eji,epjk,ekl->epil", Tc, k, Tc)
        m = np.einsum("eji,ejk,ekl->eil", Tc, m, Tc)
    kg = np.einsum("eji,epjk,ekl->epil", T, k, T)
    mg = np.einsum("eji,ejk,ekl->eil", T, m, T)
    return kg, mg, mech
