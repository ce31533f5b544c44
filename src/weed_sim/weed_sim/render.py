"""Rasterise a scene into both views of the stereo camera (moderngl, headless EGL).

Each view gives linear radiance (float RGB), the depth of every pixel along the
camera's optical axis in metres (0 where nothing was drawn), and the instance id of
the surface seen (-1 for the ground). Depth is written by the fragment shader from
the eye-space distance, so it is exact, not a non-linear depth-buffer value.
"""
from __future__ import annotations

from dataclasses import dataclass
import functools
from importlib import resources
import math

import moderngl
import numpy as np

from weed_sim.camera import StereoCamera
from weed_sim.geometry import VERTEX_ATTRIBUTES, VERTEX_FORMAT
from weed_sim.scene import Scene

SHADOW_MAP_SIZE = 1024
MAX_HIDDEN = 8


@dataclass
class View:
    radiance: np.ndarray  # (H, W, 3) float32, linear
    depth: np.ndarray     # (H, W) float32, metres along the optical axis; 0 = nothing drawn
    instance: np.ndarray  # (H, W) int32, -1 = ground


@dataclass
class StereoRender:
    left: View
    right: View


@functools.cache
def _context() -> moderngl.Context:
    try:
        return moderngl.create_standalone_context(backend='egl')
    except Exception as exc:  # moderngl raises plain Exception when EGL is missing
        raise RuntimeError(f'cannot create a headless OpenGL context ({exc}); install Mesa EGL: '
                           'apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgles2') from None


def _shader(name: str) -> str:
    return resources.files('weed_sim').joinpath('shaders', name).read_text()


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    forward = target - eye
    forward /= np.linalg.norm(forward)
    side = np.cross(forward, up)
    side /= np.linalg.norm(side)
    true_up = np.cross(side, forward)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = side, true_up, -forward
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def _orthographic(half_width: float, half_height: float, near: float, far: float) -> np.ndarray:
    return np.array([[1 / half_width, 0, 0, 0], [0, 1 / half_height, 0, 0],
                     [0, 0, -2 / (far - near), -(far + near) / (far - near)], [0, 0, 0, 1]])


def _matrix(m: np.ndarray) -> bytes:
    return np.asarray(m, np.float32).T.tobytes()  # OpenGL reads column-major


class StereoRenderer:
    """Renders scenes for one camera size (it owns GPU buffers).

    `render` may take another pose (height, tilt) of a camera of that size.
    """

    def __init__(self, camera: StereoCamera) -> None:
        self.camera = camera
        ctx = self.ctx = _context()
        self.program = ctx.program(vertex_shader=_shader('scene.vert'), fragment_shader=_shader('scene.frag'))
        size = (camera.stereo.width, camera.stereo.height)
        self._colour = ctx.texture(size, 4, dtype='f4')
        self._depth_out = ctx.texture(size, 1, dtype='f4')
        self._instance = ctx.texture(size, 1, dtype='i4')
        self._zbuffer = ctx.depth_renderbuffer(size)
        self.framebuffer = ctx.framebuffer([self._colour, self._depth_out, self._instance], self._zbuffer)
        self._shadow_depth = ctx.depth_texture((SHADOW_MAP_SIZE, SHADOW_MAP_SIZE))
        self._shadow_depth.compare_func = ''
        self._shadow_depth.repeat_x = self._shadow_depth.repeat_y = False
        self.shadow_framebuffer = ctx.framebuffer(depth_attachment=self._shadow_depth)
        self._scene_key: int | None = None
        self._vao = None

    def _upload(self, scene: Scene) -> None:
        if self._scene_key == id(scene):
            return
        if self._vao is not None:
            self._vao.release()
            self._vbo.release()
            self._ibo.release()
        self._vbo = self.ctx.buffer(scene.vertices.tobytes())
        self._ibo = self.ctx.buffer(scene.indices.astype(np.int32).tobytes())
        self._vao = self.ctx.vertex_array(self.program, [(self._vbo, VERTEX_FORMAT, *VERTEX_ATTRIBUTES)],
                                          index_buffer=self._ibo, index_element_size=4)
        self._scene_key = id(scene)

    def _set(self, name: str, value) -> None:
        if name in self.program:
            self.program[name].value = value

    def _common_uniforms(self, scene: Scene, offset, hidden) -> None:
        hidden = list(hidden)[:MAX_HIDDEN]
        self._set('u_offset', tuple(float(v) for v in offset))
        self.program['u_hidden'].value = hidden + [-2] * (MAX_HIDDEN - len(hidden))
        self._set('u_hidden_count', len(hidden))

    def _shadow_pass(self, scene: Scene) -> np.ndarray:
        x0, x1, y0, y1 = scene.ground.x0, scene.ground.x1, scene.ground.y0, scene.ground.y1
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
        radius = math.hypot(x1 - x0, y1 - y0) / 2
        sun = np.asarray(scene.lighting.sun_direction, float)
        up = np.array([0.0, 1.0, 0.0]) if abs(sun[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        view = _look_at(centre + sun * 2.0, centre, up)
        light_view_projection = _orthographic(radius, radius, 0.5, 3.5) @ view
        self.shadow_framebuffer.use()
        self.shadow_framebuffer.clear(depth=1.0)
        self.program['u_view'].write(_matrix(view))
        self.program['u_projection'].write(_matrix(_orthographic(radius, radius, 0.5, 3.5)))
        self._set('u_depth_only', 1)
        self._vao.render(moderngl.TRIANGLES)
        return light_view_projection

    def _view(self, scene: Scene, camera: StereoCamera, right: bool) -> View:
        self.framebuffer.use()
        self.framebuffer.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.program['u_view'].write(_matrix(camera.gl_view(right)))
        self.program['u_projection'].write(_matrix(camera.gl_projection()))
        eye = camera.position(right)
        self._set('u_eye', tuple(eye))
        lamp = camera.position() + camera.rotation_world_from_camera() @ np.array([0.04, -0.03, 0.0])
        self._set('u_lamp_position', tuple(lamp))
        self._set('u_lamp_axis', tuple(camera.rotation_world_from_camera()[:, 2]))
        self._set('u_depth_only', 0)
        self._vao.render(moderngl.TRIANGLES)
        h, w = camera.stereo.height, camera.stereo.width
        radiance = np.frombuffer(self._colour.read(), np.float32).reshape(h, w, 4)[::-1, :, :3]
        depth = np.frombuffer(self._depth_out.read(), np.float32).reshape(h, w)[::-1]
        instance = np.frombuffer(self._instance.read(), np.int32).reshape(h, w)[::-1] - 1
        return View(np.ascontiguousarray(radiance), np.ascontiguousarray(depth), np.ascontiguousarray(instance))

    def render(self, scene: Scene, *, camera: StereoCamera | None = None, offset=(0.0, 0.0, 0.0),
               hidden=()) -> StereoRender:
        """Both views of `scene` seen by `camera` (default the renderer's), shifted by `offset` metres."""
        camera = camera or self.camera
        ours, theirs = self.camera.stereo, camera.stereo
        if (theirs.width, theirs.height) != (ours.width, ours.height):
            raise ValueError(f'this renderer draws {ours.width}x{ours.height} images, '
                             f'not {theirs.width}x{theirs.height}')
        self._upload(scene)
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.disable(moderngl.CULL_FACE)
        self._common_uniforms(scene, offset, hidden)
        light = scene.lighting
        self._set('u_shadows', int(light.shadows))
        if light.shadows:
            light_view_projection = self._shadow_pass(scene)
            self.program['u_light_view_projection'].write(_matrix(light_view_projection))
            self._shadow_depth.use(location=0)
            self._set('u_shadow_map', 0)
        self._set('u_sun_direction', tuple(np.asarray(light.sun_direction) / np.linalg.norm(light.sun_direction)))
        self._set('u_sun_colour', light.sun_colour)
        self._set('u_ambient', light.ambient)
        self._set('u_wet', light.wet)
        self._set('u_lamp', int(light.lamp))
        self._set('u_lamp_colour', light.lamp_colour)
        self._set('u_soil_colour', scene.soil_colour)
        self._set('u_soil', scene.soil)
        self._set('u_seed', scene.texture_seed)
        return StereoRender(self._view(scene, camera, right=False), self._view(scene, camera, right=True))
