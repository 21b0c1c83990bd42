"""The paper's items are one module each (``paper/items/``): no other module of ``paper/`` names an
item, and a new item is one module that registers an ``Item``, which ``paper NAME``, ``paper list``
and ``paper report`` then know with no other file edited."""

import ast
import importlib.util
import os

from md_tables import table_rows  # tests/md_tables.py: a table's cells, whatever its padding

from spinup_poison.paper.plan import ITEMS, unregister_item
from spinup_poison.paper.report import write_report
from spinup_poison.run import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER = os.path.join(ROOT, "spinup_poison", "paper")
# The few string constants outside paper/items/ that equal an item's name but name something else
# (file, value): why. Any other, in any file, is an item named outside its module.
OTHER_MEANINGS = {
    ("runner.py", "E"): "the budget option E, always in a run's name",
    ("runner.py", "radius"): "the option radius, always in a run's name",
    ("runner.py", "va2cp"): "the attack va2cp, whose runs' cost is its simulated updates",
    ("speeds.py", "va2cp"): "the attack va2cp, whose cost model speeds.json keeps",
    ("cells.py", "E"): "the budget option E, which only an attack reads",
    ("cells.py", "radius"): "the option radius, which only an attack reads",
}


def item_names_in(paths, names) -> list[tuple[str, int, str]]:
    """(file name, line, value) of every string constant in the files equal to one of ``names``
    (docstrings included: a docstring never is a bare name)."""
    found = []
    for path in paths:
        for node in ast.walk(ast.parse(open(path).read(), path)):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in names:
                found.append((os.path.basename(path), node.lineno, node.value))
    return found


def paper_files_but_items() -> list[str]:
    return [
        os.path.join(d, f)
        for d, _, files in os.walk(PAPER)
        if os.path.join(PAPER, "items") not in (d, os.path.dirname(d))
        for f in files
        if f.endswith(".py")
    ]


def test_no_module_of_paper_but_the_items_names_an_item():
    found = item_names_in(paper_files_but_items(), set(ITEMS))
    bad = [f"{f}:{line} names the item {v!r}" for f, line, v in found if (f, v) not in OTHER_MEANINGS]
    assert not bad, "\n".join(bad)
    assert {(f, v) for f, _, v in found} == set(OTHER_MEANINGS)  # no stale exception


def test_the_item_name_scan_can_fail(tmp_path):
    f = tmp_path / "report.py"
    f.write_text('"""Doc."""\n\ndef section(item):\n    return item.name == "whole"\n')
    assert item_names_in([str(f)], set(ITEMS)) == [("report.py", 4, "whole")]


TOY = '''
"""A toy paper item: dueling DQN on CartPole, clean and AE at one C, smoke scale only."""
from spinup_poison.paper.plan import Item, Priority, attack_grids, register_item

NAME = "toy_item"


def toy_grids(scale, experts=None):
    return attack_grids("duel", "CartPole-v1", scale, (0.05,), labels=("none", "AE"))


def toy_verdicts(rec, ctx=None):
    return [("toy: every cell ran", "yes", f"{len(rec['rows'])} cells", "reproduced")]


register_item(
    Item(
        NAME,
        "Toy figure (a test's)",
        "A toy claim.",
        None,
        "bars",
        toy_grids,
        verdicts=toy_verdicts,
        priority=(Priority("toy at smoke scale", NAME, "smoke", {}, rank=100),),
    )
)
'''


def test_a_new_item_is_one_module(tmp_path, capsys):
    module = tmp_path / "toy_item.py"
    module.write_text(TOY)
    spec = importlib.util.spec_from_file_location("toy_item", module)
    before = ITEMS.names()
    spec.loader.exec_module(importlib.util.module_from_spec(spec))  # registers the item
    try:
        assert ITEMS.names() == (*before, "toy_item")
        data, out = str(tmp_path / "data"), str(tmp_path / "out")
        assert main(["paper", "toy_item", "--scale", "smoke", "--data_dir", data, "--out", out]) == 0
        rec_dir = tmp_path / "out" / "toy_item" / "smoke"
        assert {"toy_item.json", "table.md", "toy_item.png"} <= set(os.listdir(rec_dir))
        capsys.readouterr()
        assert main(["paper", "list", "--scale", "smoke", "--data_dir", data, "--out", out]) == 0
        listed = capsys.readouterr().out
        assert "toy_item  Toy figure (a test's)" in listed
        report = tmp_path / "NEW_REPORT.md"
        assert main(["paper", "report", "--out", out, "--report", str(report)]) == 0
        text = report.read_text()
        assert "## toy_item: Toy figure (a test's)" in text
        assert "toy at smoke scale: `python -m spinup_poison.run paper toy_item --scale smoke" in text
        # the tally: no results at small or paper scale
        assert any(row[:2] == ["toy_item", "-"] for row in table_rows(text))
        # With the smoke results shown, its claims are the module's verdicts.
        assert write_report(out, str(report), include_smoke=True) == 0
        assert ["toy: every cell ran", "yes", "2 cells", "reproduced"] in table_rows(report.read_text())
    finally:
        unregister_item("toy_item")
    assert ITEMS.names() == before
