"""Bundled examples: the GARTEUR-like plane frame (`garteur`), a 3-D tower (`tower`), FRFs of three known modes (`three_modes`)."""

from .garteur import (
    garteur_measured as garteur_measured,
    garteur_model as garteur_model,
    garteur_nominal as garteur_nominal,
    garteur_oracle as garteur_oracle,
    garteur_perturbation as garteur_perturbation,
    garteur_sensors as garteur_sensors,
    garteur_truth as garteur_truth,
    garteur_truth_model as garteur_truth_model,
    perturbed_parameters as perturbed_parameters,
)
