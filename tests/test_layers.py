"""The layer rules of docs/design.md, checked: public names are frozen, light layers import nothing heavy."""

import importlib
import subprocess
import sys

import pytest

# Each layer's public names. Changing one is an API change: update this list on purpose.
PUBLIC = {
    "ravencam": ["__version__", "RavencamError"],
    "ravencam.geometry": [
        "Detection",
        "StereoDetections",
        "reference_points",
        "CameraPose",
        "camera_basis",
        "stack_bases",
        "VERTICAL_LIMIT",
        "Pair",
        "Unmatched",
        "PairingResult",
        "pair_stereo",
        "UNMATCHED_REASONS",
        "Triangulation",
        "triangulate",
        "triangulate_batch",
        "MIN_DISPARITY_PX",
        "ImagePlane",
        "image_plane",
        "image_plane_batch",
        "weighted_centroid",
        "visible_half_height",
    ],
    "ravencam.control": [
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
    ],
    "ravencam.pipeline": ["FrameAnalysis", "analyze_frame"],
    "ravencam.formats": ["read_json", "parse_detections", "load_detections", "parse_pose", "load_pose"],
}


@pytest.mark.parametrize("module", sorted(PUBLIC))
def test_public_names_are_frozen(module):
    mod = importlib.import_module(module)
    assert sorted(mod.__all__) == sorted(PUBLIC[module])
    for name in mod.__all__:
        assert hasattr(mod, name), name


def test_exceptions_inherit_the_matching_builtin():
    from ravencam import errors

    assert issubclass(errors.ArmTimeoutError, TimeoutError) and issubclass(
        errors.ArmTimeoutError, errors.ArmError
    )
    assert issubclass(errors.ConfigError, ValueError) and issubclass(errors.InputError, ValueError)
    assert issubclass(errors.ArmConnectionError, ConnectionError)
    assert issubclass(errors.SourceError, OSError)
    for name in errors.__all__:
        assert issubclass(getattr(errors, name), errors.RavencamError)


HEAVY = ("torch", "torchvision", "cv2", "serial")


@pytest.mark.parametrize(
    "module", ["ravencam.geometry", "ravencam.control", "ravencam.pipeline", "ravencam.cli"]
)
def test_light_layers_import_nothing_heavy(module):
    code = f"import sys, {module}; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "", f"{module} imported {out}"
