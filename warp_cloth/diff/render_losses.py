"""Losses through the renderer: a run's depth images or silhouettes against what a camera saw.

``DepthLoss(image, camera)`` and ``SilhouetteLoss(mask, camera)`` compare the cloth as the camera
would see it with an observed depth image [m] (0 = no return, as ``render_depth`` gives it) or a
silhouette (bool). The hard renderer (ray casting, kernels/camera.py) has no useful gradient: a
pixel's depth jumps where an edge crosses it. The losses use its smooth surrogate
(kernels/diff_render.py): a soft coverage per triangle, ``sigmoid(s / edge_softness)``, ``s`` the
pixel centre's signed distance [px] to the triangle, and a soft z-buffer, a softmin of the
triangles' depths with temperature ``depth_temperature`` [m]. As both go to 0 the surrogate is the
hard image (tests/test_diff_render.py); larger values give gradients from farther away (a cloth
several pixels off its silhouette still feels it) at the price of blur at edges. Cost: pixels x
triangles per image per world (pairs outside a triangle's box, grown by a few pixels, exit early).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .._validate import check_number
from ..errors import ConfigurationError
from ..kernels import diff_render
from .losses import Loss, _steps_of

__all__ = ["DepthLoss", "SilhouetteLoss", "soft_render"]

DEFAULT_EDGE_SOFTNESS = 0.05
"""[px], DepthLoss's: a triangle covers a pixel centre this far outside its edge with probability
sigmoid(-1) = 0.27. Small: the depth term needs no blur (Z is smooth inside triangles), and blur
between triangles is what keeps the loss of the true state above 0."""
SILHOUETTE_EDGE_SOFTNESS = 0.5
"""[px], SilhouetteLoss's: wider, so that a silhouette a pixel or two off still has a gradient."""
_REACH_PX = 4.0
"""[px]: how far from a triangle's image-plane box a pixel still gets its share (at least)."""
DEFAULT_DEPTH_TEMPERATURE = 0.05
"""[m]: a surface this far behind the nearest one gets e^-1 of its weight in the soft z-buffer. It
must exceed the depth change across a few edge_softness of pixels (else a nearer neighbouring
triangle outside the pixel steals its weight) and stay below the gap between occluding layers."""


def _camera(camera):
    from ..vision.camera import Camera

    if not isinstance(camera, Camera):
        raise ConfigurationError(f"camera must be a warp_cloth.vision.Camera, got {type(camera).__name__}")
    return camera


def _pixel_centres(camera) -> np.ndarray:
    """Each pixel centre's undistorted normalised coordinates (x/z, y/z), (height * width, 2), row-major."""
    rows, columns = np.mgrid[0:camera.height, 0:camera.width]
    pixels = np.stack([columns.reshape(-1) + 0.5, rows.reshape(-1) + 0.5], axis=1)
    local = (camera.back_project(pixels, np.ones(len(pixels))) - camera.pose[:3, 3]) @ camera.pose[:3, :3]
    return (local[:, :2] / local[:, 2:3]).astype(np.float32)


class _SoftRenderer:
    """One camera's surrogate renderer of one world's triangles (global particle indices) on a device."""

    def __init__(self, camera, triangles: np.ndarray, edge_softness: float, depth_temperature: float, device):
        self.device = device
        self.pixel_count = camera.width * camera.height
        self.triangle_count = len(triangles)
        self.pixels = wp.array(_pixel_centres(camera), dtype=wp.vec2, device=device)
        self.triangles = wp.array(np.asarray(triangles, dtype=np.int32).reshape(-1), dtype=int, device=device)
        self.rotation = wp.mat33(*camera.pose[:3, :3].T.reshape(-1).tolist())  # world to camera
        self.position = wp.vec3(*camera.pose[:3, 3].tolist())
        self.edge = float(edge_softness) / float(camera.fx)  # [px] -> normalised units
        self.tau = float(depth_temperature)
        self.near = 1.0e-4
        # Pairs farther than this from a triangle's box are skipped: c < e^-30 there, and a return this
        # far from the cloth still sees the triangles within a few pixels of it.
        self.margin = max(30.0 * float(edge_softness), _REACH_PX) / float(camera.fx)

    def render(self, x: wp.array) -> tuple:
        """(D [m], C, Z [m]) arrays (pixels,) of the cloth at positions ``x`` (kernels/diff_render.py), recorded
        on an active tape."""
        P, device = self.pixel_count, self.device
        geometry = [x, self.triangles, self.triangle_count, self.pixels, self.rotation, self.position, self.near,
                    self.edge, self.tau]
        boxes = wp.empty(self.triangle_count, dtype=wp.vec4, device=device)
        wp.launch(diff_render.triangle_boxes, self.triangle_count,
                  [x, self.triangles, self.rotation, self.position, self.near, self.margin], [boxes], device=device,
                  record_tape=False)
        geometry.append(boxes)
        floor = wp.full(P, diff_render._FAR_ENERGY, dtype=float, device=device)
        pairs = P * self.triangle_count
        wp.launch(diff_render.pixel_energy_floor, pairs, geometry, [floor], device=device, record_tape=False)
        sums = [wp.zeros(P, dtype=float, device=device, requires_grad=x.requires_grad) for _ in range(3)]
        wp.launch(diff_render.soft_pixel_sums, pairs, [*geometry, floor], sums, device=device)
        images = [wp.zeros(P, dtype=float, device=device, requires_grad=x.requires_grad) for _ in range(3)]
        wp.launch(diff_render.soft_images, P, sums, images, device=device)
        return tuple(images)


def soft_render(positions, faces, camera, *, edge_softness: float = DEFAULT_EDGE_SOFTNESS,
                depth_temperature: float = DEFAULT_DEPTH_TEMPERATURE, device=None) -> tuple:
    """The surrogate images of a cloth: (depth (height, width) [m], coverage (height, width) in 0..1), float32.

    positions: (n, 3) [m]; faces: quads or triangles of particle indices (a Cloth's ``faces``).
    Compare ``warp_cloth.vision.render_depth((positions, faces), camera)``: equal as the temperatures go to 0.
    """
    from ..meshes import triangles

    camera = _camera(camera)
    edge_softness, depth_temperature = _temperatures(edge_softness, depth_temperature)
    device = wp.get_device(device)
    renderer = _SoftRenderer(camera, triangles(np.asarray(faces)), edge_softness, depth_temperature, device)
    x = wp.array(np.asarray(positions, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
    depth, coverage, _ = renderer.render(x)
    shape = (camera.height, camera.width)
    return depth.numpy().reshape(shape), coverage.numpy().reshape(shape)


def _temperatures(edge_softness, depth_temperature) -> tuple:
    return (check_number("edge_softness", edge_softness, low=0.0, low_open=True, unit="px"),
            check_number("depth_temperature", depth_temperature, low=0.0, low_open=True, unit="m"))


class RenderTerms:
    """One world's image term at ``step``: ``sum_p weight[p] (surrogate[p] - observed[p])^2``; it launches itself.

    kind: "depth" (the soft z-buffer's depth Z [m], at the observed returns) or "silhouette" (the coverage C).
    weight: (pixels,), each pixel's weight.
    """

    def __init__(self, step: int, kind: str, observed: np.ndarray, camera, triangles: np.ndarray, weight: float,
                 edge_softness: float, depth_temperature: float):
        self.step, self.kind, self.observed, self.camera = step, kind, observed, camera
        self.triangles, self.weight = triangles, weight
        self.edge_softness, self.depth_temperature = edge_softness, depth_temperature
        self._prepared = None

    def scaled(self, factor: float) -> RenderTerms:
        return RenderTerms(self.step, self.kind, self.observed, self.camera, self.triangles, self.weight * factor,
                           self.edge_softness, self.depth_temperature)

    def _prepare(self, device) -> tuple:
        if self._prepared is None or self._prepared[0].device != device:
            renderer = _SoftRenderer(self.camera, self.triangles, self.edge_softness, self.depth_temperature, device)
            self._prepared = (renderer, wp.array(self.observed.reshape(-1), dtype=float, device=device),
                              wp.array(np.asarray(self.weight, dtype=np.float32).reshape(-1), dtype=float,
                                       device=device))
        return self._prepared

    def residuals(self, x: wp.array, device) -> np.ndarray:
        """This term's residuals ``sqrt(weight[p]) (surrogate[p] - observed[p])`` (pixels,), off the tape: their
        squares sum to what ``launch`` adds (``gauss_newton.py``'s Gauss-Newton steps)."""
        renderer, _, _ = self._prepare(device)
        _, coverage, surface = renderer.render(x)
        image = (surface if self.kind == "depth" else coverage).numpy().astype(np.float64)
        weight = np.asarray(self.weight, dtype=np.float64).reshape(-1)
        return np.where(weight != 0.0, np.sqrt(weight) * (image - self.observed.reshape(-1)), 0.0)

    def launch(self, x: wp.array, loss: wp.array, world: int, device) -> None:
        """Add this term into ``loss[world]`` (positions ``x`` of every world), recorded on an active tape."""
        renderer, observed, weight = self._prepare(device)
        _, coverage, surface = renderer.render(x)
        image = surface if self.kind == "depth" else coverage
        wp.launch(diff_render.image_loss, renderer.pixel_count, [image, observed, weight, int(world)], [loss],
                  device=device)


class _ImageLoss(Loss):
    """Shared by DepthLoss and SilhouetteLoss: images (H, W) or (T, H, W) at ``times``, mean over pixels and times."""

    kind = ""

    def __init__(self, images, camera, *, times=None, edge_softness: float = DEFAULT_EDGE_SOFTNESS,
                 depth_temperature: float = DEFAULT_DEPTH_TEMPERATURE):
        self.camera = _camera(camera)
        self.edge_softness, self.depth_temperature = _temperatures(edge_softness, depth_temperature)
        name = "image" if self.kind == "depth" else "mask"
        stack = np.asarray(images)
        shape = (self.camera.height, self.camera.width)
        count = 1 if times is None else int(np.size(times))
        if stack.shape == shape:
            stack = np.broadcast_to(stack, (count, *shape))
        if stack.shape != (count, *shape):
            raise ConfigurationError(f"{name} must have the camera's shape {shape} (height, width) or "
                                     f"({count}, {shape[0]}, {shape[1]}) (one per time), got {np.shape(images)}")
        if self.kind == "silhouette" and stack.dtype != bool and not np.all(np.isin(stack, (0, 1))):
            raise ConfigurationError("mask must be a bool image (or of 0 and 1): True where the cloth is seen")
        stack = stack.astype(np.float32)
        if not np.all(np.isfinite(stack)) or (self.kind == "depth" and np.any(stack < 0)):
            raise ConfigurationError(f"{name} must hold finite depths >= 0 [m] (0 = no return)")
        self.images, self.times = stack, times

    def _world_terms(self, cloth, offset, steps, dt):
        from ..meshes import triangles

        step_list = _steps_of(self.times, steps, dt)
        tris = triangles(cloth.faces) + offset
        count = len(step_list)
        return [RenderTerms(step, self.kind, self.images[k], self.camera, tris, self._weights(self.images[k], count),
                            self.edge_softness,
                            self.depth_temperature) for k, step in enumerate(step_list)]


class DepthLoss(_ImageLoss):
    """Mean squared difference [m^2] between the soft z-buffer's depth and an observed depth image, at its returns.

    ``(1 / T) sum_t (1 / R_t) sum_{p: image_t(p) > 0} (Z_t(p) - image_t(p))^2``, R_t the returns of
    image t. Z is the surrogate's z-buffer depth (kernels/diff_render.py), defined off the simulated
    silhouette too, so the loss of the true state is ~0 (its blur is only at edges *between*
    triangles, not at the silhouette) and a return the cloth has moved away from still pulls it.
    Pixels without a return do not count: add ``SilhouetteLoss(image > 0, camera)`` for a cloth
    that covers what the camera saw empty. image: (height, width) [m] (0 = no return), or
    (T, height, width) for T ``times`` [s] (default: the end); camera: the
    ``warp_cloth.vision.Camera`` that saw it; edge_softness [px], depth_temperature [m]: the
    surrogate's temperatures (module docstring; keep depth_temperature well above the depth change
    over edge_softness pixels, and below the gap between layers that occlude each other).
    """

    kind = "depth"

    @staticmethod
    def _weights(image, count):
        returns = image.reshape(-1) > 0
        return returns / (count * max(int(returns.sum()), 1))

    def __init__(self, image, camera, *, times=None, edge_softness: float = DEFAULT_EDGE_SOFTNESS,
                 depth_temperature: float = DEFAULT_DEPTH_TEMPERATURE):
        super().__init__(image, camera, times=times, edge_softness=edge_softness,
                         depth_temperature=depth_temperature)


class SilhouetteLoss(_ImageLoss):
    """Mean squared difference between the cloth's soft coverage (0..1) and observed masks (a fraction of pixels).

    ``(1 / T P) sum_t sum_p (C_t(p) - mask_t(p))^2`` over the P pixels. mask: (height, width) bool
    (True where the cloth is seen), or (T, height, width) for T ``times``. At a finite edge_softness
    the coverage blurs the silhouette's edge, so the loss of the true state is not 0 (about the
    fraction of pixels on the edge times 0.1) and its minimum may sit slightly off the truth.
    """

    kind = "silhouette"

    @staticmethod
    def _weights(image, count):
        return np.full(image.size, 1.0 / (count * image.size))

    def __init__(self, mask, camera, *, times=None, edge_softness: float = SILHOUETTE_EDGE_SOFTNESS,
                 depth_temperature: float = DEFAULT_DEPTH_TEMPERATURE):
        super().__init__(mask, camera, times=times, edge_softness=edge_softness,
                         depth_temperature=depth_temperature)
