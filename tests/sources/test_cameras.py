"""Camera sources on real files: a side-by-side MJPG video (the ZED's code path), a pairs folder,
the rendered camera, and every error a user can hit."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from ravencam.config import EyeCalibration, StereoCalibration, StereoCamera
from ravencam.errors import SourceError
from ravencam.geometry.pose import CameraPose
from ravencam.scene import Renderer, SceneConfig, random_scene
from ravencam.sources import (
    CameraSource,
    PairFolderSource,
    SideBySideSource,
    SimCamera,
    StereoFrame,
    open_camera,
    probe_camera,
)

EYE = StereoCamera().scaled(320, 180)
# RGB colours of the two halves: distinct in every channel, so a BGR/RGB swap or a swapped half shows.
LEFT_RGB = (200, 40, 90)
RIGHT_RGB = (30, 160, 220)


class FakeClock:
    """An injected clock that advances 1/30 s each time it is read."""

    def __init__(self) -> None:
        self.ticks = itertools.count()

    def __call__(self) -> float:
        return next(self.ticks) / 30.0


def side_by_side_video(path: Path, frames: int = 4, eye=(320, 180)) -> Path:
    """An MJPG .avi of ``frames`` side-by-side frames; frame k carries k bright rows at the top."""
    width, height = eye
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (2 * width, height))
    assert writer.isOpened()
    for k in range(frames):
        rgb = np.zeros((height, 2 * width, 3), np.uint8)
        rgb[:, :width] = LEFT_RGB
        rgb[:, width:] = RIGHT_RGB
        rgb[: 16 * k] = 255
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def near(image: np.ndarray, rgb, tol: float = 12.0) -> bool:
    return bool(np.abs(image.reshape(-1, 3).mean(axis=0) - np.array(rgb)).max() < tol)


def message(excinfo) -> str:
    return str(excinfo.value)


# -- video and the ZED path ---------------------------------------------------------------------------


def test_video_delivers_rgb_halves_in_order_with_clock_times(tmp_path):
    video = side_by_side_video(tmp_path / "sbs.avi")
    with open_camera(f"video:{video}", camera=EYE, clock=FakeClock()) as source:
        assert isinstance(source, CameraSource)
        assert source.camera == EYE
        frames = list(source)
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert [f.t_s for f in frames] == pytest.approx([0, 1 / 30, 2 / 30, 3 / 30])
    for k, frame in enumerate(frames):
        assert isinstance(frame, StereoFrame)
        assert frame.left.shape == frame.right.shape == (180, 320, 3)
        assert frame.left.dtype == np.uint8 and frame.size == (320, 180)
        assert frame.source == f"video:{video}"
        body = slice(16 * k + 8, None)  # below the bright rows (and the JPEG ringing at their edge)
        assert near(frame.left[body], LEFT_RGB) and near(frame.right[body], RIGHT_RGB)
        if k:
            assert frame.left[: 16 * k - 8].mean() > 240  # frame k is frame k, not a repeat
    assert source.read() is None  # closed


def test_zed_code_path_on_a_video_capture_is_live(tmp_path):
    """The ZED's source is SideBySideSource over a VideoCapture; a live camera that stops is an error."""
    capture = cv2.VideoCapture(str(side_by_side_video(tmp_path / "zed.avi", frames=2)))
    source = SideBySideSource(capture, "zed:0", camera=EYE, live=True, clock=FakeClock())
    first = source.read()
    assert first.source == "zed:0" and near(first.left, LEFT_RGB) and near(first.right, RIGHT_RGB)
    assert source.read().index == 1
    with pytest.raises(
        SourceError, match=re.escape("camera 'zed:0' stopped delivering frames; check its cable")
    ):
        source.read()
    source.close()
    assert source.read() is None


def test_rectifier_applies_and_gives_the_rectified_camera(tmp_path):
    calibration = StereoCalibration(
        width=320,
        height=180,
        left=EyeCalibration(fx=180.0, fy=180.0, cx=160.0, cy=90.0, k1=-0.1),
        right=EyeCalibration(fx=181.0, fy=179.0, cx=158.0, cy=91.0, k1=-0.1),
        rotation_rad=(0.0, 0.01, 0.0),
        translation_mm=(-63.0, 0.0, 0.0),
    )
    video = side_by_side_video(tmp_path / "raw.avi", frames=1)
    with open_camera(f"video:{video}", calibration=calibration) as source:
        frame = source.read()
        raw = SideBySideSource(cv2.VideoCapture(str(video)), "raw", camera=EYE).read()
    assert source.camera.width == 320 and source.camera.baseline_mm == pytest.approx(63.0, rel=1e-6)
    assert source.camera.fx != pytest.approx(EYE.fx)  # the rectified model, not the one passed in
    np.testing.assert_array_equal(frame.left, source.rectifier.rectify_image(raw.left, "left"))
    np.testing.assert_array_equal(frame.right, source.rectifier.rectify_image(raw.right, "right"))


def test_video_of_the_wrong_size_names_both_sizes_when_it_opens(tmp_path):
    video = side_by_side_video(tmp_path / "small.avi", frames=1)
    with pytest.raises(SourceError) as err:
        open_camera(f"video:{video}")
    assert message(err) == (
        f"camera 'video:{video}' is a video of 640×180 px frames, but a side-by-side frame of this camera "
        "is 2560×720 px (two 1280×720 eyes, colour); give the camera model or calibration of this stream "
        "(ravencam config camera)"
    )
    with pytest.raises(SourceError, match="is a video of 640×180 px frames"):
        probe_camera(f"video:{video}")  # what `drive` asks before it loads a model
    probe_camera(f"video:{video}", camera=EYE)  # the right size: opened and closed
    probe_camera("sim")  # needs the arm: not opened here
    with pytest.raises(SourceError, match="is not a known source"):
        probe_camera("usb:0")


def test_a_frame_of_another_size_than_the_stream_said_is_refused_at_its_read(tmp_path):
    # a live camera's mode can change under it; the header check cannot see that, the read must
    capture = cv2.VideoCapture(str(side_by_side_video(tmp_path / "small.avi", frames=1)))
    with SideBySideSource(capture, "zed:0", camera=StereoCamera(), live=True) as source:
        with pytest.raises(SourceError) as err:
            source.read()
    assert message(err) == (
        "camera 'zed:0' delivered a 640×180 px frame, but a side-by-side frame of this camera is "
        "2560×720 px (two 1280×720 eyes, colour); give the camera model or calibration of this stream "
        "(ravencam config camera)"
    )


def test_missing_and_unreadable_videos(tmp_path):
    with pytest.raises(SourceError) as err:
        open_camera(f"video:{tmp_path / 'none.avi'}")
    assert message(err) == (
        f"camera 'video:{tmp_path / 'none.avi'}': {tmp_path / 'none.avi'} not found; "
        "give a side-by-side video file as video:FILE"
    )
    with pytest.raises(SourceError, match="is a folder, not a video file"):
        open_camera(f"video:{tmp_path}")
    garbage = tmp_path / "garbage.avi"
    garbage.write_bytes(b"not a video at all")
    with pytest.raises(SourceError) as err:
        open_camera(f"video:{garbage}")
    assert message(err) == (
        f"camera 'video:{garbage}': OpenCV cannot read {garbage} as a video; "
        "convert it to MJPG .avi or H.264 .mp4"
    )


def test_zed_index_that_does_not_open():
    with pytest.raises(SourceError) as err:
        open_camera("zed:57")
    assert message(err) == (
        "camera 'zed:57' did not open: no camera at 57; plug the ZED Mini in, list the devices with "
        "`ls /dev/video*`, or try another index"
    )
    with pytest.raises(SourceError, match=re.escape("no camera at '/dev/video-none'")):
        open_camera("zed:/dev/video-none")


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        (
            "zed:left",
            "camera 'zed:left': 'left' is not a camera index; write zed:0 (an index) or zed:/dev/video0",
        ),
        ("zed:", "camera 'zed:' names no zed target; write it as zed:INDEX"),
        ("video:", "camera 'video:' names no video target; write it as video:FILE"),
        ("pairs:", "camera 'pairs:' names no pairs target; write it as pairs:DIR"),
        ("usb:0", "camera 'usb:0' is not a known source; use one of zed:INDEX, video:FILE, pairs:DIR, sim"),
        ("zed", "camera 'zed' is not a known source; use one of zed:INDEX, video:FILE, pairs:DIR, sim"),
        ("sim:1", "camera 'sim:1' is not a known source; use one of zed:INDEX, video:FILE, pairs:DIR, sim"),
        ("", "camera '' is not a known source; use one of zed:INDEX, video:FILE, pairs:DIR, sim"),
    ],
)
def test_malformed_specs(spec, expected):
    with pytest.raises(SourceError) as err:
        open_camera(spec)
    assert message(err) == expected


# -- pairs folders ------------------------------------------------------------------------------------


def pairs_folder(root: Path, names=("000000.png", "000001.png"), size=(320, 180)) -> Path:
    for eye, rgb in (("left", LEFT_RGB), ("right", RIGHT_RGB)):
        (root / eye).mkdir(parents=True)
        for k, name in enumerate(names):
            image = np.zeros((size[1], size[0], 3), np.uint8)
            image[:] = rgb
            image[0, 0] = k  # tells the pairs apart
            assert cv2.imwrite(str(root / eye / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return root


def test_pairs_folder_sorted_by_name_in_rgb(tmp_path):
    root = pairs_folder(tmp_path / "d", names=("b.png", "a.png", "c.jpg"))
    (root / "left" / "notes.txt").write_text("not an image")
    with open_camera(f"pairs:{root}", camera=EYE, clock=FakeClock()) as source:
        assert len(source) == 3
        frames = list(source)
    assert [Path(f.source).name for f in frames] == ["a.png", "b.png", "c.jpg"]
    assert frames[0].source == str(root / "left" / "a.png")
    assert [f.t_s for f in frames] == pytest.approx([0, 1 / 30, 2 / 30])
    assert frames[0].left[0, 0, 0] == 1 and frames[1].left[0, 0, 0] == 0  # a.png was written second
    assert tuple(frames[0].left[5, 5]) == LEFT_RGB and tuple(frames[0].right[5, 5]) == RIGHT_RGB


def test_pairs_folder_takes_the_camera_of_a_synth_dataset(tmp_path):
    from ravencam.scene.dataset import write_dataset

    config = SceneConfig(camera=StereoCamera().scaled(160, 90))
    root = write_dataset(tmp_path / "synth", pairs=2, seed=3, config=config)
    with PairFolderSource(root) as source:
        assert source.camera == config.camera
        frames = list(source)
    assert len(frames) == 2 and frames[1].left.shape == (90, 160, 3)
    assert Path(frames[0].source).relative_to(root).parent == Path("left")


def test_pairs_folder_errors(tmp_path):
    def error(spec: str, **kw) -> str:
        with pytest.raises(SourceError) as err:
            open_camera(spec, **kw)
        return message(err)

    missing = tmp_path / "missing"
    assert error(f"pairs:{missing}") == (
        f"camera 'pairs:{missing}': {missing} not found; give a folder holding left/ and right/ images"
    )
    a_file = tmp_path / "file.png"
    a_file.write_bytes(b"")
    assert "is a file, not a folder" in error(f"pairs:{a_file}")
    (tmp_path / "half" / "left").mkdir(parents=True)
    assert error(f"pairs:{tmp_path / 'half'}") == (
        f"camera 'pairs:{tmp_path / 'half'}': {tmp_path / 'half'} has no right/ folder; a pairs folder holds "
        "left/ and right/ images paired by file name"
    )
    (tmp_path / "half" / "right").mkdir()
    assert error(f"pairs:{tmp_path / 'half'}").endswith(
        "half/left holds no images (.bmp, .jpeg, .jpg, .png, .tif, .tiff, .webp)"
    )

    root = pairs_folder(tmp_path / "odd", names=("0.png", "1.png"))
    (root / "right" / "1.png").rename(root / "right" / "2.png")
    assert error(f"pairs:{root}") == (
        f"camera 'pairs:{root}': {root / 'left' / '1.png'} has no partner {root / 'right' / '1.png'} "
        "(2 unpaired image(s)); every pair needs the same file name in both folders"
    )


def test_pairs_folder_bad_images(tmp_path):
    root = pairs_folder(tmp_path / "bad", names=("0.png", "1.png"))
    (root / "right" / "1.png").write_bytes(b"\x89PNG broken")
    with open_camera(f"pairs:{root}", camera=EYE) as source:
        assert source.read().index == 0
        with pytest.raises(SourceError) as err:
            source.read()
    assert message(err) == (
        f"camera 'pairs:{root}': cannot read {root / 'right' / '1.png'} as an image; replace or remove it"
    )
    with open_camera(f"pairs:{root}") as source, pytest.raises(SourceError) as err:
        source.read()
    assert message(err) == (
        f"camera 'pairs:{root}': {root / 'left' / '0.png'} is 320×180 px per eye, but the camera model is "
        "1280×720 px per eye; give the camera model of these images (--config) or resize them"
    )


# -- the rendered camera ------------------------------------------------------------------------------


def test_sim_camera_follows_the_pose_provider():
    scene, pose = random_scene(SceneConfig(camera=EYE), seed=5)
    turned = CameraPose(pose.position_mm + 15.0 * pose.basis[0], pose.optical_axis)
    poses = iter([pose, turned, pose])
    scenes_asked: list[int] = []

    def scene_at(k: int):
        scenes_asked.append(k)
        return scene if k < 3 else None

    camera = SimCamera(lambda: next(poses), scene_at, camera=EYE, clock=FakeClock())
    frames = list(camera)
    assert [f.index for f in frames] == [0, 1, 2] and scenes_asked == [0, 1, 2, 3]
    assert [f.t_s for f in frames] == pytest.approx([0, 1 / 30, 2 / 30])
    assert camera.camera == EYE and frames[0].source == "sim"
    reference = Renderer(EYE)
    for k, expected_pose in enumerate([pose, turned, pose]):
        want = reference.render(scene, expected_pose, noise_seed=k)
        np.testing.assert_array_equal(frames[k].left, want.left.image)
        np.testing.assert_array_equal(frames[k].right, want.right.image)
    moved = np.abs(frames[1].left.astype(int) - frames[0].left.astype(int)).mean()
    assert moved > 5.0  # moving the camera 15 mm sideways changes the view
    assert camera.last_scene is scene and camera.last_render.pose is pose


def test_sim_needs_its_providers_and_no_calibration():
    with pytest.raises(SourceError) as err:
        open_camera("sim")
    assert message(err) == (
        "camera 'sim' needs the simulated arm's pose and a scene to render; use it with `ravencam demo`, or "
        "`ravencam drive --camera sim` on a simulated arm (`ravencam arm sim`)"
    )
    calibration = StereoCalibration(
        width=320,
        height=180,
        left=EyeCalibration(fx=180, fy=180, cx=160, cy=90),
        right=EyeCalibration(fx=180, fy=180, cx=160, cy=90),
    )
    with pytest.raises(
        SourceError, match="camera 'sim' renders rectified pairs; drop the calibration for it"
    ):
        open_camera("sim", calibration=calibration, pose=CameraPose.identity, scene=lambda k: None)
    with open_camera("sim", camera=EYE, pose=CameraPose.identity, scene=lambda k: None) as source:
        assert isinstance(source, SimCamera) and source.read() is None
