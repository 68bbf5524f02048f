"""Control: the paper's single-frame rules (zoom / tilt / pan) and the proposal they produce."""

from ravencam.control.policy import CameraPolicy, Limit, Observation, PolicyDecision
from ravencam.control.proposal import COMMAND_LETTERS, Pan, Proposal, Tilt, Zoom
from ravencam.control.rules import (
    PAN_CODES,
    TILT_CODES,
    ZOOM_CODES,
    BatchProposals,
    decide,
    propose,
    propose_batch,
)

__all__ = [
    "Proposal",
    "Zoom",
    "Tilt",
    "Pan",
    "COMMAND_LETTERS",
    "decide",
    "propose",
    "propose_batch",
    "BatchProposals",
    "ZOOM_CODES",
    "TILT_CODES",
    "PAN_CODES",
    "CameraPolicy",
    "Limit",
    "Observation",
    "PolicyDecision",
]
