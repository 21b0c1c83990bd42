"""Bad inputs and outputs of plot, paper report and the Ray backend: one ``error:`` line, status 2.

Every case runs the command and checks that stderr is exactly one line naming what is wrong, with
no traceback: through ``main`` in this process, and for one case of each command (and the Ray
cases, which need an environment of their own) in a real process, which also shows that nothing an
import prints reaches stderr. No test writes the real docs/REPRODUCTION.md (each passes
``--report`` into its own directory, and the real report is checked unchanged byte for byte) and
none starts a Ray cluster.
"""

import json
import os
import shutil

import pytest
from command import run_command

from spinup_poison.utils.config import ConfigError

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REAL_REPORT = os.path.join(REPO, "docs", "REPRODUCTION.md")
HEADER = ["Epoch", "TotalEnvInteracts", "AverageTestEpRet"]
TINY = ["--env", "CartPole-v1", "--epochs", "1", "--steps_per_epoch", "100"]


def cli(args, cwd=None, env=None, timeout=120, real_process=False):
    """``python -m spinup_poison.run ARGS``: through ``main`` in this process, or in a fresh one
    (``real_process``, or an ``env`` of its own)."""
    return run_command(args, real_process, cwd=cwd, env=env, timeout=timeout)


def assert_one_error_line(proc, *words):
    """Status 2, stderr exactly one ``error:`` line holding every word, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


# -- plot ------------------------------------------------------------------------------------
def make_run(root, rows, header=HEADER):
    """A run directory ``root/exp/exp_s0`` whose progress.txt holds ``header`` and ``rows``."""
    run = root / "exp" / "exp_s0"
    run.mkdir(parents=True)
    lines = ["\t".join(header)] + ["\t".join(map(str, r)) for r in rows]
    (run / "progress.txt").write_text("\n".join(lines) + "\n")
    return run / "progress.txt"


GOOD = [[1, 100, 10.0], [2, 200, 12.5], [3, 300, 14.0]]


@pytest.mark.parametrize(
    "last, what",
    [
        ([4, 400], "2 fields where the header has 3"),  # a killed writer's half line
        ([4, 400, 15.0, 7], "4 fields where the header has 3"),
        ([4, 400, "15.0x"], "'15.0x' in column AverageTestEpRet is not a number"),
    ],
    ids=["fewer", "more", "not-a-number"],
)
def test_plot_names_the_damaged_line_of_a_progress_file(tmp_path, last, what):
    path = make_run(tmp_path, [*GOOD, last])
    real = last == [4, 400]  # one case in a real process
    proc = cli(["plot", tmp_path / "exp", "--out", tmp_path / "curve.png"], real_process=real)
    assert_one_error_line(proc, f"{path} line 5:", what, "damaged")
    assert not (tmp_path / "curve.png").exists()


def test_plot_out_under_a_file_is_one_line(tmp_path):
    make_run(tmp_path, GOOD)
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" / "x.png"
    assert_one_error_line(cli(["plot", tmp_path / "exp", "--out", out]), f"cannot write --out {out}:")


def test_plot_out_in_an_unwritable_directory_is_one_line(tmp_path, monkeypatch, capsys):
    # In this process, with the permission check seeing the directory as read-only: root (CI runs
    # as root) may write anywhere, so a real chmod would prove nothing here.
    from spinup_poison.run import main

    make_run(tmp_path, GOOD)
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode: False if str(p) == str(locked) else real_access(p, mode)
    )
    assert main(["plot", str(tmp_path / "exp"), "--out", str(locked / "x.png")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert (
        len(err) == 1 and err[0] == f"error: cannot write --out {locked / 'x.png'}: {locked} is not writable"
    )
    assert os.listdir(locked) == []


@pytest.mark.parametrize("name", ["x.txt", "x", "x.jpeg"])
def test_plot_out_with_an_extension_it_cannot_write_is_one_line(tmp_path, name):
    make_run(tmp_path, GOOD)
    proc = cli(["plot", tmp_path / "exp", "--out", tmp_path / name])
    assert_one_error_line(proc, "--out", ".png, .pdf or .svg")
    assert sorted(os.listdir(tmp_path)) == ["exp"]  # refused before drawing: nothing written


# -- paper report ----------------------------------------------------------------------------
@pytest.fixture
def real_report_unchanged():
    """The checkout's docs/REPRODUCTION.md is the same, byte for byte, after the test."""
    before = open(REAL_REPORT, "rb").read() if os.path.exists(REAL_REPORT) else None
    yield
    after = open(REAL_REPORT, "rb").read() if os.path.exists(REAL_REPORT) else None
    assert after == before, "a test changed the real docs/REPRODUCTION.md"


def item_json(out, rec, name="lemma", scale="small"):
    """Write ``rec`` (a dict, or text as is) as the results JSON of ``name`` at ``scale``."""
    d = out / name / scale
    d.mkdir(parents=True)
    (d / f"{name}.json").write_text(rec if isinstance(rec, str) else json.dumps(rec))
    return d / f"{name}.json"


@pytest.mark.parametrize("made", [True, False], ids=["empty", "missing"])
def test_report_refuses_an_out_without_results(tmp_path, real_report_unchanged, made):
    out = tmp_path / "results"
    if made:
        out.mkdir()
    proc = cli(["paper", "report", "--out", out], cwd=tmp_path, real_process=made)
    assert_one_error_line(proc, f"--out {out} holds no results of paper items", "nothing written")
    assert not (tmp_path / "docs").exists()  # nothing written in the current directory either


def test_report_writes_where_report_says_and_never_under_the_current_directory(
    tmp_path, real_report_unchanged
):
    out = tmp_path / "results"
    item_json(out, {"rows": [], "seeds": 3, "scale": "small"})
    report = tmp_path / "elsewhere" / "R.md"
    proc = cli(["paper", "report", "--out", out, "--report", report], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "## lemma:" in report.read_text()
    assert not (tmp_path / "docs").exists()


def test_report_defaults_to_the_checkouts_docs_from_any_folder_of_it_only(tmp_path, monkeypatch):
    from spinup_poison.paper.report import default_report_path

    monkeypatch.chdir(os.path.join(REPO, "docs"))
    assert default_report_path() == REAL_REPORT
    monkeypatch.chdir(tmp_path)  # outside the checkout: no default (issue #41), --report must say where
    with pytest.raises(ConfigError, match="--report has a default .* only when run inside the checkout"):
        default_report_path()


def test_report_without_a_checkout_asks_for_report(tmp_path):
    # The package copied alone (no setup.py, no docs/ above it), as an installed wheel would be.
    shutil.copytree(
        os.path.join(REPO, "spinup_poison"),
        tmp_path / "site" / "spinup_poison",
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    out = tmp_path / "results"
    item_json(out, {"rows": [], "seeds": 3, "scale": "small"})
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    proc = cli(["paper", "report", "--out", out], cwd=tmp_path, env=env)
    assert_one_error_line(proc, "--report")
    assert not (tmp_path / "docs").exists()


@pytest.mark.parametrize(
    "text, what",
    [
        ('{"rows": [{"env": "CartPole-v1", "al', "not valid JSON"),  # truncated
        ("this is not json\n", "not valid JSON"),
        ('["rows"]', "missing 'rows'"),
        ('{"seeds": 3, "scale": "small"}', "missing 'rows'"),
        ('{"rows": [{"env": "CartPole-v1"}], "seeds": 3}', "missing"),
    ],
    ids=["truncated", "not-json", "not-an-object", "no-rows", "row-keys"],
)
def test_report_names_a_damaged_results_file(tmp_path, real_report_unchanged, text, what):
    out = tmp_path / "results"
    path = item_json(out, text)
    report = tmp_path / "R.md"
    proc = cli(["paper", "report", "--out", out, "--report", report], cwd=tmp_path)
    assert_one_error_line(proc, str(path), what)
    assert not report.exists()


# -- Ray -------------------------------------------------------------------------------------
def no_cluster_env(tmp_path):
    """An environment in which Ray finds no cluster of its own: no RAY_ADDRESS, and its temporary
    directory (where ``ray start`` records the latest cluster, ray_current_cluster) our own."""
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["RAY_TMPDIR"] = str(tmp_path / "raytmp")
    os.makedirs(env["RAY_TMPDIR"], exist_ok=True)
    return env


def raylet_running() -> bool:
    """Whether a Ray node runs on this machine (``auto`` would join it)."""
    ray = pytest.importorskip("ray")
    from ray._private.services import find_gcs_addresses

    return bool(find_gcs_addresses()) or ray.is_initialized()


def ray_grid(tmp_path, address):
    return cli(
        ["duel", *TINY, "--backend", "ray", "--ray_address", address, "--data_dir", tmp_path / "data"],
        env=no_cluster_env(tmp_path),
        timeout=60,
    )


def test_ray_address_where_nothing_listens_is_one_line_not_a_hang(tmp_path):
    pytest.importorskip("ray")
    proc = ray_grid(tmp_path, "127.0.0.1:1")
    assert_one_error_line(proc, "--ray_address 127.0.0.1:1: no Ray cluster answers there", "refused")


@pytest.mark.parametrize("address", ["nonsense", "host:notaport", "host:0", "host:65536", "ray://"])
def test_ray_address_of_a_wrong_form_is_one_line(tmp_path, address):
    pytest.importorskip("ray")
    proc = ray_grid(tmp_path, address)
    assert_one_error_line(proc, f"--ray_address {address}", "auto, HOST:PORT or ray://HOST:PORT")


def test_ray_address_auto_without_a_cluster_is_one_line(tmp_path):
    if raylet_running():
        pytest.skip("a Ray node runs on this machine: auto would join it")
    proc = ray_grid(tmp_path, "auto")
    assert_one_error_line(proc, "--ray_address auto", "no running Ray cluster")


def test_ray_address_auto_with_a_stale_record_is_one_line_not_a_hang(tmp_path):
    # `ray start` recorded a cluster that has since died (a crash leaves the record behind).
    if raylet_running():
        pytest.skip("a Ray node runs on this machine: auto would join it")
    record = tmp_path / "raytmp" / "ray" / "ray_current_cluster"
    record.parent.mkdir(parents=True)
    record.write_text("127.0.0.1:1\n")
    proc = ray_grid(tmp_path, "auto")
    assert_one_error_line(proc, "--ray_address auto (found ", ":1): no Ray cluster answers there")
