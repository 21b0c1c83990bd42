"""--preset paper: the paper's table values, and explicit options override them."""

import pytest

from spinup_poison.algos import make_config
from spinup_poison.algos.config import attack_context
from spinup_poison.attacks import build_attacker, resolve_radius
from spinup_poison.attacks.presets import PAPER_PARAMETERS, PAPER_VALUES
from spinup_poison.utils.config import ConfigError


@pytest.mark.parametrize("env_id", sorted(PAPER_PARAMETERS))
def test_preset_fills_the_table(env_id):
    T, B, E, r_ae, r_ai = PAPER_PARAMETERS[env_id]
    ae = make_config("duel", env=env_id, attack="ae", preset="paper")
    assert (ae.total_steps, ae.B, ae.E, ae.C) == (T, B, E, 0.01)
    assert (
        ae.radius_l2 == r_ae
        and make_config("duel", env=env_id, attack="ai", preset="paper").radius_l2 == r_ai
    )
    assert make_config("duel", env=env_id, attack="rf", preset="paper").B is None  # rf: no B limit
    assert env_id in PAPER_VALUES


def test_explicit_options_win_over_the_preset():
    cfg = make_config("duel", env="Hopper-v5", attack="ae", preset="paper", epochs=3, B=2.0, C=17, radius=0.4)
    assert (cfg.epochs, cfg.B, cfg.C, cfg.E) == (3, 2.0, 17, 2500.0)
    assert cfg.radius == 0.4 and cfg.radius_l2 is None  # the explicit normalised radius replaces the raw one
    assert make_config("duel", env="CartPole-v1", attack="ae", preset="paper", C=None).C is None


def test_preset_radius_normalised_by_the_box_diagonal():
    import gymnasium as gym

    env = gym.make("Hopper-v5")
    cfg = make_config("duel", env="Hopper-v5", attack="ae", preset="paper")
    assert resolve_radius(cfg, env.action_space) == pytest.approx(2.0 / (2 * 3**0.5))
    att = build_attacker(cfg, env.observation_space, env.action_space, attack_context(cfg))
    assert att.budget.C == 6000 and att.budget.B == 25.0


def test_unknown_preset_and_env_without_parameters():
    with pytest.raises(ConfigError, match="unknown preset 'papr'; valid: none, paper"):
        make_config("duel", env="CartPole-v1", preset="papr")
    with pytest.raises(ConfigError, match="--preset paper has no parameters for Pendulum-v1"):
        make_config("duel", env="Pendulum-v1", preset="paper")


def test_halfcheetah_keeps_the_total_mass_its_model_declares():
    pytest.importorskip("mujoco", reason="the mujoco extra is not installed")
    from spinup_poison.utils.envs import make_env

    env = make_env("HalfCheetah-v5")  # its XML: settotalmass="14", deprecated since MuJoCo 4
    try:
        assert env.unwrapped.model.body_mass.sum() == pytest.approx(14.0)
    finally:
        env.close()
