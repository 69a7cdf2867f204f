"""Headless CPU rendering of RGB, depth and object ids with moderngl on EGL (Mesa llvmpipe).

Depth is the camera-frame z (metres, OpenCV camera), written by the fragment shader into a float attachment, so
no depth-buffer linearisation is needed; 0 means nothing was drawn. Lens distortion is applied after rendering:
a wider pinhole image is rendered and remapped (bilinear for RGB, nearest for depth and ids) so the images
follow ``x_d = distort(x)`` exactly like ``Cameras.project``.

Anti-aliasing (``msaa`` samples) applies to the RGB image only: it is rendered a second time into a multisampled
framebuffer and resolved, while depth and ids come from the single-sample pass (averaging ids or depths across an
edge would invent objects and depths), so the annotations are the same with and without it.

Lighting (``Lighting``): a key light of some colour and strength, an optional fill light, a light from the camera
side, and ambient; ``Lighting()`` is the fixed light of datasets made before lighting variety existed.
"""

from __future__ import annotations

import os

import numpy as np

from dataclasses import dataclass

from adafuse.errors import MissingDependencyError

from .mesh import Mesh
from .rigs import RigCameras

_VERT = """
#version 330
uniform mat4 view_proj;   // world -> clip (OpenCV camera folded in)
uniform mat4 view;        // world -> camera (OpenCV axes)
in vec3 in_pos; in vec3 in_nrm; in vec3 in_col; in vec3 in_col2; in vec2 in_pat; in float in_id;
out vec3 v_world; out vec3 v_nrm; out vec3 v_col; out vec3 v_col2; out vec2 v_pat; out float v_id; out float v_z;
void main() {
    vec4 p = vec4(in_pos, 1.0);
    gl_Position = view_proj * p;
    v_z = (view * p).z;
    v_world = in_pos; v_nrm = in_nrm; v_col = in_col; v_col2 = in_col2; v_pat = in_pat; v_id = in_id;
}
"""

_FRAG = """
#version 330
uniform vec3 light_dir;   // towards the light, world
uniform vec3 cam_pos;
uniform float ambient;
uniform vec3 light_color; // key light colour x strength
uniform vec3 fill_dir;    // towards the fill light, world
uniform float fill;       // fill light strength (0: none)
uniform float cam_light;  // strength of the light from the camera side
in vec3 v_world; in vec3 v_nrm; in vec3 v_col; in vec3 v_col2; in vec2 v_pat; in float v_id; in float v_z;
layout(location = 0) out vec4 out_rgb;
layout(location = 1) out vec2 out_zid;
void main() {
    vec3 n = normalize(v_nrm);
    vec3 to_cam = normalize(cam_pos - v_world);
    if (dot(n, to_cam) < 0.0) n = -n;  // two-sided
    float kind = floor(v_pat.x + 0.5);
    vec3 q = v_world * v_pat.y;
    float m = 0.0;
    if (kind == 1.0) m = mod(floor(q.x) + floor(q.y) + floor(q.z), 2.0);
    else if (kind == 2.0) m = step(0.5, fract(q.x + q.y));
    else if (kind == 3.0) m = 0.5 + 0.5 * sin(q.x * 6.1 + 2.0 * sin(q.y * 4.3)) * sin(q.z * 5.3 + q.y * 3.1);
    vec3 base = mix(v_col, v_col2, m);
    float diff = max(dot(n, normalize(light_dir)), 0.0);
    float head = max(dot(n, to_cam), 0.0);
    float fdiff = max(dot(n, normalize(fill_dir)), 0.0);
    vec3 c = base * (ambient + light_color * diff + cam_light * head + fill * fdiff);
    out_rgb = vec4(clamp(c, 0.0, 1.0), 1.0);
    out_zid = vec2(v_z, v_id + 1.0);
}
"""


def gl_projection(K: np.ndarray, W: int, H: int, near: float, far: float) -> np.ndarray:
    """(4, 4) clip matrix from OpenCV camera coordinates for a framebuffer read back row 0 = image row 0.

    Pixel (u, v) of ``K`` (centre of the top-left pixel at (0, 0)) lands on framebuffer pixel centre
    (u + 0.5, v + 0.5); y is not flipped, so the read-back rows are image rows top-down.
    """
    P = np.zeros((4, 4))
    P[0, 0], P[0, 1], P[0, 2] = 2 * K[0, 0] / W, 2 * K[0, 1] / W, 2 * (K[0, 2] + 0.5) / W - 1
    P[1, 1], P[1, 2] = 2 * K[1, 1] / H, 2 * (K[1, 2] + 0.5) / H - 1
    P[2, 2], P[2, 3] = (far + near) / (far - near), -2 * far * near / (far - near)
    P[3, 2] = 1.0
    return P


@dataclass(frozen=True)
class Lighting:
    """The lights of a render; the defaults are the fixed light of datasets made before lighting variety.

    Attributes:
        direction: (3,) towards the key light, world (normalised by the shader).
        ambient: ambient term.
        color: (3,) key light colour times strength (0.55 white by default).
        fill_direction: (3,) towards the fill light, world.
        fill: fill light strength (0: none).
        camera: strength of the light from the camera side (a headlight).
    """

    direction: tuple[float, float, float] = (0.3, 0.2, 1.0)
    ambient: float = 0.35
    color: tuple[float, float, float] = (0.55, 0.55, 0.55)
    fill_direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fill: float = 0.0
    camera: float = 0.25


def random_lighting(rng: np.random.Generator, direction, ambient: float) -> Lighting:
    """Varied lighting around a scene's key light ``direction`` (3,) and ``ambient``: a warm to cool tint of random
    strength, a fill light from a random side, a weaker or stronger camera-side light, ambient scaled by 0.6-1.3.
    Total light stays within about 0.5-1.6x the fixed one, so nothing is black or blown out."""
    temperature = rng.uniform(-1, 1)  # -1 warm (reddish), +1 cool (bluish)
    tint = np.array([1 - 0.12 * temperature, 1.0, 1 + 0.15 * temperature])
    key = rng.uniform(0.35, 0.8)
    azimuth = rng.uniform(0, 2 * np.pi)
    fill_dir = (np.cos(azimuth), np.sin(azimuth), rng.uniform(-0.2, 0.8))
    return Lighting(
        direction=tuple(float(x) for x in np.asarray(direction, np.float64)),
        ambient=float(ambient * rng.uniform(0.6, 1.3)),
        color=tuple(float(x) for x in key * tint / tint.mean()),
        fill_direction=tuple(float(x) for x in fill_dir),
        fill=float(rng.uniform(0.0, 0.3)),
        camera=float(rng.uniform(0.1, 0.35)),
    )


def _context():
    os.environ.setdefault("LIBGL_ALWAYS_SOFTWARE", "1")
    try:
        import moderngl
    except ModuleNotFoundError as exc:  # pragma: no cover
        raise MissingDependencyError("rendering needs moderngl: pip install 'adafuse[render]'") from exc
    try:
        return moderngl, moderngl.create_standalone_context(backend="egl")
    except Exception:  # noqa: BLE001 - fall back to the platform default (GLX/OSMesa) when EGL is missing
        return moderngl, moderngl.create_standalone_context()


class Renderer:
    """Renders meshes into V cameras of one size. One OpenGL context per renderer (one per worker process)."""

    def __init__(self, width: int, height: int, near: float = 0.05, far: float = 30.0, msaa: int = 0):
        self.mgl, self.ctx = _context()
        self.W, self.H, self.near, self.far = int(width), int(height), near, far
        self.msaa = min(int(msaa), int(self.ctx.max_samples)) if msaa > 0 else 0
        self.prog = self.ctx.program(vertex_shader=_VERT, fragment_shader=_FRAG)
        self._fbos: dict[tuple[int, int], object] = {}
        self._vbo = None
        self._ibo = None
        self._vao = None
        self._n_index = 0
        self._remaps: dict[bytes, tuple] = {}

    def _fbo(self, W: int, H: int):
        if (W, H) not in self._fbos:
            rgb = self.ctx.renderbuffer((W, H), 4)
            zid = self.ctx.renderbuffer((W, H), 2, dtype="f4")
            depth = self.ctx.depth_renderbuffer((W, H))
            self._fbos[(W, H)] = self.ctx.framebuffer([rgb, zid], depth)
        return self._fbos[(W, H)]

    def _msaa_fbos(self, W: int, H: int):
        """(multisampled RGB framebuffer, single-sample one it is resolved into) of size W x H."""
        key = (W, H, self.msaa)
        if key not in self._fbos:
            ms = self.ctx.framebuffer([self.ctx.renderbuffer((W, H), 4, samples=self.msaa)],
                                      self.ctx.depth_renderbuffer((W, H), samples=self.msaa))
            resolved = self.ctx.framebuffer([self.ctx.renderbuffer((W, H), 4)])
            self._fbos[key] = (ms, resolved)
        return self._fbos[key]

    def upload(self, mesh: Mesh) -> None:
        """Send a mesh (the whole scene of one frame) to the GPU."""
        data = np.ascontiguousarray(mesh.interleaved())
        index = np.ascontiguousarray(mesh.faces.astype(np.int32))
        if self._vbo is None or self._vbo.size < data.nbytes or self._ibo.size < index.nbytes:
            for obj in (self._vao, self._vbo, self._ibo):
                if obj is not None:
                    obj.release()
            self._vbo = self.ctx.buffer(reserve=max(data.nbytes, 1) * 2)
            self._ibo = self.ctx.buffer(reserve=max(index.nbytes, 1) * 2)
            self._vao = self.ctx.vertex_array(
                self.prog, [(self._vbo, "3f 3f 3f 3f 2f 1f", "in_pos", "in_nrm", "in_col", "in_col2", "in_pat", "in_id")],
                self._ibo, index_element_size=4,
            )
        self._vbo.write(data)
        self._ibo.write(index)
        self._n_index = index.size

    def render(self, cams: RigCameras, light_dir=(0.3, 0.2, 1.0), ambient: float = 0.35,
               lighting: Lighting | None = None):
        """Render the uploaded mesh into every camera, lit by ``lighting`` (default: the fixed key light
        ``light_dir`` with ``ambient``).

        Returns:
            rgb (V, H, W, 3) uint8, depth (V, H, W) float32 camera z in metres (0 = nothing), ids (V, H, W) int16
            object ids (-1 = nothing).
        """
        V = len(cams.K)
        W, H = int(cams.size[0, 0]), int(cams.size[0, 1])
        rgb = np.zeros((V, H, W, 3), np.uint8)
        depth = np.zeros((V, H, W), np.float32)
        ids = np.full((V, H, W), -1, np.int16)
        self.ctx.enable(self.mgl.DEPTH_TEST)
        self.ctx.disable(self.mgl.CULL_FACE)
        light = lighting or Lighting(tuple(float(x) for x in light_dir), float(ambient))
        for name, value in (("light_dir", light.direction), ("ambient", light.ambient), ("light_color", light.color),
                            ("fill_dir", light.fill_direction), ("fill", light.fill), ("cam_light", light.camera)):
            self.prog[name].value = value
        for v in range(V):
            distorted = bool(np.any(cams.dist[v] != 0))
            K = cams.K[v]
            rw, rh = W, H
            if distorted:
                K, rw, rh, maps = self._remap(cams, v)
            view = np.eye(4)
            view[:3, :3], view[:3, 3] = cams.R[v], cams.t[v]
            vp = gl_projection(K, rw, rh, self.near, self.far) @ view
            self.prog["view_proj"].write(vp.T.astype("f4").tobytes())
            self.prog["view"].write(view.T.astype("f4").tobytes())
            self.prog["cam_pos"].value = tuple(float(x) for x in (-cams.R[v].T @ cams.t[v]))
            fbo = self._fbo(rw, rh)
            fbo.use()
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            self._vao.render(self.mgl.TRIANGLES, vertices=self._n_index)
            img = np.frombuffer(fbo.read(components=3, attachment=0), np.uint8).reshape(rh, rw, 3)
            if self.msaa:
                ms, resolved = self._msaa_fbos(rw, rh)
                ms.use()
                ms.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                self._vao.render(self.mgl.TRIANGLES, vertices=self._n_index)
                self.ctx.copy_framebuffer(resolved, ms)
                img = np.frombuffer(resolved.read(components=3), np.uint8).reshape(rh, rw, 3)
            zid = np.frombuffer(fbo.read(components=2, attachment=1, dtype="f4"), np.float32).reshape(rh, rw, 2)
            if distorted:
                import cv2

                mx, my, nx, ny = maps
                img = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
                zid = np.stack([cv2.remap(np.ascontiguousarray(zid[..., c]), nx, ny, cv2.INTER_NEAREST,
                                          borderMode=cv2.BORDER_CONSTANT) for c in range(2)], -1)
            rgb[v] = img
            depth[v] = zid[..., 0]
            ids[v] = np.rint(zid[..., 1]).astype(np.int16) - 1
        return rgb, depth, ids

    def _remap(self, cams: RigCameras, v: int):
        """A pinhole camera covering the distorted image, and cv2.remap maps from distorted output pixels."""
        key = cams.K[v].tobytes() + cams.dist[v].tobytes() + cams.size[v].tobytes()
        if key in self._remaps:
            return self._remaps[key]

        W, H = int(cams.size[v, 0]), int(cams.size[v, 1])
        K, d = cams.K[v], cams.dist[v]
        u, w = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        import torch

        from adafuse.geometry.camera import undistort_normalized

        pts = np.stack([u.ravel(), w.ravel()], 1)
        xd = np.linalg.solve(K[:2, :2], (pts - K[:2, 2]).T).T
        und = undistort_normalized(torch.as_tensor(xd, dtype=torch.float64), torch.as_tensor(d, dtype=torch.float64))
        und = und.numpy()  # normalised undistorted coordinates of each output pixel (NaN: no solution)
        und = np.where(np.isfinite(und), und, 1e3)
        # Render at 1.5x resolution with a focal that covers all of them.
        scale = 1.5
        rw, rh = int(W * scale), int(H * scale)
        ok = (np.abs(und) < 1e2).all(1)
        span = np.abs(und[ok]).max(0) * 1.02 + 1e-6
        f = min((rw / 2 - 1) / span[0], (rh / 2 - 1) / span[1])
        Kr = np.array([[f, 0, (rw - 1) / 2], [0, f, (rh - 1) / 2], [0, 0, 1.0]])
        mx = (und[:, 0] * f + Kr[0, 2]).reshape(H, W).astype(np.float32)
        my = (und[:, 1] * f + Kr[1, 2]).reshape(H, W).astype(np.float32)
        out = (Kr, rw, rh, (mx, my, mx, my))
        self._remaps[key] = out
        return out

    def release(self) -> None:
        self.ctx.release()
