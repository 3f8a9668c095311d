"""Offscreen MuJoCo renderings of the arm's throws for Fig. 4(a).

The arm model itself (``jcps/envs/assets/arm6.xml``, with a sky and a ground grid added
for the picture only) is drawn by ``mujoco.Renderer`` at the joint positions
that the C simulator recorded along a throw (``jcps.envs.arm.throw_record``);
the ball's ballistic flight, its trail, the targets and the landing points are
drawn as extra scene geoms. Nothing is simulated here: every frame is a pure
function of a stored throw and a time.

Headless machines render through EGL (Mesa's software rasteriser on a CPU):
importing this module sets ``MUJOCO_GL=egl`` unless the user chose a backend, or
``mujoco`` is already imported, or no EGL library is installed. Where no OpenGL
context can be made, ``render_fig4a`` returns the reason instead of images, and
``jcps.paper.figures`` draws its stick figure instead.

No JAX here: ``jcps.paper.figures`` imports this module.

Example:
    >>> image, reason = probe(48, 64)  # doctest: +SKIP
    >>> image.shape if image is not None else reason  # doctest: +SKIP
    (48, 64, 3)
"""

from __future__ import annotations

import ctypes.util
import gc
import itertools
import os
import sys
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

MODEL_PATH = Path(__file__).resolve().parent.parent / "envs" / "assets" / "arm6.xml"
FRAME_SIZE = (240, 320)  # height, width of one rendered frame (pixels)
N_ARM_FRAMES = 10  # animation frames per throw from the start to the release ...
N_FLIGHT_FRAMES = 10  # ... and over the flight (≤ 40 frames for two throws)
ARM_FRAME_S = 0.12  # display time of an arm frame (the 140 ms movement, slowed ~8x)
FLIGHT_FRAME_S = 0.1  # display time of a flight frame (about real time)
HOLD_S = 1.0  # extra display time of each throw's last frame

# Camera poses (MuJoCo's free camera; azimuth 180° looks along −x, so the throw
# goes to the right): close on the arm, and wide over the whole target area.
CLOSE = dict(lookat=(0.0, -0.15, 1.3), distance=2.5, azimuth=180.0, elevation=-8.0)
WIDE = dict(lookat=(0.0, 2.9, 0.5), distance=8.6, azimuth=140.0, elevation=-24.0)

BALL_RADIUS = 0.035  # as the ball geom of arm6.xml
BALL_RGBA = (0.9, 0.3, 0.2, 1.0)
TRAIL_RGBA = (0.9, 0.3, 0.2, 0.8)
OTHER_TRAIL_RGBA = (0.95, 0.6, 0.2, 0.6)
TARGET_RGBA = (0.15, 0.35, 0.85, 1.0)
LANDING_RGBA = (0.55, 0.05, 0.05, 1.0)
ARROW_RGBA = (0.1, 0.1, 0.1, 1.0)
TARGET_RADIUS = 0.18  # m: discs on the ground, large enough to see in the wide view
LANDING_RADIUS = 0.11


def _loads(name: str, files: tuple[str, ...]) -> bool:
    """Whether the shared library ``name`` can be loaded (by the linker's cache, or by
    one of its usual file names: containers often lack the cache's entry)."""
    for candidate in (ctypes.util.find_library(name), *files):
        if not candidate:
            continue
        try:
            ctypes.CDLL(candidate)
        except OSError:
            continue
        return True
    return False


def default_gl_backend() -> None:
    """Choose an offscreen OpenGL backend where the user has not set ``MUJOCO_GL``:
    EGL (GPU machines), else OSMesa (software), else MuJoCo's own default.

    MuJoCo picks its OpenGL backend once, when ``mujoco`` is imported, so this only
    acts before that import; and only where the library loads, because a missing one
    would make ``import mujoco`` itself fail under ``MUJOCO_GL=egl`` (or ``osmesa``).
    """
    if "MUJOCO_GL" in os.environ or "mujoco" in sys.modules:
        return
    if _loads("EGL", ("libEGL.so.1", "libEGL.so", "libEGL_nvidia.so.0")):
        os.environ["MUJOCO_GL"] = "egl"
    elif _loads("OSMesa", ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")):
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


default_gl_backend()


class Throw(NamedTuple):
    """One stored throw (``jcps.envs.arm.throw_record``), as rendered."""

    qpos: np.ndarray  # [S + 1, 6] joint positions per control step
    dt: float  # control period (s)
    release_step: int  # control steps before the release
    release_vel: np.ndarray  # [3] the ball's velocity at the release
    flight: np.ndarray  # [P, 3] ball positions from the release to the ground
    flight_time: float  # seconds from the release to the ground
    landing: np.ndarray  # [2] where the ball meets z = 0
    target: np.ndarray | None  # [2] the target it was thrown at (None: the initial throw)

    @property
    def release_time(self) -> float:
        return self.release_step * self.dt


def throws_from_arrays(d: dict[str, np.ndarray]) -> list[Throw]:
    """The throws of an ``arm_throw.npz``-style dict (one throw, or K stacked on axis 0).

    Raises:
        KeyError: where ``d`` lacks the joint positions (files written before
            ``throw_record``: rerun the arm sweep with ``--resume``).
    """
    qpos = np.asarray(d["qpos"], float)
    stacked = qpos.ndim == 3
    n = qpos.shape[0] if stacked else 1

    def pick(name, i):
        x = np.asarray(d[name])
        return x[i] if stacked else x

    return [
        Throw(
            qpos=qpos[i] if stacked else qpos,
            dt=float(pick("dt", i)),
            release_step=int(pick("release_step", i)),
            release_vel=np.asarray(pick("release_vel", i), float),
            flight=np.asarray(pick("flight", i), float),
            flight_time=float(pick("flight_time", i)),
            landing=np.asarray(pick("landing", i), float),
            target=np.asarray(pick("target", i), float) if "target" in d else None,
        )
        for i in range(n)
    ]


def arm_qpos(throw: Throw, t: float) -> np.ndarray:
    """The joint positions at time t (the last control step's after the movement)."""
    k = int(np.clip(round(t / throw.dt), 0, len(throw.qpos) - 1))
    return throw.qpos[k]


def flight_points(throw: Throw, t: float) -> np.ndarray:
    """The flight up to time t [k, 3] (empty before the release), ending at the
    ball's position at t (on the ground once landed)."""
    tau = t - throw.release_time
    if tau <= 0.0:
        return np.zeros((0, 3))
    times = np.linspace(0.0, throw.flight_time, len(throw.flight))
    tau = min(tau, throw.flight_time)
    now = np.array([np.interp(tau, times, throw.flight[:, j]) for j in range(3)])
    return np.vstack([throw.flight[times < tau], now])


def still_times(throw: Throw) -> tuple[float, ...]:
    """The still's four times: the start (ball in the hand), half-way to the
    release, the release, and the landing."""
    t_rel = throw.release_time
    return (0.0, 0.5 * t_rel, t_rel, t_rel + throw.flight_time)


def animation_times(throw: Throw) -> np.ndarray:
    """``N_ARM_FRAMES`` times from the start to the release, then ``N_FLIGHT_FRAMES``
    over the flight to the landing."""
    arm = np.linspace(0.0, throw.release_time, N_ARM_FRAMES)
    flight = throw.release_time + throw.flight_time * np.arange(1, N_FLIGHT_FRAMES + 1) / (
        N_FLIGHT_FRAMES
    )
    return np.concatenate([arm, flight])


def camera_pose(throw: Throw, t: float) -> dict:
    """The animation's camera: close on the arm until the release, then easing out
    to the wide view over the first half of the flight."""
    u = np.clip((t - throw.release_time) / (0.5 * throw.flight_time), 0.0, 1.0)
    u = u * u * (3.0 - 2.0 * u)  # smoothstep
    return {k: (1.0 - u) * np.asarray(CLOSE[k]) + u * np.asarray(WIDE[k]) for k in CLOSE}


def render_model(path: Path = MODEL_PATH):
    """The arm's ``mujoco.MjModel`` with a sky and a ground grid: the same bodies,
    joints and qpos layout as the simulator's model, other visuals only."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(path))
    spec.add_texture(
        name="render_sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.72, 0.92],
        rgb2=[1.0, 1.0, 1.0],
        width=64,
        height=64,
    )
    spec.add_texture(
        name="render_grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.92, 0.92, 0.9],
        rgb2=[0.84, 0.84, 0.82],
        width=64,
        height=64,
    )
    ground = spec.add_material(name="render_ground", texrepeat=[10, 16])
    ground.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = "render_grid"
    spec.geom("ground").material = "render_ground"
    sun = spec.worldbody.add_light(name="render_sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    sun.dir, sun.diffuse, sun.castshadow = [0.3, 0.5, -1.0], [0.45, 0.45, 0.45], False
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    return spec.compile()


def make_renderer(model, height: int, width: int):
    """``(mujoco.Renderer, None)``, or ``(None, reason)`` where no OpenGL context
    can be made (no display, no EGL or OSMesa library, a wrong ``MUJOCO_GL``)."""
    import mujoco

    hook = sys.unraisablehook

    def quiet(u):  # mujoco.osmesa's GLContext.__del__ errs on a context it never made
        if getattr(u.object, "__qualname__", "") != "GLContext.__del__":
            hook(u)

    sys.unraisablehook = quiet
    try:
        try:
            with warnings.catch_warnings():  # GLFW warns before it fails; the reason says it
                warnings.simplefilter("ignore")
                return mujoco.Renderer(model, height, width), None
        except Exception as err:  # the backends raise FatalError, RuntimeError, GL errors
            backend = os.environ.get("MUJOCO_GL", "unset")
            reason = f"no OpenGL context (MUJOCO_GL={backend}): {type(err).__name__}: {err}"
        gc.collect()  # the half-made context goes now, under ``quiet``
    finally:
        sys.unraisablehook = hook
    return None, reason


def _add_geom(scene, geom_type, size, pos, rgba) -> None:
    """Append one decoration geom to the scene (dropped when the scene is full)."""
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        geom_type,
        np.asarray(size, float),
        np.asarray(pos, float),
        np.eye(3).ravel(),
        np.asarray(rgba, np.float32),
    )
    scene.ngeom += 1


def _add_connector(scene, geom_type, width: float, a, b, rgba) -> None:
    """Append a capsule or an arrow from a to b."""
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        g, geom_type, np.zeros(3), np.zeros(3), np.eye(3).ravel(), np.asarray(rgba, np.float32)
    )
    mujoco.mjv_connector(g, geom_type, width, np.asarray(a, float), np.asarray(b, float))
    scene.ngeom += 1


def _add_trail(scene, points: np.ndarray, width: float, rgba) -> None:
    import mujoco

    for a, b in itertools.pairwise(points):
        _add_connector(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, width, a, b, rgba)


def _add_disc(scene, xy, radius: float, rgba, height: float = 0.004) -> None:
    import mujoco

    pos = (xy[0], xy[1], height)
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_CYLINDER, (radius, 0.002, 0.0), pos, rgba)


def render_frame(
    renderer, model, data, throw: Throw, t: float, camera: dict, others=(), arrow: bool = False
) -> np.ndarray:
    """The scene at time t of ``throw`` seen from ``camera`` [H, W, 3] uint8.

    Until the release the ball is the model's own geom in the hand; after it, a
    sphere on the flight with its trail. ``others``: further throws whose whole
    flights, targets and landings are drawn too (the learned policy's other
    targets). ``arrow``: the release velocity (0.1 s of flight) at the release.
    """
    import mujoco

    ball = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ball")
    in_hand = t <= throw.release_time
    rgba = model.geom_rgba[ball].copy()
    model.geom_rgba[ball, 3] = 1.0 if in_hand else 0.0  # alpha 0: not drawn
    data.qpos[:] = arm_qpos(throw, t)
    mujoco.mj_forward(model, data)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = camera["lookat"]
    cam.distance, cam.azimuth, cam.elevation = (
        float(camera["distance"]),
        float(camera["azimuth"]),
        float(camera["elevation"]),
    )
    option = mujoco.MjvOption()
    option.sitegroup[:] = 0  # the ball's site sits inside the ball
    renderer.update_scene(data, cam, option)
    model.geom_rgba[ball] = rgba
    scene = renderer.scene
    for other in others:
        _add_trail(scene, other.flight, 0.012, OTHER_TRAIL_RGBA)
        if other.target is not None:
            _add_disc(scene, other.target, TARGET_RADIUS, TARGET_RGBA)
        _add_disc(scene, other.landing, LANDING_RADIUS, LANDING_RGBA, height=0.006)
    if throw.target is not None:
        _add_disc(scene, throw.target, TARGET_RADIUS, TARGET_RGBA)
    path = flight_points(throw, t)
    if len(path):
        _add_trail(scene, path, 0.015, TRAIL_RGBA)
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, (BALL_RADIUS, 0, 0), path[-1], BALL_RGBA)
        if t >= throw.release_time + throw.flight_time:
            _add_disc(scene, throw.landing, LANDING_RADIUS, LANDING_RGBA, height=0.006)
    if arrow:
        p0 = throw.flight[0]
        _add_connector(
            scene, mujoco.mjtGeom.mjGEOM_ARROW, 0.015, p0, p0 + 0.1 * throw.release_vel, ARROW_RGBA
        )
    return renderer.render().copy()


class Fig4aImages(NamedTuple):
    """What ``render_fig4a`` returns: the still's panels and the animation."""

    rows: list  # [(row label, [(image [H, W, 3], panel title), ...]), ...]
    frames: list  # [(image [H, W, 3], caption, display seconds), ...]


def _panel_titles(throw: Throw) -> list[str]:
    ms = [f"{1000 * t:.0f} ms" for t in still_times(throw)]
    x, y = np.round(throw.landing, 1) + 0.0  # + 0.0: no "-0.0"
    land = f"{ms[3]}: lands at ({x:.1f}, {y:.1f}) m"
    if throw.target is not None:
        miss = np.linalg.norm(throw.landing - throw.target)
        land = f"{ms[3]}: lands {100 * miss:.1f} cm from the target"
    return [f"{ms[0]}: ball in the hand", f"{ms[1]}: swing", f"{ms[2]}: release", land]


def render_fig4a(
    rows: list[tuple[str, Throw, list[Throw]]],
    size: tuple[int, int] = FRAME_SIZE,
    animate: bool = True,
) -> tuple[Fig4aImages | None, str | None]:
    """Render the still's panels and the animation of Fig. 4(a).

    Args:
        rows: per row of the still (and part of the animation): a label, the throw
            and the further throws drawn in its flight panel.
        size: (height, width) of one frame in pixels.
        animate: also render the animation's frames.

    Returns:
        ``(Fig4aImages, None)``, or ``(None, reason)`` where no OpenGL context can
        be made. The renderer's context is closed before returning.
    """
    import mujoco

    model = render_model()
    renderer, reason = make_renderer(model, *size)
    if renderer is None:
        return None, reason
    data = mujoco.MjData(model)
    still, frames = [], []
    try:
        for label, throw, others in rows:
            times = still_times(throw)
            panels = [  # the release's panel shows the ball's velocity
                render_frame(renderer, model, data, throw, t, CLOSE, arrow=i == 2)
                for i, t in enumerate(times[:-1])
            ]
            panels.append(render_frame(renderer, model, data, throw, times[-1], WIDE, others))
            still.append((label, list(zip(panels, _panel_titles(throw), strict=True))))
            if not animate:
                continue
            ts = animation_times(throw)
            for i, t in enumerate(ts):
                image = render_frame(renderer, model, data, throw, t, camera_pose(throw, t))
                phase = "in the hand" if t <= throw.release_time else "flight"
                caption = f"{label}: {1000 * t:.0f} ms, {phase}"
                seconds = ARM_FRAME_S if t <= throw.release_time else FLIGHT_FRAME_S
                frames.append((image, caption, seconds + (HOLD_S if i == len(ts) - 1 else 0.0)))
    finally:
        renderer.close()  # explicitly: a context left to the garbage collector at exit errs
    return Fig4aImages(still, frames), None


def probe(height: int = 48, width: int = 64) -> tuple[np.ndarray | None, str | None]:
    """One small frame of the arm in its start pose, or ``(None, reason)``."""
    import mujoco

    model = render_model()
    renderer, reason = make_renderer(model, height, width)
    if renderer is None:
        return None, reason
    try:
        data = mujoco.MjData(model)
        data.qpos[:] = [0.0, 1.2, 1.2, 0.0, 0.5, 0.0]  # jcps.envs.arm.START
        mujoco.mj_forward(model, data)
        cam = mujoco.MjvCamera()
        cam.lookat[:], cam.distance = CLOSE["lookat"], CLOSE["distance"]
        cam.azimuth, cam.elevation = CLOSE["azimuth"], CLOSE["elevation"]
        renderer.update_scene(data, cam)
        return renderer.render().copy(), None
    finally:
        renderer.close()


def still_figure(images: Fig4aImages, title: str, width_in: float = 7.0):
    """The still as a matplotlib figure: one row of panels per throw, under the
    title (each of its lines wrapped to the figure's width)."""
    import textwrap

    from matplotlib.figure import Figure

    n_rows, n_cols = len(images.rows), max(len(p) for _, p in images.rows)
    h, w = images.rows[0][1][0][0].shape[:2]
    title = "\n".join(textwrap.fill(line, int(20 * width_in)) for line in title.split("\n"))
    n_lines = title.count("\n") + 1
    height_in = width_in / n_cols * h / w * n_rows * 1.12 + 0.13 * n_lines
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    fig.get_layout_engine().set(w_pad=0.01, h_pad=0.02, wspace=0.01, hspace=0.02)
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    for (label, panels), row in zip(images.rows, axes, strict=True):
        for ax, (image, panel_title) in zip(row, panels, strict=True):
            ax.imshow(image, interpolation="none")
            ax.set_title(panel_title, fontsize=6)
            ax.set_xticks([])
            ax.set_yticks([])
        row[0].set_ylabel(label, fontsize=7)
    fig.suptitle(title, fontsize=6.5)
    return fig


def write_gif(frames: list, path: Path) -> Path:
    """The animation as a looping GIF (Pillow), each frame with its caption above it."""
    from PIL import Image, ImageDraw

    band = 14  # caption strip in pixels
    pictures, durations = [], []
    for image, caption, seconds in frames:
        h, w = image.shape[:2]
        canvas = Image.new("RGB", (w, h + band), "white")
        canvas.paste(Image.fromarray(image), (0, band))
        ImageDraw.Draw(canvas).text((4, 1), caption, fill="black")
        pictures.append(canvas)
        durations.append(round(1000 * seconds))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pictures[0].save(path, save_all=True, append_images=pictures[1:], duration=durations, loop=0)
    return path
