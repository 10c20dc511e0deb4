"""Summaries of recorded trials (ROS-free: also after the runner and the graph are gone):
per trial summary.json, summary.md and plots in its folder (rrr_bringup.analysis), and
summary.json / summary.md of all trials."""
from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

from rrr_bringup import analysis
from rrr_bringup.trial_streams import REQUIRED

if TYPE_CHECKING:  # (only for annotations: trial imports this module)
    from rrr_bringup.trial import TrialResult


def summarise(res: TrialResult, plots: bool = True) -> dict:
    """Analyse a recorded trial: summary.json, summary.md and plots in its folder
    (ROS-free: also after the runner and the graph are gone)."""
    meta = res.meta
    try:
        if not res.n:
            raise ValueError("no samples: the trial never started")
        s = analysis.analyse_folder(res.folder, res.bag, meta, plots=plots)
    except ValueError as ex:  # nothing (useful) recorded: a summary of what is known
        s = {**meta, "samples": 0, "analysis": str(ex), "bag": str(res.bag)}
        analysis.write_summary(res.folder, s)
    if res.status == "finished" and s.get("complete") is False:
        # the bag has every sample, but not every one is valid (NaN, wrong size)
        res.status = "incomplete"
        bad = {t: v for t, v in (s.get("streams") or {}).items()
               if t in (s.get("required") or REQUIRED) and v.get("missing")}
        res.reason = "the bag lacks valid samples of the trial: " + "; ".join(
            f"{t} {v['missing']} of {res.n} (first k = {v.get('first_missing')})"
            for t, v in bad.items())
        s = analysis.update_meta(res.folder, {"status": res.status, "reason": res.reason})
    res.summary = s
    return s


def summarise_all(results: list[TrialResult], out: str | Path, plots: bool = True) -> list[dict]:
    """Summaries of every trial not yet analysed (``plots``: with its PNGs), and
    summary.json / summary.md of all of them in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for r in results:
        if not r.summary and r.bag is not None:
            summarise(r, plots=plots)
    rows = [r.summary for r in results if r.summary]
    (out / "summary.json").write_text(json.dumps(rows, indent=2,
                                                 default=analysis._json_default) + "\n")
    (out / "summary.md").write_text("# Trials\n\n" + analysis.trial_table(rows))
    return rows
