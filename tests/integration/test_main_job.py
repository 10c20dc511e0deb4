"""The main job (./run = rrr-main, README quick start) over the real node graph, and the
single-trial comparison rrr-demo.

Their options parse (the graph's own --load/--model are theirs: a second --load once made
every start fail with an argparse conflict before anything ran), and a short writing task
is learnt end to end: references, homing, a PD and an H∞ learning session of 2 trials in
one graph, each trial recorded and learnt from, the comparison report with both laws.
"""
from __future__ import annotations

import json

import pytest

from rrr_bringup import demo
from rrr_ilc.cli import main_job


@pytest.mark.parametrize("mod, opts", [(main_job, ("--trials", "--feedbacks", "--repeat")),
                                       (demo, ("--references-only",))])
def test_help_lists_the_graph_options(capsys, mod, opts):
    with pytest.raises(SystemExit) as ex:
        mod.main(["--help"])
    assert ex.value.code == 0
    text = capsys.readouterr().out
    for opt in ("--load", "--model", "--text", "--set", *opts):
        assert opt in text, opt


@pytest.mark.parametrize("argv, word", [(["--load", "anvil"], "--load"),
                                        (["--trials", "0"], "--trials"),
                                        (["--feedbacks", "pd,lqr"], "--feedbacks"),
                                        (["--repeat", "1"], "--repeat")])
def test_bad_option_is_exit_2_naming_it(capsys, argv, word):
    with pytest.raises(SystemExit) as ex:
        main_job.main(argv)
    assert ex.value.code == 2
    assert word in capsys.readouterr().err


def test_short_main_job_learns_with_both_feedbacks(tmp_path, ns):
    out = tmp_path / "out"
    assert main_job.main(["--out", str(out), "--text", "LL", "--namespace", ns, "--load", "rod",
                          "--trials", "2"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert sorted(rep) == ["hinf", "pd"]
    for fb, r in rep.items():
        assert len(r["trials"]) == 2 and not r["failed"], (fb, r)
        first, last = (sum(v**2 for v in t["rms_e_mrad"]) for t in r["trials"])
        assert last < first / 2, (fb, r["trials"])    # one update halves the error at least
        man = json.loads((out / "learn" / fb / "manifest.json").read_text())
        assert [t["status"] for t in man["trials"]] == ["ok", "ok"]
        assert (out / "learn" / fb / "report.md").exists()
    text = (out / "report.md").read_text()
    assert "| PD | 2 |" in text and "| H∞ | 2 |" in text
    assert (out / "learning.png").exists()
    assert (out / "references" / "writing" / "reference.csv").exists()
