"""The stereo renderer: a scene seen from a :class:`CameraPose` through a rectified :class:`StereoCamera`.

Left eye at ``C - (S/2)·h``, right eye at ``C + (S/2)·h`` (docs/design.md, Stereo), both with the camera's one
pinhole model and the arm-to-camera rotation ``cam_from_arm`` (rows h, -v, n). Images are RGB uint8.

Once per pair: the floor texture lit, with exposure, white balance and the parts' soft shadows cast
along the light (shadows lie on the floor, so both eyes share them), and a flat colour per face (key
light, headlight, Blinn–Phong highlights; shaded along the optical axis, so both eyes share them).
Per eye: the floor by homography with its exact inverse depth, depth-buffered convex parts
(:mod:`ravencam.scene.raster`), glare on the floor, anti-aliasing of edges from the face-id buffer,
then vignetting, blur and noise.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from ravencam.config import StereoCamera
from ravencam.geometry.pose import CameraPose
from ravencam.geometry.projection import pinhole_px, project_points
from ravencam.scene.model import UP, RenderPart, Scene
from ravencam.scene.raster import NEAR_MM, PartCoverage, rasterise

__all__ = ["Renderer", "EyeRender", "StereoRender", "project_points"]

_TEX_SHIFT = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])  # OpenCV index → continuous


@dataclass(frozen=True, eq=False)
class EyeRender:
    """One eye's image and its exact buffers.

    ``image`` ``(H, W, 3)`` uint8 RGB; ``instance_map`` ``(H, W)`` int16 (0: background, k: instance
    ``k`` of the scene); ``inv_depth`` ``(H, W)`` float32 1/mm along the optical axis (0: nothing hit);
    ``unoccluded`` per instance id: where it would be seen in this image with nothing but the floor
    there (its box and mask; instances entirely outside the image are absent), or None when rendered
    with ``want_coverage=False``.
    """

    image: np.ndarray
    instance_map: np.ndarray
    inv_depth: np.ndarray
    unoccluded: dict[int, PartCoverage] | None = field(repr=False)

    def mask(self, instance_id: int) -> np.ndarray:
        """``(H, W)`` bool: the visible pixels of one instance."""
        return self.instance_map == instance_id

    @property
    def depth_mm(self) -> np.ndarray:
        """``(H, W)`` float32 depth along the optical axis, mm (inf where nothing is hit)."""
        with np.errstate(divide="ignore"):
            return np.where(self.inv_depth > 0, 1.0 / self.inv_depth, np.inf).astype(np.float32)


@dataclass(frozen=True, eq=False)
class StereoRender:
    """A rendered stereo pair with the pose and camera it was rendered from."""

    left: EyeRender
    right: EyeRender
    pose: CameraPose
    camera: StereoCamera
    timings_s: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class _Compiled:
    parts: list[RenderPart]
    vertices: np.ndarray  # (N, 3) arm frame
    faces: list[np.ndarray]  # global vertex indices
    normals: np.ndarray  # (F, 3) arm frame
    part_faces: list[tuple[int, int]]
    part_vertices: list[tuple[int, int]]
    face_albedo: np.ndarray  # (F, 3)
    face_specular: np.ndarray  # (F,)
    face_shininess: np.ndarray  # (F,)


def _compile(scene: Scene) -> _Compiled:
    parts = scene.render_parts()
    verts, faces, normals, pf, pv = [], [], [], [], []
    alb, spec, shin = [], [], []
    nv = nf = 0
    for rp in parts:
        p = rp.part
        k = len(p.faces)
        verts.append(p.vertices_mm)
        faces += [f + nv for f in p.faces]
        normals.append(p.normals)
        pf.append((nf, nf + k))
        pv.append((nv, nv + len(p.vertices_mm)))
        alb += [rp.material.albedo] * k
        spec += [rp.material.specular] * k
        shin += [rp.material.shininess] * k
        nv += len(p.vertices_mm)
        nf += k
    return _Compiled(
        parts,
        np.vstack(verts) if verts else np.zeros((0, 3)),
        faces,
        np.vstack(normals) if normals else np.zeros((0, 3)),
        pf,
        pv,
        np.array(alb, dtype=np.float64).reshape(-1, 3),
        np.array(spec, dtype=np.float64),
        np.array(shin, dtype=np.float64),
    )


class Renderer:
    """Renders :class:`Scene` objects as rectified stereo pairs of ``camera``.

    Example::

        renderer = Renderer(StereoCamera())
        pair = renderer.render(scene, pose)
        pair.left.image, pair.left.mask(1)
    """

    def __init__(
        self, camera: StereoCamera | None = None, *, antialias: bool = True, noise_bank_seed: int = 0
    ):
        self.camera = camera if camera is not None else StereoCamera()
        self.antialias = antialias
        w, h = self.camera.width, self.camera.height
        us = (np.arange(w, dtype=np.float32) + 0.5)[None, :]
        vs = (np.arange(h, dtype=np.float32) + 0.5)[:, None]
        # Vignetting profile: 0 at the principal point, 1 in the farthest corner (squared radius).
        r2 = ((us - self.camera.cx) / self.camera.fx) ** 2 + ((vs - self.camera.cy) / self.camera.fy) ** 2
        self._radius2 = (r2 / r2.max()).astype(np.float32)
        # One bank of unit Gaussian noise a little larger than a frame; each image takes a seeded window
        # of it, ~10× cheaper than drawing fresh noise for every pixel of every frame.
        bank_rng = np.random.default_rng(noise_bank_seed)
        self._noise = bank_rng.standard_normal((h + 64, w + 64, 3), dtype=np.float32)
        self._last_vignette: tuple[float, np.ndarray] | None = None
        self._last_noise: tuple[float, np.ndarray, np.ndarray] | None = None
        self._noise_pairs: tuple[float, int] = (0.0, 0)  # the last pairs' noise sigma, how many in a row

    # -- public -------------------------------------------------------------------------------------

    def render(
        self, scene: Scene, pose: CameraPose, *, noise_seed: int = 0, want_coverage: bool = True
    ) -> StereoRender:
        """Both eyes of ``scene`` from ``pose``; ``noise_seed`` picks the sensor noise (deterministic).

        ``want_coverage`` keeps each instance's unoccluded silhouette (the truth needs it; cheap).
        ``timings_s`` of the result holds seconds per stage.
        """
        t0 = time.perf_counter()
        compiled = _compile(scene)
        timings = {"compile": time.perf_counter() - t0}
        # Shared by the eyes: shadows lie on the floor, and faces are shaded along the optical axis.
        floor = self._floor_texture(scene, compiled, pose)
        rot = pose.cam_from_arm
        normals_cam = compiled.normals @ rot.T
        im = scene.imaging
        gain = np.float32(im.exposure) * np.asarray(im.white_balance, np.float32)
        colours = self._shade_faces(scene, rot, compiled, normals_cam, gain)
        timings["floor+shade"] = time.perf_counter() - t0 - timings["compile"]
        eyes = pose.eye_positions_mm(self.camera.baseline_mm)
        sigma, run = self._noise_pairs
        self._noise_pairs = (im.noise_sigma, run + 1 if im.noise_sigma == sigma else 1)
        rng = np.random.default_rng(noise_seed)
        left, right = (
            self._render_eye(
                scene, compiled, floor, normals_cam, colours, pose, eye, rng, timings, want_coverage
            )
            for eye in eyes
        )
        return StereoRender(left, right, pose, self.camera, timings)

    # -- one eye ------------------------------------------------------------------------------------

    def _render_eye(
        self,
        scene: Scene,
        compiled: _Compiled,
        floor: tuple[np.ndarray, tuple[int, int, int]],
        normals_cam: np.ndarray,
        colours: np.ndarray,
        pose: CameraPose,
        eye: np.ndarray,
        rng: np.random.Generator,
        timings: dict[str, float],
        want_coverage: bool,
    ) -> EyeRender:
        cam = self.camera
        rot = pose.cam_from_arm
        clock = [time.perf_counter()]

        def lap(stage: str) -> None:
            now = time.perf_counter()
            timings[stage] = timings.get(stage, 0.0) + now - clock[0]
            clock[0] = now

        plane = self._floor_plane(scene, rot, eye)
        image = self._board_image(scene, rot, eye, plane, floor)
        points_cam = (compiled.vertices - eye) @ rot.T
        lap("floor")
        raster = rasterise(
            cam,
            points_cam,
            compiled.faces,
            normals_cam,
            compiled.part_faces,
            compiled.part_vertices,
            [rp.instance_id for rp in compiled.parts],
            plane,
            colours,
            image,
            want_coverage=want_coverage,
        )
        face_ids = raster.face_ids
        lap("raster")

        if self.antialias:
            self._antialias(image, face_ids, raster.drawn_box)
        self._glare(scene, rot, eye, face_ids, image)
        image = self._sensor(scene, image, rng)
        lap("post")

        unoccluded = self._instance_coverage(compiled, raster.coverage) if want_coverage else None
        return EyeRender(image, raster.instance_map, raster.inv_depth, unoccluded)

    def _floor_plane(self, scene: Scene, rot: np.ndarray, eye: np.ndarray) -> tuple[float, float, float]:
        """``(a, b, c)``: the board plane's inverse depth, ``a·i + b·j + c`` 1/mm at pixel index (i, j)."""
        cam = self.camera
        n_cam = rot @ UP
        d = float(n_cam @ (rot @ (scene.board.centre_mm - eye)))
        if d >= -1e-9:  # the eye is under the board: the floor is never seen from its front
            return 0.0, 0.0, 0.0
        # 1/Z = (n·r)/d with r = ((u - cx)/fx, (v - cy)/fy, 1) at pixel centres u = i + 0.5, v = j + 0.5.
        a = n_cam[0] / (cam.fx * d)
        b = n_cam[1] / (cam.fy * d)
        c = (n_cam[2] - n_cam[0] * cam.cx / cam.fx - n_cam[1] * cam.cy / cam.fy) / d + 0.5 * (a + b)
        return float(a), float(b), float(c)

    def _homography(self, rot, eye, origin, axis_u, axis_w, px_per_mm) -> np.ndarray:
        """Board texture pixels (OpenCV indices) → image pixels (OpenCV indices)."""
        cam = self.camera
        k = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1.0]])
        cols = np.column_stack([rot @ axis_u / px_per_mm, rot @ axis_w / px_per_mm, rot @ (origin - eye)])
        return np.linalg.inv(_TEX_SHIFT) @ (k @ cols) @ _TEX_SHIFT

    def _floor_texture(self, scene: Scene, compiled: _Compiled, pose: CameraPose):
        """The board texture lit (one flat shade: the floor is one plane), with exposure, white balance
        and soft shadows; and the drape colour beyond it. ``((h, w, 3) uint8, rgb)``."""
        board, light, im = scene.board, scene.lighting, scene.imaging
        view = -pose.optical_axis
        shade = (
            light.ambient
            + light.key * max(0.0, float(UP @ light.direction))
            + light.headlight * max(0.0, float(UP @ view))
        )
        scale = (shade * np.float32(im.exposure) * np.asarray(im.white_balance, np.float32)).astype(
            np.float32
        )
        lit = cv2.transform(board.texture, np.diag(scale))
        mask = self._shadow_mask(scene, compiled)
        if mask is not None:
            keep = cv2.convertScaleAbs(mask, alpha=-light.shadow_strength, beta=255.0)
            lit = cv2.multiply(lit, cv2.cvtColor(keep, cv2.COLOR_GRAY2RGB), scale=1.0 / 255.0)
        drape = tuple(int(min(255, c * s)) for c, s in zip(board.drape_rgb, scale))
        return lit, drape

    def _shadow_mask(self, scene: Scene, compiled: _Compiled) -> np.ndarray | None:
        """``(h, w)`` uint8 soft shadow of every part on the floor texture (255: full shadow), or None.

        Along the light onto the board plane a convex part's shadow is the hull of its vertices'.
        """
        board, light = scene.board, scene.lighting.direction
        if light[1] <= 1e-3:
            return None
        ppm = board.texture_px_per_mm
        origin = board.texture_origin_mm
        au, aw = board.axes
        mask = np.zeros(board.texture.shape[:2], np.uint8)
        drawn = False
        v = compiled.vertices
        if not len(v):
            return None
        # every vertex along the light onto the board at once (per part, the loop was most of the cost)
        above = v[:, 1] - board.height_mm
        on_board = v - (np.maximum(above, 0.0) / light[1])[:, None] * light[None, :] - origin
        px = (on_board @ np.column_stack([au, aw])) * ppm - 0.5  # OpenCV pixel indices
        fixed = np.clip(np.round(px * 16), -(2**30), 2**30).astype(np.int32)
        for rp, (a, b) in zip(compiled.parts, compiled.part_vertices):
            if not rp.casts_shadow or b <= a or above[a:b].max() <= 0.05:
                continue
            cv2.fillConvexPoly(mask, cv2.convexHull(fixed[a:b]), 255, lineType=cv2.LINE_8, shift=4)
            drawn = True
        if not drawn:
            return None
        sigma_px = scene.lighting.shadow_blur_mm * ppm
        if sigma_px > 0.3:
            k = 2 * int(round(1.5 * sigma_px)) + 1
            mask = cv2.stackBlur(mask, (k, k))  # cost independent of the kernel's size
        return mask

    def _board_image(self, scene: Scene, rot, eye, plane, floor) -> np.ndarray:
        """The lit floor texture as this eye sees it (``floor`` from :meth:`_floor_texture`)."""
        cam, board = self.camera, scene.board
        lit, drape = floor
        au, aw = board.axes
        hom = self._homography(rot, eye, board.texture_origin_mm, au, aw, board.texture_px_per_mm)
        img = cv2.warpPerspective(
            lit,
            hom,
            (cam.width, cam.height),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=drape,
        )
        a, b, c = plane
        w, h = cam.width - 1, cam.height - 1
        if min(c, a * w + c, b * h + c, a * w + b * h + c) <= 0:  # the horizon is in view (affine: corners)
            js, is_ = np.mgrid[0 : cam.height, 0 : cam.width]
            img[a * is_ + b * js + c <= 0] = drape
        return img

    def _project_cv(self, points_arm, rot, eye) -> np.ndarray | None:
        """``(N, 2)`` OpenCV pixel indices of arm-frame points, or None if any is behind the eye."""
        pc = (points_arm - eye) @ rot.T
        if np.any(pc[:, 2] < NEAR_MM):
            return None
        return pinhole_px(pc, self.camera) - 0.5  # OpenCV's pixel centres are at integers

    def _vignette(self, strength: float) -> np.ndarray:
        """``(H, W, 3)`` uint8 gain ×255 falling off from the principal point (smooth: built at 1/8 size).

        The last one is kept: a closed loop renders one scene, one strength, frame after frame.
        """
        if self._last_vignette is not None and self._last_vignette[0] == strength:
            return self._last_vignette[1]
        w, h = self.camera.width, self.camera.height
        small = cv2.resize(self._radius2, (max(1, w // 8), max(1, h // 8)), interpolation=cv2.INTER_AREA)
        small = np.clip(255.0 * (1.0 - strength * small), 0, 255).astype(np.uint8)
        gain = cv2.resize(cv2.cvtColor(small, cv2.COLOR_GRAY2RGB), (w, h), interpolation=cv2.INTER_LINEAR)
        self._last_vignette = (strength, gain)
        return gain

    def _glare(self, scene: Scene, rot, eye, face_ids: np.ndarray, image: np.ndarray) -> None:
        """Add the scene's specular highlights to the visible board pixels, in place."""
        cam = self.camera
        au, aw = scene.board.axes
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        for g in scene.glares:
            ring = g.centre_mm + g.radius_mm * (np.cos(ang)[:, None] * au + np.sin(ang)[:, None] * aw)
            px = self._project_cv(ring, rot, eye)
            if px is None:
                continue
            pad = 8
            x0, y0 = max(0, int(px[:, 0].min()) - pad), max(0, int(px[:, 1].min()) - pad)
            x1 = min(cam.width, int(np.ceil(px[:, 0].max())) + pad + 1)
            y1 = min(cam.height, int(np.ceil(px[:, 1].max())) + pad + 1)
            if x1 <= x0 or y1 <= y0:
                continue
            spot = np.zeros((y1 - y0, x1 - x0), np.uint8)
            fixed = np.round((px - [x0, y0]) * 16).astype(np.int32)
            cv2.fillConvexPoly(spot, fixed, int(255 * g.strength), cv2.LINE_AA, 4)
            spot = cv2.GaussianBlur(spot, (0, 0), 2.5)
            spot *= face_ids[y0:y1, x0:x1] < 0  # on the floor only
            view = image[y0:y1, x0:x1]
            cv2.add(view, cv2.cvtColor(spot, cv2.COLOR_GRAY2RGB), dst=view)

    def _shade_faces(self, scene: Scene, rot, compiled: _Compiled, normals_cam, gain) -> np.ndarray:
        """``(F, 3)`` uint8 flat colour per face, times ``gain`` (camera axes throughout)."""
        if not compiled.faces:
            return np.zeros((0, 3), np.uint8)
        light = scene.lighting
        # One view direction, the optical axis, for every face: faces of one normal get one colour, so
        # a long part cut into pieces shows no seams.
        view = np.array([0.0, 0.0, -1.0])
        l_cam = rot @ light.direction
        n_dot_l = np.clip(normals_cam @ l_cam, 0.0, None)
        n_dot_v = np.clip(normals_cam @ view, 0.0, None)
        half = (l_cam + view) / np.linalg.norm(l_cam + view)
        n_dot_h = np.clip(normals_cam @ half, 0.0, None)
        diffuse = light.ambient + light.key * n_dot_l + light.headlight * n_dot_v
        # Key-light highlight plus a tighter one from the headlight, which endoscope images show.
        spec = compiled.face_specular * (
            n_dot_h**compiled.face_shininess + 0.5 * n_dot_v ** (4 * compiled.face_shininess)
        )
        rgb = (compiled.face_albedo * diffuse[:, None] + spec[:, None]) * gain[None, :]
        return np.clip(rgb * 255.0, 0, 255).astype(np.uint8)

    @staticmethod
    def _antialias(image: np.ndarray, face_ids: np.ndarray, box: tuple[int, int, int, int] | None) -> None:
        """Blend a 3×3 box filter into pixels beside a face or object boundary, in place (edge AA).

        Only inside ``box`` (where parts were drawn, grown by a pixel): the floor has no face edges.
        """
        if box is None:
            return
        h, w = face_ids.shape
        x0, y0 = max(0, box[0] - 2), max(0, box[1] - 2)
        x1, y1 = min(w, box[2] + 2), min(h, box[3] + 2)
        ids, view = face_ids[y0:y1, x0:x1], image[y0:y1, x0:x1]
        edge = np.zeros(ids.shape, np.uint8)
        edge[:, 1:] = ids[:, 1:] != ids[:, :-1]
        edge[1:, :] |= ids[1:, :] != ids[:-1, :]
        edge = cv2.dilate(edge, np.ones((2, 2), np.uint8), anchor=(0, 0))  # mark both sides
        cv2.copyTo(cv2.blur(view, (3, 3)), edge, view)

    def _sensor(self, scene: Scene, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Vignetting, optical blur and sensor noise, saturating to uint8 (gain is in the colours); may
        write into ``image``."""
        im = scene.imaging
        out = (
            cv2.multiply(image, self._vignette(im.vignetting), scale=1.0 / 255.0)
            if im.vignetting > 0
            else image
        )
        if im.blur_sigma_px > 0.05:
            out = cv2.GaussianBlur(out, (0, 0), im.blur_sigma_px)
        if im.noise_sigma > 0:
            h, w = out.shape[:2]
            oy, ox = (int(x) for x in rng.integers(0, 64, size=2))
            steps = self._noise_steps(float(im.noise_sigma))
            if steps is None:
                out = cv2.addWeighted(
                    out,
                    1.0,
                    self._noise[oy : oy + h, ox : ox + w],
                    float(im.noise_sigma),
                    0.0,
                    dtype=cv2.CV_8U,
                )
            else:  # the same pixels: round(pixel + σ·n) = pixel + round(σ·n) for whole pixels
                cv2.add(out, steps[0][oy : oy + h, ox : ox + w], dst=out)
                cv2.subtract(out, steps[1][oy : oy + h, ox : ox + w], dst=out)
        return out

    def _noise_steps(self, sigma: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The noise bank times ``sigma``, rounded, as two uint8 banks (its positive part and its negative
        part's magnitude) once a second pair in a row has this ``sigma``, else None. Two saturating uint8
        steps add the noise 8× faster than mixing it in float, but the banks cost what 3 pairs save: a
        closed loop renders one scene's noise frame after frame, a dataset a new one every pair."""
        if self._noise_pairs[0] != sigma or self._noise_pairs[1] < 2:
            return None
        if self._last_noise is None or self._last_noise[0] != sigma:
            steps = np.rint(self._noise * np.float32(sigma))
            np.clip(steps, -255, 255, out=steps)
            up = np.maximum(steps, 0).astype(np.uint8)
            down = np.maximum(-steps, 0).astype(np.uint8)
            self._last_noise = (sigma, up, down)
        return self._last_noise[1], self._last_noise[2]

    def _instance_coverage(
        self, compiled: _Compiled, coverage: list[PartCoverage | None]
    ) -> dict[int, PartCoverage]:
        by_instance: dict[int, list[PartCoverage]] = {}
        for rp, cov in zip(compiled.parts, coverage):
            if rp.instance_id and cov is not None:
                by_instance.setdefault(rp.instance_id, []).append(cov)
        out = {}
        for inst, covs in by_instance.items():
            x0 = min(c.box[0] for c in covs)
            y0 = min(c.box[1] for c in covs)
            x1 = max(c.box[2] for c in covs)
            y1 = max(c.box[3] for c in covs)
            mask = np.zeros((y1 - y0, x1 - x0), bool)
            for c in covs:
                mask[c.box[1] - y0 : c.box[3] - y0, c.box[0] - x0 : c.box[2] - x0] |= c.mask
            out[inst] = PartCoverage((x0, y0, x1, y1), mask)
        return out
