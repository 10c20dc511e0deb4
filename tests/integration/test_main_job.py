"""The main job (./run = rrr-demo, README quick start) over the real node graph.

Its options parse (the graph's own --load/--model are the demo's: a second --load once made
every start fail with an argparse conflict before anything ran), and a short writing task
runs end to end: references, homing, the PD and the H∞ trial, each complete and recorded,
and the comparison written with both feedbacks.
"""
from __future__ import annotations

import json

import pytest

from rrr_bringup import demo


def test_help_lists_the_graph_options(capsys):
    with pytest.raises(SystemExit) as ex:
        demo.main(["--help"])
    assert ex.value.code == 0
    text = capsys.readouterr().out
    for opt in ("--load", "--model", "--text", "--references-only", "--set"):
        assert opt in text, opt


def test_bad_load_is_exit_2_naming_it(capsys):
    with pytest.raises(SystemExit) as ex:
        demo.main(["--load", "anvil", "--references-only"])
    assert ex.value.code == 2
    assert "--load" in capsys.readouterr().err


def test_short_main_job_runs_both_feedbacks(tmp_path, ns):
    out = tmp_path / "out"
    assert demo.main(["--out", str(out), "--text", "LL", "--namespace", ns, "--load", "rod"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    text = json.dumps(summary)
    for fb in ("pd", "hinf"):
        assert fb in text, fb
    for d in sorted((out / "trials").iterdir()):
        s = json.loads((d / "summary.json").read_text())
        assert s["status"] == "finished", (d.name, s["status"])
    assert (out / "summary.md").exists() and (out / "compare_errors.png").exists()
