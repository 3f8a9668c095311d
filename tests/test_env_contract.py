"""A user's environment (``env = "module:function"``) is checked against the ``Env``
contract before anything compiles, with an error that names what is wrong."""

import sys

import jax.numpy as jnp
import numpy as np
import pytest

from jcps import envs
from jcps.envs.base import Env


def make_env(reward_fn=None, **changes) -> Env:
    fields = dict(
        name="mine",
        context_low=np.array([0.0, -1.0]),
        context_high=np.array([1.0, 1.0]),
        action_low=np.full(3, -2.0),
        action_high=np.full(3, 2.0),
        initial_mean=np.zeros(3),
        test_contexts=np.array([[0.5, 0.0], [0.2, 0.3]]),
        test_optimum=np.zeros(2),
        reward_fn=reward_fn or (lambda s, a: -jnp.sum((a - jnp.sin(s[0])) ** 2)),
    )
    return Env(**(fields | changes))


def test_a_valid_environment_passes():
    env = make_env()
    assert envs.check_env("mine:make", env) is env


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (dict(initial_mean=np.zeros(2)), r"initial_mean has shape \(2,\), the action box \(3,\)"),
        (dict(test_optimum=np.zeros(3)), r"test_optimum must have one value per test context"),
        (dict(test_contexts=np.zeros((2, 3))), r"test_contexts must be \[T, 2\]"),
        (dict(action_low=np.full(3, 3.0)), r"action_low must lie below action_high"),
        (dict(reward_fn=1.0), r"reward_fn is not callable"),
    ],
)
def test_a_broken_field_is_named(changes, message):
    with pytest.raises(ValueError, match=message):
        envs.check_env("mine:make", make_env(**changes))


@pytest.mark.parametrize(
    ("reward_fn", "message"),
    [
        (lambda s, a: -((a - s[0]) ** 2), r"must return one float \(a scalar\), got float64\[3\]"),
        (lambda s, a: -jnp.sum(a**2, keepdims=True), r"got float64\[1\]"),
        (lambda s, a: jnp.sum(a > 0), r"got int\d+\[\]"),
        # NumPy on a tracer: not a JAX function
        (lambda s, a: -float(np.sum(np.asarray(a) ** 2)), r"must be a JAX function .*raised"),
        (lambda s: -jnp.sum(s**2), r"must be a JAX function of one context \[2\] and one"),
    ],
)
def test_a_reward_that_is_not_one_float_is_refused(reward_fn, message):
    with pytest.raises(ValueError, match=message):
        envs.check_env("mine:make", make_env(reward_fn))


def test_make_checks_a_users_factory(tmp_path, monkeypatch):
    (tmp_path / "my_broken_tasks.py").write_text(
        "import jax.numpy as jnp\n"
        "from tests.test_env_contract import make_env\n"
        "def vector(scale=1.0):\n"
        "    return make_env(lambda s, a: -scale * (a - s[0]) ** 2)\n"
        "def good(scale=1.0):\n"
        "    return make_env(lambda s, a: -scale * jnp.sum((a - s[0]) ** 2))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        with pytest.raises(ValueError, match=r"'my_broken_tasks:vector'.*got float64\[3\]"):
            envs.make("my_broken_tasks:vector", scale=2.0)
        assert envs.make("my_broken_tasks:good", scale=2.0).n_action_dims == 3
    finally:
        sys.modules.pop("my_broken_tasks", None)


def test_the_digest_follows_the_tasks_code_and_data(tmp_path, monkeypatch):
    """``--resume`` compares configuration hashes: a user's environment adds its digest,
    which changes with the reward's code, the constants it closes over and the arrays."""
    source = (
        "import jax.numpy as jnp\n"
        "import numpy as np\n"
        "from tests.test_env_contract import make_env\n"
        "TARGET = np.array([0.1, 0.2, 0.3])\n"
        "def make(scale=1.0):\n"
        "    return make_env(lambda s, a: -scale * jnp.sum((a - s[0] - TARGET) ** 2))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    digests = []
    for edit in ("", "TARGET = np.array([0.1, 0.2, 0.4])\n", "-scale *|-2 * scale *"):
        text = source
        if "|" in edit:
            text = text.replace(*edit.split("|"))
        else:
            text += edit
        (tmp_path / "my_digest_task.py").write_text(text)
        sys.modules.pop("my_digest_task", None)
        digests.append(envs.digest("my_digest_task:make"))
    sys.modules.pop("my_digest_task", None)
    (tmp_path / "my_digest_task.py").write_text(source)
    assert envs.digest("my_digest_task:make") == digests[0]  # deterministic
    assert envs.digest("my_digest_task:make", scale=2.0) == envs.digest(
        "my_digest_task:make", scale=2.0
    )
    assert len(set(digests)) == 3
    sys.modules.pop("my_digest_task", None)


def test_a_misspelt_module_beside_its_package_is_named(tmp_path, monkeypatch):
    from jcps.experiment import config

    (tmp_path / "my_pkg_tasks").mkdir()
    (tmp_path / "my_pkg_tasks" / "__init__.py").write_text("")
    (tmp_path / "my_pkg_tasks" / "task.py").write_text(
        "from tests.test_env_contract import make_env\ndef make():\n    return make_env()\n"
    )
    toml = tmp_path / "mine.toml"
    text = '[experiment]\nname = "mine"\nenv = "my_pkg_tasks.tsk:make"\nn_runs = 1\n'
    rest = 'n_episodes = 100\nmethods = ["creps"]\n[features]\nname = "quadratic"\n'
    toml.write_text(text + rest + "[grid]\nupdate_every = [50]\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    try:
        with pytest.raises(config.ConfigError, match=r"No module named 'my_pkg_tasks.tsk'"):
            config.load(toml)
    finally:
        for name in ("my_pkg_tasks", "my_pkg_tasks.task"):
            sys.modules.pop(name, None)
