"""docs/interfaces.md lists every topic of ``rrr_common.topics`` (the one home of names,
types and QoS) with its type and QoS profile, and no topic that does not exist."""
from __future__ import annotations

import re
from pathlib import Path

from rrr_common import qos as Q
from rrr_common import topics as T

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "interfaces.md"
ROW = re.compile(r"^\|\s*`(/[^`]+)`\s*\|([^|]*)\|([^|]*)\|")


def _topics() -> dict[str, T.Topic]:
    return {t.name: t for t in vars(T).values() if isinstance(t, T.Topic)}


def _profiles() -> dict[int, str]:
    """id of each QoS profile object of rrr_common.qos -> its name (STREAM and COMMAND are
    equal profiles, so they are told apart by identity)."""
    return {id(v): k for k, v in vars(Q).items() if k.isupper() and hasattr(v, "reliability")}


def _doc_rows() -> dict[str, list[tuple[str, str]]]:
    """Topic table rows of the doc: name -> [(type column, QoS column), ...]."""
    rows: dict[str, list[tuple[str, str]]] = {}
    for line in DOC.read_text(encoding="utf-8").splitlines():
        m = ROW.match(line)
        if m:
            rows.setdefault(m.group(1), []).append((m.group(2).strip(), m.group(3).strip()))
    return rows


def test_the_module_has_the_topics_this_test_reads():
    topics = _topics()
    assert len(topics) >= 20 and "/joint_states" in topics and "/tau" in topics
    names = _profiles()
    assert {names[id(t.qos)] for t in topics.values()} >= {"STREAM", "COMMAND", "STATUS",
                                                           "TRIAL", "CLOCK"}


def test_every_topic_is_documented_once_with_its_type_and_qos():
    rows, names = _doc_rows(), _profiles()
    problems = []
    for name, t in sorted(_topics().items()):
        got = rows.get(name)
        if not got:
            problems.append(f"{name}: no row in a topic table of docs/interfaces.md")
            continue
        if len(got) > 1:
            problems.append(f"{name}: {len(got)} rows (one table row per topic)")
        typ, qos = got[0]
        if t.type.__name__ not in typ:
            problems.append(f"{name}: type column {typ!r}, the topic's type is "
                            f"{t.type.__name__}")
        want = names.get(id(t.qos), "?")
        if qos != want:
            problems.append(f"{name}: QoS column {qos!r}, the topic's profile is {want}")
    assert not problems, "\n".join(problems)


def test_every_documented_topic_exists():
    topics = _topics()
    stale = sorted(set(_doc_rows()) - set(topics))
    assert not stale, f"docs/interfaces.md documents topics rrr_common.topics lacks: {stale}"
