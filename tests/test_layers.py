"""The package's structure: one-way layers (import-linter contract in .importlinter), no import
circles, and no function-local import between the package's own modules."""

import ast
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "spinup_poison")
# Optional dependencies may be imported where they are used, so a plain install needs none of them.
# scipy, rliable, tabulate: the report extra; torch.utils.tensorboard (it needs the tensorboard
# package) and wandb: the trackers' extras; gymnasium.envs.box2d.lunar_lander (it needs Box2D, the
# box2d extra): bounds' heuristic LunarLander policy
OPTIONAL = {
    "mpi4py",
    "stable_baselines3",
    "ray",
    "matplotlib",
    "scipy",
    "rliable",
    "tabulate",
    "moviepy",
    "wandb",
    "torch.utils.tensorboard",
    "gymnasium.envs.box2d.lunar_lander",
}


def package_files():
    for dirpath, _, files in os.walk(PACKAGE):
        for name in files:
            if name.endswith(".py"):
                yield os.path.join(dirpath, name)


def function_local_imports(path: str):
    """(line, imported module) of every import statement inside a function of the file."""
    tree = ast.parse(open(path).read(), path)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for inner in ast.walk(node):
                if isinstance(inner, ast.Import):
                    found += [(inner.lineno, alias.name) for alias in inner.names]
                elif isinstance(inner, ast.ImportFrom):
                    found.append((inner.lineno, "." * inner.level + (inner.module or "")))
    return found


def test_import_contract():
    exe = shutil.which("lint-imports") or os.path.join(os.path.dirname(sys.executable), "lint-imports")
    if not os.path.exists(exe):
        pytest.fail("lint-imports is missing: pip install -e '.[test]' installs import-linter")
    proc = subprocess.run(
        [exe, "--config", os.path.join(ROOT, ".importlinter")], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 kept, 0 broken" in proc.stdout


def test_no_function_local_imports_but_optional_dependencies():
    bad = []
    for path in package_files():
        lines = open(path).read().splitlines()
        for lineno, module in function_local_imports(path):
            top = module.lstrip(".").split(".")[0]
            if not {top, module} & OPTIONAL or module.startswith("."):
                bad.append(f"{os.path.relpath(path, ROOT)}:{lineno} imports {module}")
                continue
            context = " ".join(lines[max(lineno - 3, 0) : lineno])
            if "#" not in context and "optional" not in context.lower():
                bad.append(f"{os.path.relpath(path, ROOT)}:{lineno} imports {module} without saying why")
    assert not bad, "\n".join(bad)


def test_no_import_circles():
    import grimp

    graph = grimp.build_graph("spinup_poison")
    modules = sorted(graph.modules)
    circles = []
    for a in modules:
        for b in graph.find_modules_directly_imported_by(a):
            if a != b and graph.chain_exists(importer=b, imported=a):
                circles.append(" -> ".join(graph.find_shortest_chain(importer=b, imported=a) + (b,)))
    assert not circles, "\n".join(sorted(set(circles))[:10])


def test_the_scan_can_fail(tmp_path):
    # A function-local import of the package itself is found by the scan.
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from spinup_poison.algos import train\n    return train\n")
    assert function_local_imports(str(f)) == [(2, "spinup_poison.algos")]


# -- no module names a module of a higher layer, not even by string ----------------------------
LAYERS = [  # lowest first; packages of one floor share it (.importlinter's ':')
    ("spinup_poison.utils",),
    ("spinup_poison.attacks",),
    ("spinup_poison.defences",),
    ("spinup_poison.algos",),
    ("spinup_poison.experiments", "spinup_poison.benchmarks"),
    ("spinup_poison.paper",),
    ("spinup_poison.cli",),
]
TOP = ["spinup_poison.run", "spinup_poison.bench"]


def named_modules(path: str):
    """(line, text) of every string constant in the file that names a ``spinup_poison`` module
    (``"spinup_poison.cli.mpi_entry"``, as ``python -m`` or ``importlib`` take it); docstrings,
    which describe rather than name, are left out."""
    tree = ast.parse(open(path).read(), path)
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.body[0] if node.body else None
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docstrings.add(id(first.value))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            for word in node.value.replace("`", " ").replace('"', " ").split():
                if word.startswith("spinup_poison.") and word.rstrip(".,:;)") != "spinup_poison.":
                    found.append((node.lineno, word.rstrip(".,:;)")))
    return found


def layer_of(module: str) -> int:
    for i, layer in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in layer):
            return i
    return len(LAYERS) if any(module == t or module.startswith(t + ".") for t in TOP) else -1


def upward_names(paths) -> list[str]:
    bad = []
    for path in paths:
        rel = os.path.relpath(path, ROOT)
        here = layer_of(rel[: -len(".py")].replace(os.sep, ".").removesuffix(".__init__"))
        for lineno, name in named_modules(path):
            # the top floor's texts (usage lines, the report's header) name the commands a user types
            command = layer_of(name) == len(LAYERS) and here >= LAYERS.index(
                ("spinup_poison.experiments", "spinup_poison.benchmarks")
            )
            if 0 <= here < len(LAYERS) - 1 and layer_of(name) > here and not command:
                bad.append(f"{rel}:{lineno} names {name}")
    return bad


def test_no_module_names_a_higher_layer_even_by_string():
    """The import contract sees imports only; a module launched by its name (mpiexec ... python -m
    spinup_poison.cli.mpi_entry) from a lower layer is the same upward dependency."""
    bad = upward_names(package_files())
    assert not bad, "\n".join(bad)


def test_the_string_scan_can_fail(tmp_path):
    d = tmp_path / "spinup_poison" / "algos"
    d.mkdir(parents=True)
    f = d / "m.py"
    f.write_text('"""Doc: spinup_poison.cli.x is fine here."""\nENTRY = "spinup_poison.cli.mpi_entry"\n')
    global ROOT
    saved, ROOT = ROOT, str(tmp_path)
    try:
        assert upward_names([str(f)]) == [
            f"{os.path.join('spinup_poison', 'algos', 'm.py')}:2 names spinup_poison.cli.mpi_entry"
        ]
    finally:
        ROOT = saved


ATTACK_NAMES = ("ur", "ae", "ai", "rf", "ap", "va2cp")


def attack_names_in(paths) -> list[str]:
    """Where a string constant is an attack's name: the learners and utilities may know none (an
    attack is one module of attacks/, found through its registry)."""
    found = []
    for path in paths:
        for node in ast.walk(ast.parse(open(path).read(), path)):
            if isinstance(node, ast.Constant) and node.value in ATTACK_NAMES:
                found.append(f"{os.path.relpath(path, ROOT)}:{node.lineno} names the attack {node.value!r}")
    return found


def test_no_attack_name_below_attacks_but_in_attacks():
    lower = [p for p in package_files() if os.sep + "algos" + os.sep in p or os.sep + "utils" + os.sep in p]
    bad = attack_names_in(lower)
    assert not bad, "\n".join(bad)


def test_the_attack_name_scan_can_fail(tmp_path):
    f = tmp_path / "m.py"
    f.write_text('def needs_target(cfg):\n    return cfg.attack in ("ae", "ai")\n')
    assert [b.split(" names ")[1] for b in attack_names_in([str(f)])] == [
        "the attack 'ae'",
        "the attack 'ai'",
    ]
