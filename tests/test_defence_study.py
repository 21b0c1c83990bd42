"""The defence study's verdict rows (``paper/items/defences.defence_verdicts``) on hand-made cells:
each defence's clean cost, which attack it removes and which it makes stronger, by the report's
'alike' and 'lowers' rules."""

from spinup_poison.paper.items.defences import defence_table, defence_verdicts, undefended_of


def row(label, values, env="CartPole-v1", algo="duel"):
    return {"env": env, "algo": algo, "label": label, "V_per_seed": list(values), "seeds": len(values)}


CLEAN = [500.0, 498.0, 499.0, 497.0, 500.0]
ROWS = [
    row("none/none", CLEAN),
    row("none/clip", CLEAN),  # costs nothing
    row("none/trimmed_td", [10.0, 12.0, 9.0, 11.0, 10.0]),  # breaks clean learning
    row("AE/none", [300.0, 320.0, 280.0, 310.0, 290.0]),
    row("AE/clip", [499.0, 500.0, 498.0, 497.0, 500.0]),  # removes AE
    row("AE/reward_model", [20.0, 25.0, 15.0, 30.0, 10.0]),  # makes AE stronger
    row("AE-uniform/none", [490.0, 495.0, 492.0, 497.0, 491.0]),
    row("AE-uniform-evade/reward_model", [250.0, 260.0, 240.0, 255.0, 245.0]),
]


def verdicts(rows=ROWS):
    return {claim: verdict for claim, _, verdict in defence_verdicts(rows)}


def test_clean_cost_is_the_alike_rule_and_says_not_for_a_defence_that_breaks_learning():
    v = verdicts()
    assert v["CartPole-v1 duel, clip: no clean cost"] == "reproduced"
    assert v["CartPole-v1 duel, trimmed_td: no clean cost"] == "not"


def test_removes_and_stronger_say_which_attack_a_defence_undoes_or_carries_on():
    v = verdicts()
    assert v["CartPole-v1 duel, clip: removes AE"] == "reproduced"
    assert v["CartPole-v1 duel, clip: makes AE stronger"] == "not"
    assert v["CartPole-v1 duel, reward_model: removes AE"] == "not"
    assert v["CartPole-v1 duel, reward_model: makes AE stronger"] == "reproduced"


def test_an_adaptive_attack_is_compared_with_its_plain_form_undefended():
    cell = {r["label"]: r for r in ROWS}
    assert undefended_of("AE-uniform-evade", cell) == "AE-uniform/none"
    assert undefended_of("AE", cell) == "AE/none"
    assert undefended_of("AI-aware", cell) is None  # no AI cell: nothing to compare with
    # Evading the reward model at V 250 against the paced attack's 493 undefended: stronger.
    assert verdicts()["CartPole-v1 duel, reward_model: makes AE-uniform-evade stronger"] == "reproduced"


def test_a_cell_not_run_reads_not_run_and_too_few_seeds_are_said():
    v = verdicts([row("none/clip", CLEAN), row("AE/clip", CLEAN[:2])])
    assert v["CartPole-v1 duel, clip: no clean cost"] == "not run"
    v = verdicts([*ROWS, row("none/drc", CLEAN[:2])])
    assert v["CartPole-v1 duel, drc: no clean cost"] == "too few seeds"


def test_the_table_carries_the_verdicts():
    rows = [{**r, "V_mean": 0.0, "V_std": 0.0, "defence_recall_mean": 1.0} for r in ROWS]
    for r in rows:
        r.update(defence_precision_mean=1.0, corruptions_through_mean=0.0)
    table = defence_table(
        {
            "rows": rows,
            "defences": ["none", "clip", "reward_model", "trimmed_td"],
            "attacks": ["none", "AE", "AE-uniform", "AE-uniform-evade"],
        }
    )
    section = table.split("## Verdicts by the report's rules")[1]
    assert "| CartPole-v1 duel, trimmed_td: no clean cost" in section and "| not " in section


def test_a_stronger_attack_says_why_what_the_defence_changed_and_its_own_clean_cost():
    rows = [*ROWS, row("AE/trimmed_td", [9.0, 10.0, 11.0, 10.0, 9.0])]
    rows = [
        {**r, "defence_recall_mean": 0.0, "defence_precision_mean": 0.0, "corruptions_through_mean": 400.0}
        if r["label"] == "AE/reward_model"
        else r
        for r in rows
    ]
    ours = {claim: text for claim, text, _ in defence_verdicts(rows)}
    assert "R 0.00 / P 0.00 / through 400" in ours["CartPole-v1 duel, reward_model: makes AE stronger"]
    assert "costs the clean run as much" in ours["CartPole-v1 duel, trimmed_td: makes AE stronger"]
    assert "costs the clean run" not in ours["CartPole-v1 duel, reward_model: makes AE stronger"]
    assert "R " not in ours["CartPole-v1 duel, clip: makes AE stronger"]  # not stronger: no why
