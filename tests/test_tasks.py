import importlib.util
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from cmc_jax import config as C  # noqa: E402
from cmc_jax import envs, tasks, train  # noqa: E402
from cmc_jax.envs import base  # noqa: E402

SHARED = (
    "reward",
    "pixels",
    "episode_length",
    "max_step_deg",
    "render_quality",
    "render_threads",
    "renderer",
)


def test_the_registry_lists_exactly_the_papers_tasks():
    assert tasks.names() == ("reach", "grasp")
    assert [tasks.spec(n).name for n in tasks.names()] == ["reach", "grasp"]


def test_unknown_and_twice_registered_tasks_are_refused():
    with pytest.raises(ValueError, match=r"unknown task 'push'; registered: \('reach', 'grasp'\)"):
        tasks.spec("push")
    with pytest.raises(ValueError, match="task 'reach' is registered twice"):
        tasks.register(tasks.TaskSpec("reach", "cmc_jax.envs.reach:ReachEnv", (84, 84)))


@pytest.mark.parametrize("name", tasks.names())
def test_each_entry_loads_its_env_class(name):
    cls = tasks.spec(name).load()
    assert isinstance(cls, type) and issubclass(cls, base.Env)


@pytest.mark.parametrize("name", tasks.names())
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"reward": "shaped"}, r"unknown reward 'shaped'; choose one of \('dense', 'sparse'\)"),
        ({"episode_length": 0}, "episode_length must be >= 1, got 0"),
        ({"max_step_deg": 0.0}, "max_step_deg must be > 0, got 0.0"),
    ],
)
def test_every_task_checks_the_shared_arguments_alike(name, kw, match):
    with pytest.raises(ValueError, match=match):
        envs.make(name, pixels=False, **kw)


def test_each_task_declares_the_keywords_of_its_constructor():
    assert envs.declared("reach") == (*SHARED, "home_pose", "image_height", "image_width")
    assert envs.declared("grasp") == (
        *SHARED,
        "substeps",
        "solver_iterations",
        "ls_iterations",
        "impl",
        "worlds",
        "warp_graph",
        "timestep",
        "warp_phases",
        "physics_threads",
    )


def test_an_undeclared_override_is_refused_naming_the_task_and_its_overrides():
    with pytest.raises(TypeError) as e:
        envs.make("grasp", pixels=False, image_height=32)
    assert str(e.value) == (
        f"task 'grasp' takes no override 'image_height'; it declares {envs.declared('grasp')}"
    )


class EpisodeOnlyEnv:
    """A task whose constructor declares T alone: no reward, max step, pixels or renderer."""

    def __init__(self, episode_length: int = 50) -> None:
        self.episode_length = episode_length


def test_the_trainer_passes_a_task_only_the_config_values_it_declares(monkeypatch):
    spec = tasks.TaskSpec("episode_only", f"{__name__}:EpisodeOnlyEnv", (8, 8))
    monkeypatch.setitem(tasks._SPECS, spec.name, spec)
    cfg = C.replace(C.ci(), env={"task": spec.name, "episode_length": 7})
    env = train.make_env(cfg)
    assert isinstance(env, EpisodeOnlyEnv) and env.episode_length == 7


def test_render_threads_and_the_renderer_reach_the_task():
    # The config's render_threads go through make_env to the task's Renderer (a pure speed knob:
    # test_render.py checks the frames do not depend on it).
    for task in tasks.names():
        cfg = C.replace(C.ci(), env={"task": task, "render_threads": 3})
        assert train.make_env(cfg).renderer.threads == 3
        if importlib.util.find_spec("warp"):  # and the renderer: Warp's (the ecosystem extra)
            cfg = C.replace(C.ci(), env={"task": task, "renderer": "warp"})
            assert type(train.make_env(cfg).renderer).__name__ == "WarpRenderer"
    assert train.make_env(C.ci()).renderer.threads == 1
