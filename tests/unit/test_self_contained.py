"""The repository explains itself (docs/method.md §1.1): no tracked text file cites a document
or a path outside the repository, and every "docs/<page>.md §n" reference names a page that
exists and a section number that is a heading of that page.

Section numbers are read from the pages' headings ("## 4. Dynamics", "### 4.2 Linear ...").
Inside docs/method.md, references to its own sections ("§6.1", "§6.3–6.5") are checked as
well; bracketed citations of the sources ("[T, §5.3.2]") are not its sections and are skipped.
"""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"

# the external document's name, built here so that this file does not cite it itself
_EXT = "SP" + "EC"
EXTERNAL = re.compile(rf"(?<![A-Za-z0-9_]){_EXT}(?![A-Za-z0-9_])")  # not SPECS, SPECTRUM
# an absolute path of the machine the project was written on, or the external document's
# directory (spelt in two pieces, like _EXT)
OUTSIDE = re.compile(r"(?<![\w.~-])/wo" r"rk/|\bshared/" + _EXT)
PARENT = re.compile(r"(?<![\w.])((?:\.\./)+[\w.-][\w./-]*)")

NUM = r"\d+(?:\.\d+)*"
SECTIONS = rf"§§?\s*{NUM}(?:\s*[-–]\s*§?\s*{NUM}|\s*(?:,|and|or|/)\s*§\s*{NUM})*"
DOC_REF = re.compile(rf"(?<![\w/.-])(?P<prefix>docs/)?(?P<page>[A-Za-z0-9_-]+\.md)"
                     rf"(?P<sections>\s*{SECTIONS})?")
OWN_REF = re.compile(rf"(?<![\w/.])(?P<sections>{SECTIONS})")
HEADING = re.compile(rf"^#{{1,6}}\s+(?P<num>{NUM})\.?\s", re.M)
SKIP_DIRS = {".git", ".venv", "out", "__pycache__", "build", "install", "log"}


def tracked_text_files() -> list[Path]:
    """Every tracked file that is UTF-8 text (git ls-files; a tree without git: every file
    outside the build and run directories)."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], check=True,
                             capture_output=True).stdout.decode()
        names = [n for n in out.split("\0") if n]
    except (OSError, subprocess.CalledProcessError):
        names = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*")
                 if p.is_file() and not SKIP_DIRS & set(p.relative_to(ROOT).parts)]
    files = []
    for n in sorted(names):
        p = ROOT / n
        if not p.is_file():
            continue
        raw = p.read_bytes()
        if b"\0" in raw:
            continue
        try:
            raw.decode("utf-8")
        except UnicodeDecodeError:
            continue
        files.append(p)
    assert files, f"no tracked text files found under {ROOT}"
    return files


def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def section_numbers(page: Path) -> set[str]:
    return {m.group("num") for m in HEADING.finditer(page.read_text(encoding="utf-8"))}


def cited_sections(sections: str) -> list[str]:
    return re.findall(NUM, sections or "")


def bad_doc_refs(text: str, where: str, docs: Path = DOCS) -> list[str]:
    """Problems with the "docs/<page>.md §n" references of ``text`` (``where``: its name)."""
    bad = []
    pages: dict[str, set[str] | None] = {}
    for m in DOC_REF.finditer(text):
        page, secs = m.group("page"), m.group("sections")
        if not m.group("prefix") and not secs:
            continue  # a bare "README.md" is not a docs reference
        path = docs / page
        if page not in pages:
            pages[page] = section_numbers(path) if path.is_file() else None
        have = pages[page]
        loc = f"{where}:{_line(text, m.start())}"
        if have is None:
            bad.append(f"{loc}: docs/{page} does not exist")
            continue
        for n in cited_sections(secs):
            if n not in have:
                bad.append(f"{loc}: docs/{page} has no section {n} (its sections: "
                           f"{', '.join(sorted(have, key=_key)) or 'none numbered'})")
    return bad


def bad_own_refs(text: str, where: str, have: set[str]) -> list[str]:
    """References of a page to its own sections ("§6.1"), outside [bracketed] citations
    and outside "page.md §n" references (checked by bad_doc_refs)."""
    blank = re.sub(r"\[[^\]\n]*\]", lambda m: " " * len(m.group(0)), text)
    blank = DOC_REF.sub(lambda m: " " * len(m.group(0)) if m.group("sections") else m.group(0),
                        blank)
    bad = []
    for m in OWN_REF.finditer(blank):
        for n in cited_sections(m.group("sections")):
            if n not in have:
                bad.append(f"{where}:{_line(text, m.start())}: no section {n} on this page")
    return bad


def _key(n: str):
    return tuple(int(x) for x in n.split("."))


def _report(problems: list[str]) -> str:
    head = "\n".join(problems[:40])
    more = f"\n... and {len(problems) - 40} more" if len(problems) > 40 else ""
    return f"{len(problems)} problem(s):\n{head}{more}"


def test_no_reference_to_the_external_specification():
    problems = []
    for p in tracked_text_files():
        text = p.read_text(encoding="utf-8")
        for m in EXTERNAL.finditer(text):
            i = _line(text, m.start())
            problems.append(f"{p.relative_to(ROOT)}:{i}: {text.splitlines()[i - 1].strip()}")
    assert not problems, ("cite docs/method.md instead of a document outside the repository; "
                          + _report(problems))


def test_no_path_outside_the_repository():
    problems = []
    for p in tracked_text_files():
        text = p.read_text(encoding="utf-8")
        rel = p.relative_to(ROOT)
        for m in OUTSIDE.finditer(text):
            problems.append(f"{rel}:{_line(text, m.start())}: {m.group(0)!r}")
        for m in PARENT.finditer(text):
            target = (p.parent / m.group(1)).resolve()
            if ROOT != target and ROOT not in target.parents:
                problems.append(f"{rel}:{_line(text, m.start())}: {m.group(1)!r} points "
                                f"outside the repository")
    assert not problems, _report(problems)


def test_doc_section_references_exist():
    problems = []
    for p in tracked_text_files():
        problems += bad_doc_refs(p.read_text(encoding="utf-8"), str(p.relative_to(ROOT)))
    for page in sorted(DOCS.glob("*.md")):
        have = section_numbers(page)
        if have:
            problems += bad_own_refs(page.read_text(encoding="utf-8"),
                                     str(page.relative_to(ROOT)), have)
    assert not problems, _report(problems)


def test_method_page_has_numbered_sections_with_anchors():
    page = DOCS / "method.md"
    assert page.is_file(), "docs/method.md is the page every method reference points to"
    text = page.read_text(encoding="utf-8")
    nums = [m.group("num") for m in HEADING.finditer(text)]
    assert len(nums) == len(set(nums)), f"duplicate section numbers: {nums}"
    anchors = set(re.findall(r'<a id="s([\d.]+)"></a>\s*\n#', text))
    assert set(nums) == anchors, f"sections without an anchor: {sorted(set(nums) - anchors)}"


def test_the_checks_find_what_they_must(tmp_path):
    """The parsers on made-up text: a missing page, a missing section, a list and a range
    with a bad member are found; good references and bracketed citations pass."""
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "a.md").write_text("# A\n## 1. One\n### 1.2 Sub\n## 2 Two\n", encoding="utf-8")
    A, B = "docs/" + "a.md", "docs/" + "b.md"   # built so that this file holds no such reference itself
    good = f"see {A} §1.2, {A} §1, §2 and {A} §§1–2 and {A}"
    assert bad_doc_refs(good, "x", docs) == []
    bare = "a" + ".md"
    bad = bad_doc_refs(f"{B} §1\n{A} §3\n{A} §1, §4\n{A} §1.2-§1.5\n{bare} §9", "x", docs)
    assert [b.split(": ", 1)[0] for b in bad] == ["x:1", "x:2", "x:3", "x:4", "x:5"], bad
    assert f"{B} does not exist" in bad[0] and "no section 3" in bad[1]
    assert "no section 4" in bad[2] and "no section 1.5" in bad[3] and "no section 9" in bad[4]
    own = bad_own_refs(f"as in §1.2 and §2, see [T, §7.1] and {A} §1; but §3.1",
                       "a", {"1", "1.2", "2"})
    assert own == ["a:1: no section 3.1 on this page"], own
    assert EXTERNAL.search(f"({_EXT} §4.1)") and EXTERNAL.search(f"{_EXT}.md")
    assert not EXTERNAL.search(f"{_EXT}S = (") and not EXTERNAL.search(f"{_EXT}TRUM")
    up, work = "../" + "shared/", "/wo" + "rk/"
    assert OUTSIDE.search(f"`{up}{_EXT}.md`") and OUTSIDE.search(f"{work}shared/x")
    assert PARENT.search(f"see `{up}x`").group(1) == up + "x"
