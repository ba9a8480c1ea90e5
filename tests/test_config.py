import dataclasses
import subprocess
import sys
import typing

import pytest

from cmc_jax import config as C
from cmc_jax import tasks


def test_paper_preset_has_every_hyperparameter_of_the_paper():
    c = C.paper()
    a, m = c.agent, c.cmc
    assert (a.tau, a.lambda_rec, a.lambda_critic, a.gamma) == (1e-3, 0.1, 1.0, 0.99)
    assert (a.lr_critic, a.lr_actor, a.batch_size) == (1e-3, 1e-4, 256)
    assert (a.updates_per_step, a.replay_capacity, a.latent_dim) == (15, 100_000, 32)
    assert (m.model_hidden, m.lr_model, m.model_updates_per_step) == (64, 1e-3, 10)
    assert (m.decay, m.sigma, m.window, m.horizon, m.plan_iters) == (0.1, 40, 20, 3, 10)
    assert (c.env.max_step_deg, c.env.episode_length) == (20.0, 50)
    assert (c.train.episodes, c.train.seeds) == (10_000, 5)
    # 7 conv layers over encoder + decoder (3 + 3 + the output conv), stride 1 as in the paper.
    assert len(a.conv_features) + len(a.decoder_features) + 1 == 7
    assert set(a.conv_strides) == {1}


def test_fast_and_ci_keep_the_method():
    for c in (C.fast(), C.ci()):
        assert C.algo_name(c) == "cacla+cmc" and c.cmc.enabled
        assert c.cmc.window < c.cmc.sigma and c.cmc.lp_init < 0
        assert c.agent.updates_per_step >= 1 and c.cmc.model_updates_per_step >= 1


@pytest.mark.parametrize(
    ("section", "field", "value", "match"),
    [
        ("cmc", "horizon", -1, "horizon H"),
        ("cmc", "horizon", 0, "horizon H"),
        ("cmc", "window", 40, "W < sigma"),
        ("cmc", "window", 41, "W < sigma"),
        ("cmc", "lp_init", 0.0, "lp_init"),
        ("cmc", "r_int_forget", 0.0, "r_int_forget"),
        ("cmc", "r_int_forget", 1.5, "r_int_forget"),
        ("cmc", "plan_unroll", 1, "plan_unroll"),  # an int is not a bool here
        ("cmc", "plan_unroll", "gpu", "plan_unroll"),
        ("env", "task", "push", "unknown task"),
        ("env", "reward", "shaped", "unknown reward"),
        ("env", "impl", "warp", "grasp's only"),  # paper() is reach
        ("env", "impl", "cuda", "unknown impl"),
        ("env", "warp_graph", "staged", "needs impl 'warp'"),
        ("env", "warp_graph", "jax", "unknown warp_graph"),
        ("env", "warp_phases", "unrolled", "needs impl 'warp'"),
        ("env", "warp_phases", "loop", "unknown warp_phases"),
        ("env", "physics_threads", 2, "needs impl 'mujoco'"),
        ("env", "physics_threads", 0, "physics_threads must be an int >= 1"),
        ("env", "physics_threads", True, "physics_threads must be an int >= 1"),
        ("env", "physics_threads", "many", "physics_threads must be an int >= 1 or auto"),
        ("env", "render_threads", 0, "render_threads"),
        ("env", "render_threads", 2.0, "render_threads"),
        ("agent", "actor", "sac", "unknown actor"),
        ("agent", "compute_dtype", "float16", "unknown compute_dtype"),
        ("agent", "replay_capacity", 10, "must hold one batch"),
        ("train", "episodes", 0, "episodes"),
        ("train", "seed_axis", "pmap", "unknown seed_axis"),
    ],
)
def test_invalid_values_raise_at_construction(section, field, value, match):
    with pytest.raises(C.ConfigError, match=match):
        C.replace(C.paper(), **{section: {field: value}})


def test_valid_edge_values_are_accepted():
    c = C.replace(C.paper(), cmc={"window": 39, "plan_iters": 0, "horizon": 1})
    assert (c.cmc.window, c.cmc.plan_iters, c.cmc.horizon) == (39, 0, 1)


def test_configs_are_frozen_and_replace_does_not_mutate():
    c = C.paper()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.agent.tau = 0.5  # type: ignore[misc]
    d = C.replace(c, agent={"tau": 0.5})
    assert c.agent.tau == 1e-3 and d.agent.tau == 0.5


def test_unknown_preset_and_section():
    with pytest.raises(C.ConfigError, match="unknown preset"):
        C.preset("huge")
    with pytest.raises(C.ConfigError, match="unknown config section"):
        C.replace(C.paper(), model={"x": 1})


def test_derived_values():
    assert C.image_shape(C.EnvConfig(task="reach")) == (84, 84)
    assert C.image_shape(C.EnvConfig(task="grasp")) == (32, 64)


def test_tasks_come_from_the_task_registry(monkeypatch):
    with pytest.raises(C.ConfigError) as e:
        C.EnvConfig(task="push")
    assert f"unknown task 'push'; choose one of {('reach', 'grasp')} or" in str(e.value)
    # A task is known to config, and its image shape read, once it is registered: nowhere else.
    monkeypatch.setitem(tasks._SPECS, "push", tasks.TaskSpec("push", "no.such:Env", (5, 7)))
    assert C.image_shape(C.EnvConfig(task="push")) == (5, 7)


def test_config_imports_without_mujoco():
    """Every module imports config (the CLI's help, plots, stats): it must not cost MuJoCo."""
    code = "import sys, cmc_jax.config; assert 'mujoco' not in sys.modules, 'mujoco imported'"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize(
    ("name", "actor", "enabled"),
    [
        ("ddpg", "ddpg", False),
        ("cacla", "cacla", False),
        ("ddpg+cmc", "ddpg", True),
        ("cacla+cmc", "cacla", True),
    ],
)
def test_a_shortcut_name_sets_the_actor_rule_and_the_cmc_switch_and_reads_back(
    name, actor, enabled
):
    for base in (C.paper(), C.with_algo(C.ci(), "ddpg")):
        c = C.with_algo(base, name)
        assert (c.agent.actor, c.cmc.enabled, C.algo_name(c)) == (actor, enabled, name)
        # Only those two fields move.
        assert c == C.replace(base, agent={"actor": actor}, cmc={"enabled": enabled})


def test_the_shortcut_names_are_every_pair_of_actor_rule_and_cmc_switch():
    assert C.ALGOS == ("ddpg", "cacla", "ddpg+cmc", "cacla+cmc")
    configs = [C.with_algo(C.paper(), n) for n in C.ALGOS]
    pairs = {(c.agent.actor, c.cmc.enabled) for c in configs}
    assert pairs == {(a, e) for a in C.ACTORS for e in (False, True)}


@pytest.mark.parametrize("name", ["sac", "cacla+CMC", "cmc", "ddpg+", ""])
def test_an_unknown_shortcut_name_names_the_choices(name):
    with pytest.raises(C.ConfigError, match=r"unknown algo .*; choose one of \('ddpg', 'cacla', "):
        C.with_algo(C.paper(), name)


@pytest.mark.parametrize(
    ("section", "field", "value"),
    [
        ("agent", "learn_every", "batch"),
        ("agent", "target_update", "never"),
        ("agent", "actor_activation", "gelu"),
        ("agent", "decoder_output", "softmax"),
        ("agent", "cacla_advantage", "gae"),
        ("agent", "cacla_mean", "median"),
        ("cmc", "plan_units", "radians"),
        ("cmc", "plan_loss", "huber"),
        ("cmc", "prediction_error", "cubed"),
        ("cmc", "r_int_scale", "tanh"),
        ("cmc", "model_heads", "relu"),
        ("cmc", "decay_clock", "wall"),
        ("agent", "actor", "td3"),
        ("agent", "decoder_upsample", "bilinear"),
        ("env", "obs", "depth"),
        ("env", "render_quality", "ultra"),
        ("train", "seed_axis", "pmap"),
    ],
)
def test_the_readings_choices_name_the_bad_value_and_the_options(section, field, value):
    with pytest.raises(C.ConfigError, match=f"unknown {field} '{value}'; choose one of"):
        C.replace(C.paper(), **{section: {field: value}})


def test_paper_and_authors_readings():
    p, a = C.paper(), C.authors()
    # The paper's text: planner in env units, targets once per step, r_int scale that forgets.
    assert (p.cmc.plan_units, p.agent.target_update, p.agent.learn_every) == (
        "env",
        "per_phase",
        "step",
    )
    assert C.plan_action_scale(p) == 20.0 and p.cmc.r_int_forget < 1.0
    # The authors' code: once per episode, 5 critic + 15 actor + 10 model steps, one minibatch.
    assert (a.agent.learn_every, a.agent.updates_per_step, a.agent.actor_updates) == (
        "episode",
        5,
        15,
    )
    assert a.cmc.model_updates_per_step == 10 and a.agent.reuse_minibatch
    assert a.agent.conv_features == (16, 8, 4) and a.agent.decoder_features == (4, 8, 16)
    assert (a.agent.critic_hidden, a.agent.actor_hidden, a.cmc.model_hidden) == (20, 20, 20)
    assert (a.cmc.plan_lr, a.cmc.plan_loss, a.cmc.plan_clip) == (0.01, "per_step", False)
    assert C.plan_action_scale(a) == 1.0 and a.agent.noise_std == 20.0
    assert (a.cmc.window, a.cmc.decay_clock) == (19, "global_step")
    # Where the sources disagree, the paper's text breaks the tie.
    assert (a.agent.tau, a.agent.lr_actor, a.agent.replay_capacity) == (1e-3, 1e-4, 100_000)
    # tiny() keeps every method choice and shrinks only sizes.
    t = C.tiny(a)
    assert (t.agent.learn_every, t.cmc.plan_loss, t.cmc.r_int_scale) == (
        "episode",
        "per_step",
        "window_max_error",
    )
    assert t.agent.batch_size == 8 and t.env.episode_length == 10


SECTIONS = {"env": C.EnvConfig, "agent": C.AgentConfig, "cmc": C.CMCConfig, "train": C.TrainConfig}
LITERAL_FIELDS = [
    (section, name, typing.get_args(hint))
    for section, cls in SECTIONS.items()
    for name, hint in typing.get_type_hints(cls).items()
    if typing.get_origin(hint) is typing.Literal
]


def test_the_choice_fields_are_literal_types():
    names = {f"{s}.{n}" for s, n, _ in LITERAL_FIELDS}
    for field in ("agent.actor", "agent.learn_every", "cmc.plan_units", "env.reward", "env.obs"):
        assert field in names, field
    assert C.REWARDS == ("dense", "sparse") and C.ACTORS == ("ddpg", "cacla")


@pytest.mark.parametrize(("section", "name", "options"), LITERAL_FIELDS)
def test_every_choice_field_checks_the_values_of_its_annotation(section, name, options):
    """The annotation is the one list of a field's choices: each of its values is accepted, any
    other is refused with a message that names them all."""
    assert C.choices(SECTIONS[section], name) == options
    warp = {"task": "grasp", "impl": "warp"}
    grasp_warp = {"impl": {"task": "grasp"}, "warp_graph": warp, "warp_phases": warp}
    base = C.replace(C.paper(), env=grasp_warp[name]) if name in grasp_warp else C.paper()
    for value in options:
        c = C.replace(base, **{section: {name: value}})
        assert getattr(getattr(c, section), name) == value
    with pytest.raises(C.ConfigError) as e:
        C.replace(C.paper(), **{section: {name: "no-such-choice"}})
    assert str(e.value) == f"unknown {name} 'no-such-choice'; choose one of {options}"
