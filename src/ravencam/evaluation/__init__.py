"""Evaluation of the control layer against people: the paper's survey (Fig. 5), agreement statistics."""

from ravencam.evaluation.agreement import (
    cohen_kappa,
    confusion_matrix,
    fleiss_kappa,
    majority,
    observed_agreement,
)
from ravencam.evaluation.survey import (
    AXES,
    AxisResult,
    DesiredMove,
    SurveyResult,
    Vote,
    desired_moves,
    evaluate_survey,
    load_truth_set,
    load_votes,
    parse_votes,
)

__all__ = [
    "majority",
    "confusion_matrix",
    "observed_agreement",
    "cohen_kappa",
    "fleiss_kappa",
    "AXES",
    "Vote",
    "DesiredMove",
    "AxisResult",
    "SurveyResult",
    "parse_votes",
    "load_votes",
    "desired_moves",
    "load_truth_set",
    "evaluate_survey",
]
