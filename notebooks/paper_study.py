# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # The reference paper's study, on the reconstructed frame
#
# The paper ("Improvement of Analytical Model Using Uncertain Test Data")
# localizes modelling errors in a steel plane frame (the "GARTEUR structure":
# 222 DOF, 33 subdomains, 66 parameters, 15 of 156 sub-beams perturbed in 8
# subdomains) with two methods: the traditional *best subspace* selection and
# its *fuzzy* selection by average surface. It then updates the model with the
# 13 selected parameters and compares (its Tables 1-7, Figs. 5-12).
#
# The paper's figure of the geometry is lost. `jaxupdate.examples.garteur` is a
# **reconstruction** that meets every count the paper gives, not the paper's
# structure: our numbers sit beside the paper's, they do not reproduce them.
#
# Two kinds of updated model are shown for each of the paper's methods:
#
# - **linear** (the paper's): the nominal model plus the localization's own
#   least-squares corrections of the 13 selected parameters, linearized at the
#   nominal model (values below -0.9 clipped to -0.9 so no stiffness turns
#   negative; the clipped ones are listed);
# - **nonlinear**: the same 13 parameters refitted by `correct`
#   (Levenberg-Marquardt on the whitened modal distance).
#
# Then the same for the engine's default method (stepwise selection with
# nonlinear refits and chi-square stopping).
#
# `JAXUPDATE_QUICK=1` runs a reduced setting (used by the tests): the paper's
# localizations run in full, but every nonlinear fit is **capped** (the refit
# of the paper's selections at 8 Levenberg-Marquardt steps and one pass, the
# default method at 2 parameters with 2 refits per step), so the nonlinear and
# default results of that mode are not the methods' results. Figures go to `JAXUPDATE_FIGURES` (default
# `notebooks/_out/paper_study_figures/`).

# %%
import math
import os
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np

from jaxupdate import correct, correlate, default_hold_out, frequency_grid, localize, modal_analysis, plots, receptance, table
from jaxupdate.examples.garteur import (
    garteur_measured,
    garteur_model,
    garteur_nominal,
    garteur_oracle,
    garteur_perturbation,
    garteur_truth_model,
    perturbed_parameters,
    perturbed_subdomains,
)
from jaxupdate import LoadedModel

QUICK = os.environ.get("JAXUPDATE_QUICK", "0") not in ("", "0")
FIG = Path(os.environ.get("JAXUPDATE_FIGURES", Path("notebooks") / "_out" / "paper_study_figures"))
FIG.mkdir(parents=True, exist_ok=True)
SEED = 0
N_SELECT = 13  # the paper's 13 selected parameters
CLIP = -0.9
T_START = time.perf_counter()
print(f"quick mode: {QUICK}; figures in {FIG}")

# %% [markdown]
# ## The structure, the perturbation, the test data
#
# The documented default perturbation (15 sub-beams in 8 subdomains; the first
# frequency drops by a third, as the paper's drops from 45 to 24 Hz) and the
# paper's noise: eigenvalues within +-1 %, shape components within +-10 % of
# the largest one (its eqs. 11-12), seed 0. The drawing below stands for the
# paper's Figs. 4 and 6: the subdomains holding a perturbed sub-beam in red.

# %%
spec = garteur_nominal()
model = LoadedModel(garteur_model(), spec, "garteur (reconstruction)")
affine = model.affine
pert = garteur_perturbation(None)
measured = garteur_measured(SEED, perturbation=pert)
TRUE_SD = perturbed_subdomains(pert)
TRUE_P = perturbed_parameters(pert)
TRUTH = garteur_truth_model(pert)  # the simulated test structure itself
print(f"{len(spec.nodes)} nodes, {len(spec.elements)} elements, {affine.n_dof} DOF, "
      f"{len(spec.subdomains)} subdomains, {affine.n_params} parameters")
print(f"perturbed subdomains ({len(TRUE_SD)}): {', '.join(TRUE_SD)}")
print(f"perturbed parameters ({len(TRUE_P)}): {', '.join(TRUE_P)}")
plots.frame_drawing(FIG / "fig06_subdomains_perturbed.png", spec, {sd: sd for sd in TRUE_SD}, {},
                    "perturbed subdomains (red) of the reconstructed frame")

# %% [markdown]
# ## Table 1 and Table 2: the initial model against the test
#
# The MAC matrix of the nominal model against the nine measured modes, and the
# correlation table of the pairs (frequency error, the paper's `Errn_ev` and
# `Err_ev`). Modes paired below MAC 0.5 are left out, as the paper leaves out
# its badly correlated modes.

# %%
P0 = np.zeros(affine.n_params)
before = correlate(model, measured, P0)
plots.mac_matrices(FIG / "table1_mac_initial.png", {"initial model": before.mac_matrix})
rows = []
for t in range(before.mac_matrix.shape[0]):
    rows.append([t + 1] + [f"{100 * v:.2f}" if v >= 0.6 else "" for v in before.mac_matrix[t, :10]])
print(table(["test"] + [str(k + 1) for k in range(10)], rows, title="Table 1: MAC x 100 of the initial model (>= 60 shown)"))


def correlation_rows(corr, modes=None):
    out = []
    for r in corr.pairs:
        if modes is not None and r["test"] not in modes:
            continue
        out.append([f"{r['test']}-{r['model']}", f"{r['f_test_hz']:.2f}", f"{r['f_model_hz']:.2f}",
                    f"{abs(r['frequency_error_pct']):.2f}", f"{100 * r['mac']:.2f}",
                    f"{r['shape_norm_error_pct']:.2f}", f"{r['shape_error_pct']:.2f}"])
    return out


HEAD = ["modes", "f_test Hz", "f_model Hz", "Err_f %", "MAC x 100", "Errn_ev %", "Err_ev %"]
print(table(HEAD, correlation_rows(before), title="\nTable 2: correlation of the initial model"))
print("unpaired test modes:", before.unpaired_test)
print("the paper's Table 2: largest Err_f 86.80 % (mode 1), modes 3, 4 and 6 badly correlated")

# %% [markdown]
# The first frequency is off by more than half, and several pairs have a MAC
# well below 0.9: the errors are large, as in the paper, so a linearization
# at the nominal model is a rough guide.
#
# **Which modes the fit uses.** The nominal model pairs eight of the nine
# test modes; following `update`'s default rule, the highest quarter of the
# paired modes is held out of the localization and the fit, so that the
# updated model can be judged on data it never saw. The paper uses six modes.

# %%
HELD = default_hold_out([r["test"] for r in before.pairs])
USED = [r["test"] for r in before.pairs if r["test"] not in HELD]
data = measured.select([k for k in range(measured.n_modes) if k + 1 not in HELD])
print(f"used test modes {USED}, held out {HELD}")

# %% [markdown]
# ## Fig. 5: FRF of the structure and the initial model
#
# Driving-point receptance at one sensor with 1 % modal damping. The
# "structure" curve uses the noise-free modes of the perturbed frame. The
# paper's sensor 12x has no counterpart in the reconstruction; the first
# sensor stands in for it.

# %%
K_SENSOR = 0
truth_modes = modal_analysis(TRUTH.affine, count=measured.n_modes + 6)
node, dof = measured.sensors[K_SENSOR]
f_grid = frequency_grid(1.15 * float(np.max(measured.frequencies_hz)))


def frf_of(modes, row):
    phi = np.asarray(modes.elastic_shapes)[row : row + 1]
    return np.asarray(receptance(modes.elastic_frequencies_hz, phi, phi, f_grid))[:, 0, 0]


H_TRUTH = frf_of(truth_modes, TRUTH.affine.dof_index(f"{node}:{dof}"))
ROW = affine.dof_index(f"{node}:{dof}")
plots.frf_overlay(FIG / "fig05_frf_initial.png", f_grid,
                  {"structure (perturbed frame)": H_TRUTH, "initial model": frf_of(before.modes, ROW)},
                  f"receptance at sensor {node}:{dof}")

# %% [markdown]
# ## Fig. 7: the traditional approach (best subspace), residual-error path
#
# The paper's tolerance (1 % drop of the residual error) decides where its
# rule stops; the paper reports 13 parameters, so 13 are ranked here and the
# rule's own stopping point is printed. Perturbed parameters are red on the
# axis and starred in the table.

# %%


def selection_table(loc, values=None, std=None, n=None):
    vals = loc.values if values is None else values
    out = []
    for k, name in enumerate(loc.selected[:n]):
        mark = "*" if name in TRUE_P else ("(sd)" if name.split(".")[0] in TRUE_SD else "")
        row = [k + 1, name, mark, f"{vals[k]:+.3f}"]
        if std is not None:
            row.append(f"{std[k]:.3f}")
        out.append(row)
    return out


def hits(selected):
    sd = {n.split(".")[0] for n in selected}
    return len(set(selected) & set(TRUE_P)), len(sd & set(TRUE_SD))


t0 = time.perf_counter()
loc_sub = localize(model, data, "subspace", stop=False, max_params=N_SELECT)
print(f"subspace: {time.perf_counter() - t0:.1f} s; {loc_sub.stop_reason}")
print(table(["step", "parameter", "perturbed", "linear value"], selection_table(loc_sub),
            title="selected (* perturbed parameter, (sd) other parameter of a perturbed subdomain)"))
hp, hs = hits(loc_sub.selected)
print(f"perturbed parameters among the 13: {hp} (paper: 4); perturbed subdomains named: {hs} of 8")
plots.selection_path(FIG / "fig07_subspace_path.png", list(loc_sub.selected), np.asarray(loc_sub.path)[1:],
                     "residual error eps_d", set(TRUE_P))

# %% [markdown]
# ## Fig. 8: the fuzzy approach, average-surface path
#
# The same data as triangular fuzzy numbers, the paper's surface criterion
# (tolerance 25 % of the first surface). The method notes point out that with a
# crisp `S` the spread of the fuzzy corrections is `|S^+| b_r`: it depends on
# the imprecision and on `S`, **not on the measured discrepancy**. The ranking
# is therefore the one the data would give if model and test agreed; whatever
# it finds, it finds by chance (the closing note counts it against random
# picks).

# %%
t0 = time.perf_counter()
loc_fz = localize(model, data, "fuzzy", stop=False, max_params=N_SELECT)
print(f"fuzzy: {time.perf_counter() - t0:.1f} s; {loc_fz.stop_reason}")
print(table(["step", "parameter", "perturbed", "peak value"], selection_table(loc_fz),
            title="selected (* perturbed parameter, (sd) other parameter of a perturbed subdomain)"))
hp, hs = hits(loc_fz.selected)
print(f"perturbed parameters among the 13: {hp} (paper: 4); perturbed subdomains named: {hs} of 8")
plots.selection_path(FIG / "fig08_fuzzy_path.png", list(loc_fz.selected), np.asarray(loc_fz.path),
                     "average surface of the fuzzy residual", set(TRUE_P))
cuts = {n: np.stack([np.asarray(c["lower"]), np.asarray(c["upper"])], axis=1) for n, c in loc_fz.fuzzy["cuts"].items()}
plots.membership_triangles(FIG / "fig08b_fuzzy_corrections.png", cuts, np.asarray(loc_fz.fuzzy["alphas"]))

# A check of the note above: the same ranking with the discrepancy removed (b_c = 0).
from jaxupdate import fuzzy_selection, ModalProblem  # noqa: E402

prob = ModalProblem(affine, data, weighting="unit")
S_pap, b_pap, _, _ = prob.paper_system(P0, prob.nominal_pairs)
blind = fuzzy_selection(S_pap, np.zeros_like(b_pap), prob.row_half_widths(), prob.names, prob.refs,
                        stop=False, max_params=N_SELECT)
print("same 13 as with no discrepancy at all (b = 0):", blind["selected"] == list(loc_fz.selected))

# %% [markdown]
# ## Updating with the 13 selected parameters: Tables 3-6, Figs. 9-12
#
# For each method, the linear update (the paper's) and the nonlinear refit of
# the same 13 parameters. The MAC table is the diagonal of the paired modes
# (as the paper's Tables 3-4); the correlation tables are its Tables 5-6.
# Held-out modes are marked `(held out)`.

# %%


def linear_update(loc):
    p = P0.copy()
    vals = np.asarray(loc.values, dtype=np.float64)
    clipped = [n for n, v in zip(loc.selected, vals) if v < CLIP]
    for n, v in zip(loc.selected, vals):
        p[affine.param_index(n)] = max(float(v), CLIP)
    return p, clipped


def summary_line(corr, name):
    out = []
    for group, modes in (("used", USED), ("held out", HELD)):
        rows = [r for r in corr.pairs if r["test"] in modes]
        if rows:
            out.append(f"{group}: largest |Err_f| {max(abs(r['frequency_error_pct']) for r in rows):.2f} %, "
                       f"smallest MAC {min(r['mac'] for r in rows):.3f}, {len(modes) - len(rows)} unpaired")
    return f"{name}: " + "; ".join(out)


def show_update(tag, title, corr, fig_no):
    rows = correlation_rows(corr)
    for r, pr in zip(rows, corr.pairs):
        if pr["test"] in HELD:
            r[0] += " (held out)"
    print(table(HEAD, rows, title=f"\n{title}"))
    print(summary_line(corr, title))
    labels = [f"{r['test']}-{r['model']}" + ("*" if r["test"] in HELD else "") for r in corr.pairs]
    plots.per_mode_comparison(FIG / f"fig{fig_no}_{tag}_per_mode.png", labels,
                              [1 - r["mac"] for r in corr.pairs], [r["frequency_error_pct"] for r in corr.pairs],
                              [r["shape_error_pct"] for r in corr.pairs], f"{title} (* held out)")


UPDATED = {}
for method, loc, nos in (("subspace", loc_sub, ("09", "11")), ("fuzzy", loc_fz, ("10", "12"))):
    p_lin, clipped = linear_update(loc)
    corr_lin = correlate(model, measured, p_lin)
    t0 = time.perf_counter()
    fit = correct(model, data, list(loc.selected), **({"max_steps": 8, "max_outer": 1} if QUICK else {}))
    corr_nl = correlate(model, measured, np.asarray(fit.p))
    print(f"\n=== {method}: linear update (clipped: {clipped or 'none'}); nonlinear refit "
          f"{time.perf_counter() - t0:.1f} s, converged {fit.converged}")
    show_update(f"{method}_linear", f"{method}, linear update (the paper's)", corr_lin, nos[1])
    show_update(f"{method}_nonlinear", f"{method}, nonlinear refit of the same 13", corr_nl, nos[1])
    plots.mac_matrices(FIG / f"table{3 if method == 'subspace' else 4}_mac_{method}.png",
                       {"initial": before.mac_matrix, "linear update": corr_lin.mac_matrix,
                         "nonlinear refit": corr_nl.mac_matrix})
    plots.frf_overlay(FIG / f"fig{nos[0]}_frf_{method}.png", f_grid,
                      {"structure": H_TRUTH, "initial model": frf_of(before.modes, ROW),
                        "linear update": frf_of(corr_lin.modes, ROW), "nonlinear refit": frf_of(corr_nl.modes, ROW)},
                      f"receptance at sensor {node}:{dof}, {method}")
    UPDATED[method] = {"linear": corr_lin, "nonlinear": corr_nl, "fit": fit}

print("\nthe paper: largest frequency error after updating 20.91 % (traditional), 13.86 % (fuzzy); "
      "smallest MAC 0.720 / 0.927")

# %% [markdown]
# What the tables say: the paper's linear update, linearized at a model whose
# first frequency is off by half, can overshoot (some corrections fall below
# -100 %, i.e. a negative stiffness, which is why they are clipped); refitting
# the same parameters nonlinearly brings the used modes much closer, but a
# selection that misses the perturbed subdomains cannot bring the held-out
# modes along. The fuzzy selection, chosen without looking at the
# discrepancy, gives the worse starting set.
#
# ## Table 7: confidence, mode by mode
#
# The paper grades each mode by eye. Here a rule, stated: *good* when
# `|Err_f| <= 2 %` and MAC >= 0.95, *acceptable* when `|Err_f| <= 15 %` and
# MAC >= 0.8, *poor* otherwise; modes left unpaired are *unpaired*.

# %%


def grade(corr, t):
    r = next((r for r in corr.pairs if r["test"] == t), None)
    if r is None:
        return "unpaired"
    e, m = abs(r["frequency_error_pct"]), r["mac"]
    return "good" if e <= 2 and m >= 0.95 else "acceptable" if e <= 15 and m >= 0.8 else "poor"


TEST_MODES = sorted(USED + HELD)
cols = [("subspace", "linear"), ("subspace", "nonlinear"), ("fuzzy", "linear"), ("fuzzy", "nonlinear")]
print(table(["mode"] + [f"{m} {k}" for m, k in cols],
            [[f"{t}" + ("*" if t in HELD else "")] + [grade(UPDATED[m][k], t) for m, k in cols] for t in TEST_MODES],
            title="Table 7: confidence per test mode (* held out)"))

# %% [markdown]
# ## The default method
#
# Stepwise forward selection: at each step the candidates are re-linearized at
# the current corrected model, the best few are refitted nonlinearly and the
# one with the smallest chi-square is kept; a candidate stays only if its
# chi-square drop is significant, and selection stops when the remaining
# distance is what the stated uncertainty explains. Its own fit is the update.
# (In quick mode: capped at 2 parameters, 2 refits per step.)

# %%
t0 = time.perf_counter()
loc_sw = localize(model, data, max_params=2, shortlist=2) if QUICK else localize(model, data)
print(f"default (stepwise){' [quick: capped]' if QUICK else ''}: {time.perf_counter() - t0:.1f} s; {loc_sw.stop_reason}")
print(table(["step", "parameter", "perturbed", "value", "std"], selection_table(loc_sw, std=loc_sw.std),
            title="selected (* perturbed parameter, (sd) other parameter of a perturbed subdomain)"))
hp, hs = hits(loc_sw.selected)
print(f"{len(loc_sw.selected)} selected; perturbed parameters among them: {hp}; perturbed subdomains named: {hs} of 8")
plots.selection_path(FIG / "fig_default_path.png", list(loc_sw.selected), np.asarray(loc_sw.path)[1 : 1 + len(loc_sw.selected)],
                     "chi-square of the fit", set(TRUE_P))
corr_sw = correlate(model, measured, np.asarray(loc_sw.correction.p))
show_update("default", "default method", corr_sw, "_default")
plots.mac_matrices(FIG / "table_default_mac.png", {"initial": before.mac_matrix, "default method": corr_sw.mac_matrix})
plots.frf_overlay(FIG / "fig_default_frf.png", f_grid,
                  {"structure": H_TRUTH, "initial model": frf_of(before.modes, ROW), "default method": frf_of(corr_sw.modes, ROW)},
                  f"receptance at sensor {node}:{dof}, default method")
plots.frame_drawing(FIG / "fig_default_selected.png", spec,
                    {n.split(".")[0]: n for n in loc_sw.selected}, {}, "subdomains selected by the default method")
print(table(["mode", "default"], [[f"{t}" + ("*" if t in HELD else ""), grade(corr_sw, t)] for t in TEST_MODES],
            title="confidence per test mode, default method (* held out)"))

# %% [markdown]
# ## What the data can tell: the noise floor and an oracle
#
# Two references that no localization can beat on these data:
#
# - **the true structure itself** against the same noisy test modes: 10 % of
#   the largest component on every shape component is a lot of noise for 40
#   sensors, and even the exact structure does not reach a MAC of 0.98 on
#   every mode (the goal); its frequency errors are the eigenvalue
#   noise (+-1 % on eigenvalues, +-0.5 % on frequencies);
# - **an oracle fit**: exactly the truly perturbed subdomain parameters,
#   fitted. The perturbation acts on sub-beams and the parameters on whole
#   subdomains, so even this fit keeps a model-form error (its chi-square
#   stays above the 99 % quantile). Dropping one perturbed subdomain at a time
#   (the rest refitted) shows which of them the data *detect* (the chi-square
#   rises by more than the chi2(1) 99 % quantile): a subdomain the data do not
#   detect can be named only by chance. (Quick mode: no drop test.)

# %%
corr_truth = correlate(TRUTH, measured, np.zeros(0))
print(summary_line(corr_truth, "the true structure (noise floor)"))
oracle = garteur_oracle(model, data, pert, **({"drop_test": False, "max_steps": 8, "max_outer": 1} if QUICK else {}))
corr_oracle = correlate(model, measured, np.asarray(oracle["fit"].p))
print(summary_line(corr_oracle, "oracle fit of the perturbed parameters" + (" [quick: capped]" if QUICK else "")))
print(f"oracle chi-square {oracle['fit'].chi2:.0f} on {oracle['fit'].dof} degrees of freedom "
      f"(99 % quantile {oracle['chi2_q99']:.0f})")
if oracle["drop"]:
    print(table(["perturbed subdomain", "chi2 rise when dropped", "detectable", "named by the default"],
                [[sd, f"{d:.1f}", "yes" if sd in oracle["detectable"] else "no",
                  "yes" if sd in {n.split('.')[0] for n in loc_sw.selected} else "no"] for sd, d in oracle["drop"].items()],
                title="which perturbed subdomains the data detect"))
    print(f"{len(oracle['detectable'])} of the 8 perturbed subdomains are detectable in these data")

# %% [markdown]
# Read the default method's numbers against these: its frequency errors and
# MACs sit at or below the oracle's (it may fit some noise with parameters of
# its own choice), and the perturbed subdomains it misses are mostly ones the
# data do not detect. Over many seeds (`benchmarks/localization.py`, numbers in
# `benchmarks/README.md`) the data detect between five and six of the eight
# perturbed subdomains on average, which bounds any fit-based localization.

# %% [markdown]
# ## Closing note: the paper's fuzzy criterion against random selection
#
# Thirteen parameters drawn at random among the 66 name, on average, each
# perturbed subdomain with probability `1 - C(64,13)/C(66,13)` and each
# perturbed parameter with probability `13/66`. The cell below puts this
# case's hits beside those expectations; `benchmarks/localization.py` counts
# the same over many random perturbations and noise draws (its numbers are in
# `benchmarks/README.md`).

# %%
n_tp = len(TRUE_P)
exp_sd = 8 * (1 - math.comb(64, N_SELECT) / math.comb(66, N_SELECT))
exp_p = N_SELECT * n_tp / 66
rows = [["random 13 (expected)", f"{exp_p:.2f}", f"{exp_sd:.2f}", f"{n_tp / 66:.2f}"]]
for name, loc in (("subspace", loc_sub), ("fuzzy", loc_fz), ("default" + (" [capped]" if QUICK else ""), loc_sw)):
    hp, hs = hits(loc.selected[:N_SELECT])
    rows.append([name, hp, hs, "yes" if loc.selected and loc.selected[0] in TRUE_P else "no"])
print(table(["selection", f"perturbed params (of {n_tp})", "perturbed subdomains (of 8)", "1st perturbed"], rows,
            title="hits among the first 13 selections, this case"))
print(f"\nfigures: {sorted(p.name for p in FIG.glob('*.png'))}")
print(f"total {time.perf_counter() - T_START:.0f} s")
