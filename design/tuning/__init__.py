"""Controller tuning: the gains that minimise the worst-case tip error under a specification."""

from .linear import (Evaluation, Gains, LinearDesign, evaluate_gains, final_margin, gains_of, linear_design,
                     robot_with_gains)
from .search import CONSTRAINTS, TuningResult, band_frequencies, constraint_parts, tune, violations
from .spec import TuningSpec, load_tuning_spec, required_disk_margin, tuning_spec_from_dict

__all__ = ["Gains", "LinearDesign", "Evaluation", "linear_design", "evaluate_gains", "final_margin",
           "gains_of", "robot_with_gains", "TuningResult", "tune", "violations", "constraint_parts", "band_frequencies",
           "CONSTRAINTS", "TuningSpec", "tuning_spec_from_dict", "load_tuning_spec", "required_disk_margin"]
