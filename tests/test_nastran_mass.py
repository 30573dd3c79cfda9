"""The mass of a deck's bars against closed forms, where `PARAM,COUPMASS` matters.

One CBAR, clamped at grid 1, grid 2 free in one motion at a time:

- axial (`ux` only): coupled mass `rho A L [[1/3, 1/6], [1/6, 1/3]]` gives
  `omega^2 = 3 E / (rho L^2)`, lumped (half the mass at each end)
  `omega^2 = 2 E / (rho L^2)`;
- bending in plane 1 (`uy`, `rz`) or plane 2 (`uz`, `ry`): Przemieniecki's consistent matrix
  `rho A L / 420 [[156, -22 L], [-22 L, 4 L^2]]` with the cubic beam's
  stiffness gives the textbook one-element cantilever `omega L^2 sqrt(rho A /
  E I) = 3.533, 34.81`; lumped (a translational point mass `rho A L / 2` at
  the tip, the rotation massless and condensed) `sqrt(6) = 2.449`;
- torsion (`rx`): no mode at all, coupled or lumped, because the deck's bar
  carries no torsional inertia in jaxupdate's reading (`io/_nastran.py`
  notes; `CoFE`'s Nastran-like beam adds `rho (I1 + I2)`, which is not
  done here).

Przemieniecki, *Theory of Matrix Structural Analysis* (1968), eq. 11.37.
"""

import jax

jax.config.update("jax_enable_x64", True)

import math

import numpy as np
import pytest
from test_nastran import card_lines

from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.io._load import load_model

E, NU, RHO, A, I1, I2, J, L = 2.1e11, 0.3, 7850.0, 2.0e-3, 3.0e-6, 2.0e-6, 4.0e-6, 1.5


def bar_hz(tmp_path, coupmass, free):
    """The frequencies of the one-bar deck with grid 2 free in components `free` only."""
    fixed = "".join(c for c in "123456" if c not in free)
    cards = ([("PARAM", ["COUPMASS", 1])] if coupmass else []) + [
        ("GRID", [1, None, 0.0, 0.0, 0.0, None, "123456"]), ("GRID", [2, None, L, 0.0, 0.0, None, fixed]),
        ("MAT1", [1, E, None, NU, RHO]), ("PBAR", [1, 1, A, I1, I2, J]), ("CBAR", [1, 1, 1, 2, 0.0, 1.0, 0.0])]
    deck = tmp_path / f"bar_{coupmass}_{free}.bdf"
    deck.write_text("\n".join(["BEGIN BULK"] + [l for c in cards for l in card_lines(*c, "small")] + ["ENDDATA"]))
    return modal_analysis(load_model(deck, params=[]).affine, count=4).elastic_frequencies_hz


@pytest.mark.parametrize("coupmass", [True, False])
def test_axial_mass_of_a_bar(tmp_path, coupmass):
    f = bar_hz(tmp_path, coupmass, "1")
    expected = math.sqrt((3.0 if coupmass else 2.0) * E / RHO) / L / (2 * math.pi)
    np.testing.assert_allclose(f, [expected], rtol=1e-12)


@pytest.mark.parametrize("plane", ["26", "35"])  # plane 1 (a planar deck, read as frame2d), plane 2 (frame3d)
@pytest.mark.parametrize("coupmass", [True, False])
def test_bending_mass_of_a_bar(tmp_path, coupmass, plane):
    f = bar_hz(tmp_path, coupmass, plane)
    scale = math.sqrt(E * (I1 if plane == "26" else I2) / (RHO * A)) / L**2 / (2 * math.pi)
    if coupmass:  # the roots of det(K - w^2 M) of the one-element cantilever, by the quadratic formula
        k = np.array([[12.0, -6.0], [-6.0, 4.0]])
        m = np.array([[156.0, -22.0], [-22.0, 4.0]]) / 420.0
        a, b, c = np.linalg.det(m), -(k[0, 0] * m[1, 1] + k[1, 1] * m[0, 0] - 2 * k[0, 1] * m[0, 1]), np.linalg.det(k)
        roots = sorted(np.sqrt([(-b - math.sqrt(b * b - 4 * a * c)) / (2 * a), (-b + math.sqrt(b * b - 4 * a * c))
                                / (2 * a)]))
        np.testing.assert_allclose(roots, [3.533, 34.81], rtol=2e-4)  # the textbook values
        np.testing.assert_allclose(f, np.array(roots) * scale, rtol=1e-10)
    else:
        np.testing.assert_allclose(f, [math.sqrt(6.0) * scale], rtol=1e-10)


@pytest.mark.parametrize("coupmass", [True, False])
def test_no_torsional_inertia(tmp_path, coupmass):
    # the torsion DOF is massless: no mode (the axial one is there to give the model a mass)
    f = bar_hz(tmp_path, coupmass, "14")
    expected = math.sqrt((3.0 if coupmass else 2.0) * E / RHO) / L / (2 * math.pi)
    np.testing.assert_allclose(f, [expected], rtol=1e-12)


def _cantilever_deck(path, step):
    """Three CBARs of length 0.3 along `step` (short free-field numbers: a field holds 8 characters)."""
    grids = "\n".join(f"GRID,{k + 1},,{step[0] * k:.1f},{step[1] * k:.1f},{step[2] * k:.1f}" for k in range(4))
    bars = "\n".join(f"CBAR,{k},10,{k},{k + 1},0.,0.,1." for k in (1, 2, 3))
    path.write_text(f"SPC = 1\nBEGIN BULK\nPARAM,COUPMASS,1\n{grids}\n{bars}\n"
                    "PBAR,10,20,1.e-3,2.e-7,8.e-7,1.e-7\nMAT1,20,2.1e11,,0.3,7850.\nSPC1,1,123456,1\nENDDATA\n")
    return modal_analysis(load_model(path, params=[]).affine, count=8).elastic_frequencies_hz


def test_a_skewed_coupled_mass_bar_reads_like_an_aligned_one(tmp_path):
    # COUPMASS gives the bar no torsional inertia: along a skewed cantilever the rotation about its
    # axis carries no mass and is no DOF (LAPACK refused M: "not positive definite"); it is condensed
    f_skew = _cantilever_deck(tmp_path / "skew.bdf", (0.1, 0.2, -0.2))
    f_x = _cantilever_deck(tmp_path / "x.bdf", (0.3, 0.0, 0.0))
    np.testing.assert_allclose(f_skew, f_x, rtol=1e-9)
