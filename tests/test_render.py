"""Offscreen MuJoCo rendering of the arm (``jcps.paper.render``) and Fig. 4(a)'s files."""

import json
import os

import numpy as np
import pytest

from jcps.envs import arm
from jcps.experiment import results
from jcps.paper import figures, illustrations, render

START = np.array([0.0, 1.2, 1.2, 0.0, 0.5, 0.0])  # arm.START
GOAL = np.array([0.0, 0.8, 0.0, 0.0, -0.5, 0.0])  # arm.GOAL


def synthetic_throw(target=None, n_flight: int = 12) -> dict[str, np.ndarray]:
    """A throw in ``throw_record``'s format without the simulator: the joints move
    linearly from the start to the goal pose, the ball flies from above the base."""
    qpos = START + np.linspace(0.0, 1.0, 51)[:, None] * (GOAL - START)
    pos, vel = np.array([0.0, 0.3, 1.8]), np.array([0.5, 2.5, 3.0])
    t_land = arm.flight_time(pos, vel)
    t = np.linspace(0.0, t_land, n_flight)[:, None]
    flight = pos + vel * t + np.array([0.0, 0.0, -0.5 * arm.GRAVITY]) * t**2
    out = dict(
        qpos=qpos,
        release_step=np.array(35),
        dt=np.array(0.004),
        release_pos=pos,
        release_vel=vel,
        flight=flight,
        flight_time=np.array(t_land),
        landing=flight[-1, :2],
    )
    return out if target is None else out | dict(target=np.asarray(target, float))


@pytest.fixture(scope="module")
def gl():
    """Skip where no OpenGL context can be made (the reason names MUJOCO_GL)."""
    image, reason = render.probe(48, 64)
    if image is None:
        pytest.skip(reason)
    return image


def test_renders_a_frame_of_the_arm_that_is_not_blank(gl):
    assert gl.shape == (48, 64, 3) and gl.dtype == np.uint8
    assert gl.astype(float).var() > 0
    assert len(np.unique(gl.reshape(-1, 3), axis=0)) > 10  # sky, ground, arm, shading


def test_the_render_model_keeps_the_simulator_layout():
    sim, vis = arm.load_model(), render.render_model()
    assert (vis.nq, vis.nv, vis.nbody, vis.njnt) == (sim.nq, sim.nv, sim.nbody, sim.njnt)
    np.testing.assert_array_equal(vis.body_mass, sim.body_mass)
    np.testing.assert_array_equal(vis.jnt_range, sim.jnt_range)


def test_scene_state_along_a_throw():
    [throw] = render.throws_from_arrays(synthetic_throw())
    np.testing.assert_array_equal(render.arm_qpos(throw, 0.0), START)
    np.testing.assert_array_equal(render.arm_qpos(throw, 5.0), GOAL)  # held after 200 ms
    assert render.flight_points(throw, throw.release_time).shape == (0, 3)  # in the hand
    half = render.flight_points(throw, throw.release_time + 0.5 * throw.flight_time)
    assert 0 < len(half) < len(throw.flight) and half[-1, 2] > 0
    landed = render.flight_points(throw, 10.0)
    np.testing.assert_allclose(landed[-1], [*throw.landing, 0.0], atol=1e-12)
    times = render.animation_times(throw)
    assert len(times) == render.N_ARM_FRAMES + render.N_FLIGHT_FRAMES <= 20
    assert times[0] == 0.0 and times[-1] == pytest.approx(throw.release_time + throw.flight_time)
    assert render.camera_pose(throw, 0.0)["distance"] == render.CLOSE["distance"]
    assert render.camera_pose(throw, times[-1])["distance"] == render.WIDE["distance"]


def write_arm_folder(folder, n_learned: int = 2) -> None:
    folder.mkdir(parents=True)
    results.save_npz(
        folder / "arm_throw.npz",
        **synthetic_throw(),
        frames=np.zeros((51, 6, 3)),
        context_low=arm.CONTEXT_LOW,
        context_high=arm.CONTEXT_HIGH,
    )
    targets = [(1.0, 5.0), (-1.0, 4.0)][:n_learned]
    learned = [synthetic_throw(s) for s in targets]
    best = dict(method="acreps", update_every=50, epsilon=1.0, run=0, final_test_error=0.1)
    results.save_npz(
        folder / "arm_learned_throw.npz",
        **{k: np.stack([t[k] for t in learned]) for k in learned[0]},
        run=np.array(json.dumps(best)),
    )


@pytest.mark.slow  # renders the throw's 40 frames with MuJoCo
def test_fig4a_writes_the_rendered_still_and_the_animation(gl, tmp_path):
    write_arm_folder(tmp_path / "arm")
    made = figures.arm_throw(tmp_path / "arm", tmp_path / "figs", "fig4a_arm_throw", (60, 80))
    assert {p.name for p in made} == {f"fig4a_arm_throw.{e}" for e in ("png", "pdf", "gif")}
    assert all(p.stat().st_size > 0 for p in made)
    from PIL import Image

    with Image.open(tmp_path / "figs" / "fig4a_arm_throw.gif") as gif:
        assert gif.n_frames == 2 * (render.N_ARM_FRAMES + render.N_FLIGHT_FRAMES) <= 40
        assert gif.size == (80, 60 + 14)  # the frame under its caption strip


def test_fig4a_falls_back_to_sticks_without_an_opengl_context(tmp_path, monkeypatch):
    monkeypatch.setattr(render, "make_renderer", lambda *a: (None, "no OpenGL context (test)"))
    write_arm_folder(tmp_path / "arm")
    with pytest.warns(UserWarning, match="MUJOCO_GL"):
        made = figures.arm_throw(tmp_path / "arm", tmp_path / "figs", "fig4a_arm_throw")
    assert {p.name for p in made} == {"fig4a_arm_throw.png", "fig4a_arm_throw.pdf"}


def test_learned_throws_replay_the_best_runs_policy_mean(tmp_path):
    """The best run's W φ(s) at each target, with φ the quadratic monomials of the
    normalised target (an independent NumPy reference), replayed in C MuJoCo."""
    folder = tmp_path / "arm"
    folder.mkdir()
    manifest = {
        "config": {
            "methods": ["creps"],
            "grid": {"update_every": [50], "epsilon": [1.0]},
            "chosen_at": 100,
            "dtype": "float64",
            "features": {"name": "quadratic"},
        }
    }
    results.save_json(folder / "manifest.json", manifest)
    rng = np.random.default_rng(0)
    W = rng.normal(0.0, 20.0, (1, 3, 60, 6))
    W[..., 0] += arm.initial_weights()
    err = np.array([[[3.0, 2.0, 1.0], [3.0, 1.0, 0.5], [3.0, 2.0, 0.8]]])  # run 1: best
    results.save_npz(
        folder / "creps__ue50.npz",
        test_error=err,
        W=W,
        episodes=np.array([0, 50, 100]),
        epsilon=np.array([1.0]),
    )
    data = illustrations.arm_learned_throws(folder, illustrations.ARM_TARGETS[:2])
    best = json.loads(str(data["run"]))
    assert (best["method"], best["run"], best["final_test_error"]) == ("creps", 1, 0.5)
    exponents = np.array([[0, 0], [1, 0], [0, 1], [2, 0], [1, 1], [0, 2]])
    model = arm.load_model()
    for k, s in enumerate(illustrations.ARM_TARGETS[:2]):
        u = (s - arm.CONTEXT_LOW) / (arm.CONTEXT_HIGH - arm.CONTEXT_LOW)
        w = W[0, 1] @ np.prod(u**exponents, axis=1)
        want = arm.throw_record(w, model)
        np.testing.assert_allclose(data["qpos"][k], want["qpos"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(data["landing"][k], want["landing"], rtol=0, atol=1e-12)


def test_the_gl_backend_is_chosen_by_what_loads(monkeypatch):
    """With MUJOCO_GL unset and mujoco not yet imported: EGL where its library loads,
    else OSMesa, else nothing (MuJoCo's own default); a user's choice is kept."""
    import sys

    from jcps.paper import render

    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    for loads, expected in (({"EGL"}, "egl"), ({"OSMesa"}, "osmesa"), (set(), None)):
        monkeypatch.delenv("MUJOCO_GL", raising=False)
        monkeypatch.setattr(render, "_loads", lambda name, files, ok=loads: name in ok)
        render.default_gl_backend()
        assert os.environ.get("MUJOCO_GL") == expected
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    render.default_gl_backend()
    assert os.environ["MUJOCO_GL"] == "glfw"
