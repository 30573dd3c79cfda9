"""Load a model (model file or matrix model) as a `LoadedModel`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..base._errors import InputError
from ..model._loaded import LoadedModel
from ..model._frames import select_model
from ..model._assembly import DEFAULT_KINDS
from ..model._limits import Limits
from ._matrix_model import read_matrix_file
from ._model_fields import bound_rules, load_document, prior_rules
from ._model_file import spec_from_dict
from ._nastran import DECK_SUFFIXES, load_deck

MATRIX_SUFFIXES = (".npz", ".mat")
MODEL_SUFFIXES = (".toml", ".json")


def load_model(path, kinds=DEFAULT_KINDS, params=None, ignore_cards=(), groups=None, bounds=(), priors=()) -> LoadedModel:
    """Read a `jaxupdate.model/1` file, a `jaxupdate.matrices/1` file or a Nastran bulk-data deck.

    **Arguments:**

    - `kinds`: parameter kinds that become candidates (frames only; a matrix
      model's candidates are its named parameters).
    - `params`: explicit parameter names instead of the candidates of `kinds`.
    - `ignore_cards`: card types of a deck to drop knowingly (`io/_nastran.py`).
    - `groups`: a deck's subdomains from a groups file or `"deck"` (its element sets; `io/_nastran_groups.py`).
    - `bounds`: bound rules `(key, lo, hi)` laid over the file's (`--bounds`; `model/_limits.py`).
    - `priors`: prior rules `(key, std)` laid over the file's and the kinds' defaults (`--prior`), or
      `None` for no prior at all, not even a default (`--prior none`).
    """
    loaded = _load(path, kinds, params, ignore_cards, groups)
    return dataclasses.replace(loaded, limits=loaded.limits.overridden(bounds).with_priors(priors))


def _load(path, kinds, params, ignore_cards, groups) -> LoadedModel:
    path = Path(path)
    suffix = path.suffix.lower()
    if groups is not None and suffix not in DECK_SUFFIXES:
        raise InputError("--groups regroups a Nastran deck's elements; a model file has its own [subdomains]",
                         source=str(path), field="--groups")
    if suffix in MATRIX_SUFFIXES:
        affine, limits = read_matrix_file(path)
        return LoadedModel(affine, None, str(path), limits)
    if suffix in MODEL_SUFFIXES:
        doc = load_document(path)
        spec = spec_from_dict(doc, str(path))
        limits = Limits(bounds=bound_rules(doc, str(path)), priors=prior_rules(doc, str(path)), source=str(path))
        # dense below SPARSE_THRESHOLD free DOFs, sparse (shift-invert eigsh, sparse Nelson) from it
        return LoadedModel(select_model(spec, params, kinds=kinds, source=str(path)), spec, str(path), limits)
    if suffix in DECK_SUFFIXES:
        return load_deck(path, kinds, params, ignore_cards, groups)
    if not path.is_file():
        raise InputError("no such file", source=str(path))
    raise InputError(
        f"unknown model type {suffix or '(none)'!r} (expected .toml, .json, .npz, .mat or a Nastran deck .bdf, "
        ".dat, .nas)", source=str(path)
    )
