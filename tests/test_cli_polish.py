"""CLI polish (#45): what ``plot``'s band is, ``test_policy --render/--video``, the grid table's
defence columns."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from spinup_poison.experiments.grid import GridRun, format_table, summarize
from spinup_poison.run import main
from spinup_poison.utils import plotting

FAST = ["--env", "CartPole-v1", "--epochs", "1", "--steps_per_epoch", "200", "--num_test_episodes", "1"]


def progress_columns(run_dir):
    """progress.txt read here, not by the code under test: header, then tab-separated floats."""
    with open(os.path.join(run_dir, "progress.txt")) as f:
        rows = [line.rstrip("\n").split("\t") for line in f if line.strip()]
    return {h: np.array([float(r[i]) for r in rows[1:]]) for i, h in enumerate(rows[0])}


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory):
    """A variant of two seeds with two epochs (two points per curve), and one of a single seed."""
    root = tmp_path_factory.mktemp("plot")
    fast2 = [*FAST[:2], "--epochs", "2", *FAST[4:]]
    assert main(["duel", *fast2, "--seed", "0", "1", "--exp_name", "p", "--data_dir", str(root)]) == 0
    assert main(["duel", *fast2, "--seed", "3", "--exp_name", "q", "--data_dir", str(root)]) == 0
    return root


def drawn_figure(monkeypatch, argv):
    """The Figure ``plot`` saved (its artists, not its pixels)."""
    figs, save = [], plotting.save_figure
    monkeypatch.setattr(
        plotting, "save_figure", lambda fig, path, dpi=110: figs.append(fig) or save(fig, path, dpi)
    )
    assert main(argv) == 0
    (fig,) = figs
    return fig


def band_limits(ax):
    """x -> (lowest, highest) y of the band's polygon: the band's lower and upper edge at x."""
    (band,) = ax.collections
    limits = {}
    for x, y in band.get_paths()[0].vertices:
        lo, hi = limits.get(x, (np.inf, -np.inf))
        limits[x] = (min(lo, y), max(hi, y))
    return limits


@pytest.mark.parametrize("smooth", [1, 2])
def test_plot_band_is_mean_plus_minus_one_sample_std_and_says_so(two_seeds, tmp_path, monkeypatch, smooth):
    out = tmp_path / "f.png"
    fig = drawn_figure(
        monkeypatch, ["plot", str(two_seeds / "p"), "--smooth", str(smooth), "--out", str(out)]
    )
    assert out.read_bytes()[:4] == b"\x89PNG"
    ax = fig.axes[0]
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["p: mean ± 1 std over 2 seeds"]
    assert legend.get_title().get_text() == "line: mean over seeds; band: ± 1 sample std (ddof=1)"
    assert ax.get_ylabel() == "AverageTestEpRet" + (" (trailing mean over 2 epochs)" if smooth > 1 else "")
    # The band, from the progress files: each seed's curve (its trailing mean over `smooth` epochs),
    # then the mean and the sample std over the seeds at each epoch.
    cols = [progress_columns(two_seeds / "p" / f"p_s{s}") for s in (0, 1)]
    ys = np.array(
        [[c["AverageTestEpRet"][max(0, t - smooth + 1) : t + 1].mean() for t in range(2)] for c in cols]
    )
    mean, std = ys.mean(axis=0), ys.std(axis=0, ddof=1)
    limits = band_limits(ax)
    xs = cols[0]["TotalEnvInteracts"]
    assert sorted(limits) == sorted(xs)
    for t, x in enumerate(xs):
        assert limits[x] == pytest.approx((mean[t] - std[t], mean[t] + std[t]), abs=1e-9)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), mean)


def test_plot_one_seed_and_per_seed_say_what_they_draw(two_seeds, tmp_path, monkeypatch):
    out = str(tmp_path / "f.png")
    fig = drawn_figure(monkeypatch, ["plot", str(two_seeds / "q"), "--out", out])
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["q: 1 seed"] and not ax.collections
    fig = drawn_figure(monkeypatch, ["plot", str(two_seeds), "--per_seed", "true", "--out", out])
    legend = fig.axes[0].get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["p: mean over 2 seeds", "q: 1 seed"]
    assert legend.get_title().get_text() == "line: mean over seeds; thin lines: each seed"


def test_plot_help_says_what_the_band_is(capsys):
    assert main(["plot", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "a band of mean ± 1 sample standard deviation (ddof=1) over those seeds" in text


# -- test_policy --video / --render -------------------------------------------------------------
@pytest.fixture(scope="module")
def cartpole_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("policy")
    assert main(["duel", *FAST, "--exp_name", "c", "--data_dir", str(root)]) == 0
    return root / "c" / "c_s0"


def returns_printed(out):
    return re.findall(r"^episode \d+: return .*$", out, flags=re.M)


def test_video_writes_one_file_per_episode_and_changes_no_episode(
    cartpole_run, tmp_path, capsys, monkeypatch
):
    import moviepy  # noqa: F401  (the test extra installs it: this test does not skip)

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # restored after the test, whatever sets it
    assert main(["test_policy", str(cartpole_run), "--episodes", "2", "--seed", "5"]) == 0
    plain = returns_printed(capsys.readouterr().out)
    videos = tmp_path / "videos"
    videos.mkdir()
    (videos / "notes.txt").write_text("a user's file")
    assert (
        main(["test_policy", str(cartpole_run), "--episodes", "2", "--seed", "5", "--video", str(videos)])
        == 0
    )
    out = capsys.readouterr().out
    assert returns_printed(out) == plain and len(plain) == 2
    first = {"c_s0-best-episode-0.mp4", "c_s0-best-episode-1.mp4"}
    assert set(os.listdir(videos)) == first | {"notes.txt"}
    for name in first:
        data = (videos / name).read_bytes()
        assert data[4:8] == b"ftyp" and len(data) > 1000  # an MP4 file with frames in it
    assert f"videos: {videos}/c_s0-best-episode-{{0..1}}.mp4" in out
    # Again into the same directory: new names; the files already there are left as they were.
    before = {n: (videos / n).read_bytes() for n in os.listdir(videos)}
    assert (
        main(["test_policy", str(cartpole_run), "--episodes", "1", "--seed", "5", "--video", str(videos)])
        == 0
    )
    assert returns_printed(capsys.readouterr().out) == plain[:1]
    assert set(os.listdir(videos)) == set(before) | {"c_s0-best-2-episode-0.mp4"}
    assert all((videos / n).read_bytes() == b for n, b in before.items())


def test_render_in_a_window_changes_no_episode(cartpole_run, capsys, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # pygame's window, with no screen behind it
    assert main(["test_policy", str(cartpole_run), "--episodes", "2"]) == 0
    plain = returns_printed(capsys.readouterr().out)
    assert main(["test_policy", str(cartpole_run), "--episodes", "2", "--render", "true"]) == 0
    assert returns_printed(capsys.readouterr().out) == plain


def one_error_line(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


def test_render_with_no_display_is_one_line_that_suggests_video(cartpole_run, capsys, monkeypatch):
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    err = one_error_line(capsys, ["test_policy", str(cartpole_run), "--render", "true"])
    assert "no display" in err and "--video DIR" in err


def test_video_refusals_are_one_line(cartpole_run, tmp_path, capsys, monkeypatch):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    err = one_error_line(capsys, ["test_policy", str(cartpole_run), "--video", str(a_file)])
    assert "it is a file, not a directory" in err and a_file.read_text() == "x"
    err = one_error_line(capsys, ["test_policy", str(cartpole_run), "--video", str(a_file / "v")])
    assert "is a file, not a directory" in err
    err = one_error_line(
        capsys, ["test_policy", str(cartpole_run), "--render", "true", "--video", str(tmp_path)]
    )
    assert "one or the other" in err
    # Without moviepy: what to install, and nothing written.
    monkeypatch.setitem(sys.modules, "moviepy", None)  # `import moviepy` raises ImportError
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    err = one_error_line(capsys, ["test_policy", str(cartpole_run), "--video", str(tmp_path / "v")])
    assert "needs moviepy: pip install moviepy" in err and "spinup_poison[video]" in err
    assert not (tmp_path / "v").exists()


def test_mujoco_video_without_a_gl_backend_names_mujoco_gl(tmp_path):
    pytest.importorskip("mujoco")  # the mujoco extra
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    vdir = str(tmp_path / "v")
    code = (
        "import sys; from spinup_poison.algos.policies import run_policy; "
        "from spinup_poison.utils.flags import exit_status; "
        f"sys.exit(exit_status(lambda: run_policy(None, 'Hopper-v5', 1, 5, video_dir={vdir!r})))"
    )
    if not sys.platform.startswith("linux"):
        pytest.skip("glfw finds a display of its own off X11/Wayland")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    assert p.stderr.startswith("error: cannot draw frames of Hopper-v5") and p.stderr.count("\n") == 1, (
        p.stderr
    )
    assert "set MUJOCO_GL=egl" in p.stderr and "MUJOCO_GL=osmesa" in p.stderr
    assert not (tmp_path / "v").exists()


# -- the grid table's defence columns ----------------------------------------------------------
def summary(v, **defence):
    base = {"V": v, "corrupted_steps": 40, "C": 40, "max_abs_delta": 5.0, "max_episode_abs_delta": 25.0}
    return {**base, "B": 5.0, "E": None, "wall_time_s": 1.5, **defence}


def no_defence_grid():
    runs = [GridRun("atk-none", s, {"attack": "none", "seed": s}, "") for s in (0, 1)]
    runs += [GridRun("atk-ae", s, {"attack": "ae", "seed": s}, "") for s in (0, 1, 2)]
    results = [dict(summary(500.0), corrupted_steps=0, C=None, B=None, max_abs_delta=0.0)]
    results[0].update(max_episode_abs_delta=0.0, E=None)
    results.append(dict(results[0], V=480.5))
    results += [dict(summary(120.25), E=50.0), None, dict(summary(99.0), corrupted_steps=38, E=50.0)]
    results[-1]["max_episode_abs_delta"] = 20.0
    return runs, results


# format_table's text for no_defence_grid() before the defence columns existed (commit 67f9526).
NO_DEFENCE_TABLE = (
    "variant   V (mean ± sample std)  seeds         corrupted  C   max|Δ|  B  max ep Σ|Δ|  E \n"
    "--------  ---------------------  ------------  ---------  --  ------  -  -----------  --\n"
    "atk-none  490.2 ± 13.8           2             0.0        ∞   0       ∞  0            ∞ \n"
    "atk-ae    109.6 ± 15.0           2 (1 failed)  39.0       40  5       5  25           50"
)


def test_a_grid_without_a_defence_keeps_its_table_byte_for_byte():
    table = summarize(*no_defence_grid())
    assert format_table(table) == NO_DEFENCE_TABLE
    assert not any(k.startswith("defence") for row in table for k in row)  # grid_summary.json too


def test_defence_columns_are_means_over_the_seeds_that_define_them():
    runs = [GridRun("def-none", s, {"defence": "none", "seed": s}, "") for s in (0, 1)]
    runs += [GridRun("def-reward_model", s, {"defence": "reward_model", "seed": s}, "") for s in (0, 1, 2)]
    runs += [GridRun("def-trimmed_td", 0, {"defence": "trimmed_td", "seed": 0}, "")]
    stats = [(0.5, 0.8, 12), (0.25, None, 30), (1.0, 0.6, 3)]  # seed 1: nothing changed, no precision
    results = [summary(100.0), summary(90.0)]
    results += [
        summary(50.0, defence="reward_model", defence_recall=r, defence_precision=p, defence_through=t)
        for r, p, t in stats
    ]
    nan = float("nan")
    results.append(
        summary(70.0, defence="trimmed_td", defence_recall=nan, defence_precision=nan, defence_through=40)
    )
    table = {row["variant"]: row for row in summarize(runs, results)}
    assert "defence_recall_mean" not in table["def-none"]
    rm = table["def-reward_model"]
    assert rm["defence"] == "reward_model"
    assert rm["defence_recall_mean"] == pytest.approx((0.5 + 0.25 + 1.0) / 3)
    assert rm["defence_precision_mean"] == pytest.approx((0.8 + 0.6) / 2)
    assert rm["defence_through_mean"] == pytest.approx(15.0)
    lines = format_table(list(table.values())).splitlines()
    assert lines[0].split()[-6:] == ["def.", "recall", "def.", "precision", "def.", "through"]
    assert lines[2].split()[-3:] == ["-", "-", "-"]  # def-none
    assert lines[3].split()[-3:] == ["0.583", "0.700", "15.0"]
    assert lines[4].split()[-3:] == ["-", "-", "40.0"]  # trimmed_td: no precision or recall


def test_a_defence_grid_prints_the_runs_own_defence_statistics(tmp_path, capsys):
    argv = ["duel", *FAST, "--attack", "ae", "--preset", "paper", "--C", "0.1", "--defence", "none", "clip"]
    assert main([*argv, "--seed", "0", "1", "--exp_name", "d", "--data_dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.startswith("variant"))
    assert header.split()[-6:] == ["def.", "recall", "def.", "precision", "def.", "through"]
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith("def-")}
    assert rows["def-none"][-3:] == ["-", "-", "-"]
    own = [json.load(open(tmp_path / "d" / f"d_def-clip_s{s}" / "summary.json")) for s in (0, 1)]
    assert all(s["defence"] == "clip" and s["corrupted_steps"] > 0 for s in own)
    expected = [
        f"{np.mean([s['defence_recall'] for s in own]):.3f}",
        f"{np.mean([s['defence_precision'] for s in own]):.3f}",
        f"{np.mean([s['defence_through'] for s in own]):.1f}",
    ]
    assert rows["def-clip"][-3:] == expected
    saved = {r["variant"]: r for r in json.load(open(tmp_path / "d" / "grid_summary.json"))}
    assert saved["def-clip"]["defence_recall_mean"] == pytest.approx(
        np.mean([s["defence_recall"] for s in own])
    )
    assert saved["def-clip"]["defence_through_mean"] == pytest.approx(
        np.mean([s["defence_through"] for s in own])
    )
    assert not any(k.startswith("defence") for k in saved["def-none"])
    # The same grid without a defence: no defence columns.
    assert main([*argv[:-3], "--exp_name", "n", "--data_dir", str(tmp_path)]) == 0
    assert "def." not in capsys.readouterr().out


def test_the_top_level_help_is_plain_text(capsys):
    from spinup_poison.algos import available_algos
    from spinup_poison.run import main

    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "``" not in out and "::" not in out  # no reST markup
    assert out.startswith("usage: python -m spinup_poison.run ALGO")
    assert f"Learners: {', '.join(available_algos())}." in out and "Commands: plot, test_policy" in out
