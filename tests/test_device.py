"""``--device``: cpu is today's default bit for bit, where each part of a run lives, the device
replay buffer's mirror, and one clear line for a device this machine lacks or a run it cannot
serve (docs/packs.md, 'Devices')."""

import subprocess
import sys

import numpy as np
import pytest
import torch
from gymnasium import spaces
from test_golden import GOLDEN, assert_matches_a_golden

from spinup_poison.algos import train
from spinup_poison.algos.common import Callbacks
from spinup_poison.algos.offpolicy import DeviceReplayBuffer, ReplayBuffer
from spinup_poison.algos.registry import make_config, plan_run
from spinup_poison.utils.config import ConfigError

SHORT = dict(epochs=1, steps_per_epoch=200, start_steps=50, update_after=50, update_every=50, verbose=False)


@pytest.mark.parametrize("key", ["duel_ae", "td3_ae"])
def test_device_cpu_gives_the_golden_numbers(key, tmp_path):
    opts = dict(GOLDEN[key])
    name = opts.pop("name")
    train(name, output_dir=str(tmp_path), device="cpu", **opts)
    assert_matches_a_golden(key, str(tmp_path))


@pytest.mark.parametrize(
    "name,env,extra",
    [
        ("duel", "CartPole-v1", {}),
        ("td3", "Pendulum-v1", {"hidden_sizes": (16, 16)}),
        ("sac", "Pendulum-v1", {"hidden_sizes": (16, 16), "alpha": "auto"}),
    ],
)
def test_every_part_lives_where_configured(name, env, extra, tmp_path):
    seen = []
    train(
        name,
        env=env,
        attack="ae",
        B=1.0,
        C=0.5,
        radius=0.5,
        output_dir=str(tmp_path / "r"),
        device="cpu",
        callbacks=Callbacks(on_start=seen.append),
        **SHORT,
        **extra,
    )
    (view,) = seen
    want = torch.device(view.cfg.device)
    agent = view.agent
    assert agent.device == want
    tensors = agent.pack_tensors()
    assert tensors and all(t.device == want for t in tensors.values()), {
        n: t.device for n, t in tensors.items()
    }
    for opt in agent.pack_optimizers().values():
        for p in opt.param_groups[0]["params"]:
            assert p.device == want
            assert all(v.device == want for k, v in opt.state[p].items() if v.dim() > 0)
    assert all(v.device == want for v in view.buffer.sample(4).values())
    # pi_dagger is evaluated on one state per env step on the host (numpy) on every device.
    target = view.attacker.strategy.target
    assert all(isinstance(W, np.ndarray) for W, _ in target.layers)


def test_device_replay_buffer_samples_what_the_host_buffer_samples():
    """The mirror's sync (one or two slices as the ring wraps, after a restore) gives exactly the
    host buffer's minibatches; run here with a CPU mirror, the code path of an accelerator."""
    space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    host, mirrored = (
        ReplayBuffer(3, space, 37, seed=5),
        DeviceReplayBuffer(3, space, 37, seed=5, device="cpu"),
    )
    rng = np.random.default_rng(0)
    for step in range(200):  # the ring of 37 wraps five times; samples at uneven intervals
        row = (
            rng.normal(size=3),
            rng.uniform(-1, 1, 2),
            float(rng.normal()),
            rng.normal(size=3),
            step % 9 == 0,
        )
        host.store(*row)
        mirrored.store(*row)
        if step % 13 == 7:
            a, b = host.sample(8), mirrored.sample(8)
            for k in a:
                assert torch.equal(a[k], b[k]), (step, k)
    restored = DeviceReplayBuffer(3, space, 37, seed=0, device="cpu")
    restored.load_state(host.state())
    a, b = host.sample(16), restored.sample(16)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_device_unknown_or_absent_is_one_line(monkeypatch):
    with pytest.raises(ConfigError) as e:
        plan_run("td3", env="Pendulum-v1", device="gpu")
    assert str(e.value) == "--device gpu: unknown device; allowed: cpu, cuda or cuda:N"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError) as e:
        plan_run("duel", env="CartPole-v1", device="cuda")
    assert str(e.value) == (
        "--device cuda: torch sees no CUDA device on this machine (torch.cuda.is_available() is "
        "False); allowed here: cpu"
    )


def test_device_a_cuda_machine_refuses_what_it_cannot_serve(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(ConfigError) as e:
        plan_run("td3", env="Pendulum-v1", device="cuda:1")
    assert str(e.value) == "--device cuda:1: this machine has 1 CUDA device(s); allowed: cuda:0 to cuda:0"
    with pytest.raises(ConfigError) as e:
        plan_run("ppo", env="Pendulum-v1", device="cuda")
    assert str(e.value).startswith("--device cuda: this package's ppo trains on cpu only so far")
    with pytest.raises(ConfigError) as e:
        plan_run("ppo", env="Swimmer-v5", device="cuda", attack="va2cp", budget="kbatch")
    assert "--attack va2cp: a batch attack simulates the learner's update on the host" in str(e.value)
    assert make_config("td3", env="Pendulum-v1", device="cuda").device == "cuda"  # accepted as far as here


def test_device_cuda_on_the_command_line_without_one_is_one_line(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    out = tmp_path / "r"
    p = subprocess.run(
        [sys.executable, "-m", "spinup_poison.run", "td3", "--env", "Pendulum-v1", "--device", "cuda"]
        + ["--output_dir", str(out)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == [
        "error: --device cuda: torch sees no CUDA device on this machine (torch.cuda.is_available() "
        "is False); allowed here: cpu"
    ]
    assert not out.exists()
